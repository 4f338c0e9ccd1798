"""The posterior secrecy objective: its recursion, derivatives and effect (issue 10, item 3)."""

from __future__ import annotations

import numpy as np
import pytest

from locsec.control.posterior import range_information, range_information_derivative
from locsec.errors import ValidationError
from locsec.information import posterior_bound
from locsec.scenario import letter_scenario


@pytest.fixture(scope="module")
def problem():
    scenario = letter_scenario()
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=400)
    rng = np.random.default_rng(0)
    runs = 5
    belief = adversary.init(rng, runs)
    x = np.zeros((runs, 4))
    x[:, :2] = rng.normal(0, 0.5, (runs, 2))
    x[:, 2:] = rng.normal(0, 0.3, (runs, 2))
    ctrl = scenario.build_controller(name="horizon", alpha=2.0, horizon=6, objective="posterior")
    objective = ctrl.build_objective(plant, 2, x, plant.policy(2, x), rng, belief)
    return plant, x, belief, objective


def test_range_information_and_its_derivative(rng):
    nodes = rng.uniform(-5, 5, (4, 2))
    info = rng.uniform(0.5, 2.0, 4)
    p = rng.uniform(-4, 4, (6, 2))
    m = range_information(p, nodes, info)
    for i, q in enumerate(p):
        u = (nodes - q) / np.linalg.norm(nodes - q, axis=1, keepdims=True)
        np.testing.assert_allclose(
            m[i], (info[:, None, None] * u[:, :, None] * u[:, None, :]).sum(0)
        )
    h = 1e-6
    fd = np.stack(
        [
            (range_information(p + h * e, nodes, info) - range_information(p - h * e, nodes, info))
            / (2 * h)
            for e in np.eye(2)
        ],
        axis=1,
    )
    np.testing.assert_allclose(range_information_derivative(p, nodes, info), fd, atol=1e-7)


def test_predicted_bound_is_the_information_recursion(problem):
    # The objective's predicted bounds equal locsec.information's recursion along the planned
    # path, started from the belief's covariance (an independent implementation).
    plant, x, _, objective = problem
    rows = np.arange(x.shape[0])
    delta = np.random.default_rng(3).normal(0, 0.3, (x.shape[0], objective.n_deltas, 2))
    bounds = objective.predicted_bounds(delta, rows)
    path = np.concatenate(
        [objective.first_position[:, None], objective.plan_positions(delta, rows)], axis=1
    )
    cov0 = np.linalg.inv(objective.info0)
    for r in rows:
        # Prepend a dummy step for the prior (t = 0 carries no measurement in the recursion).
        positions = np.concatenate([path[r, :1], path[r]])[None]
        cov = posterior_bound(positions, plant.network, plant.dynamics, prior_cov=cov0[r])[0]
        np.testing.assert_allclose(bounds[r], cov[2:, 0, 0] + cov[2:, 1, 1], rtol=1e-9)


def test_gradient_and_hessian_against_finite_differences(problem):
    _, x, _, objective = problem
    rows = np.arange(x.shape[0])
    delta = np.random.default_rng(4).normal(0, 0.3, (x.shape[0], objective.n_deltas, 2))
    _, grad = objective.secrecy(delta, rows)
    h = 1e-6
    fd = np.zeros_like(grad)
    for i in range(objective.n_deltas):
        for c in range(2):
            e = np.zeros_like(delta)
            e[:, i, c] = h
            fd[:, i, c] = (
                objective.secrecy(delta + e, rows)[0] - objective.secrecy(delta - e, rows)[0]
            ) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-9)
    hess = objective.secrecy_hessian(delta, rows).reshape(x.shape[0], -1, 2 * objective.n_deltas)
    n = 2 * objective.n_deltas
    fdh = np.zeros_like(hess)
    flat = delta.reshape(x.shape[0], n)
    for i in range(n):
        e = np.zeros_like(flat)
        e[:, i] = 1e-5
        plus = objective.secrecy((flat + e).reshape(delta.shape), rows)[1].reshape(-1, n)
        minus = objective.secrecy((flat - e).reshape(delta.shape), rows)[1].reshape(-1, n)
        fdh[:, i] = (plus - minus) / 2e-5
    np.testing.assert_allclose(hess, fdh, rtol=1e-4, atol=1e-7)


