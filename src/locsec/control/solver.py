"""A batched box-constrained solver: spectral projected gradient (SPG), one problem per row.

Minimises ``f_r(x_r)`` over ``lower <= x_r <= upper`` for every row ``r`` at once (Birgin,
Martínez and Raydan, 2000): projected gradient steps with Barzilai-Borwein step lengths and a
monotone Armijo backtracking line search. Each row keeps its own step length, line search and
stopping test; the objective is evaluated only on the rows still running. No per-row Python
loop: the loops are over iterations and backtracking halvings.

Stopping (issue 24): a row is converged when its projected-gradient measure is below ``tol``.
Where that absolute test fails, three scale-aware stops end a row not converged, so that a
badly scaled problem (values near 1e14, deltas near 1e6) stops when it stops making relative
progress instead of spending every limit: no relative decrease in its last iteration where
``tol`` is below the objective's rounding (:data:`RELATIVE_DROP`), a line search whose predicted
decrease fell below the rounding of ``f`` (reported ``stuck``), and a work budget of
``max_iter`` x :data:`EVALS_PER_ITERATION` objective evaluations per row (the pre-run estimate
counts it: :func:`locsec.studies.estimate.solver_budget`). Results at normal scales are
unchanged by them (byte-identical reproduce, compare, sweep and keep-out outputs).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["SolverResult", "minimize_box", "minimize_box_newton", "projected_gradient_norm"]

FloatArray = NDArray[np.float64]
#: Initial trust radius of a Newton step: the largest component of the first step (the deltas'
#: units, m/s^2); later steps may be up to twice the previous accepted one.
_TRUST = 0.5
#: Relative rounding level of an objective value (a few hundred ulps).
_ROUNDING = 1e-13
#: Objective evaluations a row may spend per iteration of its limit (its work budget): the
#: line searches of a badly scaled problem otherwise spend up to ``2 max_halvings`` each.
EVALS_PER_ITERATION = 4
#: Halvings of the step evaluated together in one call of the objective after the unit step
#: (:func:`_descend`); 1 gives the halvings one call each (the same iterates either way).
LINE_SEARCH_BLOCK = 4
#: The scale-relative stop, for a row whose tolerance is below its objective's rounding: where
#: ``_ROUNDING max(1, |f|) / max(1, ||x||_inf)`` (the gradient's rounding noise, for values at
#: 1e14 and deltas at 1e6 about 1e-5) exceeds ``tol``, a row whose last iteration lowered ``f``
#: by at most ``RELATIVE_DROP max(1, |f|)`` makes no more relative progress; it stops, not
#: converged. At the letter's scales (``|f| / ||x|| < 1e6``) it never acts.
RELATIVE_DROP = 1e-12
#: ``fun(x, rows) -> (f, grad)`` for ``x`` of shape ``(len(rows), n)``: values ``(len(rows),)``.
Objective = Callable[[FloatArray, NDArray[np.intp]], tuple[FloatArray, FloatArray]]
#: ``hess(x, rows) -> (len(rows), n, n)``.
Hessian = Callable[[FloatArray, NDArray[np.intp]], FloatArray]


class SolverResult(NamedTuple):
    """Solutions, objective values, convergence flags and iteration counts, one per row.

    ``converged`` is True only where the projected-gradient optimality measure met the
    tolerance. ``stuck`` marks rows whose line search found no decrease before that: they keep
    their best point but are not converged.
    """

    x: FloatArray
    fun: FloatArray
    converged: NDArray[np.bool_]
    iterations: NDArray[np.intp]
    stuck: NDArray[np.bool_]
    #: Rows stopped by a scale-aware stop before the absolute test held (not converged): the
    #: scale-relative test (:data:`RELATIVE_DROP`) or the work budget.
    stalled: NDArray[np.bool_] | None = None
    #: Objective evaluations per row (the work budget counts them).
    evaluations: NDArray[np.intp] | None = None


def minimize_box(
    fun: Objective,
    x0: FloatArray,
    lower: float | FloatArray = -np.inf,
    upper: float | FloatArray = np.inf,
    max_iter: int = 300,
    tol: float = 1e-7,
    armijo: float = 1e-4,
    max_halvings: int = 40,
    rows: NDArray[np.intp] | None = None,
) -> SolverResult:
    """Minimise every row's objective over a box, from ``x0``.

    Parameters
    ----------
    fun : callable
        ``fun(x, rows)`` returns objective values and gradients of the rows ``rows``.
    x0 : ndarray, shape (R, n)
        Starting points (projected onto the box first).
    lower, upper : float or ndarray broadcastable to (R, n)
        The box.
    max_iter : int
        Iteration limit; a row that reaches it is returned at its best point (the iterates are
        monotone and feasible) with ``converged`` False.
    tol : float
        Stop a row when the infinity norm of its projected gradient step ``P(x - g) - x`` is
        below ``tol``.
    rows : ndarray of int, optional
        The objective's row of each row of ``x0`` (default ``0 .. R-1``): solve a subset.

    Returns
    -------
    SolverResult
    """
    lam = np.empty(x0.shape[0])  # each row's Barzilai-Borwein step length

    def start(x: FloatArray, g: FloatArray, lo: FloatArray, hi: FloatArray) -> None:
        step = _projected_step(x, g, 1.0, lo, hi)
        lam[:] = np.clip(1.0 / np.maximum(np.abs(step).max(axis=1), 1e-12), 1e-10, 1e10)

    def direction(rows, xa, ga, pg, la, ha):
        return _projected_step(xa, ga, lam[rows][:, None], la, ha)

    def update(rows, s, y):
        sy = np.einsum("ij,ij->i", s, y)
        ss = np.einsum("ij,ij->i", s, s)
        lam[rows] = np.where(sy > 0, np.clip(ss / np.where(sy > 0, sy, 1.0), 1e-10, 1e10), 1e10)

    return _descend(
        fun, x0, lower, upper, max_iter, tol, armijo, max_halvings, direction, start, update, rows
    )


def minimize_box_newton(
    fun: Objective,
    hess: Hessian,
    x0: FloatArray,
    lower: float | FloatArray = -np.inf,
    upper: float | FloatArray = np.inf,
    max_iter: int = 100,
    tol: float = 1e-7,
    armijo: float = 1e-4,
    max_halvings: int = 40,
    trust: float | FloatArray = _TRUST,
    rows: NDArray[np.intp] | None = None,
) -> SolverResult:
    """Projected Newton for every row over a box (Bertsekas, 1982), batched.

    Variables at a bound whose gradient pushes outwards are held; on the others the step is
    ``-|H|^{-1} g`` with the Hessian's eigenvalues replaced by their absolute values (floored),
    a descent direction also where the problem is not convex. The step of the free variables
    is at most a trust radius per row (``trust`` at first, then twice the last accepted step;
    ``inf``: plain Newton). A projected Armijo line search keeps the iterates feasible and
    monotone. Same interface and result as :func:`minimize_box`.
    """
    n = x0.shape[1]

    def direction(rows, xa, ga, pg, la, ha):
        eps = np.minimum(1e-9 + 1e-3 * pg[:, None], 0.5 * (ha - la))
        held = ((xa <= la + eps) & (ga > 0)) | ((xa >= ha - eps) & (ga < 0))
        free = ~held
        h = hess(xa, index[rows]) * (free[:, :, None] & free[:, None, :])
        h[:, np.arange(n), np.arange(n)] += held
        eigval, eigvec = np.linalg.eigh(h)
        floor = 1e-8 * np.maximum(1.0, np.abs(eigval).max(axis=1, keepdims=True))
        coef = np.einsum("rji,rj->ri", eigvec, np.where(held, 0.0, ga))
        d = -np.einsum("rij,rj->ri", eigvec, coef / np.maximum(np.abs(eigval), floor))
        # A step of the free variables no longer than the trust radius: far from a minimum the
        # modified Hessian's tiny eigenvalues make the raw step huge, and the line search then
        # accepts a jump into a distant (worse) basin.
        size = np.abs(np.where(held, 0.0, d)).max(axis=1)
        d = d * np.minimum(1.0, radius[rows] / np.maximum(size, 1e-300))[:, None]
        return np.where(held, -ga, d)  # held variables: a projected gradient step (at the bound)

    # The radius starts at `trust` and may double with each accepted step, so a distant minimum
    # is still reached in a few (geometrically growing) steps; an infinite radius stays so.
    radius = np.broadcast_to(np.asarray(trust, dtype=float), (x0.shape[0],)).copy()

    def update(rows, step, _grad_change):
        grown = np.maximum(_TRUST, 2.0 * np.abs(step).max(axis=1))
        radius[rows] = np.where(np.isinf(radius[rows]), np.inf, grown)

    index = np.arange(x0.shape[0]) if rows is None else np.asarray(rows)
    return _descend(
        fun, x0, lower, upper, max_iter, tol, armijo, max_halvings, direction, None, update, rows
    )


def _descend(
    fun: Objective,
    x0: FloatArray,
    lower: float | FloatArray,
    upper: float | FloatArray,
    max_iter: int,
    tol: float,
    armijo: float,
    max_halvings: int,
    direction: Callable[..., FloatArray],
    start: Callable[..., None] | None = None,
    update: Callable[..., None] | None = None,
    rows: NDArray[np.intp] | None = None,
) -> SolverResult:
    """The shared loop: stopping test, search direction, projected Armijo backtracking.

    ``direction(rows, x, g, pg, lo, hi)`` gives each running row's search direction;
    ``update(rows, s, y)`` sees each step and gradient change (for step-length rules). Both get
    local row numbers (of ``x0``); ``fun`` gets the objective's rows (``rows``). Every row is
    iterated on its own: its result does not depend on the other rows of the batch.
    """
    runs, n = x0.shape
    lo = np.broadcast_to(np.asarray(lower, dtype=float), (runs, n))
    hi = np.broadcast_to(np.asarray(upper, dtype=float), (runs, n))
    x = np.clip(x0, lo, hi)
    index = np.arange(runs) if rows is None else np.asarray(rows)  # the objective's rows
    f, g = fun(x, index)
    if start is not None:
        start(x, g, lo, hi)
    converged = np.zeros(runs, dtype=bool)
    stuck = np.zeros(runs, dtype=bool)
    stalled = np.zeros(runs, dtype=bool)
    iterations = np.zeros(runs, dtype=np.intp)
    evaluations = np.ones(runs, dtype=np.intp)
    budget = max_iter * EVALS_PER_ITERATION
    drop = np.full(runs, np.inf)  # each row's decrease of f in its last iteration
    active = np.arange(runs)
    for _ in range(max_iter):
        pg = np.abs(_projected_step(x[active], g[active], 1.0, lo[active], hi[active])).max(axis=1)
        done = pg <= tol
        converged[active[done]] = True
        # The scale-aware stops, only where the absolute test failed: the optimality measure
        # at the rounding noise of this objective's own scale, or the row's work spent.
        level = np.maximum(1.0, np.abs(f[active]))
        unresolvable = _ROUNDING * level / np.maximum(1.0, np.abs(x[active]).max(axis=1)) > tol
        flat = unresolvable & (drop[active] <= RELATIVE_DROP * level)
        tired = ~done & (flat | (evaluations[active] >= budget))
        stalled[active[tired]] = True
        done |= tired
        active, pg = active[~done], pg[~done]
        if active.size == 0:
            break
        iterations[active] += 1
        xa, ga, fa, la, ha = x[active], g[active], f[active], lo[active], hi[active]
        d = direction(active, xa, ga, pg, la, ha)
        x_new, f_new, g_new = xa.copy(), fa.copy(), ga.copy()
        pending = np.arange(active.size)
        accepted = np.zeros(active.size, dtype=bool)
        # Along the method's direction first; where that finds no decrease, once more along
        # the projected steepest-descent step (a safeguard against a poor direction or step
        # length; the optimality measure is still above the tolerance there).
        for attempt in range(2):
            if attempt == 1:
                if pending.size == 0:
                    break
                scale = 1.0 / np.maximum(1.0, np.abs(ga[pending]).max(axis=1))
                d[pending] = _projected_step(
                    xa[pending], ga[pending], scale[:, None], la[pending], ha[pending]
                )
            t = np.ones(active.size)
            searching = pending
            tried, block = 0, 1  # the unit step alone first: most searches end there
            while searching.size and tried < max_halvings:
                # The next `block` halvings of each searching row, evaluated in one call (a
                # call's cost is mostly fixed at these batch sizes); each row then takes the
                # first that passes, as the halvings one by one would (the same bits: a row's
                # objective does not depend on the rows beside it).
                k = min(block, max_halvings - tried)
                s = searching.size
                rep = np.repeat(searching, k)
                steps = (t[searching][:, None] * 0.5 ** np.arange(k)).reshape(-1)  # exact
                trial = np.clip(xa[rep] + steps[:, None] * d[rep], la[rep], ha[rep])
                ft, gt = fun(trial, index[active[rep]])
                decrease = np.einsum("ij,ij->i", ga[rep], trial - xa[rep])
                ok = (decrease < 0) & (ft <= fa[rep] + armijo * decrease)
                # Near a minimum the decrease falls below the rounding of f: accept a step
                # that keeps f within rounding and halves the optimality measure (the
                # approximate Armijo test of Hager and Zhang, 2005).
                level = _ROUNDING * np.maximum(1.0, np.abs(fa[rep]))
                pg_trial = np.abs(_projected_step(trial, gt, 1.0, la[rep], ha[rep])).max(axis=1)
                ok |= (ft <= fa[rep] + level) & (pg_trial <= 0.5 * pg[rep])
                # A shorter step cannot pass: its predicted decrease is already below the
                # rounding of f (a badly scaled objective's noise), so the search gives up.
                hopeless = ~ok & (np.abs(decrease) < level)
                ends = (ok | hopeless).reshape(s, k)
                ended = ends.any(axis=1)
                first = np.where(ended, ends.argmax(axis=1), k - 1)
                evaluations[active[searching]] += first + 1  # the halvings one by one's count
                pick = np.arange(s) * k + first
                passed = ended & ok[pick]
                idx = searching[passed]
                chosen = pick[passed]
                x_new[idx], f_new[idx], g_new[idx] = trial[chosen], ft[chosen], gt[chosen]
                accepted[idx] = True
                searching = searching[~ended]
                t[searching] *= 0.5**k
                tried, block = tried + k, LINE_SEARCH_BLOCK
            pending = pending[~accepted[pending]]
        if update is not None:
            update(active, x_new - xa, g_new - ga)
        drop[active] = fa - f_new
        x[active], f[active], g[active] = x_new, f_new, g_new
        # Rows whose line search failed cannot descend along their direction: they keep their
        # (best) point and stop, reported stuck, not converged (their optimality measure is
        # still above the tolerance; a non-smooth point such as a node is one cause).
        failed = np.zeros(active.size, dtype=bool)
        failed[pending] = True
        stuck[active[failed]] = True
        active = active[~failed]
        if active.size == 0:
            break
    return SolverResult(x, f, converged, iterations, stuck, stalled, evaluations)


def projected_gradient_norm(
    g: FloatArray, x: FloatArray, lower: float | FloatArray, upper: float | FloatArray
) -> FloatArray:
    """The optimality measure ``||P(x - g) - x||_inf`` per row (0 at a box-KKT point)."""
    lo = np.broadcast_to(np.asarray(lower, dtype=float), x.shape)
    hi = np.broadcast_to(np.asarray(upper, dtype=float), x.shape)
    return np.abs(_projected_step(x, g, 1.0, lo, hi)).max(axis=1)


def _projected_step(
    x: FloatArray, g: FloatArray, lam: float | FloatArray, lo: FloatArray, hi: FloatArray
) -> FloatArray:
    """``P(x - lam g) - x``, the projected gradient step onto the box."""
    return np.clip(x - lam * g, lo, hi) - x
