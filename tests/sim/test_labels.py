"""Labelled data with its labels (issue 22, item 7): a rollout's Dataset says which scenario,
seed and version made it, and its component axes have names."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import LETTER_TEXT
from locsec import __version__
from locsec.config.scenario import load_scenario, parse_scenario
from locsec.errors import ValidationError
from locsec.sim import dataset
from locsec.sim.labelled import case_rollouts, cases_to_xarray, write_netcdf
from locsec.sim.results import rollout_from_xarray
from locsec.studies.letter import scenario_roller

xr = pytest.importorskip("xarray")
ROOT = Path(__file__).resolve().parents[2]


def _rollout(name: str, runs: int = 2, particles: int = 40, **updates):
    scenario = load_scenario(ROOT / "scenarios" / name).with_updates(
        {"monte_carlo.runs": runs, "monte_carlo.seed": 11, "adversary.particles": particles}
        | updates
    )
    return scenario, scenario_roller(scenario, workers=1)(scenario.build_controller())


@pytest.fixture(scope="module")
def letter():
    return _rollout("letter.toml")


@pytest.fixture(scope="module")
def unicycle():
    # The adversary filters with a double integrator: coordinates that are not the robot's.
    updates = {"adversary.motion": "double_integrator", "adversary.input_knowledge": "none"}
    return _rollout("unicycle.toml", **updates)


def _netcdf(ds, path):
    write_netcdf(path, ds)
    return xr.load_dataset(path, engine="scipy")


def test_the_default_metadata_names_scenario_seed_and_version(letter):
    scenario, result = letter
    ds = result.to_xarray()  # nothing passed in
    meta = dataset.dataset_metadata(ds)
    assert meta["scenario"] == "letter" and meta["seed"] == 11 and meta["runs"] == 2
    assert meta["steps"] == scenario.steps and meta["particles"] == 40
    assert meta["robot"] == "double_integrator" and meta["sensing"] == "range"
    assert meta["nodes"] == len(scenario.network.nodes)
    assert meta["scenario_toml"] == scenario.to_toml()
    assert ds.attrs["locsec_version"] == __version__
    assert ds.attrs["scenario"] == "letter" and ds.attrs["seed"] == 11
    # What the caller passes wins over the rollout's record.
    assert dataset.dataset_metadata(result.to_xarray(seed=5, note="x"))["seed"] == 5


def test_the_seed_recorded_is_the_one_rollout_ran_with(letter):
    # The record is made inside rollout(): a rollout of another seed says so.
    scenario, result = letter
    other = scenario_roller(scenario.with_updates({"monte_carlo.seed": 12}), workers=1)(
        scenario.build_controller()
    )
    assert other.provenance["seed"] == 12 and result.provenance["seed"] == 11
    assert not np.array_equal(other.states, result.states)


def test_double_integrator_axes_have_names(letter, tmp_path):
    _, result = letter
    back = _netcdf(result.to_xarray(), tmp_path / "di.nc")
    assert list(back["coord"].values) == ["x", "y"]
    assert list(back["state"].values) == ["x", "y", "vx", "vy"]
    assert list(back["state2"].values) == ["x", "y", "vx", "vy"]
    # The labels select what they say.
    vx = back["states"].sel(state="vx").values
    np.testing.assert_array_equal(vx, result.states[..., 2])
    np.testing.assert_array_equal(back["deltas"].sel(coord="y").values, result.deltas[..., 1])
    cov = back["covariances"].sel(state="x", state2="vy").values
    np.testing.assert_array_equal(cov, result.covariances[..., 0, 3])
    for dim in ("coord", "state", "state2"):
        assert back[dim].attrs["description"]
    again = rollout_from_xarray(back)
    assert again.state_names == ("x", "y", "vx", "vy") and again.provenance == result.provenance


def test_a_wheeled_robot_is_labelled_by_its_model(unicycle, tmp_path):
    _, result = unicycle
    assert result.state_names == ("x", "y", "theta", "v")
    back = _netcdf(result.to_xarray(), tmp_path / "uni.nc")
    assert list(back["state"].values) == ["x", "y", "theta", "v"]
    assert back["deltas"].dims == ("run", "step", "input")
    assert list(back["input"].values) == ["a", "omega"]
    np.testing.assert_array_equal(back["states"].sel(state="theta").values, result.states[..., 2])
    # The adversary filters in its own double-integrator coordinates: they get their own axis.
    assert result.filter_names == ("x", "y", "vx", "vy")
    assert back["estimates"].dims == ("run", "t", "filter_state")
    assert back["covariances"].dims == ("run", "t", "filter_state", "filter_state2")
    assert list(back["filter_state"].values) == ["x", "y", "vx", "vy"]
    np.testing.assert_array_equal(
        back["estimates"].sel(filter_state="vy").values, result.estimates[..., 3]
    )
    assert dataset.dataset_metadata(back)["robot"] == "unicycle"
    again = rollout_from_xarray(back)
    for f in dataclasses.fields(again):
        a, b = getattr(again, f.name), getattr(result, f.name)
        if isinstance(a, np.ndarray):
            assert a.tobytes() == b.tobytes(), f.name
        elif f.name != "decision_seconds":
            assert a == b, f.name


def test_a_filter_in_the_robot_s_own_model_shares_its_axis(tmp_path):
    _, result = _rollout("unicycle.toml")
    assert result.filter_names == result.state_names == ("x", "y", "theta", "v")
    back = _netcdf(result.to_xarray(), tmp_path / "own.nc")
    assert back["estimates"].dims == ("run", "t", "state") and "filter_state" not in back.dims
    assert rollout_from_xarray(back).filter_names == ("x", "y", "theta", "v")


def test_cases_keep_each_case_record_and_share_the_common_one(letter, tmp_path):
    _, result = letter
    other = dataclasses.replace(result, provenance=result.provenance | {"seed": 99})
    ds = cases_to_xarray([("a", 1.0, result), ("b", None, other)])
    meta = dataset.dataset_metadata(ds)
    assert meta["scenario"] == "letter" and "seed" not in meta  # the seeds differ
    back = _netcdf(ds, tmp_path / "cases.nc")
    assert list(back["state"].values) == ["x", "y", "vx", "vy"]
    cases = case_rollouts(back)
    assert cases[0][2].provenance == result.provenance
    assert cases[1][2].provenance["seed"] == 99


def test_a_file_without_labels_still_reads(letter, tmp_path):
    # A file written before the axes had names: integer labels, no provenance attribute.
    _, result = letter
    ds = result.to_xarray()
    ds = ds.assign_coords({d: np.arange(ds.sizes[d], dtype=np.int32) for d in ("coord", "state")})
    ds = ds.assign_coords(state2=np.arange(4, dtype=np.int32))
    ds.attrs.pop(dataset.PROVENANCE)
    ds.attrs["locsec_metadata"] = json.dumps({})
    again = rollout_from_xarray(_netcdf(ds, tmp_path / "old.nc"))
    assert again.state_names == ("x", "y", "vx", "vy") and again.provenance == {}
    np.testing.assert_array_equal(again.states, result.states)


def _speed_only_rollout():
    from locsec.studies import scenario_roller

    scenario = parse_scenario(LETTER_TEXT + "[safety]\nspeed_max = 5.0\n")
    scenario = scenario.with_updates({"monte_carlo.runs": 2, "adversary.particles": 20})
    return scenario_roller(scenario, workers=1)(scenario.build_controller())


def test_to_xarray_of_a_speed_limit_only_rollout_is_written_by_plain_to_netcdf(tmp_path):
    """``to_xarray()`` once kept ``zone_clearance`` with a zero-length zone dimension, which
    NetCDF-3 cannot read back."""
    xr = pytest.importorskip("xarray")
    from locsec.sim.results import rollout_from_xarray

    result = _speed_only_rollout()
    assert result.zone_clearance.shape == (2, 0)
    result.to_xarray().to_netcdf(tmp_path / "r.nc", engine="scipy")
    back = rollout_from_xarray(xr.load_dataset(tmp_path / "r.nc", engine="scipy"))
    assert back.zone_clearance.shape == (2, 0)
    assert back.states.tobytes() == result.states.tobytes()


def test_a_damaged_dataset_is_refused_by_name():
    """A NaN in states, or states cut to 3 times for 10 steps, was once read without a word."""
    pytest.importorskip("xarray")
    import numpy as np

    from locsec.sim.results import rollout_from_xarray

    ds = _speed_only_rollout().to_xarray()
    bad = ds.copy(deep=True)
    bad["states"].values[1, 2, 0] = np.nan
    with pytest.raises(ValidationError) as err:
        rollout_from_xarray(bad)
    assert err.value.field == "ds.states[1, 2, 0]"
    with pytest.raises(ValidationError) as err:
        rollout_from_xarray(ds.isel(t=slice(0, 3)))
    assert err.value.field == "ds.t"
    minus = ds.copy(deep=True)
    minus["plan_clearance"].values[0, 0] = -np.inf
    with pytest.raises(ValidationError, match="plan_clearance"):
        rollout_from_xarray(minus)


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda r, e: r.to_xarray(note=float("nan")), "metadata.note"),
        (lambda r, e: r.to_xarray(timing="yes"), "timing"),
        (lambda r, e: e.cases_to_xarray(None), "labelled"),
        (lambda r, e: e.cases_to_xarray([("taylor", float("nan"), r)]), "labelled[0].alpha"),
    ],
)
def test_export_arguments_are_checked(call, field):
    """Bad export arguments (a NaN note, a non-bool timing, no cases) once failed inside xarray."""
    pytest.importorskip("xarray")
    from locsec.sim import labelled as export

    with pytest.raises(ValidationError) as err:
        call(_speed_only_rollout(), export)
    assert err.value.field == field


def test_a_rollout_read_without_timing_can_be_exported_and_read_again(tmp_path):
    """The reader's own "not timed" NaN marker was once refused on the second read."""
    xr = pytest.importorskip("xarray")
    from locsec.sim.labelled import write_netcdf
    from locsec.sim.results import rollout_from_xarray, rollout_to_xarray

    write_netcdf(tmp_path / "a.nc", rollout_to_xarray(_speed_only_rollout(), timing=False))
    once = rollout_from_xarray(xr.load_dataset(tmp_path / "a.nc", engine="scipy"))
    twice = rollout_from_xarray(once.to_xarray())
    assert twice.decision_seconds.shape == once.decision_seconds.shape
    assert twice.states.tobytes() == once.states.tobytes()
