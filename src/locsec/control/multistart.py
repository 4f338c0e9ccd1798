"""The multi-start solve of the optimal controllers (:mod:`locsec.control.optimal`).

The window problem is not convex: it is solved for all runs at once from several starts (the
shifted previous plan, the origin, and the Taylor step scaled by 1, 1/2 and 2; with a secrecy
target, the least-norm step that meets the linearised targets, scaled), by the batched projected
Newton (or SPG) solver of :mod:`locsec.control.solver` inside an augmented Lagrangian for the
constraints, and each run keeps its best feasible point. A posterior decision after the first
carries its multipliers to the next (:func:`saved_multipliers`, :func:`warm_multipliers`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from locsec.control.solver import minimize_box, minimize_box_newton

__all__ = [
    "FEASIBLE",
    "START_PULL",
    "TARGET_START_SCALES",
    "plan_starts",
    "pull_to_goal",
    "saved_multipliers",
    "solve_from_starts",
    "warm_multipliers",
]

FloatArray = NDArray[np.float64]

#: A constraint counts as met within this violation (metres, m/s).
FEASIBLE = 1e-6
#: Trust radius of the first Newton step of the trust-region starts (m/s^2).
_TRUST_RADIUS = 0.5
#: With the posterior objective and a terminal requirement, a Taylor start whose predicted end is
#: farther than this many terminal radii from the goal is pulled back to that distance by the
#: least change of the deltas. (From far out, the Newton steps first shrink the quartic terminal
#: penalty by a third each, for some ten iterations; the pulled-back starts reach the same
#: optima on the letter's runs, see benchmarks/bench_posterior.py.)
START_PULL = 3.0
#: With a secrecy target, the first decision's starts besides the origin: the least-norm step
#: that meets the linearised targets times these (then pulled back to the goal).
TARGET_START_SCALES = (3.0, 10.0, 30.0, 100.0)


def plan_starts(
    objective: Any,  # a WindowObjective, PosteriorObjective or PlanConstrainedObjective
    previous: FloatArray | None,
    runs: int,
    window: int,
    d_max: float,
    posterior: bool,
) -> FloatArray:
    """Starting points ``(5, R, W, 2)``: the shifted previous solution, the origin, and the
    Taylor step (the minimiser of the linearised objective in the box) scaled by 1, 1/2, 2.

    The problem is not convex; a few starts, solved together, find better local optima.
    With the posterior objective: no shifted start without a previous solution (it would be
    the origin again), and with a terminal requirement the Taylor starts' ends pulled back
    to within :data:`START_PULL` radii of the goal.
    """
    zero = np.zeros((runs, window, 2))
    _, grad0 = objective(zero.reshape(runs, -1), np.arange(runs))
    taylor = -0.5 * grad0.reshape(runs, window, 2)
    shifted = zero.copy()
    if previous is not None and previous.shape[1] > 1:
        keep = min(window, previous.shape[1] - 1)
        shifted[:, :keep] = previous[:, 1 : keep + 1]
    scaled = [np.clip(f * taylor, -d_max, d_max) for f in (1.0, 0.5, 2.0)]
    if not posterior:
        return np.stack([shifted, zero, *scaled])
    if getattr(objective, "has_targets", False):
        # Least effort: along the targeted bounds' gradients, from the least-norm step that
        # meets the linearised targets to far beyond it (the far starts, pulled back to
        # the goal, find the basins the alpha controller's long Taylor steps find).
        value, grads = objective.target_gradients(zero, np.arange(runs))
        short = np.maximum(objective.bound_targets - value, 0.0)
        norm = np.maximum(np.sum(grads * grads, axis=(2, 3)), 1e-300)
        step = np.einsum("rg,rgwc->rwc", short / norm, grads)
        scaled = [np.clip(f * step, -d_max, d_max) for f in TARGET_START_SCALES]
    if objective.has_terminal:
        scaled = [np.clip(pull_to_goal(objective, s), -d_max, d_max) for s in scaled]
    return np.stack([*([] if previous is None else [shifted]), zero, *scaled])


def solve_from_starts(
    objective: Any,  # as plan_starts'
    starts: FloatArray,
    solver: str = "newton",
    d_max: float = 1.0,
    max_iter: int = 100,
    tol: float = 1e-7,
    max_rounds: int = 12,
    single: bool = False,
    found: dict[str, Any] | None = None,
    box: tuple[FloatArray, FloatArray] | None = None,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], NDArray[np.bool_]]:
    """Solve from every start (all runs at once); keep each run's best feasible point.

    Returns the deltas ``(R, W, 2)``, the objective values, and per run whether the kept
    point converged (optimality measure below ``tol`` and every constraint met to 1e-6)
    and whether its line search got stuck. The Newton solver solves every start twice,
    with a trust radius on its first step and without; ``single``: once, without (a warm
    start near its optimum). With constraints, ``found["objective"]`` is set to the
    problem of the kept points (their multipliers and penalties). ``box``: each run's own
    bounds ``(R, 2W)`` inside ``[-d_max, d_max]`` (a trust region; default the box alone).
    """
    if solver == "newton" and not single:
        # Every start twice: with a trust radius on the Newton step and without. Neither
        # finds the better local optimum everywhere (a far first step can jump basins).
        starts = np.concatenate([starts, starts])
    n_starts, runs, window, _ = starts.shape
    if solver == "ipopt":
        from locsec.control.nlp import solve_ipopt

        delta, value, ok = solve_ipopt(objective, starts, d_max, max_iter=max_iter * 5)
        # IPOPT's own success is not enough: the constraints must hold to our tolerance.
        ok = ok & (objective.violation(delta) <= FEASIBLE)
        return delta, value, ok, np.zeros(runs, bool)
    stacked = objective.tile(n_starts)
    x = starts.reshape(n_starts * runs, window * 2).copy()
    if not single and getattr(stacked, "has_targets", False):
        # A cold least-effort problem: each start's first-order target multipliers.
        stacked.estimate_target_multipliers(starts.reshape(-1, window, 2))
    if box is None:
        box = (np.full((runs, window * 2), -d_max), np.full((runs, window * 2), d_max))
    lower, upper = (np.tile(b, (n_starts, 1)) for b in box)
    # Newton: the first half of the (doubled) starts with a trust radius, the second without.
    trust = np.repeat([_TRUST_RADIUS, np.inf], x.shape[0] // 2)
    if single:
        trust = np.full(x.shape[0], np.inf)
    converged = np.zeros(x.shape[0], bool)
    stuck = np.zeros(x.shape[0], bool)

    def run(rows: NDArray[np.intp]) -> None:
        """Solve the given rows from their current points; every row on its own."""
        if solver == "newton":
            result = minimize_box_newton(
                stacked,
                stacked.hessian,
                x[rows],
                lower[rows],
                upper[rows],
                max_iter,
                tol,
                trust=trust[rows],
                rows=rows,
            )
        else:
            result = minimize_box(
                stacked, x[rows], lower[rows], upper[rows], max_iter, tol, rows=rows
            )
        x[rows], converged[rows], stuck[rows] = result.x, result.converged, result.stuck

    run(np.arange(x.shape[0]))
    complementarity = np.zeros(x.shape[0])
    if stacked.has_constraints:
        complementarity = stacked.complementarity(x.reshape(-1, window, 2))
        previous = np.full(x.shape[0], np.inf)
        done = np.zeros(x.shape[0], bool)
        for _ in range(max_rounds):
            violation = stacked.update_multipliers(x.reshape(-1, window, 2))
            measure = np.maximum(violation, complementarity)
            # A row that meets the measure is finished: it is not solved again, so its
            # result does not depend on the other rows of the batch.
            done |= measure <= FEASIBLE
            if done.all():
                break
            # Raise the penalty only of the rows whose measure did not fall enough.
            slow = ~done & (measure > 0.25 * previous)
            stacked.penalty = np.where(slow, 4.0 * stacked.penalty, stacked.penalty)
            previous = measure
            pending = np.flatnonzero(~done)
            run(pending)
            complementarity[pending] = stacked.complementarity(
                x[pending].reshape(-1, window, 2), pending
            )
    violation = stacked.violation(x.reshape(-1, window, 2))
    delta = x.reshape(n_starts, runs, window, 2)
    rows = np.arange(n_starts * runs)
    value = stacked.value(delta.reshape(-1, window, 2), rows)
    # Rank: feasible first, then by objective.
    score = np.where(violation > FEASIBLE, np.inf, value).reshape(n_starts, runs)
    score = np.where(np.isinf(score).all(axis=0), violation.reshape(n_starts, runs), score)
    best = np.argmin(score, axis=0)
    pick = (best, np.arange(runs))
    kkt = np.maximum(violation, complementarity) <= FEASIBLE
    ok = (converged & kkt).reshape(n_starts, runs)[pick]
    if found is not None and stacked.has_constraints:
        found["objective"] = stacked.take(best * runs + np.arange(runs))
    return (
        delta[pick],
        value.reshape(n_starts, runs)[pick],
        ok,
        stuck.reshape(n_starts, runs)[pick],
    )


def pull_to_goal(objective: Any, delta: FloatArray) -> FloatArray:
    """``delta`` ``(R, W, 2)`` changed least (in norm) so that its linearised final position is
    within :data:`START_PULL` terminal radii of the goal (unchanged where it is, or where the
    window does not move the final position)."""
    runs = delta.shape[0]
    gain = objective.final_gain.transpose(0, 2, 1, 3).reshape(runs, 2, -1)  # (R, 2, 2W)
    flat = delta.reshape(runs, -1)
    goal = np.broadcast_to(objective.goal, objective.final_free.shape)
    end = objective.final_free - goal + np.einsum("rcn,rn->rc", gain, flat)
    norm = np.linalg.norm(end, axis=-1, keepdims=True)
    reach = START_PULL * objective.radius
    want = np.where(norm > reach, end * (reach / np.maximum(norm, 1e-300)), end)
    gram = gain @ gain.transpose(0, 2, 1)
    det = gram[:, 0, 0] * gram[:, 1, 1] - gram[:, 0, 1] * gram[:, 1, 0]
    ok = det > 1e-12 * np.maximum(1.0, np.trace(gram, axis1=1, axis2=2)) ** 2
    gram[~ok] = np.eye(2)
    step = np.linalg.solve(gram, (want - end)[..., None])
    flat = flat + np.where(ok[:, None], (gain.transpose(0, 2, 1) @ step)[..., 0], 0.0)
    return flat.reshape(delta.shape)


#: The window objective's multiplier fields a posterior decision carries to the next one.
_MULTIPLIERS = (
    "speed_multipliers",
    "terminal_multipliers",
    "clearance_multipliers",
    "bound_multipliers",
    "deviation_multipliers",
)


def saved_multipliers(objective: Any) -> dict[str, FloatArray]:
    """The kept points' multipliers (of the window objective's own constraints)."""
    base = getattr(objective, "base", objective)  # a plan-constrained problem: its base's
    saved = {k: getattr(base, k, None) for k in _MULTIPLIERS}
    return {k: np.array(v) for k, v in saved.items() if v is not None}


def warm_multipliers(objective: Any, saved: dict[str, FloatArray] | None) -> None:
    """Start ``objective``'s multipliers from the previous decision's: one step on, the
    per-step ones shifted like the plan (the window's new last step starts at zero)."""
    base = getattr(objective, "base", objective)
    for key, value in (saved or {}).items():
        current = getattr(base, key, None)
        if current is None:
            continue
        if key in ("speed_multipliers", "clearance_multipliers", "deviation_multipliers"):
            # One entry per planned step.
            shifted = np.zeros_like(current)
            keep = min(current.shape[1], value.shape[1] - 1)
            shifted[:, :keep] = value[:, 1 : keep + 1]
            value = shifted
        if value.shape == current.shape:
            setattr(base, key, value.copy())
