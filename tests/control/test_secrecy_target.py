"""A secrecy target instead of alpha: the least-effort plan that reaches a predicted bound
(issue 19, part C)."""

from __future__ import annotations

import numpy as np
import pytest

from locsec.config.scenario import letter_scenario
from locsec.control.posterior import TARGET_PRICE_MAX
from locsec.core.information import posterior_bound
from locsec.errors import ValidationError

RUNS = 6


def _decision_inputs(seed=5, runs=RUNS, t=0):
    """The letter's plant, a belief and states at step ``t`` (a few noisy steps along the
    nominal from the start, so that the beliefs differ between runs)."""
    scenario = letter_scenario()
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=300)
    rng = np.random.default_rng(seed)
    x = np.tile(scenario.build_start(), (runs, 1))
    belief = adversary.init(rng, runs)
    for k in range(t):
        u = plant.policy(k, x)
        x = plant.dynamics.step(x, u, rng.standard_normal((runs, 4)))
        ranges = plant.network.sample(x[:, :2], rng)
        belief = adversary.step(belief, adversary.filter_input(u, u), ranges, rng)
    return scenario, plant, adversary.estimate(belief), x, belief


def _controller(scenario, **options):
    base = {"horizon": 6, "objective": "posterior", "terminal_radius": 1.0}
    return scenario.build_controller(name="horizon", **{**base, **options})


def _objective(ctrl, plant, x_ce, own, belief, t=0):
    rng = np.random.default_rng(0)
    nominal = plant.policy(t, own)
    zero = np.zeros((x_ce.shape[0], min(ctrl.horizon, plant.steps - t), 2))
    states, _, trans = ctrl._closed_loop(plant, t, x_ce, nominal, zero)
    goal = states[:, -1, :2] + np.einsum("rcd,rd->rc", trans[:, -1, :2], own - x_ce)
    return ctrl.build_objective(plant, t, x_ce, nominal, rng, belief, goal, own=own), goal


def test_target_values_are_the_information_recursion():
    # g = sqrt(tr([J^-1]_pp)) of the window's last position (final) and the mean over its
    # positions (mean), against locsec.core.information's recursion along the same planned path.
    scenario, plant, x_ce, own, belief = _decision_inputs()
    ctrl = _controller(scenario, final_bound=0.8, mean_bound=0.7)
    objective, _ = _objective(ctrl, plant, x_ce, own, belief)
    rows = np.arange(RUNS)
    delta = np.random.default_rng(1).normal(0, 0.4, (RUNS, objective.n_deltas, 2))
    g = objective.target_values(delta, rows)
    path = np.concatenate(
        [objective.first_position[:, None], objective.plan_positions(delta, rows)], axis=1
    )
    cov0 = np.linalg.inv(objective.info0)
    for r in rows:
        positions = np.concatenate([path[r, :1], path[r]])[None]
        cov = posterior_bound(positions, plant.network, plant.dynamics, prior_cov=cov0[r])[0]
        root = np.sqrt(cov[2:, 0, 0] + cov[2:, 1, 1])
        np.testing.assert_allclose(g[r], [root[-1], root.mean()], rtol=1e-9)
    np.testing.assert_allclose(objective.target_constraints(delta, rows), [0.8, 0.7] - g)


@pytest.mark.parametrize("priced", [False, True])
def test_target_terms_against_finite_differences(priced):
    # The targets' augmented-Lagrangian term: gradient against central differences of the
    # value, Hessian against central differences of the gradient; on the PHR branch (some
    # targets active, some slack) and at the capped price (best effort, a linear term).
    scenario, plant, x_ce, own, belief = _decision_inputs(seed=7)
    ctrl = _controller(scenario, final_bound=0.8, mean_bound=0.7)
    objective, _ = _objective(ctrl, plant, x_ce, own, belief)
    rows = np.arange(RUNS)
    rng = np.random.default_rng(2)
    delta = rng.normal(0, 0.6, (RUNS, objective.n_deltas, 2))
    objective.bound_multipliers = rng.uniform(0, 50, (RUNS, 2))
    objective.bound_targets = objective.target_values(delta, rows) + rng.normal(0, 0.05, (RUNS, 2))
    if priced:
        objective.bound_priced = rng.uniform(size=(RUNS, 2)) < 0.5
        objective.bound_priced[0] = True
    value, grad, hess = objective._target_terms(delta, rows, 2)
    v1, g1, _ = objective._target_terms(delta, rows, 1)
    np.testing.assert_allclose(v1, value)
    np.testing.assert_allclose(g1, grad)
    n = 2 * objective.n_deltas
    flat = delta.reshape(RUNS, n)
    h = 1e-6
    fd_grad = np.zeros((RUNS, n))
    fd_hess = np.zeros((RUNS, n, n))
    for i in range(n):
        e = np.zeros_like(flat)
        e[:, i] = h
        plus = objective._target_terms((flat + e).reshape(delta.shape), rows, 1)
        minus = objective._target_terms((flat - e).reshape(delta.shape), rows, 1)
        fd_grad[:, i] = (plus[0] - minus[0]) / (2 * h)
        fd_hess[:, i] = (plus[1] - minus[1]).reshape(RUNS, n) / (2 * h)
    scale = np.abs(fd_grad).max()
    np.testing.assert_allclose(grad.reshape(RUNS, n), fd_grad, atol=1e-6 * scale)
    hscale = np.abs(fd_hess).max()
    np.testing.assert_allclose(
        hess, 0.5 * (fd_hess + fd_hess.transpose(0, 2, 1)), atol=1e-5 * hscale
    )


