"""Labelled data with its labels (issue 22, item 7): a rollout's Dataset says which scenario,
seed and version made it, and its component axes have names."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from locsec import __version__
from locsec.config.scenario import load_scenario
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
