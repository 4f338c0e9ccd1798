"""exact, horizon and expected controllers: against IPOPT, scipy, the Taylor step and bounds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.optimize import minimize

from conftest import LETTER_NODES
from locsec.adversary import FilterState
from locsec.control import ControllerSettings, taylor_delta
from locsec.control.nlp import solve_ipopt
from locsec.control.optimal import OptimalController
from locsec.control.solver import minimize_box, minimize_box_newton
from locsec.core.fisher import det_fim, hess_det_fim
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.network import Network
from locsec.models.plant import Plant
from locsec.models.policies import Schedule
from locsec.sim.rollout import rollout


def one_step_objective(delta, p_pred, alpha, dt=1.0, nodes=LETTER_NODES):
    """P1 (5) under certainty equivalence, written out directly."""
    return np.sum(delta**2, axis=-1) + alpha * det_fim(p_pred + dt * delta, nodes)


def random_states(rng, runs):
    x = np.empty((runs, 4))
    x[:, :2] = rng.uniform(-2, 12, (runs, 2))
    x[:, 2:] = rng.uniform(-1, 1, (runs, 2))
    return x


@pytest.mark.parametrize("d_max", [np.inf, 0.5])
def test_exact_never_worse_than_taylor_and_matches_scipy(letter_plant, rng, d_max):
    runs, alpha = 60, 4.5
    x, pi = random_states(rng, runs), rng.uniform(-1, 1, (runs, 2))
    ctrl = OptimalController(ControllerSettings(alpha=alpha, d_max=d_max), horizon=1)
    delta = ctrl.decide(letter_plant, 0, x, pi, rng).delta
    p_pred = x[:, :2] + 2 * x[:, 2:] + pi
    ours = one_step_objective(delta, p_pred, alpha)
    taylor = one_step_objective(taylor_delta(p_pred, LETTER_NODES, alpha, d_max), p_pred, alpha)
    assert np.all(ours <= taylor + 1e-12)
    assert np.all(np.abs(delta) <= d_max)
    bounds = None if np.isinf(d_max) else [(-d_max, d_max)] * 2
    for r in range(runs):
        best = min(
            minimize(
                lambda d, r=r: one_step_objective(d, p_pred[r], alpha),
                x0,
                bounds=bounds,
                method="L-BFGS-B",
                options={"ftol": 1e-14, "gtol": 1e-10},
            ).fun
            for x0 in (np.zeros(2), taylor_delta(p_pred[r], LETTER_NODES, alpha, d_max))
        )
        assert ours[r] <= best + 1e-6


def _det_eq3(p, nodes=LETTER_NODES):
    """Eq. (3) with lambda = 1, written out here: sum_{i<j} sin^2(phi_j - phi_i), p (..., 2)."""
    phi = np.arctan2(nodes[:, 1] - p[..., 1, None], nodes[:, 0] - p[..., 0, None])
    total = np.zeros(p.shape[:-1])
    for i in range(len(nodes)):
        for j in range(i + 1, len(nodes)):
            total += np.sin(phi[..., j] - phi[..., i]) ** 2
    return total


def _grid_optimum(p_pred, alpha, d_max, dt=1.0):
    """Global minimum of P1 (5), ``||d||^2 + alpha det J(p_pred + dt d)`` over ``|d_i| <= D``,
    by a dense grid (step 0.02) refined around its five best points (step 5e-4)."""
    # ||d*||^2 <= f(0) = alpha det J(p_pred) bounds the search when D = inf.
    reach = min(d_max, np.sqrt(alpha * _det_eq3(p_pred)) + 0.02)
    axis = np.linspace(-reach, reach, int(np.ceil(2 * reach / 0.02)) + 1)
    grid = np.stack(np.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)

    def f(d):
        return np.sum(d * d, axis=-1) + alpha * _det_eq3(p_pred + dt * d)

    coarse = f(grid)
    fine = np.linspace(-0.02, 0.02, 81)
    local = np.stack(np.meshgrid(fine, fine, indexing="ij"), -1).reshape(-1, 2)
    return min(f(np.clip(grid[k] + local, -d_max, d_max)).min() for k in np.argsort(coarse)[:5])


@pytest.mark.parametrize(("alpha", "d_max"), [(2.0, np.inf), (4.5, np.inf), (4.5, 0.4)])
def test_horizon_one_and_exact_reach_the_grid_optimum_of_p1(
    letter, letter_plant, rng, alpha, d_max
):
    # An independent solution of the one-step problem: a grid search of P1 under certainty
    # equivalence with det J from eq. (3) written in this file. Neither the exact controller nor
    # the horizon controller with H = 1 may end above the grid optimum (the Taylor step does, by
    # 1e-4 to 0.5 on these states), and neither may beat it by more than the grid's resolution
    # (which would mean a different objective).
    runs = 12
    x, pi = random_states(rng, runs), rng.uniform(-1, 1, (runs, 2))
    scenario = letter.with_updates({"controller.d_max": d_max}) if np.isfinite(d_max) else letter
    p_pred = x[:, :2] + 2 * x[:, 2:] + pi  # p~ + 2 dt v~ + dt pi, dt = 1 (Section III)
    best = np.array([_grid_optimum(p, alpha, d_max) for p in p_pred])
    for name, extra in (("exact", {}), ("horizon", {"horizon": 1})):
        ctrl = scenario.build_controller(name=name, alpha=alpha, **extra)
        delta = ctrl.decide(letter_plant, 0, x, pi, rng).delta
        assert np.all(np.abs(delta) <= d_max + 1e-12)
        ours = np.sum(delta**2, axis=1) + alpha * _det_eq3(p_pred + delta)
        assert np.all(ours <= best + 1e-6), (name, ours - best)
        assert np.all(ours >= best - 1e-5), (name, ours - best)


def _window_problem(rng, runs, horizon, alpha, **kw):
    plant = Plant(
        Network(LETTER_NODES), DoubleIntegrator(), Schedule((0, 6), [(0.5, 0.5), (0.9, -1.8)]), 10
    )
    ctrl = OptimalController(
        ControllerSettings(alpha=alpha, d_max=kw.pop("d_max", np.inf)), horizon=horizon, **kw
    )
    x, pi = random_states(rng, runs), np.tile([0.5, 0.5], (runs, 1))
    goal = np.tile([20.0, 5.0], (runs, 1)) if np.isfinite(ctrl.terminal_radius) else None
    objective = ctrl.build_objective(plant, 2, x, pi, rng, goal=goal)
    starts = ctrl._starts(objective, None, runs, objective.n_deltas)
    return ctrl, objective, starts


@pytest.mark.parametrize(
    ("horizon", "alpha", "extra"),
    [
        (1, 4.5, {}),
        (3, 2.0, {}),
        (5, 1.0, {"d_max": 0.4}),
        (5, 1.0, {"speed_max": 2.5}),
        (4, 2.0, {"terminal_radius": 2.0}),
    ],
)
def test_batched_solvers_match_ipopt(rng, horizon, alpha, extra):
    ctrl, objective, starts = _window_problem(rng, 12, horizon, alpha, **dict(extra))
    _, ref_value, ok = solve_ipopt(objective, starts, ctrl.settings.d_max)
    assert ok.all()
    mine = OptimalController(
        ctrl.settings,
        horizon=horizon,
        max_iter=2000,
        **{k: v for k, v in extra.items() if k != "d_max"},
    )
    delta, value, converged, _ = mine.solve(objective, starts)
    assert converged.all()
    assert np.all(value <= ref_value + 1e-3), value - ref_value
    assert np.all(np.abs(delta) <= ctrl.settings.d_max + 1e-12)
    assert np.all(objective.violation(delta) <= 1e-6)
    if extra:
        return
    # SPG, the first-order alternative, is checked where it is reliable: no box, no constraint
    # (node clearance off), on the runs whose plans stay off the nodes (at a node det J jumps),
    # to 1e-6: a first-order method stalls at rounding level near 1e-7 on these objectives.
    ctrl, objective, starts = _window_problem(
        np.random.default_rng(7), 12, horizon, alpha, node_clearance=0.0
    )
    ref_delta, ref_value, ok = solve_ipopt(objective, starts, ctrl.settings.d_max)
    spg = OptimalController(ctrl.settings, horizon=horizon, solver="spg", max_iter=2000, tol=1e-6)
    delta, value, converged, _ = spg.solve(objective, starts)
    rows = np.arange(12)

    def clear(d):
        gaps = objective.plan_positions(d, rows)[:, :, None] - objective.nodes
        return np.linalg.norm(gaps, axis=-1).min(axis=(1, 2)) > 0.1

    smooth = clear(delta) & clear(ref_delta)
    assert smooth.sum() >= 8
    assert converged[smooth].all()
    assert np.all(value[smooth] <= ref_value[smooth] + 1e-3)


def test_bounds_respected_in_closed_loop(letter, letter_plant):
    ctrl = letter.with_updates({"controller.d_max": 0.3}).build_controller(
        name="horizon", alpha=3.0, speed_max=2.0, horizon=4
    )
    r = rollout(
        letter_plant,
        ctrl,
        letter.build_adversary(letter_plant, particles=100),
        letter.build_start(),
        4,
        2,
    )
    assert np.all(np.abs(r.deltas) <= 0.3 + 1e-12)


def test_terminal_requirement_met(letter, letter_plant):
    ctrl = letter.build_controller(name="horizon", alpha=2.0, horizon=4, terminal_radius=1.0)
    nominal = letter.build_nominal()
    adversary = letter.build_adversary(letter_plant, particles=200)
    r = rollout(letter_plant, ctrl, adversary, letter.build_start(), 4, 4)
    n = rollout(letter_plant, nominal, adversary, letter.build_start(), 4, 4)
    # The goal is met for the planned (certainty-equivalent) trajectory; the true end point
    # differs by the adversary-estimate error the plan started from.
    miss = np.linalg.norm(r.states[:, -1, :2] - n.states[:, -1, :2], axis=1)
    assert np.median(miss) < 2.5
    assert r.converged.mean() > 0.8


def test_expected_with_one_particle_is_certainty_equivalence(letter_plant, rng):
    runs = 8
    x, pi = random_states(rng, runs), rng.uniform(-1, 1, (runs, 2))
    belief = FilterState(x[:, None, :].copy(), np.zeros((runs, 1)))
    settings = ControllerSettings(alpha=3.0)
    exact = OptimalController(settings, horizon=1).decide(letter_plant, 0, x, pi, rng).delta
    for mode in ("particles", "unscented"):
        got = (
            OptimalController(settings, horizon=1, belief=mode)
            .decide(letter_plant, 0, x, pi, rng, belief=belief)
            .delta
        )
        np.testing.assert_allclose(got, exact, atol=1e-9)


def test_expected_needs_a_belief(letter_plant, rng):
    ctrl = OptimalController(ControllerSettings(alpha=1.0), belief="particles")
    with pytest.raises(ValidationError, match="belief"):
        ctrl.decide(letter_plant, 0, np.zeros((2, 4)), np.zeros((2, 2)), rng)


def test_iteration_limit_reported_and_feasible(rng):
    ctrl, objective, starts = _window_problem(rng, 20, 5, 4.5, d_max=0.5)
    limited = OptimalController(ctrl.settings, horizon=5, max_iter=1)
    delta, value, converged, _ = limited.solve(objective, starts)
    assert not converged.all()
    assert np.all(np.abs(delta) <= 0.5) and np.all(np.isfinite(value))
    full = OptimalController(ctrl.settings, horizon=5).solve(objective, starts)
    assert np.all(full[1] <= value + 1e-12)


def test_solvers_on_a_quadratic(rng):
    # min ||x - c||^2 over a box: the projection of c.
    c = rng.normal(0, 3, (50, 4))

    def fun(x, rows):
        return np.sum((x - c[rows]) ** 2, axis=1), 2 * (x - c[rows])

    def hess(x, rows):
        return np.broadcast_to(2 * np.eye(4), (len(rows), 4, 4)).copy()

    for res in (
        minimize_box(fun, np.zeros((50, 4)), -1.0, 2.0),
        minimize_box_newton(fun, hess, np.zeros((50, 4)), -1.0, 2.0),
    ):
        np.testing.assert_allclose(res.x, np.clip(c, -1.0, 2.0), atol=1e-7)
        assert res.converged.all()


def test_hessian_equals_finite_differences(rng):
    nodes = rng.uniform(-10, 10, (5, 2))
    rii = rng.uniform(0.2, 2.0, 5)
    from locsec.core.fisher import grad_det_fim

    h = 1e-5
    for p in rng.uniform(-12, 12, (20, 2)):
        if np.min(np.linalg.norm(nodes - p, axis=1)) < 0.5:
            continue
        fd = np.stack(
            [
                (grad_det_fim(p + h * e, nodes, rii) - grad_det_fim(p - h * e, nodes, rii))
                / (2 * h)
                for e in np.eye(2)
            ],
            axis=1,
        )
        np.testing.assert_allclose(hess_det_fim(p, nodes, rii), fd, rtol=1e-5, atol=1e-8)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"horizon": 0}, "horizon"),
        ({"belief": "psychic"}, "belief"),
        ({"speed_max": -1.0}, "speed_max"),
        ({"solver": "magic"}, "solver"),
    ],
)
def test_bad_options(kwargs, field):
    with pytest.raises(ValidationError) as err:
        OptimalController(ControllerSettings(), **kwargs)
    assert err.value.field == field


@settings(max_examples=40)
@given(
    arrays(np.float64, (3, 4), elements=st.floats(-1e3, 1e3)),
    st.floats(0, 1e4),
    st.one_of(st.just(np.inf), st.floats(0.01, 10)),
)
def test_exact_delta_finite_and_inside_box(x, alpha, d_max):
    plant = Plant(
        Network(LETTER_NODES), DoubleIntegrator(), Schedule((0, 6), [(0.5, 0.5), (0.9, -1.8)]), 10
    )
    ctrl = OptimalController(ControllerSettings(alpha=alpha, d_max=d_max), horizon=2)
    delta = ctrl.decide(plant, 3, x, np.zeros((3, 2)), np.random.default_rng(0)).delta
    assert np.all(np.isfinite(delta))
    assert np.all(np.abs(delta) <= d_max)