def _kkt(objective, delta, price=0.0, h=1e-6):
    """Independent stationarity of ``min E - price g_0`` s.t. every constraint within 1e-5 of
    binding (terminal, clearance, the targets unless priced): FD gradients, NNLS multipliers;
    relative residual per run, or the largest violation of a non-priced constraint."""
    from scipy.optimize import nnls

    runs, w = delta.shape[:2]
    n, rows = 2 * w, np.arange(delta.shape[0])

    def values(flat):
        d = flat.reshape(runs, w, 2)
        cons = [c.reshape(runs, -1) for c in objective.constraint_values(d, rows) if c is not None]
        f = objective.value(d, rows)
        if price:
            f = f - price * objective.target_values(d, rows)[:, 0]
        else:
            cons.append(objective.target_constraints(d, rows))
        return f, np.concatenate(cons, axis=1)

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
        mu = nnls(grad_c[r, active].T, -grad_f[r])[0] if active.any() else np.zeros(0)
        stationary = grad_f[r] + grad_c[r, active].T @ mu
        out[r] = max(np.abs(stationary).max() / max(1.0, np.abs(grad_f[r]).max()), c0[r].max())
    return out


def test_least_effort_plan_reaches_the_alpha_plans_bound_for_no_more_effort():
    # Paired on the same runs: the alpha controller's plan reaches some predicted final bound;
    # the target controller asked for that bound reaches it (the constraint active) at a KKT
    # point of the least-effort problem (independent measure). From its own starts it spends
    # no more effort than the alpha plan on all runs but at most one (the problem is not
    # convex: its starts and alpha's reach different local optima); with the alpha plan among
    # its starts (a KKT point of the least-effort problem, kept by the first-order
    # multipliers) on every run. IPOPT from the same starts finds no less effort on all runs
    # but at most one (it reaches another local optimum on some: measured, not hidden).
    pytest.importorskip("casadi")
    from locsec.control.nlp import solve_ipopt

    scenario, plant, x_ce, own, belief = _decision_inputs(seed=3, t=2)
    rows = np.arange(RUNS)
    alpha_ctrl = _controller(scenario, alpha=300.0)
    alpha_obj, _ = _objective(alpha_ctrl, plant, x_ce, own, belief, t=2)
    starts = alpha_ctrl._starts(alpha_obj, None, RUNS, alpha_obj.n_deltas)
    d_alpha, _, ok_alpha, _ = alpha_ctrl.solve(alpha_obj, starts)
    assert ok_alpha.all()
    alpha_effort = np.sum(d_alpha**2, axis=(1, 2))
    target_ctrl = _controller(scenario, final_bound=1.0)
    objective, _ = _objective(target_ctrl, plant, x_ce, own, belief, t=2)
    reached = objective.target_values(d_alpha, rows)  # the alpha plan's bound, per run
    objective.bound_targets = reached.copy()
    starts = target_ctrl._starts(objective, None, RUNS, objective.n_deltas)
    found = {}
    for extra in (None, d_alpha):
        tried = starts if extra is None else np.concatenate([starts, extra[None]])
        delta, effort, converged, _ = target_ctrl.solve(objective.take(rows), tried)
        found[extra is None] = effort
        assert converged.all()
        np.testing.assert_allclose(objective.target_values(delta, rows), reached, atol=1e-6)
        np.testing.assert_allclose(effort, np.sum(delta**2, axis=(1, 2)))
        assert np.all(_kkt(objective, delta) <= 1e-4)
        no_more = effort <= alpha_effort + 1e-6
        assert no_more.all() if extra is not None else no_more.sum() >= RUNS - 1, (
            effort - alpha_effort
        )
    _, ref, ok = solve_ipopt(objective, starts, target_ctrl.settings.d_max)
    assert ok.sum() >= RUNS - 1
    effort = found[True]  # from the same starts as IPOPT
    no_worse = effort <= ref + 1e-6 * np.maximum(1.0, ref)
    assert np.sum(no_worse & ok) >= RUNS - 1, effort - ref


