"""The robots' sequential linearisation in a trust region (locsec.control.sequential): a
converged plan is a stationary point of the true (nonlinear) window problem, checked by
central differences through the robot's closed loop, and every accepted step lowers the true
merit."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import nnls

from locsec.config.scenario import load_scenario
from locsec.control import optimal, sequential
from locsec.control.prediction import closed_loop

ROOT = Path(__file__).resolve().parents[2]
D_MAX = 0.5
#: Rounds within which a smooth, unconstrained plan converges here.
ROUNDS = 12


def first_setting():
    """A unicycle's horizon controller with a wide box (where the linear model is poorest),
    4 runs' first states and nominal inputs, and the random stream."""
    scenario = load_scenario(ROOT / "scenarios" / "unicycle.toml").with_updates(
        {"controller.d_max": D_MAX}
    )
    plant = scenario.build_plant()
    ctrl = scenario.build_controller("horizon", 1.0, horizon=10)
    rng = np.random.default_rng(5)
    x_ce = np.asarray(scenario.start) + rng.normal(0.0, [0.5, 0.5, 0.05, 0.05], (4, 4))
    return plant, ctrl, x_ce, plant.policy(0, x_ce), rng


def first_decision():
    """The first horizon decision of :func:`first_setting`, and the true objective and
    planned positions of its window."""
    plant, ctrl, x_ce, nominal, rng = first_setting()
    decision = ctrl.decide(plant, 0, x_ce, nominal, rng)

    def true_value(delta):
        """The objective without constraint terms on the true closed loop (the model about
        ``delta`` is exact there)."""
        model = ctrl.build_objective(plant, 0, x_ce, nominal, rng, reference=delta)
        return model.value(delta, np.arange(delta.shape[0]))

    def positions(delta):
        """The planned positions ``p_{t+2} ..`` of the noise-free closed loop."""
        states = closed_loop(plant, 0, x_ce, nominal, delta)[0]
        return states[:, 2 : 2 + delta.shape[1], :2]

    return decision, true_value, positions, np.asarray(plant.network.nodes), ctrl.node_clearance


@pytest.fixture(scope="module")
def problem():
    """The first decision, its true problem, and the refinement's record of it."""
    seen, handed, rebuilds = [], [], []

    def recording(*args):
        solve = args[6]

        def watched(model, starts, **options):
            handed.append((model.curvature_point, starts[0].reshape(starts.shape[1], -1)))
            return solve(model, starts, **options)

        refined = sequential.refine_plan(*args[:6], watched, *args[7:])
        seen.append(refined)
        rebuilds.append(args[4])
        return refined

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(optimal, "refine_plan", recording)
        found = first_decision()
    (refined,) = seen
    return (*found, refined, handed, rebuilds[0])


def central(fun, delta, h=1e-6):
    """Central differences of ``fun`` ``(R, ...)`` in every delta: ``(R, ..., 2W)``."""
    runs = delta.shape[0]
    columns = []
    for j in range(delta[0].size):
        e = np.zeros((runs, delta[0].size))
        e[:, j] = h
        e = e.reshape(delta.shape)
        columns.append((fun(delta + e) - fun(delta - e)) / (2 * h))
    return np.stack(columns, axis=-1)


def test_a_converged_robot_plan_is_a_kkt_point_of_the_true_problem(problem):
    """Every converged run: on its free deltas, the gradient of the true objective is balanced
    by nonnegative multipliers of its active node clearances (NNLS, through the closed loop);
    on the deltas at the box, the gradient points outwards."""
    decision, true_value, positions, nodes, clearance, refined, *_ = problem
    delta, converged = decision.memory["previous"], decision.converged
    # Two of the runs end on a node's clearance. With the violation alone in the merit, steps
    # along that curved constraint were refused and the region shrank until both stopped (2 of
    # 4 converged); judged on the Lagrangian merit one of them converges too, the other ends on
    # a kink, flagged. The two away from the nodes converge in a few rounds, as Newton's method
    # does (Gauss-Newton's linear tail took over 30).
    assert converged.sum() >= 3
    assert np.abs(delta).max() > 0.1  # the plans moved: the refinement had work
    grad = central(true_value, delta)  # (R, 2W)
    gaps = positions(delta)[:, :, None, :] - nodes  # (R, K, S, 2)
    distance = np.linalg.norm(gaps, axis=-1)
    assert distance.min() >= clearance - 1e-6  # the true plans keep the clearance
    free_of_nodes = converged & (distance.min(axis=(1, 2)) > clearance + 1e-3)
    assert free_of_nodes.sum() >= 2
    assert refined.finished[free_of_nodes].max() <= ROUNDS, refined.finished
    rows = central(
        lambda d: clearance**2 - np.sum((positions(d)[:, :, None, :] - nodes) ** 2, -1), delta
    )
    flat = delta.reshape(delta.shape[0], -1)
    worst = 0.0
    for r in np.flatnonzero(converged):
        free = np.abs(flat[r]) < D_MAX - 1e-9
        active = distance[r] < clearance + 1e-5
        jac = rows[r][active]  # (A, 2W)
        if jac.shape[0]:
            mult, _ = nnls(jac[:, free].T, -grad[r, free])
            residual = grad[r] + mult @ jac
        else:
            residual = grad[r]
        worst = max(worst, np.abs(residual[free]).max(initial=0.0))
        # at the box: the descent direction points out of it
        assert np.all(residual[~free] * np.sign(flat[r, ~free]) <= 1e-6)
    assert worst < 1e-5, worst  # the plan moved at most STEP_TOL: |H| STEP_TOL


