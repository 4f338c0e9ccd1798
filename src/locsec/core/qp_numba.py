"""The compiled (numba) body of :func:`locsec.core.qp.solve_qp`'s exact method, run by run.

Imported only when a batch is large enough for it (:data:`locsec.core.qp.COMPILED_MIN_RUNS`) and
numba is installed (``pip install 'locsec[fast]'``). It is steps 1-3 of :mod:`locsec.core.qp`'s
docstring, written as the NumPy code computes them, expression by expression and candidate by
candidate in the same order (the violated rows first, then the pairs with a violated row), with
NumPy's NaN-propagating ``minimum``/``maximum`` and no fused multiply-adds: the same bits as the
NumPy path (``tests/core/test_qp_compiled.py``). A run without a feasible candidate is returned
as not found; the caller gives it the least-violation answer with the NumPy code.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from locsec.core.qp import FEASIBILITY_RTOL as RTOL


@njit(cache=True, error_model="numpy")
def _min(a: float, b: float) -> float:  # np.minimum: NaN if either is NaN
    if a != a or b != b:
        return math.nan
    return a if a <= b else b


@njit(cache=True, error_model="numpy")
def _max(a: float, b: float) -> float:  # np.maximum
    if a != a or b != b:
        return math.nan
    return a if a >= b else b


@njit(cache=True, error_model="numpy")
def _clip(x: float, lo: float, hi: float) -> float:  # np.clip: minimum(maximum(x, lo), hi)
    return _min(_max(x, lo), hi)


@njit(cache=True, error_model="numpy")
def _abs_finite(b: float) -> float:  # |b| of a present row, 0 of an absent one (+inf)
    return abs(b) if math.isfinite(b) else 0.0


@njit(cache=True, error_model="numpy")
def _row_ok(ax: float, ay: float, b: float) -> bool:
    return math.isfinite(b) and (ax != 0.0 or ay != 0.0)


@njit(cache=True, error_model="numpy")
def _segment(
    cx: float,
    cy: float,
    ax: float,
    ay: float,
    b: float,
    lox: float,
    loy: float,
    hix: float,
    hiy: float,
) -> tuple[float, float, bool]:
    """:func:`locsec.core.qp._segments` of one row and one run."""
    row_ok = _row_ok(ax, ay, b)
    excess = ax * cx + ay * cy - (b if row_ok else 0.0)
    fx = cx - excess * ax
    fy = cy - excess * ay
    x1 = (lox - fx) / -ay
    x2 = (hix - fx) / -ay
    y1 = (loy - fy) / ax
    y2 = (hiy - fy) / ax
    s_lo = _max(_min(x1, x2), _min(y1, y2))
    s_hi = _min(_max(x1, x2), _max(y1, y2))
    s = _min(_max(0.0, s_lo), s_hi)
    seg_x = fx - s * ay
    seg_y = fy + s * ax
    ok = row_ok and math.isfinite(seg_x) and math.isfinite(seg_y)
    reach = abs(s_hi) if math.isfinite(s_hi) else 0.0
    ok = ok and s_lo <= s_hi + RTOL * (1.0 + reach + abs(fx) + abs(fy))
    if not ok:
        return 0.0, 0.0, False
    return _clip(seg_x, lox, hix), _clip(seg_y, loy, hiy), True


@njit(cache=True, error_model="numpy")
def _meets_all(
    px: float, py: float, ax: np.ndarray, ay: np.ndarray, b: np.ndarray, j: int, rows: np.ndarray
) -> bool:
    """``_gaps``' test ``gap <= tol`` of every row ``rows`` at one point of run ``j``."""
    size = _max(abs(px), abs(py))
    for i in rows:
        gap = ax[i, j] * px
        gap += ay[i, j] * py
        gap -= b[i, j]
        if not gap <= RTOL * (1.0 + _abs_finite(b[i, j]) + size):
            return False
    return True


