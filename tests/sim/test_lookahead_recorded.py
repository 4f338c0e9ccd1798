"""The decisions the safety filter's look-ahead replaced, recorded in every result (issue 21).

``Rollout.looked_ahead`` travels as ``Rollout.unsafe_state`` does: the rollout's record, the
NetCDF dataset, ``looked_ahead_fraction`` in the summary and ``info["looked_ahead"]`` of the
environments. Independent computation: the same decisions replayed one by one through
:func:`locsec.sim.step.filtered_change` from the recorded states (noise-free runs, exact own
state), whose look-ahead flags the record must equal, run by run and step by step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from locsec.config.scenario import load_scenario
from locsec.control.base import ControllerSettings, Decision
from locsec.sim import metrics
from locsec.sim.rollout import rollout
from locsec.sim.step import filtered_change

KEEP_OUT = Path(__file__).resolve().parents[2] / "scenarios" / "keep_out.toml"
CENTRE = np.array([5.0, 5.0])
#: Moving starts the check accepts at u_max 1 that the one-step filter loses to a target pulling
#: at the zone (from tests/sim/test_lookahead.py's aimed starts), and one it never needs to save.
STARTS = ([0.66, 1.92, 2.49, 1.99], [1.1, 2.41, 2.3, 1.87], [0.84, 8.98, 2.71, -3.43], [0.0] * 4)


@dataclass(frozen=True)
class Pulling:
    """A controller whose target pulls at the zone's centre at 3 per coordinate (absolute
    input; the nominal is taken off), from its own exact state."""

    settings: ControllerSettings = field(
        default_factory=lambda: ControllerSettings(alpha=0.0, certainty_equivalent="own")
    )
    name: str = "pulling"
    uses_emulation = False

    def decide(self, plant, t, x_ce, nominal, rng, memory=None, belief=None) -> Decision:
        gap = CENTRE - x_ce[:, :2]
        return Decision(3.0 * gap / np.linalg.norm(gap, axis=1, keepdims=True) - nominal)


def _scenario(start: list[float]) -> Any:
    return load_scenario(KEEP_OUT).with_updates(
        {"safety.u_max": 1.0, "dynamics.q": 0.0, "adversary.particles": 200, "start": start}
    )


def _replayed(scenario: Any, result: Any) -> np.ndarray:
    """The look-ahead's flags of every recorded decision, replayed from the recorded states."""
    plant = scenario.build_plant()
    flags = np.zeros(result.deltas.shape[:2], bool)
    for t in range(result.deltas.shape[1]):
        x, pi = result.states[:, t], result.nominal[:, t]
        delta, _, _, ahead = filtered_change(
            plant.safety, x, pi, plant.dynamics, np.inf, Pulling().decide(plant, t, x, pi, None)
        )
        np.testing.assert_allclose(delta, result.deltas[:, t], atol=1e-12)
        flags[:, t] = ahead
    return flags


@pytest.fixture(scope="module")
def rolled() -> list[tuple[Any, Any]]:
    out = []
    for start in STARTS:
        scenario = _scenario(start)
        plant = scenario.build_plant()
        assert plant.safety.start_problem(np.array(start), 1.0) is None  # the check accepts it
        result = rollout(
            plant, Pulling(), scenario.build_adversary(plant), scenario.build_start(), 3, seed=0
        )
        out.append((scenario, result))
    return out


def test_the_rollout_records_each_replaced_decision(rolled):
    replaced = 0
    for scenario, result in rolled:
        assert result.looked_ahead is not None and result.looked_ahead.dtype == bool
        np.testing.assert_array_equal(result.looked_ahead, _replayed(scenario, result))
        replaced += int(result.looked_ahead.sum())
        # the look-ahead kept every run out of the zone on every segment
        assert result.segment_clearance.min() >= 0.0
    assert replaced >= 3  # it binds in these runs (and never in the resting start's)
    assert not rolled[-1][1].looked_ahead.any()


