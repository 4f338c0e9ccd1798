"""The posterior secrecy objective: its recursion, derivatives and effect (issue 10, item 3)."""

from __future__ import annotations

import numpy as np
import pytest

from locsec.config.scenario import letter_scenario
from locsec.control.posterior import range_information, range_information_derivative
from locsec.core.information import posterior_bound
from locsec.errors import ValidationError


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
    # The objective's predicted bounds equal locsec.core.information's recursion along the planned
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


# -- the exact Hessian, the warm starts and the converged flag (issue 19, part A) ---------------
def test_second_derivative_of_the_range_information(rng):
    from locsec.control.posterior import range_information_second_derivative

    nodes = rng.uniform(-5, 5, (4, 2))
    info = rng.uniform(0.5, 2.0, 4)
    p = rng.uniform(-4, 4, (3, 5, 2))
    h = 1e-6
    fd = np.stack(
        [
            (
                range_information_derivative(p + h * e, nodes, info)
                - range_information_derivative(p - h * e, nodes, info)
            )
            / (2 * h)
            for e in np.eye(2)
        ],
        axis=-3,
    )  # [..., e, f, :, :]
    second = range_information_second_derivative(p, nodes, info)
    assert second.shape == (3, 5, 2, 2, 2, 2)
    np.testing.assert_allclose(second, fd, rtol=1e-7, atol=1e-8)


def _sensor_problem():
    from locsec.config.scenario import parse_scenario

    table = """
[[network.node]]
position = [5.0, 3.0]
kind = "range"
sigma = 0.5
exponent = 2.0

[[network.node]]
position = [5.0, 10.0]
kind = "bearing"
sigma = 0.1

[[network.node]]
position = [10.0, 10.0]
kind = "rss"
sigma_db = 4.0
exponent = 3.0
"""
    return parse_scenario(table)


def _fd_hessian(objective, delta, rows, h=1e-5):
    """Central differences of the analytic gradient, ``(r, 2W, 2W)``."""
    r, w = delta.shape[:2]
    n = 2 * w
    flat = delta.reshape(r, n)
    out = np.zeros((r, n, n))
    for i in range(n):
        e = np.zeros_like(flat)
        e[:, i] = h
        plus = objective.secrecy((flat + e).reshape(delta.shape), rows)[1].reshape(r, n)
        minus = objective.secrecy((flat - e).reshape(delta.shape), rows)[1].reshape(r, n)
        out[:, i] = (plus - minus) / (2 * h)
    return 0.5 * (out + out.transpose(0, 2, 1))


@pytest.mark.parametrize(
    ("kind", "t", "target"),
    [
        ("range", 0, "final"),
        ("range", 6, "mean"),
        ("sensors", 2, "final"),
    ],
)
def test_exact_hessian_against_finite_differences_of_the_gradient(kind, t, target):
    # The forward-over-reverse Hessian of the posterior term against central differences of its
    # (adjoint) gradient, tightly: the difference error is ~1e-8 of the Hessian's scale. t = 6
    # leaves fewer positions than deltas (the window reaches the mission end).
    scenario = letter_scenario() if kind == "range" else _sensor_problem()
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=300)
    rng = np.random.default_rng(8)
    runs = 4
    belief = adversary.init(rng, runs, rng.normal(0, 0.5, (runs, 4)) * [1, 1, 0.1, 0.1])
    x = np.zeros((runs, 4))
    x[:, :2] = rng.uniform(0, 8, (runs, 2))
    x[:, 2:] = rng.normal(0, 0.3, (runs, 2))
    ctrl = scenario.build_controller(
        name="horizon", alpha=3.0, horizon=6, objective="posterior", target=target
    )
    objective = ctrl.build_objective(plant, t, x, plant.policy(t, x), rng, belief)
    rows = np.arange(runs)
    delta = rng.normal(0, 0.4, (runs, objective.n_deltas, 2))
    n = 2 * objective.n_deltas
    hess = objective.secrecy_hessian(delta, rows).reshape(runs, n, n)
    fd = _fd_hessian(objective, delta, rows)
    scale = np.abs(fd).max()
    assert scale > 1e-3
    np.testing.assert_allclose(hess, fd, rtol=0, atol=1e-6 * scale)
    np.testing.assert_array_equal(hess, hess.transpose(0, 2, 1))