def test_the_rounds_improve_on_the_first_solve_and_record_their_falls(problem):
    """The rounds improve every run's true merit on the first (multi-start) solve's, by over 1
    where the refinement had work, and never leave it worse (the merit judged is the augmented
    Lagrangian at each round's multipliers, so the true merit may move by rounding along an
    active constraint, never by more); each round records its accepted steps' falls."""
    refined = problem[5]
    merits, falls, foreseen = refined.merits, refined.falls, refined.foreseen
    assert merits.shape[0] == refined.rounds + 2 and falls.shape == merits[1:].shape
    assert foreseen.shape == falls.shape and (~np.isnan(falls)).sum() > 8
    assert np.all(merits[-1] <= merits[1] + 1e-6), merits[-1] - merits[1]
    assert (merits[1] - merits[-1]).max() > 1.0


def test_every_model_the_solver_gets_is_about_its_start(problem):
    """The curvature term is centred on the plan the solve starts from, so the model's
    gradient there is the true one (a stale centre would move every stationary point)."""
    handed = problem[6]
    assert len(handed) > 2
    for centre, start in handed:
        np.testing.assert_array_equal(centre, start)


def test_the_curvature_makes_the_model_second_order_exact(problem):
    """About a plan, along a random direction: the linear model's error in the objective falls
    as the step squared; the curved model's is a hundredth of it or less (the true closed loop
    as reference)."""
    decision, true_value, *_ = problem
    delta = decision.memory["previous"]
    plant, ctrl, x_ce, nominal, rng = first_setting()

    def rebuild(reference, rows=None):
        assert rows is None or np.array_equal(rows, np.arange(4))
        return ctrl.build_objective(plant, 0, x_ce, nominal, rng, reference=reference)

    linear = rebuild(delta)
    curvature = sequential.curvature_at(linear, delta, rebuild)
    curved = replace(linear, curvature=curvature, curvature_point=delta.reshape(4, -1))
    direction = np.random.default_rng(1).standard_normal(delta.shape)
    every = np.arange(4)
    errors = {}
    for t in (1e-3, 1e-4):
        moved = delta + t * direction
        truth = true_value(moved)
        errors[t] = (
            np.abs(linear.value(moved, every) - truth),
            np.abs(curved.value(moved, every) - truth),
        )
    smooth = decision.converged  # (a run on a kink of the closed loop has no curvature)
    linear_ratio = errors[1e-4][0][smooth] / errors[1e-3][0][smooth]
    assert np.all((linear_ratio > 5e-3) & (linear_ratio < 2e-2)), linear_ratio  # ~1e-2
    for t, (linear_error, curved_error) in errors.items():
        # the curvature removes all but a trace of the second-order error
        assert np.all(curved_error[smooth] < 1e-2 * linear_error[smooth]), t