def test_decision_raises_the_predicted_bound(problem):
    plant, x, belief, _ = problem
    scenario = letter_scenario()
    rows = np.arange(x.shape[0])
    ctrl = scenario.build_controller(name="horizon", alpha=20.0, horizon=6, objective="posterior")
    decision = ctrl.decide(plant, 2, x, plant.policy(2, x), np.random.default_rng(5), None, belief)
    objective = ctrl.build_objective(
        plant, 2, x, plant.policy(2, x), np.random.default_rng(5), belief
    )
    planned = objective.predicted_bounds(decision.memory["previous"], rows)[:, -1]
    nominal = objective.predicted_bounds(np.zeros_like(decision.memory["previous"]), rows)[:, -1]
    assert decision.converged.mean() >= 0.8
    assert np.all(planned >= nominal - 1e-12) and np.any(planned > nominal + 1e-3)
    assert plant.network.ranges(decision.plan).min() >= ctrl.node_clearance


def test_posterior_needs_a_belief_and_valid_options(problem):
    plant, x, _, _ = problem
    scenario = letter_scenario()
    ctrl = scenario.build_controller(name="horizon", alpha=1.0, horizon=3, objective="posterior")
    with pytest.raises(ValidationError, match="objective"):
        ctrl.decide(plant, 0, x, plant.policy(0, x), np.random.default_rng(0))
    with pytest.raises(ValueError, match="objective"):
        scenario.build_controller(name="horizon", objective="entropy")
    with pytest.raises(ValueError, match="target"):
        scenario.build_controller(name="horizon", objective="posterior", target="median")


@pytest.mark.parametrize(
    ("horizon", "alpha", "target"), [(1, 20.0, "final"), (4, 30.0, "final"), (4, 30.0, "mean")]
)
def test_batched_newton_matches_ipopt_on_the_posterior_objective(horizon, alpha, target):
    # The IPOPT reference writes the recursion out symbolically in CasADi (an independent
    # implementation of the objective and its derivatives); the batched Newton solver must
    # reach its value from the same starts on random instances.
    pytest.importorskip("casadi")
    from locsec.control.nlp import solve_ipopt

    scenario = letter_scenario()
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=300)
    rng = np.random.default_rng(11 + horizon)
    runs = 8
    belief = adversary.init(rng, runs, rng.normal(0, 0.5, (runs, 4)) * [1, 1, 0.1, 0.1])
    x = np.zeros((runs, 4))
    x[:, :2] = rng.uniform(-1, 8, (runs, 2))
    x[:, 2:] = rng.normal(0, 0.3, (runs, 2))
    ctrl = scenario.build_controller(
        name="horizon",
        alpha=alpha,
        horizon=horizon,
        objective="posterior",
        target=target,
        max_iter=500,
    )
    objective = ctrl.build_objective(plant, 2, x, plant.policy(2, x), rng, belief)
    starts = ctrl._starts(objective, None, runs, objective.n_deltas)
    ref_delta, ref_value, ok = solve_ipopt(objective, starts, ctrl.settings.d_max)
    assert ok.all()
    rows = np.arange(runs)
    # The same objective: ours evaluated at IPOPT's solutions gives IPOPT's values.
    ours_at_ref, _ = objective(ref_delta.reshape(runs, -1), rows)
    np.testing.assert_allclose(ours_at_ref, ref_value, rtol=1e-9, atol=1e-9)
    delta, value, converged, _ = ctrl.solve(objective, starts)
    assert converged.all()
    scale = np.maximum(1.0, np.abs(ref_value))
    # Never worse than IPOPT from the same starts; the same optimum on most runs (the problem
    # is not convex: where they differ, the batched solver's is the better local minimum).
    assert np.all(value <= ref_value + 1e-6 * scale), value - ref_value
    assert np.sum(np.abs(value - ref_value) <= 1e-6 * scale) >= runs - 2
    assert np.all(objective.violation(delta) <= 1e-6)