def test_out_of_reach_target_is_best_effort_and_not_converged():
    # A target no plan of the window reaches: the decision maximises the bound at the capped
    # price (stationary for effort - TARGET_PRICE_MAX g with the terminal requirement), with
    # bounded effort, and is reported not converged with target_met False.
    scenario, plant, x_ce, own, belief = _decision_inputs(seed=4)
    ctrl = _controller(scenario, final_bound=5.0)
    rng = np.random.default_rng(0)
    decision = ctrl.decide(plant, 0, x_ce, plant.policy(0, own), rng, None, belief, own=own)
    assert not decision.converged.any()
    assert not decision.memory["target_met"].any()
    objective, _ = _objective(ctrl, plant, x_ce, own, belief)
    delta = decision.memory["previous"]
    rows = np.arange(RUNS)
    g = objective.target_values(delta, rows)[:, 0]
    assert np.all(g > objective.target_values(0 * delta, rows)[:, 0] + 0.1)
    assert np.all(g < 5.0)
    assert np.all(_kkt(objective, delta, price=TARGET_PRICE_MAX) <= 1e-4)


def test_reachable_target_decisions_along_a_rollout_are_kkt_points():
    # The closed loop with a target: at every decision a run called converged has its target
    # met (active or slack) at a KKT point of the least-effort problem; memory["target_met"]
    # agrees with the plan's own shortfall.
    from test_posterior_objective import _letter_decisions

    scenario = letter_scenario()
    ctrl = scenario.build_controller(
        name="horizon", horizon=10, objective="posterior", terminal_radius=1.0, final_bound=0.8
    )
    plant, steps = _letter_decisions(ctrl, 6, 4, seed=1)
    checked = 0
    for t, x_ce, nominal, belief, _, decision in steps:
        objective = ctrl.build_objective(
            plant, t, x_ce, nominal, np.random.default_rng(0), belief, decision.memory["goal"]
        )
        delta = decision.memory["previous"]
        rows = np.arange(delta.shape[0])
        shortfall = objective.target_constraints(delta, rows).max(axis=1)
        np.testing.assert_array_equal(decision.memory["target_met"], shortfall <= 1e-6)
        ok = decision.converged
        assert np.all(decision.memory["target_met"][ok])
        assert np.all(_kkt(objective, delta)[ok] <= 1e-4)
        checked += int(ok.sum())
    assert checked >= 18


def test_bound_ratio_targets_the_nominal_bound_times_k():
    # bound_ratio k: the target is k times the no-change plan's predicted bound at the first
    # decision (the reference); k = 1 asks for nothing (zero change without a terminal
    # requirement), k = 1.15 reaches 1.15 times the nominal's final bound.
    scenario, plant, x_ce, own, belief = _decision_inputs(seed=6)
    rows = np.arange(RUNS)
    rng = np.random.default_rng(0)
    nominal = plant.policy(0, own)
    for k in (1.0, 1.15):
        ctrl = scenario.build_controller(
            name="horizon", horizon=10, objective="posterior", bound_ratio=k
        )
        decision = ctrl.decide(plant, 0, x_ce, nominal, rng, None, belief)
        reference = decision.memory["bound_reference"]
        objective = ctrl.build_objective(
            plant, 0, x_ce, nominal, rng, belief, bound_reference=reference
        )
        zero = np.zeros_like(decision.memory["previous"])
        nominal_bound = np.sqrt(objective.predicted_bounds(zero, rows))
        np.testing.assert_allclose(reference[:, 2:], nominal_bound, rtol=1e-12)
        assert np.all(np.isnan(reference[:, :2]))
        np.testing.assert_allclose(objective.bound_targets[:, 0], k * nominal_bound[:, -1])
        reached = objective.target_values(decision.memory["previous"], rows)[:, 0]
        if k == 1.0:
            np.testing.assert_allclose(decision.memory["previous"], 0.0, atol=1e-12)
        else:
            assert decision.converged.all()
            np.testing.assert_allclose(reached, k * nominal_bound[:, -1], atol=1e-6)


@pytest.mark.parametrize(
    ("options", "field"),
    [
        ({"final_bound": -0.1}, "final_bound"),
        ({"mean_bound": float("nan")}, "mean_bound"),
        ({"bound_ratio": float("inf")}, "bound_ratio"),
        ({"final_bound": 1.0, "objective": "det_j"}, "final_bound"),
        ({"bound_ratio": 1.2, "final_bound": 1.0}, "bound_ratio"),
    ],
)
def test_bad_target_options(options, field):
    from locsec.control.optimal import OptimalController

    with pytest.raises(ValidationError) as info:
        OptimalController(**{"objective": "posterior", **options})
    assert info.value.field == field
