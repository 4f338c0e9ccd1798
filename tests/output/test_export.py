"""Labelled export: Rollout <-> xarray Dataset <-> NetCDF, trajectories.csv, closest approach."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from locsec.cli import main
from locsec.config.scenario import letter_scenario, load_scenario
from locsec.errors import LocsecError, ValidationError
from locsec.output.report import experiment_cases
from locsec.sim import dataset, results
from locsec.sim import labelled as export
from locsec.sim.labelled import write_netcdf
from locsec.sim.results import Rollout
from locsec.studies import run_experiment, scenario_roller

ROOT = Path(__file__).resolve().parents[2]


def _scenario(name: str = "letter", runs: int = 10, particles: int = 40):
    base = letter_scenario() if name == "letter" else load_scenario(ROOT / "scenarios" / name)
    return base.with_updates({"monte_carlo.runs": runs, "adversary.particles": particles})


@pytest.fixture(scope="module")
def letter_rollout():
    scenario = _scenario()
    return scenario, scenario_roller(scenario, workers=1)(scenario.build_controller())


@pytest.fixture(scope="module")
def keep_out_rollout():
    scenario = _scenario("keep_out.toml")
    return scenario, scenario_roller(scenario, workers=1)(scenario.build_controller())


def _assert_same(a: Rollout, b: Rollout) -> None:
    """Every field equal; arrays with the same dtype, shape and bytes (bit for bit)."""
    for f in dataclasses.fields(Rollout):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert isinstance(y, np.ndarray), f.name
            assert x.dtype == y.dtype and x.shape == y.shape, f.name
            assert x.tobytes() == y.tobytes(), f.name
        else:
            assert x == y and type(x) is type(y), f.name


def _netcdf(ds, path):
    xr = pytest.importorskip("xarray")
    write_netcdf(path, ds)
    return xr.load_dataset(path, engine="scipy")


def _hand_built(runs: int = 3, steps: int = 4, nodes: int = 2, zones: int = 2) -> Rollout:
    rng = np.random.default_rng(7)
    states = rng.normal(size=(runs, steps + 1, 4))
    states[0, 0, 0] = -0.0  # the sign of zero survives
    converged = rng.random((runs, steps)) < 0.5
    converged[0, 0], converged[0, 1] = True, False
    plan = rng.random((runs, steps))
    plan[1] = np.inf  # "no plan"
    slack = np.zeros((runs, steps))
    slack[2, 3] = 5e-324  # the smallest subnormal
    return Rollout(
        states=states,
        nominal=rng.normal(size=(runs, steps, 2)),
        deltas=rng.normal(size=(runs, steps, 2)),
        estimates=rng.normal(size=(runs, steps + 1, 4)),
        det_j=rng.random((runs, steps + 1)) * 1e300,
        converged=converged,
        decision_seconds=rng.random((2, steps)),
        controller="horizon",
        alpha=0.1,
        stuck=~converged,
        plan_clearance=plan,
        emulated=None,
        emulation="independent",
        pcrb=None,
        ranges=rng.random((runs, steps, nodes)),
        covariances=None,
        smoothed=None,
        adversary="none+rbpf",
        infeasible=converged.copy(),
        slack=slack,
        zone_clearance=rng.normal(size=(runs, zones)),
        **_present({"true_nodes": rng.normal(size=(runs, nodes, 2))}),
        node_clearance=rng.random((runs, nodes)),
    )


def _present(optional: dict) -> dict:
    """The optional fields this Rollout has (another helper adds fields as we go)."""
    names = {f.name for f in dataclasses.fields(Rollout)}
    return {k: v for k, v in optional.items() if k in names}


# -- the Dataset's layout ---------------------------------------------------------------------


def test_every_rollout_field_is_exported():
    """A new Rollout field must get a variable (or be a scalar attribute): none is dropped."""
    names = {f.name for f in dataclasses.fields(Rollout)}
    assert names == set(dataset.VARIABLES) | set(dataset.SCALARS)


def test_dataset_layout(letter_rollout):
    pytest.importorskip("xarray")
    scenario, result = letter_rollout
    ds = result.to_xarray(**export.scenario_metadata(scenario))
    runs, steps = result.runs, result.steps
    assert dict(ds.sizes) == {
        "run": runs,
        "t": steps + 1,
        "step": steps,
        "coord": 2,
        "state": 4,
        "state2": 4,
        "node": 3,
        "chunk": result.decision_seconds.shape[0],
    }
    assert ds["states"].dims == ("run", "t", "state")
    assert ds["controls"].dims == ("run", "step", "coord")
    assert ds["covariances"].dims == ("run", "t", "state", "state2")
    assert ds["node_clearance"].dims == ("run", "node")
    for name in ("infeasible", "slack", "zone_clearance"):  # no safety: not recorded
        assert name not in ds
    assert ds.attrs["controller"] == "taylor" and ds.attrs["alpha"] == result.alpha
    assert ds.attrs["emulation"] == result.emulation
    assert ds.attrs["adversary"] == result.adversary
    assert ds.attrs["scenario"] == "letter" and ds.attrs["seed"] == 0
    assert ds.attrs["scenario_toml"] == scenario.to_toml()
    from locsec import __version__

    assert ds.attrs["locsec_version"] == __version__
    np.testing.assert_array_equal(ds["states"].values, result.states)
    np.testing.assert_array_equal(ds["controls"].values, result.nominal + result.deltas)


def test_adversary_error_is_the_position_error(letter_rollout):
    pytest.importorskip("xarray")
    _, result = letter_rollout
    err = result.to_xarray()["adversary_error"].values
    for r in range(result.runs):
        for t in range(result.steps + 1):
            want = math.dist(result.estimates[r, t, :2], result.states[r, t, :2])
            assert err[r, t] == pytest.approx(want, rel=1e-14, abs=1e-15)


# -- NetCDF round trips -----------------------------------------------------------------------


def test_netcdf_round_trip_of_a_rollout(letter_rollout, tmp_path):
    scenario, result = letter_rollout
    meta = export.scenario_metadata(scenario)
    back = _netcdf(result.to_xarray(**meta), tmp_path / "one.nc")
    _assert_same(results.rollout_from_xarray(back), result)
    # The rollout's own record (seed, runs, robot, ...) is the default metadata.
    assert dataset.dataset_metadata(back) == result.provenance | meta
    assert back.attrs["scenario_toml"] == scenario.to_toml()
    assert back["converged"].dtype == bool


def test_netcdf_round_trip_keeps_bools_none_fields_and_odd_numbers(tmp_path):
    result = _hand_built()
    meta = {
        "scenario": "α-test ✓",
        "scenario_toml": 'name = "α"\n[x]\ny = 1\n',
        "seed": 10**18,  # beyond NetCDF3's 32-bit integer attributes: kept in the JSON
        "flag": True,
        "nothing": None,
        "ratio": 0.1,
    }
    ds = results.rollout_to_xarray(result, **meta)
    for name in ("emulated", "pcrb", "covariances", "smoothed"):
        assert name not in ds
    back = _netcdf(ds, tmp_path / "odd.nc")
    again = results.rollout_from_xarray(back)
    _assert_same(again, result)
    for name in ("emulated", "pcrb", "covariances", "smoothed"):
        assert getattr(again, name) is None
    assert again.converged.any() and not again.converged.all()
    assert np.signbit(again.states[0, 0, 0])
    assert dataset.dataset_metadata(back) == meta
    assert back.attrs["scenario"] == "α-test ✓"


def test_netcdf_round_trip_with_safety_fields(keep_out_rollout, tmp_path):
    scenario, result = keep_out_rollout
    assert result.zone_clearance is not None and result.zone_clearance.shape[1] > 0
    ds = result.to_xarray(**export.scenario_metadata(scenario))
    assert ds["zone_clearance"].dims == ("run", "zone")
    assert ds["infeasible"].dims == ("run", "step")
    _assert_same(results.rollout_from_xarray(_netcdf(ds, tmp_path / "safe.nc")), result)


def test_netcdf_round_trip_with_an_empty_axis(tmp_path):
    # A [safety] table with speed limits only: zone_clearance has 0 columns, which NetCDF-3
    # cannot store as an array (a 0-length dimension is its unlimited one).
    result = _hand_built(zones=0)
    assert result.zone_clearance.shape == (3, 0)
    back = _netcdf(results.rollout_to_xarray(result), tmp_path / "nozones.nc")
    assert "zone_clearance" not in back and back.attrs[dataset.EMPTY_VARIABLES]
    _assert_same(results.rollout_from_xarray(back), result)
    other = dataclasses.replace(result, controller="exact")
    cases = export.case_rollouts(
        _netcdf(
            export.cases_to_xarray([("a", 1.0, result), ("b", None, other)], timing=True),
            tmp_path / "c.nc",
        )
    )
    _assert_same(cases[0][2], result)
    _assert_same(cases[1][2], other)


def test_cli_netcdf_with_speed_limits_only_is_readable(tmp_path, capsys):
    xr = pytest.importorskip("xarray")

    text = (ROOT / "scenarios" / "keep_out.toml").read_text()
    text = text[: text.index("[safety]")] + "[safety]\nspeed_max = 5.0\n"
    path = tmp_path / "speed.toml"
    path.write_text(text)
    out = tmp_path / "out"
    argv = ["run", str(path), "--out", str(out), "--no-figures", "--runs", "2"]
    assert main([*argv, "--particles", "30", "--format", "netcdf"]) == 0
    capsys.readouterr()
    cases = export.case_rollouts(xr.load_dataset(out / "results.nc", engine="scipy"))
    assert cases and all(r.zone_clearance.shape == (2, 0) for _, _, r in cases)


def test_without_timing_the_decision_seconds_are_nan(letter_rollout, tmp_path):
    _, result = letter_rollout
    back = _netcdf(results.rollout_to_xarray(result, timing=False), tmp_path / "nt.nc")
    assert "decision_seconds" not in back
    again = results.rollout_from_xarray(back)
    assert again.decision_seconds.shape == (1, result.steps)
    assert np.isnan(again.decision_seconds).all()
    _assert_same(dataclasses.replace(again, decision_seconds=result.decision_seconds), result)


def test_cases_round_trip(letter_rollout, tmp_path):
    scenario, result = letter_rollout
    other = dataclasses.replace(result, states=result.states + 1.0, controller="exact", alpha=2.0)
    labelled = [("nominal", None, result), ("exact H=5", 2.0, other)]
    ds = export.cases_to_xarray(labelled, timing=True, **export.scenario_metadata(scenario))
    assert ds.sizes["case"] == 2 and ds.attrs["format"] == dataset.CASES_FORMAT
    back = _netcdf(ds, tmp_path / "cases.nc")
    assert list(back["policy"].values) == ["nominal", "exact H=5"]
    assert list(back["controller"].values) == ["taylor", "exact"]
    cases = export.case_rollouts(back)
    assert [(p, a) for p, a, _ in cases] == [("nominal", None), ("exact H=5", 2.0)]
    _assert_same(cases[0][2], result)
    _assert_same(cases[1][2], other)
    assert dataset.dataset_metadata(back) == result.provenance | export.scenario_metadata(scenario)


def test_cases_must_share_their_axes(letter_rollout):
    pytest.importorskip("xarray")
    _, result = letter_rollout
    fewer = dataclasses.replace(
        result,
        **{
            f.name: getattr(result, f.name)[:5]
            for f in dataclasses.fields(Rollout)
            if isinstance(getattr(result, f.name), np.ndarray) and f.name != "decision_seconds"
        },
    )
    with pytest.raises(ValidationError, match="labelled"):
        export.cases_to_xarray([("a", 1.0, result), ("b", 1.0, fewer)])


def test_bad_input_is_refused(letter_rollout):
    pytest.importorskip("xarray")
    _, result = letter_rollout
    with pytest.raises(ValidationError, match="metadata"):
        results.rollout_to_xarray(result, **{"bad key": 1})
    with pytest.raises(ValidationError, match="reserved"):
        results.rollout_to_xarray(result, controller="x")
    with pytest.raises(ValidationError, match=r"metadata\.seq"):
        results.rollout_to_xarray(result, seq=[1, 2])
    with pytest.raises(ValidationError, match="Rollout"):
        results.rollout_to_xarray("not a rollout")
    cases = export.cases_to_xarray([("nominal", None, result)])
    with pytest.raises(ValidationError, match="format"):
        results.rollout_from_xarray(cases)
    with pytest.raises(ValidationError, match="format"):
        export.case_rollouts(result.to_xarray())
    with pytest.raises(ValidationError, match="states"):
        results.rollout_from_xarray(result.to_xarray().drop_vars("states"))


def test_missing_xarray_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "xarray", None)  # import xarray -> ImportError
    with pytest.raises(LocsecError, match=r"'xarray' extra.*locsec\[xarray\]"):
        dataset.require_netcdf()


# -- trajectories.csv -------------------------------------------------------------------------


def test_trajectory_rows_are_the_states(letter_rollout, tmp_path):
    _, result = letter_rollout
    other = dataclasses.replace(result, states=result.states[:, :, [1, 0, 2, 3]] * 3.0)
    labelled = [("nominal", None, result), ("taylor", 4.5, other)]
    rows = export.trajectory_rows(labelled)
    runs, times = result.runs, result.steps + 1
    assert len(rows) == 2 * runs * times
    k = 0
    for policy, alpha, r in labelled:
        for run in range(runs):
            for t in range(times):
                x, y = float(r.states[run, t, 0]), float(r.states[run, t, 1])
                want = (policy, alpha, run, t, x, y)
                assert rows[k] == want
                assert all(type(a) is type(b) for a, b in zip(rows[k], want, strict=True))
                k += 1
    pytest.importorskip("xarray")  # (the test extra has it: no skip in CI)
    # The same rows from the Dataset and from the file.
    ds = export.cases_to_xarray(labelled)
    assert export.trajectory_rows(ds) == rows
    assert export.trajectory_rows(_netcdf(ds, tmp_path / "c.nc")) == rows
    one = export.trajectory_rows(other.to_xarray())
    assert one == [("taylor", other.alpha, *row[2:]) for row in rows[runs * times :]]


def test_trajectories_csv_written_by_experiments(tmp_path):
    from locsec.output.report import write_experiment

    exp = run_experiment(_scenario(runs=10, particles=30), fig3_alphas=(2.0,))
    write_experiment(exp, tmp_path / "out", figures=False)
    with open(tmp_path / "out" / "trajectories.csv", newline="") as fh:
        table = list(csv.reader(fh))
    assert tuple(table[0]) == export.TRAJECTORY_COLUMNS
    body = table[1:]
    cases = experiment_cases(exp)
    assert [c[:2] for c in cases] == [
        ("nominal", None),
        ("random", None),
        ("taylor", exp.scenario.controller.alpha),
        ("taylor", 2.0),
    ]
    k = 0
    for policy, alpha, result in cases:
        for run in range(result.runs):
            for t in range(result.steps + 1):
                p, a, r, tt, x, y = body[k]
                assert (p, a, int(r), int(tt)) == (
                    policy,
                    "" if alpha is None else repr(alpha),
                    run,
                    t,
                )
                assert float(x) == result.states[run, t, 0]  # repr: exact
                assert float(y) == result.states[run, t, 1]
                k += 1
    assert k == len(body)
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert "trajectories.csv" in {f["name"] for f in manifest["files"]}
    assert not (tmp_path / "out" / "results.nc").exists()  # csv: no NetCDF


# -- closest approach -------------------------------------------------------------------------


def _brute_clearance(states, nodes):
    """min over t of ||p_t - q_j||, one run, node and time at a time."""
    runs, times = states.shape[:2]
    out = np.empty((runs, len(nodes)))
    for r in range(runs):
        for j, q in enumerate(nodes):
            out[r, j] = min(math.dist(states[r, t, :2], q) for t in range(times))
    return out


def test_node_clearance_is_the_closest_approach(letter_rollout):
    scenario, result = letter_rollout
    nodes = scenario.build_network().nodes
    assert result.node_clearance.shape == (result.runs, len(nodes))
    np.testing.assert_allclose(
        result.node_clearance, _brute_clearance(result.states, nodes), rtol=1e-14, atol=1e-14
    )


def test_node_clearance_counts_the_start():
    """Starting 0.2 m from node (5, 3), at rest: the closest approach is at t = 0 or, where
    the disturbance pushed the agent nearer, at t = 1 (the nominal then moves it away)."""
    scenario = _scenario().with_updates({"start": [5.0, 2.8, 0.0, 0.0]})
    result = scenario_roller(scenario, workers=1)(scenario.build_nominal())
    nodes = scenario.build_network().nodes
    assert np.all(result.node_clearance[:, 0] <= 0.2 + 1e-12)
    assert np.sum(np.isclose(result.node_clearance[:, 0], 0.2, rtol=1e-12)) >= 3
    np.testing.assert_allclose(
        result.node_clearance, _brute_clearance(result.states, nodes), rtol=1e-14, atol=1e-14
    )


def test_node_clearance_uses_the_true_nodes():
    scenario = _scenario("uncertain_nodes.toml", runs=10, particles=30)
    result = scenario_roller(scenario, workers=1)(scenario.build_controller())
    true_nodes = result.true_nodes
    # The scenario draws each run's true nodes: a skip here would hide the case this test is for.
    assert true_nodes is not None and true_nodes.shape[0] == result.runs
    want = np.stack(
        [_brute_clearance(result.states[r : r + 1], true_nodes[r])[0] for r in range(result.runs)]
    )
    np.testing.assert_allclose(result.node_clearance, want, rtol=1e-14, atol=1e-14)


# -- the command line -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv",
    [
        ["reproduce"],
        ["run", "letter"],
        ["compare", "letter", "--controllers", "taylor", "--alphas", "1"],
    ],
    ids=["reproduce", "run", "compare"],
)
def test_cli_format_netcdf_writes_results_nc(argv, tmp_path, capsys):
    xr = pytest.importorskip("xarray")

    out = tmp_path / "out"
    small = ["--runs", "10", "--particles", "30", "--no-progress", "--no-figures"]
    assert main([*argv, *small, "--out", str(out), "--format", "netcdf"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    listed = {f["name"] for f in manifest["files"]}
    assert {"results.nc", "trajectories.csv"} <= listed
    ds = xr.load_dataset(out / "results.nc", engine="scipy")
    assert ds.attrs["format"] == dataset.CASES_FORMAT
    assert list(ds["policy"].values[:2]) == ["nominal", "random"]
    assert ds.sizes["run"] == 10
    assert "decision_seconds" not in ds  # wall times stay in timing.json
    rows = export.trajectory_rows(ds)
    with open(out / "trajectories.csv", newline="") as fh:
        table = list(csv.reader(fh))[1:]
    assert len(table) == len(rows)
    for got, want in zip(table[::97], rows[::97], strict=True):
        assert got[0] == want[0] and float(got[4]) == want[4] and float(got[5]) == want[5]
    meta = dataset.dataset_metadata(ds)
    assert meta["runs"] == 10 and meta["particles"] == 30 and meta["scenario"] == "letter"


def test_results_nc_is_the_same_for_the_same_seed(tmp_path):
    pytest.importorskip("xarray")
    from locsec.output.report import write_experiment

    scenario = _scenario(runs=10, particles=30)
    for name in ("a", "b"):
        write_experiment(run_experiment(scenario), tmp_path / name, False, format="netcdf")
    assert (tmp_path / "a" / "results.nc").read_bytes() == (
        tmp_path / "b" / "results.nc"
    ).read_bytes()


@pytest.mark.parametrize("command", [["reproduce"], ["run", "letter"], ["compare"]])
def test_cli_without_xarray_says_which_extra(command, tmp_path, capsys, monkeypatch):
    from locsec import studies as experiments

    def no_computing(*args, **kwargs):
        raise AssertionError("computed before the format was checked")

    monkeypatch.setattr(experiments, "reproduce", no_computing)
    monkeypatch.setattr(experiments, "run_experiment", no_computing)
    monkeypatch.setattr(experiments, "compare", no_computing)
    monkeypatch.setitem(sys.modules, "xarray", None)
    out = tmp_path / "out"
    code = main(
        [*command, "--runs", "10", "--out", str(out), "--no-progress", "--format", "netcdf"]
    )
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'xarray' extra" in err[0] and "locsec[xarray]" in err[0]
    assert not out.exists()  # refused before anything was computed or written


def test_cli_csv_is_the_default(tmp_path, capsys):

    out = tmp_path / "out"
    assert (
        main(
            [
                "reproduce",
                "--runs",
                "10",
                "--particles",
                "30",
                "--out",
                str(out),
                "--no-progress",
                "--no-figures",
            ]
        )
        == 0
    )
    names = {p.name for p in out.iterdir()}
    assert "trajectories.csv" in names and "results.nc" not in names


def test_a_results_folder_with_results_nc_can_be_replaced(tmp_path):
    """results.nc is listed in the manifest, so a later run may replace the folder whole."""
    pytest.importorskip("xarray")
    from locsec.output.report import write_experiment

    exp = run_experiment(_scenario(runs=10, particles=30))
    out = tmp_path / "out"
    write_experiment(exp, out, figures=False, format="netcdf")
    assert (out / "results.nc").exists()
    write_experiment(exp, out, figures=False, format="csv")
    assert not (out / "results.nc").exists() and (out / "trajectories.csv").exists()
    with pytest.raises(ValidationError, match="format"):
        write_experiment(exp, tmp_path / "bad", figures=False, format="hdf5")
    assert not (tmp_path / "bad").exists()


def test_the_netcdf_file_names_its_only_non_finite_markers(tmp_path, cli, scenario_file):
    """The NetCDF file once held NaN and infinity without saying which variables use them as
    markers."""
    xr = pytest.importorskip("xarray")
    scenario = scenario_file()
    code, _, err = cli(
        "run", scenario, "--format", "netcdf", "--no-figures", "--out", tmp_path / "o"
    )
    assert code == 0, err
    with xr.open_dataset(tmp_path / "o" / "results.nc") as ds:
        assert "NaN" in ds["alpha"].attrs["description"]
        assert "inf" in ds["plan_clearance"].attrs["description"]
        for name, var in ds.data_vars.items():
            if name != "plan_clearance" and np.issubdtype(var.dtype, np.floating):
                assert np.all(np.isfinite(var.values)), name