@njit(cache=True, error_model="numpy")
def _enumerate(
    cx: float,
    cy: float,
    ax: np.ndarray,
    ay: np.ndarray,
    b: np.ndarray,
    j: int,
    order: np.ndarray,
    v: int,
    m: int,
    lox: float,
    loy: float,
    hix: float,
    hiy: float,
) -> tuple[float, float, bool]:
    """``_enumerate_leading`` of run ``j`` over the rows ``order[:m]`` (violated first, ``v``)."""
    best = math.inf
    bx, by, found = 0.0, 0.0, False
    n_cand = v + v * (m - 1) - v * (v - 1) // 2
    for p in range(n_cand):
        # candidate p: a segment of row first (p < v), else the vertex of pair (first, second)
        if p < v:
            first, second = p, -1
        else:
            q = p - v
            first = 0
            while q >= m - 1 - first:
                q -= m - 1 - first
                first += 1
            second = first + 1 + q
        i1 = order[first]
        if second < 0:
            px, py, ok = _segment(cx, cy, ax[i1, j], ay[i1, j], b[i1, j], lox, loy, hix, hiy)
        else:
            i2 = order[second]
            a1x, a1y, a2x, a2y = ax[i1, j], ay[i1, j], ax[i2, j], ay[i2, j]
            ok1, ok2 = _row_ok(a1x, a1y, b[i1, j]), _row_ok(a2x, a2y, b[i2, j])
            b1 = b[i1, j] if ok1 else 0.0
            b2 = b[i2, j] if ok2 else 0.0
            det = a1x * a2y - a1y * a2x
            vx = (b1 * a2y - b2 * a1y) / det
            vy = (a1x * b2 - a2x * b1) / det
            size = abs(vx) + abs(vy)
            pad = RTOL * (1.0 + size)
            ok = ok1 and ok2 and det != 0.0 and math.isfinite(size)
            ok = ok and vx >= lox - pad and vx <= hix + pad and vy >= loy - pad and vy <= hiy + pad
            px = _clip(vx, lox, hix) if ok else 0.0
            py = _clip(vy, loy, hiy) if ok else 0.0
        if not ok:
            continue
        # _feasible: every row the candidate does not lie on by construction
        scale = RTOL * (1.0 + _max(abs(px), abs(py)))
        for r in range(m):
            if r == first or r == second:
                continue
            i = order[r]
            gap = px * ax[i, j]
            gap += py * ay[i, j]
            gap -= b[i, j]
            gap -= scale
            if not gap <= RTOL * _abs_finite(b[i, j]):
                ok = False
                break
        if not ok:
            continue
        dist = (px - cx) * (px - cx) + (py - cy) * (py - cy)
        if dist < best or not found:
            best, bx, by, found = dist, px, py, True
    return bx, by, found


@njit(cache=True, nogil=True, error_model="numpy")
def solve_chunk(
    cx: np.ndarray,
    cy: np.ndarray,
    ax: np.ndarray,
    ay: np.ndarray,
    b: np.ndarray,
    lox: np.ndarray,
    loy: np.ndarray,
    hix: np.ndarray,
    hiy: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``locsec.core.qp._project`` of a chunk: ``delta`` ``(r,)`` twice, whether a feasible
    candidate was found ``(r,)`` and the active rows ``(M, r)`` (``gap >= -tol``) there."""
    m, r = ax.shape
    dx, dy = np.empty(r), np.empty(r)
    found = np.ones(r, np.bool_)
    active = np.zeros((m, r), np.bool_)
    order = np.empty(m, np.intp)
    every = np.arange(m)
    for j in range(r):
        x = _clip(cx[j], lox[j], hix[j])  # step 1: the box projection
        y = _clip(cy[j], loy[j], hiy[j])
        size = _max(abs(x), abs(y))
        v = 0
        for i in range(m):  # the violated rows first, each group in its original order
            gap = ax[i, j] * x
            gap += ay[i, j] * y
            gap -= b[i, j]
            if gap > RTOL * (1.0 + _abs_finite(b[i, j]) + size):
                order[v] = i
                v += 1
        if v:
            k = v
            for i in range(m):
                if not _in(order, v, i):
                    order[k] = i
                    k += 1
            done = False
            if v == 1:  # one active row: the violated row's segment, if it meets every row
                i1 = order[0]
                sx, sy, ok = _segment(
                    cx[j], cy[j], ax[i1, j], ay[i1, j], b[i1, j], lox[j], loy[j], hix[j], hiy[j]
                )
                if ok and _meets_all(sx, sy, ax, ay, b, j, order[1:]):
                    x, y, done = sx, sy, True
            else:  # the projection onto the violated rows alone, if it meets every row
                sx, sy, ok = _enumerate(
                    cx[j], cy[j], ax, ay, b, j, order, v, v, lox[j], loy[j], hix[j], hiy[j]
                )
                if ok and _meets_all(sx, sy, ax, ay, b, j, every):
                    x, y, done = sx, sy, True
            if not done:
                x, y, found[j] = _enumerate(
                    cx[j], cy[j], ax, ay, b, j, order, v, m, lox[j], loy[j], hix[j], hiy[j]
                )
        dx[j], dy[j] = x, y
        size = _max(abs(x), abs(y))
        for i in range(m):
            gap = ax[i, j] * x
            gap += ay[i, j] * y
            gap -= b[i, j]
            active[i, j] = gap >= -(RTOL * (1.0 + _abs_finite(b[i, j]) + size))
    return dx, dy, found, active


@njit(cache=True, error_model="numpy")
def _in(order: np.ndarray, v: int, i: int) -> bool:
    for k in range(v):
        if order[k] == i:
            return True
    return False