def test_the_summary_counts_the_replaced_decisions(rolled):
    for _, result in rolled:
        s = metrics.summary(result)
        assert s["looked_ahead_fraction"] == pytest.approx(result.looked_ahead.mean())
        keys = list(s)  # beside unsafe_state_fraction
        assert keys.index("looked_ahead_fraction") == keys.index("unsafe_state_fraction") + 1
    assert metrics.summary(rolled[0][1])["looked_ahead_fraction"] > 0


def test_the_dataset_carries_the_replaced_decisions(rolled, tmp_path):
    pytest.importorskip("xarray")
    import xarray as xr

    from locsec.sim.labelled import case_rollouts, cases_to_xarray, write_netcdf
    from locsec.sim.results import rollout_from_xarray

    _, result = rolled[0]
    ds = result.to_xarray()
    assert ds["looked_ahead"].dims == ("run", "step")
    assert ds["looked_ahead"].dtype == bool and "description" in ds["looked_ahead"].attrs
    np.testing.assert_array_equal(ds["looked_ahead"].values, result.looked_ahead)
    path = write_netcdf(tmp_path / "r.nc", ds)
    with xr.open_dataset(path) as read:
        back = rollout_from_xarray(read.load())
    assert back.looked_ahead.dtype == bool
    np.testing.assert_array_equal(back.looked_ahead, result.looked_ahead)
    # and in a cases Dataset (compare's, the sweep's)
    cases = cases_to_xarray([("pulling", None, r) for _, r in rolled])
    for (_, _, back), (_, r) in zip(case_rollouts(cases), rolled, strict=True):
        np.testing.assert_array_equal(back.looked_ahead, r.looked_ahead)


def test_without_safety_nothing_is_recorded():
    scenario = load_scenario(KEEP_OUT.with_name("letter.toml")).with_updates(
        {"adversary.particles": 100}
    )
    plant = scenario.build_plant()
    result = rollout(
        plant,
        scenario.build_nominal(),
        scenario.build_adversary(plant),
        scenario.build_start(),
        2,
        seed=0,
    )
    assert result.looked_ahead is None
    assert "looked_ahead_fraction" not in metrics.summary(result)


def test_the_environment_reports_the_replaced_decisions(rolled):
    pytest.importorskip("gymnasium")
    from locsec.envs.secrecy import Episodes, make_setup

    scenario, result = rolled[0]
    episodes = Episodes.from_seed(make_setup(scenario), result.runs, 0)
    seen = []
    for t in range(result.steps):
        loop = episodes.loop
        _, info = episodes.step(Pulling().decide(None, t, loop.own, loop.nominal, None).delta)
        seen.append(info["looked_ahead"])
    flags = np.stack(seen, axis=1)
    assert flags.any()
    np.testing.assert_array_equal(flags, result.looked_ahead)


def test_the_safety_warning_names_the_replaced_decisions_beside_a_failure(rolled):
    from dataclasses import replace

    from locsec.studies.letter import safety_warning

    _, result = rolled[0]
    share = result.looked_ahead.mean()
    assert share > 0
    # the look-ahead at work alone is no failure: no warning from it
    calm = replace(result, infeasible=np.zeros_like(result.infeasible))
    calm = replace(calm, unsafe_state=np.zeros_like(result.unsafe_state))
    assert safety_warning({"pulling": calm}) is None
    failed = replace(calm, unsafe_state=np.ones_like(result.unsafe_state))
    warning = safety_warning({"pulling": failed})
    assert warning is not None and f"{share:.1%} replaced by the look-ahead" in warning
    # where it never bound, the text is the one without the record
    never = replace(failed, looked_ahead=np.zeros_like(result.looked_ahead))
    assert safety_warning({"pulling": never}) == safety_warning(
        {"pulling": replace(failed, looked_ahead=None)}
    )
    assert "look-ahead" not in safety_warning({"pulling": never})
