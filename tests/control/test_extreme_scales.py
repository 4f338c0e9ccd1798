"""The optimisers at extreme but valid scales (issue 24, item 7): they stop when they stop making
relative progress, report such rows not converged, and spend a bounded work per decision.

Every ``converged`` flag is checked against an independent optimality measure: the box-KKT
residual computed here from the test's own gradient (interior ``|g_i|``; at a lower bound
``max(0, -g_i)``; at an upper bound ``max(0, g_i)``). Liveness bounds only, no wall clock.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import LETTER_NODES, ROOT
from locsec.control import ControllerSettings
from locsec.control.optimal import OptimalController
from locsec.control.solver import (
    EVALS_PER_ITERATION,
    minimize_box,
    minimize_box_newton,
)
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.network import Network
from locsec.models.plant import Plant
from locsec.models.policies import Schedule


def kkt_residual(x, g, lo, hi):
    """The box-KKT residual per row, from the gradient ``g`` at ``x`` (not the solver's)."""
    lo, hi = np.broadcast_to(lo, x.shape), np.broadcast_to(hi, x.shape)
    at_lo, at_hi = x <= lo, x >= hi
    r = np.where(at_lo, np.maximum(0.0, -g), np.where(at_hi, np.maximum(0.0, g), np.abs(g)))
    return r.max(axis=1)


A = np.array([[2.0, 0.3, 0.1, 0.0], [0.3, 1.5, 0.2, 0.1], [0.1, 0.2, 1.0, 0.3], [0, 0.1, 0.3, 1.2]])


def scaled_quadratic(scale, centre, offset):
    """``f_r(x) = s_r (x - c_r)' A (x - c_r) + F_r`` (``A`` SPD, not diagonal) and its Hessian,
    the gradient formed as ``2 s (A x - A c)``: badly scaled where ``s_r`` and ``|c_r|`` are huge
    (its rounding noise, ~1e-16 s |A| |c|, is then far above 1e-7), like the letter's window
    problems at ``sigma = 1e-6``."""
    a = np.array(
        [[2.0, 0.3, 0.1, 0.0], [0.3, 1.5, 0.2, 0.1], [0.1, 0.2, 1.0, 0.3], [0, 0.1, 0.3, 1.2]]
    )
    ac = centre @ a

    def fun(x, rows):
        ax = x @ a
        value = np.einsum("ij,ij->i", x, ax) - 2 * np.einsum("ij,ij->i", ac[rows], x)
        value += np.einsum("ij,ij->i", ac[rows], centre[rows])
        return scale[rows] * value + offset[rows], 2 * scale[rows, None] * (ax - ac[rows])

    def hess(x, rows):
        return 2 * scale[rows, None, None] * np.broadcast_to(a, (len(rows), 4, 4))

    return fun, hess


def _mixed_batch(rng, rows=40):
    """Half the rows at the letter's scale, half at ``sigma = 1e-6, alpha = 1e6``'s (values
    ~5e14, deltas ~2e6, as that case's window problems)."""
    bad = np.arange(rows) % 2 == 1
    scale = np.where(bad, 1e8, 1.0)
    centre = np.where(bad[:, None], rng.uniform(1e6, 2e6, (rows, 4)), rng.normal(0, 1, (rows, 4)))
    offset = np.where(bad, 5e14, 0.0)
    return bad, scale, centre, offset


@pytest.mark.parametrize("method", ["spg", "newton"])
def test_badly_scaled_rows_stop_not_converged_and_normal_rows_converge(rng, method):
    bad, scale, centre, offset = _mixed_batch(rng)
    fun, hess = scaled_quadratic(scale, centre, offset)
    x0 = np.zeros((bad.size, 4))
    lo, hi = -5.0, 3e6
    max_iter = 300
    if method == "spg":
        res = minimize_box(fun, x0, lo, hi, max_iter=max_iter)
    else:
        res = minimize_box_newton(fun, hess, x0, lo, hi, max_iter=max_iter)
    _, g = fun(res.x, np.arange(bad.size))
    kkt = kkt_residual(res.x, g, lo, hi)
    # The flag agrees with the independent measure, row by row.
    assert np.all(kkt[res.converged] <= 1e-7)
    assert np.all(kkt[~res.converged] > 1e-7)
    assert not (res.converged & (res.stalled | res.stuck)).any()
    assert res.converged[~bad].all() and not res.stalled[~bad].any()
    # The badly scaled rows: at their optimum to the rounding of their scale, stopped by the
    # scale-relative test long before the iteration limit, not converged.
    # (a row whose gradient happens to round to zero is converged: the flag says so rightly).
    assert (~res.converged[bad]).sum() >= bad.sum() // 2
    assert np.all(res.converged[bad] | res.stalled[bad] | res.stuck[bad])
    # f - f* (formed here without cancellation) within a few thousand ulps of f's terms.
    gap = res.x[bad] - centre[bad]
    excess = scale[bad] * np.einsum("ij,jk,ik->i", gap, A, gap)
    assert np.all(
        excess <= 1e-12 * scale[bad] * np.einsum("ij,jk,ik->i", centre[bad], A, centre[bad])
    )
    assert res.iterations[bad].max() <= 30, res.iterations[bad]


def test_work_budget_bounds_every_row():
    # A Newton whose Hessian is 1e6 times too small: every step overshoots by 1e6 and the line
    # search halves ~20 times per iteration; the budget stops the row (not converged).
    rows = 6
    centre = np.linspace(-1.0, 1.0, rows * 4).reshape(rows, 4)
    fun, _ = scaled_quadratic(np.ones(rows), centre, np.zeros(rows))

    def weak_hess(x, r):
        return 2e-6 * np.broadcast_to(np.eye(4), (len(r), 4, 4)).copy()

    max_iter, max_halvings = 60, 40
    res = minimize_box_newton(
        fun, weak_hess, np.zeros((rows, 4)), max_iter=max_iter, trust=np.inf, tol=1e-14
    )
    budget = max_iter * EVALS_PER_ITERATION
    assert np.all(res.evaluations <= budget + 2 * max_halvings + 1), res.evaluations
    assert np.all(res.evaluations >= budget), res.evaluations  # the budget, not the limit
    assert np.all(res.iterations < max_iter)
    _, g = fun(res.x, np.arange(rows))
    kkt = kkt_residual(res.x, g, -np.inf, np.inf)
    assert np.all(kkt[res.converged] <= 1e-14) and np.all(kkt[~res.converged] > 1e-14)
    assert np.all(res.stalled[~res.converged] | res.stuck[~res.converged])


def test_rows_do_not_depend_on_the_batch(rng):
    bad, scale, centre, offset = _mixed_batch(rng, 10)
    fun, hess = scaled_quadratic(scale, centre, offset)
    x0 = np.zeros((10, 4))
    whole = minimize_box_newton(fun, hess, x0, -5.0, 3e6)
    part = minimize_box_newton(fun, hess, x0[bad], -5.0, 3e6, rows=np.flatnonzero(bad))
    np.testing.assert_array_equal(part.x, whole.x[bad])
    np.testing.assert_array_equal(part.evaluations, whole.evaluations[bad])


def test_exact_controller_at_sigma_1e_6_alpha_1e6(rng):
    """The window problem of the issue's case: bounded work, flags against the KKT residual."""
    plant = Plant(
        Network(LETTER_NODES, sigma=1e-6),
        DoubleIntegrator(),
        Schedule((0, 6), [(0.5, 0.5), (0.9, -1.8)]),
        10,
    )
    ctrl = OptimalController(ControllerSettings(alpha=1e6, d_max=np.inf), horizon=1)
    runs = 4
    x = np.column_stack([rng.normal(1, 0.3, (runs, 2)), np.full((runs, 2), 0.5)])
    pi = np.tile([0.5, 0.5], (runs, 1))
    objective = ctrl.build_objective(plant, 2, x, pi, rng)
    starts = ctrl._starts(objective, None, runs, objective.n_deltas)
    delta, _, converged, _ = ctrl.solve(objective, starts)
    flat = delta.reshape(runs, -1)
    _, g = objective(flat, np.arange(runs))
    kkt = kkt_residual(flat, g, -np.inf, np.inf)
    assert np.all(kkt[converged] <= ctrl.tol)
    assert np.all(kkt[~converged] > ctrl.tol)
    assert np.all(np.isfinite(delta))


def _zones(k):
    from locsec.config.scenario import load_scenario

    zones = [{"center": [1.0 + 2 * (i % 10), 1.0 + 2 * (i // 10)], "radius": 0.3} for i in range(k)]
    return load_scenario("scenarios/keep_out.toml").with_updates({"safety.keep_out": zones})


def test_least_violation_time_is_in_the_estimate(monkeypatch):
    from locsec.studies import estimate
    from locsec.studies.plan import plan_run

    small, large = _zones(20), _zones(40)
    m_small, m_large = estimate.safety_rows(small), estimate.safety_rows(large)
    t_small = estimate.least_violation_seconds(small, 3)
    t_large = estimate.least_violation_seconds(large, 3)
    # Its worst case: candidates (~m^3 / 6) times rows, the m^4 growth, and linear in the runs.
    expected = estimate.least_violation_candidates(m_large) * m_large
    expected /= estimate.least_violation_candidates(m_small) * m_small
    assert t_large / t_small == pytest.approx(expected, rel=1e-12)
    assert estimate.least_violation_seconds(large, 6) == pytest.approx(2 * t_large, rel=1e-12)
    # The run's estimate names it, and counts the safety filter's time at every step of every
    # rollout (nominal, random, taylor; tests/studies/test_estimate_model.py).
    plan = plan_run(large, runs=3, particles=50)
    assert "least-violation candidates, up to" in plan.estimate.what
    with_filter = plan.estimate.step_seconds
    for name in ("SAFETY_STEP_SECONDS", "SAFETY_STEP_ROW_SECONDS", "SAFETY_RUN_ROW_SECONDS"):
        monkeypatch.setattr(estimate, name, 0.0)
    monkeypatch.setattr(estimate, "SAFETY_RUN_PAIR_SECONDS", 0.0)
    without = plan_run(large, runs=3, particles=50).estimate.step_seconds
    per_step = estimate.safety_cost(large, 3)[1]
    monkeypatch.undo()
    assert per_step == 0.0
    assert with_filter - without == pytest.approx(
        3 * large.steps * estimate.safety_cost(large, 3)[1], rel=1e-9
    )


def test_the_estimate_counts_the_solver_budget():
    from locsec.config.scenario import load_scenario
    from locsec.control.solver import EVALS_PER_ITERATION
    from locsec.studies import estimate
    from locsec.studies.plan import plan_run

    assert OptimalController(ControllerSettings(alpha=1.0)).max_iter == estimate.DEFAULT_MAX_ITER
    assert estimate.solver_budget(100) == 100 * EVALS_PER_ITERATION + 81
    letter = load_scenario("letter").with_updates({"controller.name": "exact"})
    base = estimate.controller_cost(letter)[1]
    more = estimate.controller_cost(letter, "exact", {"max_iter": 1000})[1]
    ratio = estimate.solver_budget(1000) / estimate.solver_budget(100)
    assert more == pytest.approx(base * ratio, rel=1e-12)
    fewer = estimate.controller_cost(letter, "exact", {"max_iter": 10})[1]
    assert fewer == pytest.approx(base, rel=1e-12)  # the fit's typical work is the floor
    assert "481 objective evaluations" in plan_run(letter, runs=2, particles=50).estimate.what


# -- the extreme cases, end to end: each finishes with bounded work per solve -----------
SCALE = {"network.sigma": [1e-6, 1e-6, 1e-6], "controller.alpha": 1e6}
DISC = {
    "start": [0.0, 0.0, 0.5, 0.0],
    "safety.keep_out": [{"center": [1e6, 0.0], "radius": 999998.0}],
    "safety.speed_max": 1e-6,
    "safety.u_max": 1e-6,
}
EXTREME = [
    pytest.param("letter", {**SCALE, "controller.name": "exact"}, id="sigma-exact"),
    pytest.param(
        "letter",
        {**SCALE, "controller.name": "horizon"},
        id="sigma-horizon",
        marks=pytest.mark.slow,
    ),
    pytest.param(
        "letter",
        {**SCALE, "controller.name": "expected"},
        id="sigma-expected",
        marks=pytest.mark.slow,
    ),
    pytest.param(
        "letter", {**SCALE, "controller.name": "taylor"}, id="sigma-taylor", marks=pytest.mark.slow
    ),
    pytest.param(
        "letter",
        {"network.rii": 1e12, "controller.alpha": 1e6, "controller.name": "exact"},
        id="rii-exact",
        marks=pytest.mark.slow,
    ),
]


@pytest.mark.parametrize("controller", ["exact", "horizon", "taylor"])
def test_the_disc_no_input_can_brake_for_is_refused_before_computing(controller):
    # The 1e6 m disc 2 m ahead of a start at 0.5 m/s under speed and input limits of 1e-6: it
    # ran (slowly) and entered the zone in every run; the start check under input limits
    # (locsec.models.savable) now refuses it, naming the limits, before anything is computed.
    from locsec.config.scenario import load_scenario
    from locsec.errors import ValidationError

    with pytest.raises(ValidationError, match=r"safety\.u_max") as err:
        load_scenario(ROOT / "scenarios" / "keep_out.toml").with_updates(
            {**DISC, "controller.name": controller}
        )
    assert "cannot be kept out" in str(err.value)


@pytest.mark.parametrize(("name", "updates"), EXTREME)
def test_extreme_case_finishes_with_bounded_work(monkeypatch, name, updates):
    import faulthandler

    import locsec.control.solver as solver
    from locsec.config.scenario import load_scenario
    from locsec.studies.estimate import solver_budget
    from locsec.studies.plan import plan_run

    spent = []
    descend = solver._descend

    def counted(*args, **kwargs):
        result = descend(*args, **kwargs)
        spent.append((int(result.evaluations.max()), int(args[4])))  # evaluations, max_iter
        return result

    monkeypatch.setattr(solver, "_descend", counted)
    path = "letter" if name == "letter" else f"scenarios/{name}.toml"
    plan = plan_run(load_scenario(path).with_updates(updates), runs=2, particles=50)
    faulthandler.dump_traceback_later(900, exit=True)  # a liveness bound, not a speed test
    try:
        experiment = plan.run()
    finally:
        faulthandler.cancel_dump_traceback_later()
    for rollout in experiment.secrecy.values():
        assert np.all(np.isfinite(rollout.deltas))
    # Every solve's rows within their work budget (the estimate's count).
    assert all(used <= solver_budget(limit) for used, limit in spent), max(spent)


def _weak_newton(rows=6):
    """A Newton whose Hessian is 1e6 times too small: every line search halves ~20 times."""
    centre = np.linspace(-1.0, 1.0, rows * 4).reshape(rows, 4)
    fun, _ = scaled_quadratic(np.ones(rows), centre, np.zeros(rows))

    def weak_hess(x, r):
        return 2e-6 * np.broadcast_to(np.eye(4), (len(r), 4, 4)).copy()

    return fun, weak_hess


def _row_by_row(fun, hess):
    """``fun`` evaluated one row at a time: a row's bits cannot depend on the rows beside it (a
    matrix product of one row takes another BLAS path than of several)."""

    def each(x, rows):
        parts = [fun(x[k : k + 1], rows[k : k + 1]) for k in range(len(rows))]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    return each, hess


@pytest.mark.parametrize("block", [2, 3, 4, 7])
def test_halvings_evaluated_together_give_the_halvings_one_by_one(rng, monkeypatch, block):
    """The line search's blocks of halvings (solver.LINE_SEARCH_BLOCK) change the calls, not
    the iterates: every field of the result, evaluations included, equals one halving per call,
    on badly scaled rows (the rounding branch), long backtracking and the budget's stop."""
    import locsec.control.solver as solver

    bad, scale, centre, offset = _mixed_batch(rng)
    fun, hess = _row_by_row(*scaled_quadratic(scale, centre, offset))
    weak_fun, weak_hess = _row_by_row(*_weak_newton())
    cases = [
        lambda: minimize_box(fun, np.zeros((bad.size, 4)), -5.0, 3e6, max_iter=300),
        lambda: minimize_box_newton(fun, hess, np.zeros((bad.size, 4)), -5.0, 3e6, max_iter=300),
        lambda: minimize_box_newton(
            weak_fun, weak_hess, np.zeros((6, 4)), max_iter=60, trust=np.inf, tol=1e-14
        ),
        lambda: minimize_box_newton(
            weak_fun, weak_hess, np.zeros((6, 4)), max_iter=60, max_halvings=5, tol=1e-14
        ),
    ]
    for case in cases:
        monkeypatch.setattr(solver, "LINE_SEARCH_BLOCK", 1)
        one = case()
        monkeypatch.setattr(solver, "LINE_SEARCH_BLOCK", block)
        together = case()
        for name in one._fields:
            np.testing.assert_array_equal(getattr(together, name), getattr(one, name), name)
    assert one.evaluations.max() > 20  # the searches did backtrack