def test_a_model_of_some_runs_is_theirs_in_the_model_of_all(problem):
    """``rebuild(reference, rows)`` (the curvature's models of the pending runs only) gives
    those runs' rows of ``rebuild(reference)``."""
    decision, rebuild = problem[0], problem[7]
    reference = decision.memory["previous"] + 0.01
    rows = np.array([3, 1])
    whole, part = rebuild(reference).take(rows), rebuild(reference[rows], rows)
    flat = reference[rows].reshape(2, -1)
    every = np.arange(2)
    np.testing.assert_allclose(
        part.plan_positions(reference[rows], every),
        whole.plan_positions(reference[rows], every),
        rtol=0,
        atol=1e-12,
    )
    for got, want in zip(part(flat, every), whole(flat, every), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


# A synthetic trust-region problem: each run minimises f(x) = sum((x - a)^4 / 4 + (x - a)^2 / 2)
# over x in [-1, 1]^2, on models exact to first order at their reference with a curvature of
# 0.01 only (far too flat: their own minimiser overshoots), solved exactly by L-BFGS-B.
_FLAT = 0.01
_TARGET = np.array([[0.3, 0.3], [-0.2, 0.1]])


def _true(x, a):
    """f and its gradient at the flat points ``x`` ``(r, 2)``."""
    e = x - a
    return np.sum(e**4 / 4 + e**2 / 2, axis=1), e**3 + e


@dataclass(frozen=True)
class _Quartic:
    """The model of :data:`_TARGET`'s runs ``rows`` about ``reference`` ``(r, 1, 2)``, with the
    fields :func:`sequential.refine_plan` replaces (its curvature and the curvature's centre)."""

    reference: np.ndarray
    rows: np.ndarray
    curvature: np.ndarray | None = None
    curvature_point: np.ndarray | None = None

    def __call__(self, flat, rows):
        ref = self.reference.reshape(self.reference.shape[0], -1)[rows]
        f0, g0 = _true(ref, _TARGET[self.rows][rows])
        d = flat - ref
        value = f0 + np.sum(g0 * d, axis=1) + 0.5 * _FLAT * np.sum(d * d, axis=1)
        grad = g0 + _FLAT * d
        if self.curvature is not None:
            c = flat - self.curvature_point[rows]
            cc = np.einsum("rij,rj->ri", self.curvature[rows], c)
            value, grad = value + 0.5 * np.sum(c * cc, axis=1), grad + cc
        return value, grad

    def value(self, delta, rows):
        return self(delta.reshape(delta.shape[0], -1), rows)[0]

    def violation(self, delta):
        return np.zeros(delta.shape[0])

    def plan_positions(self, delta, rows):
        return delta  # the model predicts its plan exactly: only the objective is curved


def test_a_refused_step_halves_the_region_and_newton_rounds_converge():
    """Run 0's first step (to the box's corner) raises the true merit: it is refused, and the
    next solve's region is half that step; a step the model foresaw well doubles the region;
    the merit never rises, and the rounds reach each run's minimiser."""
    every = np.arange(2)
    boxes, answers = [], []

    def rebuild(reference, rows=None):
        return _Quartic(reference, every if rows is None else np.asarray(rows))

    def solve(model, starts, single=True, box=None, found=None):
        from scipy.optimize import minimize

        boxes.append((box[0].copy(), box[1].copy()))
        out = np.empty_like(starts[0].reshape(starts.shape[1], -1))
        for r in range(out.shape[0]):
            res = minimize(
                lambda x, r=r: [v[0] for v in model(x[None], np.array([r]))],
                starts[0][r].ravel(),
                jac=True,
                bounds=list(zip(box[0][r], box[1][r], strict=True)),
                method="L-BFGS-B",
                options={"ftol": 1e-15, "gtol": 1e-12},
            )
            out[r] = res.x
        answers.append(out.copy())
        return (
            out.reshape(-1, 1, 2),
            None,
            np.ones(out.shape[0], bool),
            np.zeros(out.shape[0], bool),
        )

    first = np.array([[[1.0, 1.0]], [[-0.15, 0.08]]])  # run 0 overshoots, run 1 does not
    refined = sequential.refine_plan(
        rebuild(np.zeros((2, 1, 2))),
        first.copy(),
        np.ones(2, bool),
        np.zeros(2, bool),
        rebuild,
        lambda d: (None, None, None),
        solve,
        None,
        d_max=1.0,
        rounds=30,
        tol=1e-9,
    )
    f0 = _true(np.zeros((2, 2)), _TARGET)[0]
    assert refined.merits[1, 0] == pytest.approx(f0[0])  # refused: the merit is kept
    assert refined.merits[1, 1] < f0[1]  # accepted
    lower, upper = boxes[0]
    np.testing.assert_allclose(upper[0] - lower[0], [1.0, 1.0])  # 2 x (half the step of 1)
    # Run 0's next step, from 0, matched its model well: the region grows to twice that step.
    step = np.abs(answers[0][0]).max()
    assert 0.25 < step < 0.5
    lower, upper = boxes[1]
    np.testing.assert_allclose(upper[0] - lower[0], [4 * step, 4 * step])  # 2 x (2 x step)
    assert np.all(np.diff(refined.merits, axis=0) <= 1e-15)
    assert refined.converged.all()
    np.testing.assert_allclose(refined.delta.reshape(2, 2), _TARGET, atol=1e-6)