def _letter_decisions(ctrl, runs, steps, seed=0):
    """``decide`` along the letter's closed loop for the first ``steps`` decisions: per step the
    inputs, the memory it was given and the decision (the adversary's own filter as the belief,
    its estimate as the certainty-equivalent state)."""
    scenario = letter_scenario()
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=300)
    rng = np.random.default_rng(seed)
    x = np.tile(scenario.build_start(), (runs, 1))
    belief = adversary.init(rng, runs)
    memory, out = None, []
    for t in range(steps):
        x_ce = adversary.estimate(belief)
        nominal = plant.policy(t, x_ce)
        decision = ctrl.decide(plant, t, x_ce, nominal, rng, memory, belief)
        out.append((t, x_ce, nominal, belief, memory, decision))
        memory = decision.memory
        u = nominal + decision.delta
        x = plant.dynamics.step(x, u, rng.standard_normal((runs, 4)))
        ranges = plant.network.sample(x[:, :2], rng)
        belief = adversary.step(belief, adversary.filter_input(u, nominal), ranges, rng)
    return plant, out


def _kkt_residual(objective, delta, h=1e-6):
    """An optimality measure independent of the solver: with finite-difference gradients of the
    objective (no penalty terms) and of every constraint within 1e-5 of binding, the smallest
    ``||grad f + sum mu_i grad c_i||_inf`` over ``mu >= 0`` (NNLS), relative to
    ``max(1, ||grad f||_inf)``, or the largest violation if larger. Per run."""
    from scipy.optimize import nnls

    runs, w = delta.shape[:2]
    n = 2 * w
    rows = np.arange(runs)

    def values(flat):
        d = flat.reshape(runs, w, 2)
        cons = [c.reshape(runs, -1) for c in objective.constraint_values(d, rows) if c is not None]
        cons += [c.reshape(runs, -1) for c in _extra_constraints(objective, d, rows)]
        return objective.value(d, rows), np.concatenate(cons, axis=1)

    flat = delta.reshape(runs, n)
    _, c0 = values(flat)
    grad_f, grad_c = np.zeros((runs, n)), np.zeros((runs, c0.shape[1], n))
    for i in range(n):
        e = np.zeros_like(flat)
        e[:, i] = h
        fp, cp = values(flat + e)
        fm, cm = values(flat - e)
        grad_f[:, i], grad_c[:, :, i] = (fp - fm) / (2 * h), (cp - cm) / (2 * h)
    out = np.empty(runs)
    for r in range(runs):
        active = c0[r] >= -1e-5
        if active.any():
            mu, _ = nnls(grad_c[r, active].T, -grad_f[r])
            stationary = grad_f[r] + grad_c[r, active].T @ mu
        else:
            stationary = grad_f[r]
        scale = max(1.0, np.abs(grad_f[r]).max())
        out[r] = max(np.abs(stationary).max() / scale, c0[r].max(initial=0.0))
    return out


def _extra_constraints(objective, delta, rows):
    """The posterior objective's secrecy-target constraints (``<= 0``: met), if any."""
    if getattr(objective, "has_targets", False):
        return [objective.target_constraints(delta, rows)]
    return []


def test_warm_started_decisions_reach_ipopt_and_their_kkt_points():
    # After a cold (multi-start) first decision, the warm-started ones (the shifted plan and the
    # previous multipliers, solved once) with the terminal requirement: IPOPT from the same
    # start reaches no better value, and every decision the controller calls converged is a
    # KKT point by the independent measure (the flag is honest).
    pytest.importorskip("casadi")
    from locsec.control.nlp import solve_ipopt

    scenario = letter_scenario()
    ctrl = scenario.build_controller(
        name="horizon", alpha=300.0, horizon=10, objective="posterior", terminal_radius=1.0
    )
    runs = 6
    plant, steps = _letter_decisions(ctrl, runs, 4, seed=2)
    checked = 0
    for t, x_ce, nominal, belief, memory, decision in steps:
        goal = decision.memory["goal"]
        objective = ctrl.build_objective(
            plant, t, x_ce, nominal, np.random.default_rng(0), belief, goal
        )
        delta = decision.memory["previous"]
        kkt = _kkt_residual(objective, delta)
        assert decision.converged.mean() >= 0.8
        assert np.all(kkt[decision.converged] <= 1e-4), kkt
        checked += int(decision.converged.sum())
        if t == 0:
            continue
        start = ctrl._starts(objective, memory["previous"], runs, objective.n_deltas)[:1]
        _, ref_value, ok = solve_ipopt(objective, start, ctrl.settings.d_max)
        ours = objective.value(delta, np.arange(runs))
        both = ok & decision.converged
        assert both.sum() >= runs - 1
        scale = np.maximum(1.0, np.abs(ref_value))
        assert np.all(ours[both] <= ref_value[both] + 1e-6 * scale[both]), ours - ref_value
    assert checked >= 18


