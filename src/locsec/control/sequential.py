"""Sequential linearisation of a wheeled robot's plan, in a trust region.

A robot's closed-loop prediction (:mod:`locsec.models.vehicles`, footnote 2 of the letter) is
nonlinear in the planned deltas, so the window problem of :mod:`locsec.control.optimal` is
solved on a model: the prediction linearised about a reference plan. The model is exact at its
reference (the planned positions, so the objective, the constraints and their gradients there
are the true closed loop's); :func:`curvature_at` adds the second derivatives the linear
prediction lacks (of the objective and, at the last multipliers, of the constraints: the
Lagrangian's), by forward differences of the true gradient, so that a round is a Newton step.
Gauss-Newton's rounds (the linear model alone) converge linearly, at a rate near 0.6 per round
on the unicycle example: 30 rounds and more to a plan stationary to 1e-6.

Each round solves the model about the last accepted plan, from that plan only (the multi-start
search is the first solve's), in a trust region of the deltas, and judges the step on the true
problem: the merit :func:`lagrangian_merit` (the augmented Lagrangian the solver minimises, at
the multipliers and penalty the model holds: the previous round's solve's, none in the first
round; plus ``MERIT_WEIGHT`` times the violation beyond the solver's tolerance) must fall by at
least :data:`ACCEPT_RATIO` of what the model predicted. The multipliers' terms make the merit the
model's own (its curvature is the Lagrangian's): judged on the objective and the violation
alone, a step along a curved active constraint (a keep-out zone's row, a node's clearance) was
refused for the second-order violation no linear row foresees, round after round (the Maratos
effect: the unicycle keep-out example's horizon decisions with the zone rows,
``docs/results/robots_planned.json``, and ``tests/control/test_robot_plan_rows.py``). The merit
changes with the multipliers from round to round, so no single function is proven to fall;
convergence is claimed only where the model's own solution stops moving (below). A
refused step halves the region; a step whose fall matched the model well lets it double. Without
the region, a far minimum of an inaccurate model sent the plan tens of metres away and back,
round after round. A plan is converged when the model about it moves it by at most
:data:`STEP_TOL`, inside the region, and predicts its positions to ``tol``: then it is a KKT
point of the true problem (tested against central differences through the closed loop). A run
refused :data:`IDLE_ROUNDS` rounds in a row (a plan on a kink of the closed loop, where no smooth
model holds), or whose region falls below :data:`RADIUS_MIN`, stops, not converged.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from locsec.control.constrained import with_fields
from locsec.control.multistart import FEASIBLE

__all__ = [
    "ACCEPT_RATIO",
    "CURVATURE_REUSE",
    "IDLE_ROUNDS",
    "RADIUS_MIN",
    "STEP_TOL",
    "RefinedPlan",
    "curvature_at",
    "lagrangian_merit",
    "merit",
    "prices_of",
    "refine_plan",
    "relinearise",
]

FloatArray = NDArray[np.float64]

#: A step is accepted when the true merit falls by at least this fraction of the model's fall.
ACCEPT_RATIO = 0.1
#: Above this fraction the model was good: the region may double.
GOOD_RATIO = 0.75
#: Weight of the constraints' violation in the merit (per metre, or m/s).
MERIT_WEIGHT = 1e3
#: Converged: the model's minimiser within this of its reference (m/s^2, the deltas' units).
STEP_TOL = 1e-6
#: A run whose steps were refused this many rounds in a row stops (not converged): the
#: region has shrunk 2^IDLE_ROUNDS times about a plan no smooth model improves (a kink).
IDLE_ROUNDS = 8
#: Below this trust radius (m/s^2, 100 times the solvers' default tolerance) a solve stops at
#: its start whatever the gradient: no convergence is claimed there.
RADIUS_MIN = 1e-5
#: Forward-difference step of the curvature (m/s^2).
CURVATURE_STEP = 1e-6
#: The curvature is taken again once a pending plan has moved this far from where it was
#: taken (m/s^2, largest delta).
CURVATURE_REUSE = 0.05


class RefinedPlan(NamedTuple):
    """The plan after the rounds, with the model it solves and its closed-loop prediction."""

    delta: FloatArray
    converged: NDArray[np.bool_]
    stuck: NDArray[np.bool_]
    objective: Any
    states: FloatArray
    sens: FloatArray
    trans: FloatArray
    rounds: int
    #: The true merit (:func:`merit`) of each run's accepted plan before the rounds and after
    #: each, ``(rounds + 2, R)`` (:func:`refine_plan`; None from :func:`relinearise`).
    merits: FloatArray | None = None
    #: The round at which each run converged ``(R,)``, -1 if it did not (:func:`refine_plan`).
    finished: NDArray[np.intp] | None = None
    #: Each round's true and foreseen fall of :func:`lagrangian_merit` (at the round's
    #: multipliers) of each run's accepted step, ``(rounds + 1, R)`` twice (NaN where the run
    #: was not solved or its step was refused; :func:`refine_plan`).
    falls: FloatArray | None = None
    foreseen: FloatArray | None = None


def refine_plan(
    objective: Any,
    delta: FloatArray,
    converged: NDArray[np.bool_],
    stuck: NDArray[np.bool_],
    rebuild: Callable[..., Any],
    predict: Callable[[FloatArray], tuple[FloatArray, FloatArray, FloatArray]],
    solve: Callable[..., tuple[FloatArray, FloatArray, NDArray[np.bool_], NDArray[np.bool_]]],
    restart: Callable[[Any, NDArray[np.intp]], FloatArray],
    d_max: float,
    rounds: int,
    tol: float,
) -> RefinedPlan:
    """Re-linearise and re-solve until every run's plan solves its own linearisation.

    Parameters
    ----------
    objective : window objective
        The model the first (multi-start) solve used; ``delta`` ``(R, W, 2)`` is its solution,
        ``converged`` and ``stuck`` that solve's flags per run.
    rebuild : callable
        ``rebuild(reference)``: the model linearised about the deltas ``reference``;
        ``rebuild(reference, rows)``: of the runs ``rows`` only.
    predict : callable
        ``predict(delta)``: the closed loop's states, sensitivities and transitions.
    solve : callable
        ``solve(model, starts, single=True, box=(lower, upper))`` as
        :func:`locsec.control.multistart.solve_from_starts`.
    restart : callable
        ``restart(model, runs)``: multi-start points (:func:`relinearise`'s; not used here).
    d_max : float
        The deltas' box.
    rounds : int
        Re-linearisations at most; a run still off after them is not converged.
    tol : float
        A plan is converged when its model predicts its positions to this, metres.
    """
    runs = delta.shape[0]
    radius = np.full(runs, np.inf)
    # The first solve's model is about the zero deltas (the nominal prediction): its step from
    # there is judged like the others.
    point = np.zeros_like(delta)
    current = merit(objective, point)  # the true merit of each run's accepted plan
    history = [current.copy()]
    # each round's accepted steps' true and foreseen falls
    falls: list[FloatArray] = []
    foreseen: list[FloatArray] = []
    done, stopped = np.zeros(runs, bool), np.zeros(runs, bool)
    idle = np.zeros(runs, int)  # rounds since each run's last accepted step
    prices: dict[str, FloatArray] = {}  # each run's multipliers after its last solve
    curvature = np.zeros((runs, delta[0].size, delta[0].size))
    curved_at = np.full_like(delta, np.inf)  # where each run's curvature was taken
    finished = np.full(runs, -1)  # the round at which each run converged
    # Each round works on the pending runs only (their models built alone): a run that has
    # converged or stopped costs nothing more.
    sub, model, candidate = np.arange(runs), objective, delta.copy()
    for attempt in range(rounds + 1):
        rows = np.arange(sub.size)
        # The truth at the candidates (exact there) at the multipliers the model holds (the
        # last solve's): the step is judged on the augmented Lagrangian the solver minimises
        # (the model's curvature is the Lagrangian's), so that a step along a curved active
        # constraint is not refused for the second-order violation no linear row foresees.
        priced_at = prices_of(model)
        truth = with_fields(rebuild(candidate, None if sub.size == runs else sub), **priced_at)
        plan_error = truth.plan_positions(candidate, rows) - model.plan_positions(candidate, rows)
        error = np.max(np.abs(plan_error), axis=(1, 2), initial=0.0)
        new = merit(truth, candidate)
        before = lagrangian_merit(model, point[sub])  # the model is exact at its reference
        predicted = before - lagrangian_merit(model, candidate)
        actual = before - lagrangian_merit(truth, candidate)
        accept = actual >= ACCEPT_RATIO * np.maximum(predicted, 0.0)
        # Converged: the accepted candidate solves the model about itself (to tol), in the
        # whole box (its step well inside the trust region, which then held no delta).
        step = np.max(np.abs(candidate - point[sub]), axis=(1, 2), initial=0.0)
        still = accept & (step < 0.5 * radius[sub]) & (step <= STEP_TOL) & (error <= tol)
        finished[sub[still]] = attempt
        done[sub] = still
        good = accept & (actual >= GOOD_RATIO * predicted)
        # A refused step halves the region; a step the model foresaw well may double it.
        grown = np.where(good, np.maximum(radius[sub], 2.0 * step), radius[sub])
        radius[sub] = np.where(accept, grown, 0.5 * step)
        idle[sub] = np.where(accept, 0, idle[sub] + 1)
        current[sub] = np.where(accept, new, current[sub])
        point[sub] = np.where(accept[:, None, None], candidate, point[sub])
        history.append(current.copy())
        for record, fall in ((falls, actual), (foreseen, predicted)):
            record.append(np.full(runs, np.nan))
            record[-1][sub] = np.where(accept, fall, np.nan)
        # A region shrunk below the solver's tolerance, or refused step after step, moves the
        # plan no more: that run stops, not converged (a plan on a kink of the closed loop,
        # say a saturating input).
        stopped |= ~done & ((radius < RADIUS_MIN) | (idle >= IDLE_ROUNDS))
        pending = ~done & ~stopped
        if not pending.any() or attempt == rounds:
            break
        sub = np.flatnonzero(pending)
        model = with_fields(rebuild(point[sub], sub), **{k: v[sub] for k, v in prices.items()})
        # The curvature is kept while the plans stay near where it was taken (the tail's
        # steps are short; a curvature costs 2W models).
        moved = np.abs(point[sub] - curved_at[sub]).max(axis=(1, 2), initial=0.0)
        if np.any(moved > CURVATURE_REUSE):
            curvature[sub] = curvature_at(model, point[sub], rebuild, None, sub)
            curved_at[sub] = point[sub]
        # About the model's own reference: its gradient there stays the true one.
        centre = point[sub].reshape(sub.size, -1)
        model = with_fields(model, curvature=curvature[sub], curvature_point=centre)
        reach = radius[sub][:, None]
        box = (np.maximum(centre - reach, -d_max), np.minimum(centre + reach, d_max))
        kept: dict[str, Any] = {}
        candidate, _, ok, jam = solve(model, point[sub][None], single=True, box=box, found=kept)
        keep_prices(prices, kept.get("objective"), runs, sub)
        converged[sub], stuck[sub] = ok, jam
    states, sens, trans = predict(point)
    merits = np.array(history)
    return RefinedPlan(
        point, converged & done, stuck, rebuild(point), states, sens, trans, attempt, merits,
        finished, np.array(falls), np.array(foreseen),
    )  # fmt: skip


def prices_of(model: Any) -> dict[str, FloatArray]:
    """The multipliers ``model`` holds (of :data:`_PRICES`), by field."""
    return {k: v for k in _PRICES if (v := getattr(model, k, None)) is not None}


def lagrangian_merit(model: Any, delta: FloatArray) -> FloatArray:
    """The merit a trust-region round judges its step on, ``(R,)``: ``model``'s augmented
    Lagrangian (the value the solver minimises: the objective and every constraint's
    Powell-Hestenes-Rockafellar term at the multipliers and penalty ``model`` holds), plus
    ``MERIT_WEIGHT`` times the violation beyond :data:`~locsec.control.multistart.FEASIBLE`.
    A row's term is bounded below (by ``-mu^2 / 2 rho``): moving deep inside a row earns
    nothing beyond it."""
    rows = np.arange(delta.shape[0])
    excess = np.maximum(model.violation(delta) - FEASIBLE, 0.0)
    return model(delta.reshape(delta.shape[0], -1), rows)[0] + MERIT_WEIGHT * excess


def merit(model: Any, delta: FloatArray) -> FloatArray:
    """``value + MERIT_WEIGHT * excess`` of the deltas ``(R, W, 2)`` on ``model``: its own
    objective without the constraint terms, and its largest constraint violation beyond
    :data:`~locsec.control.multistart.FEASIBLE`."""
    rows = np.arange(delta.shape[0])
    # A violation within FEASIBLE is the solver's own tolerance: met, and not charged (else a
    # short step along an active constraint is refused for it, and the region collapses).
    excess = np.maximum(model.violation(delta) - FEASIBLE, 0.0)
    return model.value(delta, rows) + MERIT_WEIGHT * excess


def relinearise(
    objective: Any,
    delta: FloatArray,
    converged: NDArray[np.bool_],
    stuck: NDArray[np.bool_],
    rebuild: Callable[[FloatArray], Any],
    predict: Callable[[FloatArray], tuple[FloatArray, FloatArray, FloatArray]],
    solve: Callable[..., tuple[FloatArray, FloatArray, NDArray[np.bool_], NDArray[np.bool_]]],
    restart: Callable[[Any, NDArray[np.intp]], FloatArray],
    d_max: float,
    rounds: int,
    tol: float,
) -> RefinedPlan:
    """Re-linearise along the solution until the plan is the closed loop's (eq. (2) with a
    saturating state-feedback nominal, whose prediction is piecewise affine; or IPOPT).

    Only the runs whose plan is off are solved again, from their plan and the multi-start
    points ``restart(model, runs)`` (so no run depends on the others); the box is the
    solver's own (``d_max`` unused). Arguments as :func:`refine_plan`'s.
    """
    runs = delta.shape[0]
    every = np.arange(runs)
    for attempt in range(rounds + 1):
        states, sens, trans = predict(delta)
        plan = states[:, 2 : objective.n_positions + 2, :2]
        linear = objective.plan_positions(delta, every)
        off = np.max(np.abs(plan - linear), axis=(1, 2), initial=0.0) > tol
        if not off.any():
            break
        if attempt == rounds:  # still off: not the closed loop's optimum
            converged = converged & ~off
            break
        sub = np.flatnonzero(off)
        objective = rebuild(delta)
        part = objective.take(sub)
        again = solve(part, np.concatenate([delta[sub][None], restart(part, sub)]))
        delta[sub], converged[sub], stuck[sub] = again[0], again[2], again[3]
    return RefinedPlan(delta, converged, stuck, objective, states, sens, trans, attempt)


def curvature_at(
    model: Any,
    point: FloatArray,
    rebuild: Callable[..., Any],
    prices: dict[str, FloatArray] | None = None,
    rows: NDArray[np.intp] | None = None,
) -> FloatArray:
    """The curvature ``(r, 2W, 2W)`` that ``model`` (linearised about ``point`` ``(r, W, 2)``)
    lacks, of the objective and of its constraints at the model's multipliers (the
    Lagrangian's): ``C e_j = (g(point + h e_j) - m(point + h e_j)) / h``, ``g`` the true
    gradient (the model about the shifted point, exact there), ``m`` the model's, which agree
    at ``point``; symmetrised. With it the model is second-order exact at ``point`` (Newton's,
    not Gauss-Newton's). ``model`` and ``point`` are of the runs ``rows`` (default all), whose
    models ``rebuild(reference, rows)`` builds; ``prices``: multipliers to set on those (default
    the model's own)."""
    count = point.shape[0]
    every = np.arange(count)
    if prices is None:
        prices = {k: getattr(model, k) for k in _PRICES if getattr(model, k, None) is not None}
    flat = point.reshape(count, -1)
    curvature = np.empty((count, flat.shape[1], flat.shape[1]))
    for j in range(flat.shape[1]):
        shifted = flat.copy()
        shifted[:, j] += CURVATURE_STEP
        true_model = with_fields(rebuild(shifted.reshape(point.shape), rows), **prices)
        true_grad = true_model(shifted, every)[1]
        curvature[:, :, j] = (true_grad - model(shifted, every)[1]) / CURVATURE_STEP
    return 0.5 * (curvature + curvature.transpose(0, 2, 1))


#: The multipliers a round carries to the next (:func:`keep_prices`).
_PRICES = (
    "speed_multipliers",
    "terminal_multipliers",
    "clearance_multipliers",
    "bound_multipliers",
    "deviation_multipliers",
    "multipliers",  # the planned steps' safety rows (locsec.control.constrained)
)


def keep_prices(
    prices: dict[str, FloatArray], solved: Any, runs: int, rows: NDArray[np.intp]
) -> None:
    """Store the multipliers of ``solved`` (the problem of ``rows`` after its solve) in
    ``prices`` (one row per run of ``runs``)."""
    if solved is None:
        return
    for key in _PRICES:
        value = getattr(solved, key, None)
        if value is None:
            continue
        value = np.asarray(value, dtype=float)
        if key not in prices:
            prices[key] = np.zeros((runs, *value.shape[1:]))
        prices[key][rows] = value
