"""Arrival planned from the agent's own state (issue 19, part B)."""

from __future__ import annotations

import numpy as np
import pytest

from locsec.config.scenario import letter_scenario
from locsec.control.base import ControllerSettings
from locsec.control.optimal import ARRIVAL_SIGMAS, OptimalController
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.network import Network
from locsec.models.plant import Plant
from locsec.models.policies import WaypointTracker
from locsec.sim.rollout import rollout

LETTER_NODES = np.array([[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]])


def _tracker_plant() -> Plant:
    """A state-feedback nominal that never saturates: the closed loop is affine in the state."""
    policy = WaypointTracker(np.array([[4.0, 4.0], [12.0, 2.0]]), (5, 10), u_max=1e3)
    return Plant(Network(LETTER_NODES), DoubleIntegrator(), policy, 10)


@pytest.mark.parametrize("t", [0, 3, 8])
def test_terminal_prediction_from_own_state_is_the_closed_loop_from_it(rng, t):
    # final_free from own (x_ce's prediction moved by the closed loop's transition) is the
    # closed loop rolled out from the own state itself: exact for an affine nominal, with the
    # plan's positions (the secrecy terms) still x_ce's.
    plant = _tracker_plant()
    ctrl = OptimalController(ControllerSettings(alpha=2.0), horizon=4, terminal_radius=1.0)
    runs = 5
    x_ce = np.concatenate([rng.uniform(0, 8, (runs, 2)), rng.normal(0, 0.5, (runs, 2))], 1)
    own = x_ce + rng.normal(0, 0.7, (runs, 4))
    nominal = plant.policy(t, own)
    goal = np.tile([12.0, 2.0], (runs, 1))
    with_own = ctrl.build_objective(plant, t, x_ce, nominal, rng, goal=goal, own=own)
    without = ctrl.build_objective(plant, t, x_ce, nominal, rng, goal=goal)
    zero = np.zeros((runs, with_own.n_deltas, 2))
    from_own = ctrl._closed_loop(plant, t, own, nominal, zero)[0][:, -1, :2]
    np.testing.assert_allclose(with_own.final_free, from_own, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        without.final_free,
        ctrl._closed_loop(plant, t, x_ce, nominal, zero)[0][:, -1, :2],
        rtol=1e-12,
    )
    np.testing.assert_array_equal(with_own.final_gain, without.final_gain)
    np.testing.assert_array_equal(with_own.plan_free, without.plan_free)
    assert with_own.radius == pytest.approx(1.0 - ctrl.terminal_margin(plant))
    assert without.radius == 1.0


def test_terminal_margin_is_the_uncorrectable_disturbance():
    # The margin: ARRIVAL_SIGMAS standard deviations (largest axis) of p_T given x_{T-2} under
    # eq. (2) with Q, against the sample covariance of simulated last two steps.
    q = np.diag([1e-4, 4e-4, 2e-4, 1e-4])
    dyn = DoubleIntegrator(dt=0.5, q=q)
    plant = Plant(Network(LETTER_NODES), dyn, _tracker_plant().policy, 10)
    ctrl = OptimalController(horizon=3, terminal_radius=1.0)
    rng = np.random.default_rng(1)
    n = 400_000
    x = np.tile([1.0, 2.0, 0.3, -0.2], (n, 1))
    u = np.tile([0.1, 0.2], (n, 1))
    noise = rng.standard_normal((2, n, 4))  # standard normal: step() applies Q's factor
    end = dyn.step(dyn.step(x, u, noise[0]), u, noise[1])[:, :2]
    sigma = np.sqrt(np.linalg.eigvalsh(np.cov(end.T)).max())
    assert ctrl.terminal_margin(plant) == pytest.approx(ARRIVAL_SIGMAS * sigma, rel=5e-3)


def test_own_state_is_checked():
    scenario = letter_scenario()
    plant = scenario.build_plant()
    ctrl = scenario.build_controller(name="horizon", horizon=3, terminal_radius=1.0)
    x = np.zeros((4, 4))
    with pytest.raises(ValidationError, match="own"):
        ctrl.decide(plant, 0, x, plant.policy(0, x), np.random.default_rng(0), own=np.zeros((3, 4)))
    with pytest.raises(ValidationError, match="own"):
        ctrl.decide(
            plant, 0, x, plant.policy(0, x), np.random.default_rng(0), own=np.full((4, 4), np.nan)
        )
    assert OptimalController.uses_own_state


def test_runs_arrive_within_the_radius_of_the_nominal_end():
    # The letter with the posterior objective (alpha 300) and terminal_radius = 1: planned from
    # the agent's own state (the rollout passes it), at least 99 % of the runs end within 1 m of
    # the nominal's noise-free end point (from x_ce, 0.4.0's way, about 20 % did).
    scenario = letter_scenario()
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=500)
    ctrl = scenario.build_controller(
        name="horizon", alpha=300.0, horizon=10, objective="posterior", terminal_radius=1.0
    )
    result = rollout(plant, ctrl, adversary, scenario.start, runs=20, seed=4, workers=1)
    x = np.asarray(scenario.start, dtype=float)[None]
    for t in range(plant.steps):
        x = plant.dynamics.step(x, plant.policy(t, x))
    offset = np.linalg.norm(result.states[:, -1, :2] - x[0, :2], axis=1)
    assert np.mean(offset <= 1.0) >= 0.99, offset
    # It is the secrecy controller still: the runs leave the nominal path.
    assert np.median(np.abs(result.deltas).max(axis=(1, 2))) > 0.5
    assert result.converged.mean() >= 0.95


def test_default_goal_is_the_nominal_end_from_the_own_state(rng):
    # At the first decision the default goal is the nominal's noise-free end point from where
    # the agent is (own), not from the emulated adversary's estimate.
    plant = _tracker_plant()
    ctrl = OptimalController(ControllerSettings(alpha=1.0), horizon=3, terminal_radius=1.0)
    runs = 4
    x_ce = np.concatenate([rng.uniform(0, 3, (runs, 2)), np.zeros((runs, 2))], 1)
    own = x_ce + rng.normal(0, 1.0, (runs, 4))
    nominal = plant.policy(0, own)
    decision = ctrl.decide(plant, 0, x_ce, nominal, rng, own=own)
    x = own.copy()
    for t in range(plant.steps):
        x = plant.dynamics.step(x, nominal if t == 0 else plant.policy(t, x))
    np.testing.assert_allclose(decision.memory["goal"], x[:, :2], rtol=1e-12, atol=1e-12)
    without = ctrl.decide(plant, 0, x_ce, nominal, rng)
    assert np.abs(without.memory["goal"] - x[:, :2]).max() > 0.1
