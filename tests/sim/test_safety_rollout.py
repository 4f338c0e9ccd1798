"""Safety constraints in the closed loop: the rollout's safety filter (issue 12, items 3 and 5)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from locsec.config.scenario import load_scenario
from locsec.core.qp import solve_p2
from locsec.sim import metrics
from locsec.sim.rollout import rollout

KEEP_OUT = Path(__file__).resolve().parents[2] / "scenarios" / "keep_out.toml"


@pytest.fixture(scope="module")
def keep_out():
    scenario = load_scenario(KEEP_OUT).with_updates({"adversary.particles": 200})
    return scenario, scenario.build_plant()


def _roll(scenario, plant, controller, runs=200):
    adversary = scenario.build_adversary(plant)
    return rollout(plant, controller, adversary, scenario.build_start(), runs=runs, seed=1)


@pytest.mark.parametrize(
    ("name", "alpha", "options"),
    [
        ("nominal", None, {}),
        ("taylor", 1.0, {}),
        ("taylor", 4.5, {}),
        ("horizon", 1.0, {"horizon": 5}),
    ],
)
def test_no_run_enters_the_keep_out_zone(keep_out, name, alpha, options):
    scenario, plant = keep_out
    ctrl = (
        scenario.build_nominal()
        if name == "nominal"
        else scenario.build_controller(name=name, alpha=alpha, **options)
    )
    result = _roll(scenario, plant, ctrl, runs=100 if name == "horizon" else 200)
    s = metrics.summary(result)
    assert s["zone_entries"] == 0 and s["min_zone_clearance"] > 0, s
    assert s["infeasible_fraction"] == 0.0 and s["max_slack"] == 0.0
    # The speed limit of the scenario holds at every step on the planned (noise-free) speeds:
    # the true speed exceeds it only by the process noise.
    speed = np.linalg.norm(result.states[:, 1:, 2:], axis=-1)
    assert speed.max() <= plant.safety.speed_max + 0.05


def test_without_the_filter_the_nominal_path_crosses_the_zone(keep_out):
    # The check above bites: the same runs with no safety table enter the disc.
    scenario, plant = keep_out
    free = scenario.with_updates({"safety.keep_out": [], "safety.speed_max": float("inf")})
    free = free.with_updates({"safety.u_max": float("inf")})
    free_plant = free.build_plant()
    assert free_plant.safety is None
    result = _roll(free, free_plant, free.build_nominal())
    clearance = plant.safety.signed_distance(result.states[..., :2]).min(axis=(1, 2))
    assert np.mean(clearance < 0) > 0.9


@pytest.mark.parametrize("d_max", [float("inf"), 0.6])
def test_filtered_taylor_step_is_the_exact_constrained_p2(keep_out, rng, d_max):
    # The Taylor controller hands the filter its unclipped step, so the applied change is the
    # solution of the constrained P2 (13) itself, solved independently here by solve_p2 with
    # the same rows (which tests/core/test_qp.py checks against DAQP).
    from locsec.sim.step import filtered_change

    scenario, plant = keep_out
    ctrl = scenario.with_updates({"controller.d_max": d_max}).build_controller(alpha=4.5)
    runs = 64
    x = np.zeros((runs, 4))
    x[:, :2] = rng.uniform(2.0, 6.0, (runs, 2))
    x[:, 2:] = rng.normal(0.5, 0.4, (runs, 2))
    pi = np.tile([0.5, 0.5], (runs, 1))
    decision = ctrl.decide(plant, 2, x, pi, rng)
    applied, infeasible, _, replaced = filtered_change(
        plant.safety, x, pi, plant.dynamics, ctrl.settings.d_max, decision
    )
    cons = plant.safety.constraints(x, pi, plant.dynamics, ctrl.settings.d_max)
    z = plant.network.grad_det_fim(plant.dynamics.predict_position(x, pi, steps=2))
    reference = solve_p2(z, 4.5, cons.A, cons.b, ctrl.settings.d_max, cons.lower, cons.upper)
    # The look-ahead (tests/sim/test_lookahead.py) replaces only infeasible answers here (D).
    assert not (replaced & ~infeasible).any() and (d_max < np.inf or not replaced.any())
    np.testing.assert_allclose(applied[~replaced], reference.delta[~replaced], atol=1e-10)
    np.testing.assert_array_equal(infeasible, reference.infeasible | cons.conflict)
    # The filter changed something (some rows bind), and the rows hold where they can.
    assert np.any(np.abs(applied - decision.delta) > 1e-6)
    ok = ~infeasible
    assert ok.sum() >= runs // 2
    assert np.all(np.einsum("rmc,rc->rm", cons.A[ok], applied[ok]) <= cons.b[ok] + 1e-9)


@pytest.mark.parametrize("first", [3.5, 4.0, 4.5])
def test_two_discs_on_a_symmetric_path_are_kept_out(first):
    # attack 2: two discs on the nominal's diagonal, no noise. The first rows (the tangents at
    # the nominal prediction) left no feasible change at one step, and the least-violation
    # change drove into a disc; the filter now tries other tangents. Independent check: the
    # exact HO-CBF condition of every zone holds along the noise-free path.
    zones = [
        {"center": [first, first], "radius": 0.3},
        {"center": [first + 1.5, first + 1.5], "radius": 0.3},
    ]
    if first == 3.5:
        zones = [{"center": [5.0, 5.0], "radius": 0.3}, {"center": [3.5, 3.5], "radius": 0.5}]
    scenario = load_scenario(KEEP_OUT).with_updates(
        {
            "adversary.particles": 50,
            "dynamics.q": 0.0,
            "safety.keep_out": zones,
            "safety.margin": 0.0,
        }
    )
    plant = scenario.build_plant()
    result = rollout(
        plant,
        scenario.build_nominal(),
        scenario.build_adversary(plant),
        scenario.build_start(),
        3,
        0,
    )
    assert not result.infeasible.any() and result.zone_clearance.min() > 0
    safety = plant.safety
    h = safety.barrier(result.states[..., :2])  # (R, T+1, Z)
    g1, g2 = safety.gains
    bound = (2 - g1 - g2) * h[:, 1:-1] - (1 - g1) * (1 - g2) * h[:, :-2]
    assert np.all(h[:, 2:] >= bound - 1e-9)
