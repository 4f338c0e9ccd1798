"""The constrained problem P2 (13) as an exact, batched two-variable QP.

With safety constraints (:mod:`locsec.models.safety`) the letter's P2 (13) becomes

.. math:: \\min_{\\delta}\\ \\lVert\\delta\\rVert^2 + \\alpha\\, z \\cdot \\delta
          \\quad \\text{s.t.}\\quad A\\delta \\le b,\\quad l \\le \\delta \\le u,

one problem per run, with ``z = grad det J(p_pred)`` (eqs. (11)-(12)) and the box the letter's
``|delta_i| <= D`` (possibly narrowed by an input limit). Completing the square,
``||delta||^2 + alpha z . delta = ||delta - c||^2 - ||c||^2`` with ``c = -alpha z / 2``: the
solution is the Euclidean projection of ``c`` onto the convex polygon
``P = {A delta <= b} ∩ box``. Without rows it is ``clip(c, l, u)``, the letter's closed form.

The exact active-set method (:func:`solve_qp`)
-----------------------------------------------
In two variables the projection onto ``P`` lies at one of finitely many candidate points, each
in closed form (rows ``a_i`` scaled to unit length first):

1. ``clip(c, l, u)``, the projection onto the box; if it meets every row it is the answer
   (``P`` lies in the box). Most runs stop here, and there the answer *is* ``clip(c, l, u)``,
   bit for bit.
2. For each row ``i``, the projection of ``c`` onto the segment ``{a_i . delta = b_i} ∩ box``:
   the foot ``f = c - (a_i . c - b_i) a_i`` moved along the line to the nearest point inside the
   box. This covers every optimum with row ``i`` active and at most box bounds besides.
3. For each pair of rows ``i < j`` that are not parallel, the vertex where both hold with
   equality.

If the optimum ``delta*`` has no active row it is the box projection (1); if exactly one row is
active (plus perhaps bounds) it is the minimiser over that row's segment (2); if two or more
non-parallel rows are active it is their vertex (3). Every candidate that satisfies all the
constraints is a point of ``P``, so the feasible candidate nearest to ``c`` is ``delta*``:
exact, with no iteration and no per-run Python loop (all runs at once, in chunks that bound the
memory). A candidate counts as feasible within the relative tolerance
:data:`FEASIBILITY_RTOL`; the rows that define it are met by construction. Only candidates
with a row that ``clip(c)`` violates among their defining rows can be the optimum, so a run
with ``V`` violated rows has ``V`` segments and ``V(M-1) - V(V-1)/2`` vertices to check (at
most ``M + M(M-1)/2``); and a run with one violated row first tries that row's segment alone:
if it is feasible it is the answer (the projection onto a superset of ``P`` that lies in
``P``).

The search is confined to ``|delta_i - clip(c, l, u)_i| <= FALLBACK_RADIUS`` (1e6 in the units
of ``delta``, which does not change step 1): a polygon whose only points lie farther away
(nearly parallel rows) counts as infeasible, and every answer stays finite.

Infeasible runs: least violation
--------------------------------
Where no candidate is feasible the rows contradict each other inside the box (the box itself is
a hard constraint and is never empty). Such a run gets the **least-violation** answer, in two
stages:

1. ``s* = min_{delta in box} max_i (a_i . delta - b_i) / ||a_i||``, the smallest achievable
   largest violation, each row measured as the Euclidean distance (in the units of ``delta``)
   from ``delta`` to its half-plane (the box within the search region above, so finite). This
   is a linear programme in ``(delta, s)`` whose optimum is a vertex: a box corner, a point of
   a box edge where two rows' violations are equal, or a point where three rows' violations are
   equal; these are enumerated in closed form.
2. ``delta`` = the projection of ``c`` onto ``{a_i . delta <= b_i + s* ||a_i||} ∩ box``: of all
   the points that violate no row by more than ``s*``, the one closest to the secrecy optimum.
   The same exact method solves it.

The run is flagged (``infeasible``) and ``slack`` is ``s*``; :func:`row_violation` gives each
row's violation at the answer. Nothing is ever NaN, and an infeasible run never falls back
silently to the nominal input.
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.checks import as_nonneg_scalar, as_points
from locsec.core.qp_checks import MAGNITUDE_MAX, as_bound, as_rows, check_magnitude
from locsec.errors import ValidationError

__all__ = [
    "COMPILED_MIN_RUNS",
    "FALLBACK_RADIUS",
    "FEASIBILITY_RTOL",
    "KERNELS",
    "MAGNITUDE_MAX",
    "QPResult",
    "row_violation",
    "solve_p2",
    "solve_qp",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: A point meets row ``i`` when ``a_i . delta - b_i <= FEASIBILITY_RTOL * (1 + |b_i| + |delta|)``
#: (unit rows; ``|delta|`` the point's largest coordinate).
FEASIBILITY_RTOL = 1e-10
#: Half-width of the region around ``clip(c, lower, upper)`` in which answers are sought (units
#: of ``delta``): every answer is finite, and an infeasible run's least violation exists.
FALLBACK_RADIUS = 1e6
#: Array entries per temporary of the solver (runs are processed in chunks that fit the cache).
_CHUNK_ENTRIES = 2**18
#: ``kernel`` values of :func:`solve_qp`.
KERNELS = ("auto", "numpy", "numba")
#: Batches from which ``kernel = "auto"`` runs the compiled kernel where numba is installed (the
#: same bits, :mod:`locsec.core.qp_numba`); below it a NumPy call costs about a millisecond, less
#: than importing numba.
COMPILED_MIN_RUNS = 4096
_compiled_module: Any = None


class QPResult(NamedTuple):
    """The solutions of a batch of QPs (see the module docstring).

    Attributes
    ----------
    delta : ndarray, shape (R, 2)
        The minimiser; for an infeasible run, the least-violation point.
    infeasible : ndarray of bool, shape (R,)
        True where the rows cannot all hold inside the box.
    slack : ndarray, shape (R,)
        ``s*``, the smallest achievable largest row violation (distance from ``delta`` to the
        half-plane, units of ``delta``) of an infeasible run; 0 where feasible.
    active : ndarray of bool, shape (R, M)
        Rows that hold with equality at ``delta`` (within the tolerance), or are violated
        (:func:`row_violation` gives each row's violation).
    bound : ndarray of int8, shape (R, 2)
        -1 where a coordinate is at its lower bound, +1 at its upper bound, 0 inside.
    """

    delta: FloatArray
    infeasible: BoolArray
    slack: FloatArray
    active: BoolArray
    bound: NDArray[np.int8]


# -- the public functions --------------------------------------------------------------------
def solve_qp(
    target: ArrayLike,
    A: ArrayLike | None = None,
    b: ArrayLike | None = None,
    lower: ArrayLike = -np.inf,
    upper: ArrayLike = np.inf,
    kernel: str = "auto",
) -> QPResult:
    """Project ``target`` onto ``{A delta <= b, lower <= delta <= upper}``, every run at once.

    Minimises ``||delta - target||^2`` exactly (see the module docstring for the method and
    for the least-violation answer of an infeasible run).

    Parameters
    ----------
    target : array_like, shape (R, 2)
        The unconstrained minimiser ``c`` (for P2 (13): ``-alpha z / 2``).
    A : array_like, shape (R, M, 2) or (M, 2), optional
        Constraint rows (any scale: each is normalised). A zero row means ``0 <= b``.
    b : array_like, shape (R, M) or (M,), optional
        Right-hand sides; ``+inf`` marks an absent row (padding), ``-inf`` is refused.
    lower, upper : float or array_like broadcastable to (R, 2)
        The box, a hard constraint: ``lower <= upper``, ``lower < inf``, ``upper > -inf``.
    kernel : {"auto", "numpy", "numba"}
        Who runs the exact method: NumPy, or the compiled kernel (:mod:`locsec.core.qp_numba`,
        ``pip install 'locsec[fast]'``), which gives the same bits; ``"auto"``: the kernel for
        batches of at least :data:`COMPILED_MIN_RUNS` runs where numba is installed.

    Returns
    -------
    QPResult

    Raises
    ------
    ValidationError
        Naming the argument: wrong shapes, NaN, a target or bound beyond
        :data:`MAGNITUDE_MAX`, ``b = -inf``, a row offset ``|b_i| / ||a_i||`` beyond
        :data:`MAGNITUDE_MAX`, an empty box, or ``kernel = "numba"`` without numba.
    """
    c = as_points("target", target, 2, ndim=2)
    check_magnitude("target", c)
    runs = c.shape[0]
    compiled = _use_compiled(kernel, runs)
    a_arr, b_arr = as_rows(A, b, runs)
    lo = as_bound("lower", lower, runs, -np.inf)
    hi = as_bound("upper", upper, runs, np.inf)
    if np.any(lo > hi):
        r, k = (int(i) for i in np.argwhere(lo > hi)[0])
        raise ValidationError(
            f"lower[{r}][{k}]", float(lo[r, k]), f"exceeds upper[{r}][{k}] = {hi[r, k]!r}"
        )
    return _solve(c, a_arr, b_arr, lo, hi, compiled)


def _use_compiled(kernel: str, runs: int) -> Any:
    """The compiled module where ``kernel`` asks for it (``"auto"``: a batch of at least
    :data:`COMPILED_MIN_RUNS` runs, numba installed), else None."""
    global _compiled_module
    if not isinstance(kernel, str) or kernel not in KERNELS:
        raise ValidationError("kernel", kernel, f"must be one of {', '.join(KERNELS)}")
    if kernel == "numpy" or (
        kernel == "auto" and (runs < COMPILED_MIN_RUNS or importlib.util.find_spec("numba") is None)
    ):
        return None
    if _compiled_module is None:
        try:
            qp_numba = importlib.import_module("locsec.core.qp_numba")
        except ImportError as exc:  # numba missing or broken
            raise ValidationError(
                "kernel", kernel, f"needs numba: pip install 'locsec[fast]' ({exc})"
            ) from None
        _compiled_module = qp_numba
    return _compiled_module


def solve_p2(
    z: ArrayLike,
    alpha: float,
    A: ArrayLike | None = None,
    b: ArrayLike | None = None,
    d_max: float = np.inf,
    lower: ArrayLike = -np.inf,
    upper: ArrayLike = np.inf,
    kernel: str = "auto",
) -> QPResult:
    """The constrained P2 (13): ``min ||delta||^2 + alpha z . delta`` s.t. ``A delta <= b``,
    ``|delta_i| <= D`` and ``lower <= delta <= upper``.

    Parameters
    ----------
    z : array_like, shape (R, 2)
        ``grad det J(p_pred)`` (eqs. (11)-(12)).
    alpha : float
        The weight of the linear term, ``>= 0`` (the Taylor controller passes ``alpha dt``:
        ``delta`` moves ``p_{t+2}`` by ``dt delta``).
    A, b : array_like, optional
        Constraint rows as in :func:`solve_qp` (e.g.
        :meth:`locsec.models.safety.Safety.constraints`).
    d_max : float
        The letter's box ``D`` (``inf``: none).
    lower, upper : float or array_like broadcastable to (R, 2)
        Further bounds (an input limit); intersected with ``[-D, D]``, and that intersection
        must not be empty.
    kernel : {"auto", "numpy", "numba"}
        As in :func:`solve_qp`.

    Returns
    -------
    QPResult
        Without rows, or where no row binds, ``delta == clip(-alpha z / 2, -D, D)`` exactly
        (with the target saturated at ``+-MAGNITUDE_MAX``).
    """
    alpha = as_nonneg_scalar("alpha", alpha)
    d_max = as_nonneg_scalar("d_max", d_max, allow_inf=True)
    grad = as_points("z", z, 2, ndim=2)
    with np.errstate(over="ignore"):
        target = (-0.5 * alpha) * grad
    # Beyond MAGNITUDE_MAX only for absurd alpha z; saturate rather than refuse (as taylor does).
    np.clip(target, -MAGNITUDE_MAX, MAGNITUDE_MAX, out=target)
    runs = target.shape[0]
    lo = np.maximum(as_bound("lower", lower, runs, -np.inf), -d_max)
    hi = np.minimum(as_bound("upper", upper, runs, np.inf), d_max)
    return solve_qp(target, A, b, lo, hi, kernel)


# -- the solver --------------------------------------------------------------------------------
# Inside, a chunk's runs are the last (contiguous) axis: rows ``(M, r)``, candidates ``(P, r)``,
# so that every reduction runs over a leading axis (NumPy reduces a short last axis slowly).
_Problem = tuple[
    FloatArray,  # cx (r,)
    FloatArray,  # cy
    FloatArray,  # ax (M, r): unit rows (or zero)
    FloatArray,  # ay
    FloatArray,  # b (M, r): +inf for absent rows
    FloatArray,  # lox (r,)
    FloatArray,  # loy
    FloatArray,  # hix
    FloatArray,  # hiy
]


def _take(prob: _Problem, idx: NDArray[np.intp]) -> _Problem:
    """The sub-problem of the runs ``idx``."""
    return tuple(x[..., idx] for x in prob)  # type: ignore[return-value]  # same 9 fields


def _solve(
    c: FloatArray,
    a: FloatArray,
    b: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    compiled: Any = None,
) -> QPResult:
    """:func:`solve_qp` on checked inputs, chunk by chunk (rows normalised per chunk), by NumPy
    or by the ``compiled`` module."""
    runs, m = a.shape[:2]
    delta = np.empty((runs, 2))
    infeasible = np.zeros(runs, bool)
    slack = np.zeros(runs)
    active = np.zeros((runs, m), bool)
    # Search within FALLBACK_RADIUS of the box projection (which this does not change).
    centre = np.clip(c, lo, hi)
    near_lo = np.maximum(lo, centre - FALLBACK_RADIUS)
    near_hi = np.minimum(hi, centre + FALLBACK_RADIUS)
    for part in _chunks(runs, 4 * m + 8):
        ax, ay, b_unit = _unit_rows(a[part], b[part], part.start)
        prob = (c[part, 0], c[part, 1], ax, ay, b_unit, *near_lo[part].T, *near_hi[part].T)
        dx, dy, bad, s_bad, act = _solve_chunk(prob, compiled)  # type: ignore[arg-type]  # _Problem
        delta[part, 0], delta[part, 1] = dx, dy
        infeasible[part], slack[part], active[part] = bad, s_bad, act.T
    bound = np.where(delta <= lo, -1, np.where(delta >= hi, 1, 0)).astype(np.int8)
    return QPResult(delta, infeasible, slack, active, bound)


def _unit_rows(a: FloatArray, b: FloatArray, first_run: int) -> tuple[FloatArray, ...]:
    """Rows ``(M, r)`` scaled to unit length (a zero row keeps ``(0, b)``) and their offsets;
    raises if an offset ``|b_i| / ||a_i||`` exceeds :data:`MAGNITUDE_MAX`."""
    shape = a.shape[1::-1]
    ax_raw, ay_raw = a[:, :, 0].T, a[:, :, 1].T
    norm = np.hypot(ax_raw, ay_raw, out=np.empty(shape))
    scale = np.where(norm == 0.0, 1.0, norm)
    ax = np.divide(ax_raw, scale, out=np.empty(shape))
    ay = np.divide(ay_raw, scale, out=np.empty(shape))
    b_unit = np.divide(b.T, scale, out=np.empty(shape))
    far = np.isfinite(b_unit) & (np.abs(b_unit) > MAGNITUDE_MAX)
    if far.any():
        i, r = (int(k) for k in np.argwhere(far)[0])
        raise ValidationError(
            f"b[{first_run + r}][{i}]",
            float(b[r, i]),
            f"is {float(b_unit[i, r]):.3g} times ||A[{first_run + r}][{i}]||; |b_i| / ||a_i|| "
            f"must be within {MAGNITUDE_MAX:g}",
        )
    return ax, ay, b_unit


def _chunks(n: int, per_run: int) -> list[slice]:
    """Slices of ``n`` runs with at most ``_CHUNK_ENTRIES / per_run`` runs each."""
    step = max(1, _CHUNK_ENTRIES // max(per_run, 1))
    return [slice(i, min(n, i + step)) for i in range(0, n, step)]


def _solve_chunk(
    prob: _Problem, compiled: Any = None
) -> tuple[FloatArray, FloatArray, BoolArray, FloatArray, BoolArray]:
    """Delta ``(r,)`` twice, infeasible, slack ``(r,)`` and the active rows ``(M, r)``; steps 1-3
    by NumPy or the ``compiled`` module, the least violation by NumPy."""
    ax, ay, b = prob[2], prob[3], prob[4]
    r = ax.shape[1]
    infeasible = np.zeros(r, bool)
    slack = np.zeros(r)
    if compiled is not None:
        dx, dy, found, active = compiled.solve_chunk(*prob)
        bad = np.flatnonzero(~found)
        if bad.size == 0:
            return dx, dy, infeasible, slack, active
    else:
        dx, dy, found, gap, tol = _project(prob)
        bad = np.flatnonzero(~found)
    if bad.size:
        sx, sy, s_bad, flagged = _least_violation(_take(prob, bad))
        dx[bad], dy[bad] = sx, sy
        slack[bad] = np.where(flagged, s_bad, 0.0)
        infeasible[bad] = flagged
        gap, tol = _gaps(dx, dy, ax, ay, b)
    return dx, dy, infeasible, slack, gap >= -tol  # absent rows: gap -inf, never active


def _project(
    prob: _Problem,
) -> tuple[FloatArray, FloatArray, BoolArray, FloatArray, FloatArray]:
    """Steps 1-3 of the module docstring: the projection ``(r,)`` twice, where one was found
    ``(r,)``, and the rows' gaps and tolerances there ``(M, r)``."""
    cx, cy, ax, ay, b, lox, loy, hix, hiy = prob
    dx, dy = np.clip(cx, lox, hix), np.clip(cy, loy, hiy)  # step 1: the box projection
    found = np.ones(cx.shape[0], bool)
    gap, tol = _gaps(dx, dy, ax, ay, b)
    violated = gap > tol
    todo = np.flatnonzero(violated.any(axis=0))
    if todo.size == 0:
        return dx, dy, found, gap, tol
    # One active row: the segment projection of a row clip(c) violates, if it is feasible.
    sx, sy, one = _one_active(_take(prob, todo), violated[:, todo])
    dx[todo[one]], dy[todo[one]] = sx[one], sy[one]
    todo = todo[~one]
    if todo.size:
        sx, sy, found[todo] = _enumerate(_take(prob, todo), violated[:, todo])
        dx[todo], dy[todo] = sx, sy
    gap, tol = _gaps(dx, dy, ax, ay, b)
    return dx, dy, found, gap, tol


def _tolerance(b: FloatArray, size: FloatArray) -> FloatArray:
    """Each row's feasibility tolerance ``(M, r)`` at points of magnitude ``size`` ``(r,)``."""
    return FEASIBILITY_RTOL * (1.0 + np.where(np.isfinite(b), np.abs(b), 0.0) + size)


def _gaps(
    dx: FloatArray, dy: FloatArray, ax: FloatArray, ay: FloatArray, b: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """``a_i . delta - b_i`` and the tolerances at one point per run, both ``(M, r)``."""
    gap = ax * dx
    gap += ay * dy
    gap -= b
    return gap, _tolerance(b, np.maximum(np.abs(dx), np.abs(dy)))


def _feasible(
    px: FloatArray,
    py: FloatArray,
    ax: FloatArray,
    ay: FloatArray,
    b: FloatArray,
    defines: BoolArray,
) -> BoolArray:
    """Whether candidates ``(P, r)`` meet every row ``(M, r)`` they do not lie on by
    construction (``defines`` ``(P, M)``), ``(P, r)``; each candidate's tolerance scales with
    its own magnitude (a far vertex must not loosen the test of a near one)."""
    scale = FEASIBILITY_RTOL * (1.0 + np.maximum(np.abs(px), np.abs(py)))
    b_tol = FEASIBILITY_RTOL * np.where(np.isfinite(b), np.abs(b), 0.0)
    ok = np.ones(px.shape, bool)
    for i in range(ax.shape[0]):  # a loop over the few rows, not over runs
        gap = px * ax[i]
        gap += py * ay[i]
        gap -= b[i]
        gap -= scale
        meets = gap <= b_tol[i]
        meets |= defines[:, i : i + 1]
        ok &= meets
    return ok


def _first(ok: BoolArray, *values: FloatArray) -> tuple[FloatArray | BoolArray, ...]:
    """Per run, ``values`` at the first candidate where ``ok`` ``(P, r)``, and whether any."""
    found = np.zeros(ok.shape[1], bool)
    picked = [np.zeros(ok.shape[1]) for _ in values]
    for p in range(ok.shape[0] - 1, -1, -1):  # backwards: the first wins
        take = ok[p]
        for out, value in zip(picked, values, strict=True):
            np.copyto(out, value[p], where=take)
        found |= take
    return (*picked, found)


def _nearest(
    valid: BoolArray, px: FloatArray, py: FloatArray, cx: FloatArray, cy: FloatArray
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Per run, the valid candidate ``(P, r)`` nearest to ``c``, and whether there is one."""
    dist = (px - cx) ** 2 + (py - cy) ** 2
    dist[~valid] = np.inf
    least = dist.min(axis=0)
    bx, by, found = _first(valid & (dist == least), px, py)
    return bx, by, found  # type: ignore[return-value]  # _first: a tuple of unions


def _one_active(prob: _Problem, violated: BoolArray) -> tuple[FloatArray, FloatArray, BoolArray]:
    """The optimum where it has exactly one active row besides bounds, and where so.

    For a row ``k`` that ``d0 = clip(c, lo, hi)`` violates (``violated`` ``(M, r)``), the
    projection onto ``P_k = {a_k . d <= b_k} ∩ box`` has row ``k`` active, so it is the segment
    candidate ``s_k``; if ``s_k`` meets every row it lies in ``P ⊆ P_k`` and is therefore the
    projection onto ``P``. Conversely an optimum with one active row has a row that ``d0``
    violates active. This cheap test is made for the runs where ``d0`` violates one row only
    (the usual case); every other run goes on to the enumeration.
    """
    cx, cy, ax, ay, b, lox, loy, hix, hiy = prob
    m, r = ax.shape
    single = violated.sum(axis=0) == 1
    # The violated row where single (elsewhere any row: those runs are masked).
    k = np.minimum((violated * np.arange(m)[:, None]).sum(axis=0), m - 1)
    cols = np.arange(r)
    akx, aky, bk = ax[k, cols], ay[k, cols], b[k, cols]
    sx, sy, ok = _segments(cx, cy, akx, aky, bk, lox, loy, hix, hiy)
    ok &= single
    defines = np.arange(m)[:, None] == k  # (M, r): row k holds with equality by construction
    size = np.maximum(np.abs(sx), np.abs(sy))
    tol = _tolerance(b, size)
    for i in range(m):  # a loop over the few rows, not over runs
        gap = sx * ax[i]
        gap += sy * ay[i]
        gap -= b[i]
        ok &= (gap <= tol[i]) | defines[i]
    return sx, sy, ok


def _segments(
    cx: FloatArray,
    cy: FloatArray,
    ax: FloatArray,
    ay: FloatArray,
    b: FloatArray,
    lox: FloatArray,
    loy: FloatArray,
    hix: FloatArray,
    hiy: FloatArray,
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Step 2 of the module docstring: the projection of ``c`` onto the segment
    ``{a . d = b} ∩ box`` of each row (rows ``(..., r)``, runs last), coordinates twice, and
    where the segment exists."""
    row_ok = np.isfinite(b) & ((ax != 0.0) | (ay != 0.0))  # absent and zero rows: no segment
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # The foot f, the direction t = (-a_y, a_x) (unit), the points f + s t. Coordinate k
        # bounds s to the interval between (lo_k - f_k) / t_k and (hi_k - f_k) / t_k (a line
        # parallel to axis k: +-inf if f_k is inside the box, else an empty or NaN interval).
        excess = ax * cx + ay * cy - np.where(row_ok, b, 0.0)
        fx, fy = cx - excess * ax, cy - excess * ay
        x1, x2 = (lox - fx) / -ay, (hix - fx) / -ay
        y1, y2 = (loy - fy) / ax, (hiy - fy) / ax
        s_lo = np.maximum(np.minimum(x1, x2), np.minimum(y1, y2))
        s_hi = np.minimum(np.maximum(x1, x2), np.maximum(y1, y2))
        s = np.minimum(np.maximum(0.0, s_lo), s_hi)
        seg_x = fx - s * ay
        seg_y = fy + s * ax
        ok = row_ok & np.isfinite(seg_x) & np.isfinite(seg_y)
        reach = np.where(np.isfinite(s_hi), np.abs(s_hi), 0.0)  # never inf in the tolerance
        ok &= s_lo <= s_hi + FEASIBILITY_RTOL * (1.0 + reach + np.abs(fx) + np.abs(fy))
    seg_x = np.where(ok, np.clip(seg_x, lox, hix), 0.0)
    seg_y = np.where(ok, np.clip(seg_y, loy, hiy), 0.0)
    return seg_x, seg_y, ok


def _enumerate(prob: _Problem, violated: BoolArray) -> tuple[FloatArray, FloatArray, BoolArray]:
    """The exact projection by candidate enumeration (steps 2-3 of the module docstring),
    ``(r,)`` twice, and whether a feasible candidate was found ``(r,)``.

    Only candidates with a row that ``clip(c)`` violates (``violated`` ``(M, r)``) among their
    defining rows are formed: an optimum whose active rows ``clip(c)`` all meets would be the
    optimum over those rows alone, which is ``clip(c)`` itself. Runs are grouped by their
    number of violated rows ``V`` (each run's candidates depend on that run alone), and each
    group has ``V`` segments and the pairs with a violated row, instead of all
    ``M + M(M-1)/2``.
    """
    m, r = prob[2].shape
    out_x, out_y, found = np.empty(r), np.empty(r), np.empty(r, bool)
    count = violated.sum(axis=0)
    for v in np.unique(count):
        idx = np.flatnonzero(count == v)
        cx, cy, ax, ay, b, lox, loy, hix, hiy = _take(prob, idx)
        # The violated rows first, each group in its original order.
        order = np.argsort(~violated[:, idx], axis=0, kind="stable")
        ax, ay, b = (np.take_along_axis(x, order, axis=0) for x in (ax, ay, b))
        sub = (cx, cy, ax, ay, b, lox, loy, hix, hiy)
        for part in _chunks(idx.size, (v * m) * m):
            piece = _take(sub, np.arange(part.start, part.stop))
            rest = np.arange(part.stop - part.start)
            if v > 1:  # the projection onto the violated rows alone (v = 1: _one_active's)
                out_x[idx[part]], out_y[idx[part]], found[idx[part]] = out = _within(piece, int(v))
                rest = np.flatnonzero(~out[2])
            if rest.size:
                full = _enumerate_leading(_take(piece, rest), int(v))
                out_x[idx[part][rest]], out_y[idx[part][rest]], found[idx[part][rest]] = full
    return out_x, out_y, found


def _within(prob: _Problem, v: int) -> tuple[FloatArray, FloatArray, BoolArray]:
    """The projection onto the box and the first ``v`` (violated) rows alone, and where it meets
    every row: the answer there (a superset's projection in ``P``), from ``v(v+1)/2`` candidates."""
    cx, cy, ax, ay, b, lox, loy, hix, hiy = prob
    sx, sy, ok = _enumerate_leading((cx, cy, ax[:v], ay[:v], b[:v], lox, loy, hix, hiy), v)
    gap, tol = _gaps(sx, sy, ax, ay, b)
    ok &= (gap <= tol).all(axis=0)
    return sx, sy, ok


def _enumerate_leading(prob: _Problem, v: int) -> tuple[FloatArray, FloatArray, BoolArray]:
    """:func:`_enumerate` where the first ``v`` rows are the violated ones."""
    cx, cy, ax, ay, b, lox, loy, hix, hiy = prob
    m = ax.shape[0]
    first, second = np.triu_indices(m, 1)
    keep = first < v
    first, second = first[keep], second[keep]
    # defines[p, i]: row i holds with equality at candidate p by construction.
    defines = np.zeros((v + first.size, m), bool)
    defines[np.arange(v), np.arange(v)] = True
    defines[v + np.arange(first.size), first] = True
    defines[v + np.arange(first.size), second] = True
    seg_x, seg_y, seg_ok = _segments(cx, cy, ax[:v], ay[:v], b[:v], lox, loy, hix, hiy)
    row_ok = np.isfinite(b) & ((ax != 0.0) | (ay != 0.0))
    bf = np.where(row_ok, b, 0.0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # 3. Vertices of two rows (Cramer's rule); near-parallel rows give far vertices.
        a1x, a1y, b1 = ax[first], ay[first], bf[first]
        a2x, a2y, b2 = ax[second], ay[second], bf[second]
        det = a1x * a2y - a1y * a2x
        vx = (b1 * a2y - b2 * a1y) / det
        vy = (a1x * b2 - a2x * b1) / det
        size = np.abs(vx) + np.abs(vy)
        pad = FEASIBILITY_RTOL * (1.0 + size)
        vert_ok = row_ok[first] & row_ok[second] & (det != 0.0) & np.isfinite(size)
        vert_ok &= (vx >= lox - pad) & (vx <= hix + pad) & (vy >= loy - pad) & (vy <= hiy + pad)
        vx = np.where(vert_ok, np.clip(vx, lox, hix), 0.0)
        vy = np.where(vert_ok, np.clip(vy, loy, hiy), 0.0)
    px = np.concatenate([seg_x, vx])  # (P, r)
    py = np.concatenate([seg_y, vy])
    valid = np.concatenate([seg_ok, vert_ok])
    valid &= _feasible(px, py, ax, ay, b, defines)
    return _nearest(valid, px, py, cx, cy)


def _least_violation(
    prob: _Problem,
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray]:
    """The least-violation answer of runs without a feasible candidate (module docstring).

    Returns the point ``(r,)`` twice, ``s*`` ``(r,)`` and whether ``s*`` exceeds the tolerance
    (a run whose polygon is a single point that rounding missed is not flagged).
    """
    cx, cy, ax, ay, b, lox, loy, hix, hiy = prob
    px, py, s_star = _minimax(ax, ay, b, lox, loy, hix, hiy)  # stage 1 (the box is finite)
    # Stage 2: the point nearest to c among those violating no row by more than s*.
    tol = FEASIBILITY_RTOL * (1.0 + np.abs(s_star))
    relaxed = b + np.maximum(s_star, 0.0) + tol
    dx, dy, found, _, _ = _project((cx, cy, ax, ay, relaxed, lox, loy, hix, hiy))
    dx = np.where(found, dx, np.clip(px, lox, hix))
    dy = np.where(found, dy, np.clip(py, loy, hiy))
    return dx, dy, s_star, s_star > tol


def _minimax(
    ax: FloatArray,
    ay: FloatArray,
    b: FloatArray,
    lox: FloatArray,
    loy: FloatArray,
    hix: FloatArray,
    hiy: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Argmin ``(r,)`` twice and min of ``max_i a_i . d - b_i`` over the finite box (present
    rows), by the vertices of the LP in ``(d, s)``."""
    m, r = ax.shape
    present = np.isfinite(b)
    bf = np.where(present, b, 0.0)
    i2, j2 = np.triu_indices(m, 1)
    xs: list[FloatArray] = []
    ys: list[FloatArray] = []
    oks: list[BoolArray] = []
    for x_edge in (lox, hix):  # the box corners
        for y_edge in (loy, hiy):
            xs.append(x_edge[None])
            ys.append(y_edge[None])
            oks.append(np.ones((1, r), bool))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # Two rows equally violated, on a box edge: (a_i - a_j) . d = b_i - b_j.
        ex, ey, rhs = ax[i2] - ax[j2], ay[i2] - ay[j2], bf[i2] - bf[j2]
        pair_ok = present[i2] & present[j2]
        for beta in (lox, hix):
            xs.append(np.broadcast_to(beta, ex.shape))
            ys.append((rhs - ex * beta) / ey)
            oks.append(pair_ok & (ey != 0))
        for beta in (loy, hiy):
            xs.append((rhs - ey * beta) / ex)
            ys.append(np.broadcast_to(beta, ex.shape))
            oks.append(pair_ok & (ex != 0))
        # Three rows equally violated.
        i3, j3, k3 = (
            np.array(
                [(i, j, k) for i in range(m) for j in range(i + 1, m) for k in range(j + 1, m)],
                dtype=np.intp,
            )
            .reshape(-1, 3)
            .T
        )
        e1x, e1y, r1 = ax[i3] - ax[j3], ay[i3] - ay[j3], bf[i3] - bf[j3]
        e2x, e2y, r2 = ax[i3] - ax[k3], ay[i3] - ay[k3], bf[i3] - bf[k3]
        det = e1x * e2y - e1y * e2x
        xs.append((r1 * e2y - r2 * e1y) / det)
        ys.append((e1x * r2 - e2x * r1) / det)
        oks.append(present[i3] & present[j3] & present[k3] & (det != 0))
        px = np.concatenate(xs)  # (Q, r)
        py = np.concatenate(ys)
        ok = np.concatenate(oks) & np.isfinite(px) & np.isfinite(py)
        pad = FEASIBILITY_RTOL * (1.0 + np.abs(px) + np.abs(py))
        ok &= (px >= lox - pad) & (px <= hix + pad) & (py >= loy - pad) & (py <= hiy + pad)
        px = np.where(ok, np.clip(px, lox, hix), lox)
        py = np.where(ok, np.clip(py, loy, hiy), loy)
    worst = np.full(px.shape, -np.inf)
    for i in range(m):
        if present[i].any():
            piece = px * ax[i] + py * ay[i] - bf[i]
            worst = np.maximum(worst, np.where(present[i], piece, -np.inf))
    worst[~ok] = np.inf
    least = worst.min(axis=0)
    bx, by, _ = _first(worst == least, px, py)
    return bx, by, least  # type: ignore[return-value]  # _first: a tuple of unions


def row_violation(delta: ArrayLike, A: ArrayLike, b: ArrayLike) -> FloatArray:
    """``max(0, (a_i . delta - b_i) / ||a_i||)`` of every run and row, ``(R, M)``: each row's
    violation as the distance from ``delta`` to its half-plane (a zero row: ``max(0, -b_i)``).
    """
    d = as_points("delta", delta, 2, ndim=2)
    a_arr, b_arr = as_rows(A, b, d.shape[0])
    norm = np.hypot(a_arr[..., 0], a_arr[..., 1])
    gap = np.einsum("rmk,rk->rm", a_arr, d) - b_arr
    return np.maximum(gap / np.where(norm == 0.0, 1.0, norm), 0.0)