@pytest.mark.parametrize(("max_iter", "max_rounds"), [(2, 12), (100, 1)])
def test_converged_is_false_where_the_kkt_measure_fails(max_iter, max_rounds):
    # The same decisions stopped early (two Newton iterations per round; or one multiplier
    # round, where the Newton solver converges on the penalised problem but the terminal
    # requirement is not met yet): no run the controller calls converged fails the
    # independent KKT measure, and there are runs that fail it (so the check has teeth).
    scenario = letter_scenario()
    ctrl = scenario.build_controller(
        name="horizon",
        alpha=300.0,
        horizon=10,
        objective="posterior",
        terminal_radius=1.0,
        max_iter=max_iter,
        max_rounds=max_rounds,
    )
    plant, steps = _letter_decisions(ctrl, 6, 2, seed=2)
    kkt, converged = [], []
    for t, x_ce, nominal, belief, _, decision in steps:
        objective = ctrl.build_objective(
            plant, t, x_ce, nominal, np.random.default_rng(0), belief, decision.memory["goal"]
        )
        kkt.append(_kkt_residual(objective, decision.memory["previous"]))
        converged.append(decision.converged)
    kkt, converged = np.concatenate(kkt), np.concatenate(converged)
    assert np.any(kkt[~converged] > 1e-4)
    assert np.all(kkt[converged] <= 1e-4)


def test_taylor_starts_are_pulled_back_to_the_goal_least_change():
    # With a terminal requirement, the posterior objective's far Taylor starts are pulled back
    # so that their linearised end is START_PULL radii from the goal, by a change of the deltas
    # in the row space of the final gain (the least-norm change); near ones are left alone.
    # Random gains (a state-feedback policy's blocks are not multiples of I).
    from types import SimpleNamespace

    from locsec.control.multistart import START_PULL, pull_to_goal

    rng = np.random.default_rng(3)
    runs, w = 6, 5
    objective = SimpleNamespace(
        final_gain=rng.normal(0, 1, (runs, w, 2, 2)),
        final_free=rng.normal(0, 1, (runs, 2)),
        goal=np.zeros(2),
        radius=0.8,
    )
    far = rng.normal(0, 5.0, (runs, w, 2))
    far[0] *= 1e-3  # this one stays within the reach
    objective.final_free[0] = 0.0
    pulled = pull_to_goal(objective, far)

    def end(d):
        return objective.final_free + np.einsum("ricd,rid->rc", objective.final_gain, d)

    before, after = np.linalg.norm(end(far), axis=1), np.linalg.norm(end(pulled), axis=1)
    moved = before > START_PULL * objective.radius
    assert moved.sum() >= 3 and not moved[0]
    np.testing.assert_allclose(after[moved], START_PULL * objective.radius, rtol=1e-10)
    np.testing.assert_array_equal(pulled[~moved], far[~moved])
    # The change is in the row space of the final gain: no component in its null space.
    gain = np.stack([objective.final_gain[..., c, :].reshape(runs, -1) for c in range(2)], 1)
    change = (pulled - far).reshape(runs, -1)
    for r in np.flatnonzero(moved):
        coef = np.linalg.lstsq(gain[r].T, change[r], rcond=None)[0]
        np.testing.assert_allclose(gain[r].T @ coef, change[r], atol=1e-10)
