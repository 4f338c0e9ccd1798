"""Fisher information of a 2-D position from range measurements (Section II-A).

For range measurements with Gaussian noise of variance ``sigma_j**2`` the Fisher information
matrix (FIM) of the agent position ``p`` is

.. math:: J(p) = \\sum_j \\lambda_j u_j u_j^T, \\qquad u_j = (q_j - p) / \\lVert q_j - p \\rVert,

with range information intensity (RII) ``lambda_j = 1 / sigma_j**2``. Writing ``phi_j`` for the
angle of ``u_j``, ``Lambda = sum_j lambda_j``, ``C = sum_j lambda_j cos 2 phi_j`` and
``S = sum_j lambda_j sin 2 phi_j``, the matrix is ``[[Lambda + C, S], [S, Lambda - C]] / 2`` and

.. math:: \\det J = (\\Lambda^2 - C^2 - S^2) / 4
              = \\sum_{i<j} \\lambda_i \\lambda_j \\sin^2(\\phi_j - \\phi_i),

the right-hand side being eq. (3) of the letter (with equal RIIs ``lambda``). Every function here
is O(S) per position, except :func:`det_fim_pairwise`, the O(S^2) cross-check.

All functions are pure and batched: ``p`` has shape ``(..., 2)``, ``nodes`` ``(S, 2)``, and
``rii`` is a scalar or ``(S,)``.

Arguments (:mod:`locsec.checks`): the public functions check them and raise
:class:`~locsec.errors.ValidationError` (a ``ValueError`` naming the argument) for NaN, infinite,
non-numeric (``None``, strings, booleans) or misshapen input. Coordinates must lie within
``+-1e300`` (``COORD_MAX``), RIIs be ``>= 0`` and sum to at most 1e120 (``RII_SUM_MAX``). The
private ``fim_unchecked``, ``det_fim_unchecked``, ``grad_det_fim_unchecked`` and
``hess_det_fim_unchecked`` skip the checks for trusted inputs inside solver loops.

Scale: ``det J`` depends only on bearings, so every function works on offsets ``(q_j - p) / s``
with ``s`` a power of two at or above the largest coordinate magnitude of the agent and the nodes
(exact scaling: no overflow or underflow of squares, whether coordinates are 1e-150 or 1e155).
Hence ``det J(k p, k q) = det J(p, q)``, the gradient scales as ``1 / k`` and the Hessian as
``1 / k**2``. A node whose offset is below ``COINCIDENT * s`` (``COINCIDENT = 1e-12``, relative)
coincides with the agent: it carries no bearing and contributes nothing (its unit vector is
undefined there); a node any farther counts in full. Near a node the gradient grows like
``1 / distance``; where a derivative's exact value exceeds the float range (only within
~1e-300 of the length scale of a node, or for RIIs near their bound) it saturates at
``+-FLOAT_MAX``. For valid input no function returns NaN, and ``fim``, ``det_fim`` and the
derivatives never return an infinite value; the criteria are ``inf`` where ``J`` is singular.
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.checks import (
    COORD_MAX,
    RII_SUM_MAX,
    as_array,
    as_nodes,
    as_points,
    as_rii,
    check_coordinate,
)
from locsec.core.fisher_scale import (
    COINCIDENT2,
    FLOAT_MAX,
    UNSCALED_MAX,
    UNSCALED_MIN,
    Scale,
    inverse_scale_one,
    length_scale,
    saturate,
    unscale,
)
from locsec.errors import ValidationError

__all__ = [
    "FLOAT_MAX",
    "a_criterion",
    "d_criterion",
    "det_fim",
    "det_fim_bound",
    "det_fim_pairwise",
    "e_criterion",
    "fim",
    "grad_det_fim",
    "grad_det_fim_one",
    "hess_det_fim",
]

FloatArray = NDArray[np.float64]

_F64 = np.dtype(np.float64)


# -- argument checks (public boundary) -------------------------------------------------------
def _checked(
    p: ArrayLike, nodes: ArrayLike, rii: ArrayLike
) -> tuple[FloatArray, FloatArray, float | FloatArray]:
    """Validated ``p (..., 2)``, ``nodes (S, 2)`` and ``rii`` (float or ``(S,)``)."""
    nodes_arr = as_nodes("nodes", nodes)
    p_arr = as_points("p", p)
    lam = as_rii("rii", rii, nodes_arr.shape[0])
    return p_arr, nodes_arr, lam


# -- unchecked kernels (trusted inputs: float arrays of the documented shapes and ranges) -------
def _geometry(
    p: FloatArray, nodes: FloatArray, rii: float | FloatArray, sc: Scale
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Offsets ``q_j - p`` (scaled by ``1 / s`` if ``sc`` says so), squared norms, RIIs.

    Returns ``dx, dy, d2, lam``, each of shape ``(..., S)``; ``lam`` is zero where the node
    coincides with the agent so that such a node drops out of every sum.
    """
    dx = nodes[:, 0] - p[..., 0, None]
    dy = nodes[:, 1] - p[..., 1, None]
    if sc.mult is not None:
        dx *= sc.mult
        dy *= sc.mult
    d2 = dx * dx + dy * dy
    lam = np.broadcast_to(np.asarray(rii, dtype=float), d2.shape)
    on_node = d2 < sc.thr2
    if np.any(on_node):
        lam = np.where(on_node, 0.0, lam)
        d2 = np.where(on_node, 1.0, d2)
    return dx, dy, d2, lam


#: Up to this many nodes, and from ``_LOOP_POSITIONS`` positions on, the sums run node by node
#: over contiguous arrays of positions (no ``(..., S)`` temporaries); otherwise one broadcast over
#: the node axis is faster (fewer NumPy calls).
_LOOP_NODES = 64
_LOOP_POSITIONS = 2048


def _double_angle_sums(
    p: FloatArray, nodes: FloatArray, rii: float | FloatArray, sc: Scale
) -> tuple[FloatArray, FloatArray, FloatArray, tuple[FloatArray, ...]]:
    """``Lambda, C, S`` (see the module docstring) and the per-node terms the gradient reuses."""
    dx, dy, d2, lam = _geometry(p, nodes, rii, sc)
    cos2 = (dx * dx - dy * dy) / d2
    sin2 = 2.0 * dx * dy / d2
    total = _node_sum(lam)
    c_sum = _node_sum(lam * cos2)
    s_sum = _node_sum(lam * sin2)
    return total, c_sum, s_sum, (dx, dy, d2, lam, cos2, sin2)


def _node_sum(terms: FloatArray) -> FloatArray:
    """Sum over the node axis (last) in node order, as the node-by-node path adds them.

    NumPy sums a contiguous axis pairwise from 8 terms on; this path must give the same bits as
    the node loop, whatever the batch size that selects one or the other.
    """
    if terms.shape[-1] < 8:
        return terms.sum(axis=-1)
    # A running sum adds left to right, one term at a time: the loop's bits, in one C loop
    # (a Python loop over the nodes took 1000 steps per sum with 1000 nodes). The last column is
    # copied: a view would keep the whole running sum, (positions, nodes), alive (a map of 4e4
    # points over 3000 nodes held 3 GB of them).
    return np.add.accumulate(terms, axis=-1)[..., -1].copy()


def _looped(p: FloatArray, nodes: FloatArray, rii: float | FloatArray) -> tuple | None:
    """Inputs of the node-by-node path, or None when the broadcast path is the faster one."""
    if nodes.shape[0] > _LOOP_NODES or p.size < 2 * _LOOP_POSITIONS:
        return None
    lam = np.broadcast_to(np.asarray(rii, dtype=float), (nodes.shape[0],))
    return p, nodes.tolist(), lam.tolist()


def _node_terms(
    px: FloatArray, py: FloatArray, sc: Scale, qx: float, qy: float, lam: float
) -> tuple[Any, ...]:
    """One node's ``dx, dy, d2, lam_eff`` over contiguous position arrays (on-node: weight 0)."""
    dx = qx - px
    dy = qy - py
    if sc.mult is not None:
        dx *= sc.mult
        dy *= sc.mult
    d2 = dx * dx
    d2 += dy * dy
    weight = lam * (d2 >= sc.thr2)
    np.maximum(d2, sc.thr2, out=d2)
    return dx, dy, d2, weight


def _sums_looped(p: FloatArray, nodes: list, lam: list) -> tuple[Any, ...]:
    # Flat contiguous copies: at least 1-d, whatever the leading shape (restored by callers).
    px = p[..., 0].reshape(-1).copy()
    py = p[..., 1].reshape(-1).copy()
    q_abs = max((abs(v) for q in nodes for v in q), default=0.0)
    sc = length_scale(np.stack([px, py], axis=-1), np.array([[q_abs, 0.0]]), ())
    total = np.zeros(px.shape)
    c_sum = np.zeros(px.shape)
    s_sum = np.zeros(px.shape)
    # The same arithmetic, term by term and in the same order, as the broadcast path
    # (_double_angle_sums): a position's result must not depend on the batch it is in.
    for (qx, qy), lam_j in zip(nodes, lam, strict=True):
        dx, dy, d2, w = _node_terms(px, py, sc, qx, qy, lam_j)
        total += w
        c_sum += w * ((dx * dx - dy * dy) / d2)
        s_sum += w * (2.0 * dx * dy / d2)
    return px, py, sc, total, c_sum, s_sum


#: Node-axis block for many nodes: keeps the ``(positions, block)`` temporaries in cache.
_NODE_BLOCK = 256


def _node_blocks(nodes: FloatArray, rii: float | FloatArray) -> list[tuple[FloatArray, FloatArray]]:
    lam = np.broadcast_to(np.asarray(rii, dtype=float), (nodes.shape[0],))
    return [
        (nodes[k : k + _NODE_BLOCK], lam[k : k + _NODE_BLOCK])
        for k in range(0, nodes.shape[0], _NODE_BLOCK)
    ]


def _sums(p: FloatArray, nodes: FloatArray, rii: float | FloatArray) -> tuple[Any, ...]:
    """``Lambda, C, S`` by the fastest path: node by node, one broadcast, or node blocks."""
    looped = _looped(p, nodes, rii)
    if looped is not None:
        lead = looped[0].shape[:-1]
        return tuple(a.reshape(lead) for a in _sums_looped(*looped)[3:])
    sc = length_scale(p, nodes)
    if nodes.shape[0] <= _NODE_BLOCK:
        return _double_angle_sums(p, nodes, rii, sc)[:3]
    parts = [_double_angle_sums(p, q, lam, sc)[:3] for q, lam in _node_blocks(nodes, rii)]
    return tuple(sum(part[i] for part in parts) for i in range(3))


def fim_unchecked(p: FloatArray, nodes: FloatArray, rii: float | FloatArray) -> FloatArray:
    """:func:`fim` on trusted inputs."""
    total, c_sum, s_sum = _sums(p, nodes, rii)
    out = np.empty((*total.shape, 2, 2))
    out[..., 0, 0] = 0.5 * (total + c_sum)
    out[..., 1, 1] = 0.5 * (total - c_sum)
    out[..., 0, 1] = out[..., 1, 0] = 0.5 * s_sum
    return out


#: ``det J`` below this fraction of its bound ``Lambda^2 / 4`` has lost digits to cancellation
#: in ``(Lambda^2 - C^2 - S^2) / 4`` (relative error about ``1e-16`` over the fraction): such
#: positions (J nearly singular: nearly collinear bearings, one node far more informative than
#: the others, an agent far from every node) are computed again in J's principal frame.
_CANCEL = 1e-8


def _cancelled(total: FloatArray, c_sum: FloatArray, s_sum: FloatArray) -> NDArray[np.bool_]:
    """Positions whose double-angle ``det J`` is below ``_CANCEL`` of its bound."""
    bound = total * total
    return (bound - (c_sum * c_sum + s_sum * s_sum) < _CANCEL * bound) & (bound > 0)


#: Position-node terms per block of :func:`_principal` (about ten ``(block, S)`` temporaries of
#: 8 MiB each): a map whose points lie near nodes of a large network (3000 nodes: most of its
#: 4e4 points) took 3.2 GB at once. Each position's sums are its own, so blocks give the same bits.
PRINCIPAL_BLOCK_ENTRIES = 2**20


def _principal(
    p: FloatArray, nodes: FloatArray, rii: float | FloatArray, gradient: bool
) -> tuple[FloatArray, FloatArray | None]:
    """:func:`_principal_block` over blocks of positions of at most
    :data:`PRINCIPAL_BLOCK_ENTRIES` position-node terms each."""
    rows = max(1, PRINCIPAL_BLOCK_ENTRIES // max(1, nodes.shape[0]))
    if p.shape[0] <= rows:
        return _principal_block(p, nodes, rii, gradient)
    parts = [
        _principal_block(p[k : k + rows], nodes, rii, gradient) for k in range(0, p.shape[0], rows)
    ]
    det = np.concatenate([part[0] for part in parts])
    if not gradient:
        return det, None
    return det, np.concatenate([part[1] for part in parts if part[1] is not None])


def _principal_block(
    p: FloatArray, nodes: FloatArray, rii: float | FloatArray, gradient: bool
) -> tuple[FloatArray, FloatArray | None]:
    """``det J`` (and its gradient) at positions ``(K, 2)`` in the frame of J's eigenvectors.

    With ``a_j, b_j`` the components of ``u_j`` along the major and minor axes (angle
    ``theta = atan2(S, C) / 2``), ``det J = (sum lam a^2)(sum lam b^2) - (sum lam a b)^2``:
    the small eigenvalue is a sum of non-negative terms, not a difference of large ones. With
    ``grad a_j = -(e - a_j u_j) / d_j`` (``e`` the major axis; ``b`` likewise, ``f`` the minor),
    the gradient is ``J_bb grad J_aa + J_aa grad J_bb - 2 J_ab grad J_ab``.
    """
    sc = length_scale(p, nodes)
    dx, dy, d2, lam = _geometry(p, nodes, rii, sc)
    d = np.sqrt(d2)
    ux, uy = dx / d, dy / d
    theta = 0.5 * np.arctan2(
        np.sum(lam * 2.0 * ux * uy, axis=-1), np.sum(lam * (ux * ux - uy * uy), axis=-1)
    )
    cos, sin = np.cos(theta)[..., None], np.sin(theta)[..., None]
    # (u is the unit vector from the agent to the node; the FIM is even in it)
    a = ux * cos + uy * sin
    b = uy * cos - ux * sin
    j_aa, j_bb, j_ab = (np.sum(lam * x, axis=-1) for x in (a * a, b * b, a * b))
    det = np.maximum(j_aa * j_bb - j_ab * j_ab, 0.0)
    if not gradient:
        return det, None
    # d u / d p = -(I - u u^T) / d: grad a = -(e - a u) / d, grad b = -(f - b u) / d.
    grad_a = -np.stack([cos - a * ux, sin - a * uy], axis=-1) / d[..., None]
    grad_b = -np.stack([-sin - b * ux, cos - b * uy], axis=-1) / d[..., None]
    lam3 = lam[..., None]
    g_aa = np.sum(2.0 * lam3 * a[..., None] * grad_a, axis=-2)
    g_bb = np.sum(2.0 * lam3 * b[..., None] * grad_b, axis=-2)
    g_ab = np.sum(lam3 * (b[..., None] * grad_a + a[..., None] * grad_b), axis=-2)
    grad = j_bb[..., None] * g_aa + j_aa[..., None] * g_bb - 2.0 * j_ab[..., None] * g_ab
    return det, unscale(grad, sc.mult, 1)  # (sc.mult is (K, 1): it broadcasts over x, y)


def det_fim_unchecked(p: FloatArray, nodes: FloatArray, rii: float | FloatArray) -> FloatArray:
    """:func:`det_fim` on trusted inputs (the solvers' objective calls it in their loops)."""
    total, c_sum, s_sum = _sums(p, nodes, rii)
    bound = 0.25 * total * total
    det = np.clip(bound - 0.25 * (c_sum * c_sum + s_sum * s_sum), 0.0, bound)
    bad = _cancelled(total, c_sum, s_sum)
    if np.any(bad):
        det = np.array(det, copy=True)
        det[bad] = np.minimum(_principal(p[bad], nodes, rii, False)[0], bound[bad])
    return det


def det_grad_fim_unchecked(
    p: FloatArray, nodes: FloatArray, rii: float | FloatArray
) -> tuple[FloatArray, FloatArray]:
    """:func:`det_fim_unchecked` and :func:`grad_det_fim_unchecked` together, with the same bits:
    on the broadcast path (the solvers' small batches) the double-angle sums and the per-node
    terms are computed once for both (an objective and its gradient at each trial point)."""
    if p.size == 2 or nodes.shape[0] > _NODE_BLOCK or _looped(p, nodes, rii) is not None:
        return det_fim_unchecked(p, nodes, rii), grad_det_fim_unchecked(p, nodes, rii)
    sc = length_scale(p, nodes)
    total, c_sum, s_sum, (dx, dy, d2, lam, cos2, sin2) = _double_angle_sums(p, nodes, rii, sc)
    bound = 0.25 * total * total
    det = np.clip(bound - 0.25 * (c_sum * c_sum + s_sum * s_sum), 0.0, bound)
    coef = lam * (c_sum[..., None] * sin2 - s_sum[..., None] * cos2) / d2
    grad = np.zeros((*c_sum.shape, 2))
    grad[..., 0] += _node_sum(coef * dy)
    grad[..., 1] -= _node_sum(coef * dx)
    grad = unscale(grad, sc.mult, 1)
    bad = _cancelled(total, c_sum, s_sum)
    if np.any(bad):
        det = np.array(det, copy=True)
        principal_det, principal_grad = _principal(p[bad], nodes, rii, True)
        det[bad] = np.minimum(principal_det, bound[bad])
        grad[bad] = principal_grad
    return det, grad


def grad_det_fim_unchecked(p: FloatArray, nodes: FloatArray, rii: float | FloatArray) -> FloatArray:
    """:func:`grad_det_fim` on trusted inputs."""
    if p.size == 2 and nodes.shape[0] <= _LOOP_NODES:
        x, y = p.ravel().tolist()
        return np.array(grad_det_fim_one_unchecked(x, y, nodes, rii)).reshape(p.shape)
    looped = _looped(p, nodes, rii)
    if looped is not None:
        px, py, sc, total, c_sum, s_sum = _sums_looped(*looped)
        gx = np.zeros(px.shape)
        gy = np.zeros(px.shape)
        for (qx, qy), lam_j in zip(looped[1], looped[2], strict=True):
            dx, dy, d2, w = _node_terms(px, py, sc, qx, qy, lam_j)
            cos2 = (dx * dx - dy * dy) / d2
            sin2 = 2.0 * dx * dy / d2
            coef = w * (c_sum * sin2 - s_sum * cos2) / d2  # as the broadcast path computes it
            gx += coef * dy
            gy -= coef * dx
        out = np.stack([gx, gy], axis=-1)
        mult = None if sc.mult is None else sc.mult[:, None]
        out = unscale(out, mult, 1)
        bad = _cancelled(total, c_sum, s_sum)
        if np.any(bad):
            out[bad] = _principal(np.stack([px, py], axis=-1)[bad], nodes, rii, True)[1]
        return out.reshape(*looped[0].shape[:-1], 2)
    total, c_sum, s_sum = _sums(p, nodes, rii)
    sc = length_scale(p, nodes)
    out = np.zeros((*c_sum.shape, 2))
    for block, lam_block in _node_blocks(nodes, rii):
        dx, dy, d2, lam = _geometry(p, block, lam_block, sc)
        cos2 = (dx * dx - dy * dy) / d2
        sin2 = 2.0 * dx * dy / d2
        coef = lam * (c_sum[..., None] * sin2 - s_sum[..., None] * cos2) / d2
        out[..., 0] += _node_sum(coef * dy)
        out[..., 1] -= _node_sum(coef * dx)
    out = unscale(out, sc.mult, 1)
    bad = _cancelled(total, c_sum, s_sum)
    if np.any(bad):
        out[bad] = _principal(p[bad], nodes, rii, True)[1]
    return out


def _grad_one(
    px: float, py: float, flat: list[float], lams: list[float], inv_s: float
) -> tuple[float, float]:
    """The gradient for one position in plain floats (trusted inputs; ``flat``: x0, y0, x1, ...)."""
    if UNSCALED_MIN <= inv_s <= UNSCALED_MAX:
        # Power-of-two scaling commutes with rounding: skipping it here (a factor of 1.0 is
        # exact) gives the same bits as the array path's scaled arithmetic; no intermediate can
        # overflow in this range.
        mult, thr2 = 1.0, COINCIDENT2 / (inv_s * inv_s)
    else:
        mult, thr2 = inv_s, COINCIDENT2
    terms = []
    total = c_sum = s_sum = 0.0
    it = iter(flat)
    for qx, qy, lam in zip(it, it, lams, strict=False):
        dx, dy = (qx - px) * mult, (qy - py) * mult
        d2 = dx * dx + dy * dy
        if d2 < thr2:
            continue
        cos2, sin2 = (dx * dx - dy * dy) / d2, 2.0 * dx * dy / d2
        total += lam
        c_sum += lam * cos2
        s_sum += lam * sin2
        terms.append((dx, dy, d2, cos2, sin2, lam))
    if total > 0.0 and total * total - (c_sum * c_sum + s_sum * s_sum) < _CANCEL * total * total:
        grad = cast(
            FloatArray,
            _principal(np.array([[px, py]]), np.array(flat).reshape(-1, 2), np.array(lams), True)[
                1
            ],
        )
        return float(grad[0, 0]), float(grad[0, 1])
    gx = gy = 0.0
    for dx, dy, d2, cos2, sin2, lam in terms:
        coef = lam * (c_sum * sin2 - s_sum * cos2) / d2
        gx += coef * dy
        gy -= coef * dx
    gx *= mult
    gy *= mult
    if -FLOAT_MAX <= gx <= FLOAT_MAX and -FLOAT_MAX <= gy <= FLOAT_MAX:
        return gx, gy
    return saturate(gx), saturate(gy)


def grad_det_fim_one_unchecked(
    px: float, py: float, nodes: FloatArray, rii: float | FloatArray
) -> tuple[float, float]:
    """:func:`_grad_one` from a trusted ``(S, 2)`` float array and RII (float or ``(S,)``)."""
    lams = [rii] * nodes.shape[0] if isinstance(rii, float) else np.asarray(rii, float).tolist()
    flat = nodes.ravel().tolist()
    return _grad_one(px, py, flat, lams, inverse_scale_one(px, py, _flat_abs_max(flat)))


def _flat_abs_max(flat: list[float]) -> float:
    """Largest magnitude in a list of floats (0 for an empty list; NaN-blind, see callers)."""
    return max(max(flat), -min(flat)) if flat else 0.0


def grad_det_fim_one_named(
    px: float, py: float, nodes: ArrayLike, rii: ArrayLike, names: tuple[str, str, str, str]
) -> tuple[float, float]:
    """Validate one position, nodes and RIIs with float screens, then :func:`_grad_one`.

    The screens (a sum, a max and a min over the flat lists) cost a few hundred nanoseconds; only
    when one fails do the array validators run, to name the offending argument and entry.
    """
    x_name, y_name, nodes_name, rii_name = names
    if not (-COORD_MAX <= px <= COORD_MAX and -COORD_MAX <= py <= COORD_MAX):  # NaN: False
        check_coordinate(x_name, px)
        check_coordinate(y_name, py)
    arr = nodes if type(nodes) is np.ndarray and nodes.dtype is _F64 else None
    if arr is None or arr.ndim != 2 or arr.shape[1] != 2:
        arr = as_nodes(nodes_name, nodes)
    flat = arr.ravel().tolist()
    q_abs = max(max(flat), -min(flat)) if flat else 0.0  # NaN-blind, hence the sum:
    if not (q_abs <= COORD_MAX and math.isfinite(sum(flat))):  # a NaN or inf makes it so
        as_nodes(nodes_name, arr)  # raises, naming the entry
    n = arr.shape[0]
    if isinstance(rii, float):
        lam = float(rii)
        if not (0.0 <= lam and lam * n <= RII_SUM_MAX):
            as_rii(rii_name, rii, n)  # raises
        lams = [lam] * n
    elif type(rii) is np.ndarray and rii.dtype is _F64 and rii.shape == (n,):
        lams = rii.tolist()
        if lams and not (sum(lams) <= RII_SUM_MAX and min(lams) >= 0.0):  # NaN: False
            as_rii(rii_name, rii, n)  # raises, naming the entry
    else:
        lam_arr = as_rii(rii_name, rii, n)
        lams = [lam_arr] * n if isinstance(lam_arr, float) else lam_arr.tolist()
    return _grad_one(px, py, flat, lams, inverse_scale_one(px, py, q_abs))


def hess_det_fim_unchecked(p: FloatArray, nodes: FloatArray, rii: float | FloatArray) -> FloatArray:
    """:func:`hess_det_fim` on trusted inputs."""
    sc = length_scale(p, nodes)
    _, c_sum, s_sum, (dx, dy, d2, lam, cos2, sin2) = _double_angle_sums(p, nodes, rii, sc)
    ax, ay = dy / d2, -dx / d2
    grad_c = np.stack([(-2 * lam * sin2 * ax).sum(-1), (-2 * lam * sin2 * ay).sum(-1)], -1)
    grad_s = np.stack([(2 * lam * cos2 * ax).sum(-1), (2 * lam * cos2 * ay).sum(-1)], -1)
    # Per-node weights of a a^T and of grad a in C * grad^2 C + S * grad^2 S.
    w_outer = lam * (-4.0 * c_sum[..., None] * cos2 - 4.0 * s_sum[..., None] * sin2)
    w_grad_a = lam * (-2.0 * c_sum[..., None] * sin2 + 2.0 * s_sum[..., None] * cos2) / d2
    second = np.empty((*c_sum.shape, 2, 2))
    second[..., 0, 0] = (w_outer * ax * ax + w_grad_a * sin2).sum(-1)
    second[..., 1, 1] = (w_outer * ay * ay - w_grad_a * sin2).sum(-1)
    second[..., 0, 1] = second[..., 1, 0] = (w_outer * ax * ay - w_grad_a * cos2).sum(-1)
    outer = (
        grad_c[..., :, None] * grad_c[..., None, :] + grad_s[..., :, None] * grad_s[..., None, :]
    )
    out = -0.5 * (outer + second)
    return unscale(out, None if sc.mult is None else sc.mult[..., None], 2)


# -- public, checked functions -----------------------------------------------------------------
def fim(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike = 1.0) -> FloatArray:
    """Fisher information matrix ``J(p)`` of the position from range measurements.

    Parameters
    ----------
    p : array_like, shape (..., 2)
        Agent positions (finite, ``|x| <= 1e300``).
    nodes : array_like, shape (S, 2)
        Sensing-node positions ``q_j`` (finite, ``|x| <= 1e300``).
    rii : float or array_like, shape (S,)
        Range information intensities ``lambda_j`` (``1 / sigma_j**2`` for Gaussian noise):
        finite, ``>= 0``, summing to at most 1e120.

    Returns
    -------
    ndarray, shape (..., 2, 2)
        ``J(p) = sum_j lambda_j u_j u_j^T`` (Section II-A), symmetric positive semidefinite.

    Raises
    ------
    ValidationError
        A ``ValueError`` naming the argument (and entry) that is not in the ranges above.
    """
    return fim_unchecked(*_checked(p, nodes, rii))


def det_fim(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike = 1.0) -> FloatArray:
    """Determinant of the FIM, ``det J(p)``, in O(S) (the value of eq. (3)).

    Computed as ``(Lambda**2 - C**2 - S**2) / 4`` from the bearings (scale-free) and clipped to
    its exact range ``[0, Lambda**2 / 4]`` so that rounding never reports a negative information.
    Where that difference cancels (``det J`` below ``1e-8`` of its bound: J nearly singular), it
    is computed again in J's principal frame (:func:`_principal`), as is the gradient.

    Parameters
    ----------
    p, nodes, rii
        As in :func:`fim` (checked the same way).

    Returns
    -------
    ndarray, shape (...)
    """
    return det_fim_unchecked(*_checked(p, nodes, rii))


#: Largest node count :func:`det_fim_bound` takes for a scalar RII (its float range's limit).
_MAX_BOUND_NODES = 10**15


def det_fim_bound(rii: ArrayLike, n_nodes: int | None = None) -> float:
    """Upper bound ``(sum_j lambda_j)**2 / 4`` of ``det J`` over all positions.

    ``rii`` is checked as in :func:`fim`; for a scalar ``rii`` the number of nodes is needed.
    """
    if np.ndim(rii) == 0:
        if n_nodes is None:
            raise ValidationError("n_nodes", None, "is needed when rii is a scalar")
        if isinstance(n_nodes, bool) or not isinstance(n_nodes, (int, np.integer)) or n_nodes < 0:
            raise ValidationError("n_nodes", n_nodes, "must be an integer >= 0")
        if n_nodes > _MAX_BOUND_NODES:  # (10**400 nodes overflowed the float conversion)
            raise ValidationError("n_nodes", n_nodes, f"must be at most {_MAX_BOUND_NODES:g}")
        total = float(as_rii("rii", rii, int(n_nodes))) * int(n_nodes)
    else:
        lam = as_array("rii", rii)
        if lam.ndim != 1:
            raise ValidationError("rii", rii, f"must have shape (S,), got {lam.shape}")
        total = float(np.sum(as_rii("rii", lam, lam.shape[0])))
    return 0.25 * total * total


def det_fim_pairwise(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike = 1.0) -> FloatArray:
    """Eq. (3): ``sum_{i<j} lambda_i lambda_j sin^2(phi_j - phi_i)``, in O(S^2).

    Kept as an independent cross-check of :func:`det_fim`; the angles come from ``arctan2``.
    Arguments are checked as in :func:`fim`.
    """
    p_arr, nodes_arr, lam = _checked(p, nodes, rii)
    dx, dy, _, lam = _geometry(p_arr, nodes_arr, lam, length_scale(p_arr, nodes_arr))
    phi = np.arctan2(dy, dx)
    diff = phi[..., None, :] - phi[..., :, None]
    weight = lam[..., None, :] * lam[..., :, None]
    pair_terms = weight * np.sin(diff) ** 2
    # Each unordered pair appears twice in the full (S, S) sum; the diagonal is zero.
    return 0.5 * pair_terms.sum(axis=(-2, -1))


def grad_det_fim(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike = 1.0) -> FloatArray:
    """Gradient of ``det J`` with respect to the agent position, in O(S).

    Eqs. (11)-(12) of the letter are this gradient evaluated at the predicted position
    ``p~_{t-1} + 2 v~_{t-1} + pi_{t-1}``: ``z = grad_det_fim(p_pred)``. With
    ``grad phi_j = (dy_j, -dx_j) / d_j**2`` (``(dx_j, dy_j) = q_j - p``),

    .. math:: \\nabla \\det J = \\sum_j \\lambda_j (C \\sin 2\\phi_j - S \\cos 2\\phi_j)
              \\nabla \\phi_j.

    Computed in the scaled units of the module docstring and multiplied by ``1 / s`` at the end
    (so ``grad_det_fim(k p, k nodes) == grad_det_fim(p, nodes) / k``); a component beyond the
    float range saturates at ``+-FLOAT_MAX``.

    Parameters
    ----------
    p, nodes, rii
        As in :func:`fim` (checked the same way).

    Returns
    -------
    ndarray, shape (..., 2)
    """
    p_arr, nodes_arr, lam = _checked(p, nodes, rii)
    return grad_det_fim_unchecked(p_arr, nodes_arr, lam)


def hess_det_fim(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike = 1.0) -> FloatArray:
    """Hessian of ``det J`` with respect to the agent position, in O(S), shape ``(..., 2, 2)``.

    With ``a_j = grad phi_j = (dy_j, -dx_j) / d_j^2``, ``c_j = cos 2 phi_j``, ``s_j = sin 2 phi_j``:
    ``grad C = -2 sum lambda_j s_j a_j``, ``grad S = 2 sum lambda_j c_j a_j``,
    ``grad a_j = [[s_j, -c_j], [-c_j, -s_j]] / d_j^2``, and

    .. math:: \\nabla^2 \\det J = -\\tfrac12 (\\nabla C \\nabla C^T + C \\nabla^2 C
              + \\nabla S \\nabla S^T + S \\nabla^2 S),

    with ``grad^2 C = -2 sum lambda_j (2 c_j a_j a_j^T + s_j grad a_j)`` and
    ``grad^2 S = 2 sum lambda_j (-2 s_j a_j a_j^T + c_j grad a_j)``. Computed in scaled units
    and multiplied by ``1 / s**2`` at the end (saturating at ``+-FLOAT_MAX``); arguments are
    checked as in :func:`fim`.
    """
    return hess_det_fim_unchecked(*_checked(p, nodes, rii))


def grad_det_fim_one(
    px: float, py: float, nodes: ArrayLike, rii: ArrayLike = 1.0
) -> tuple[float, float]:
    """:func:`grad_det_fim` for one position ``(px, py)``, in plain Python floats.

    A single agent's decision is dominated by NumPy's per-call overhead on 2-vectors; this path
    does the same arithmetic on floats (the tests check it against the array path). Arguments
    are checked as in :func:`fim` (``px`` and ``py`` must be real numbers).
    """
    for name, value in (("px", px), ("py", py)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ValidationError(name, value, "must be a real number")
    return grad_det_fim_one_named(float(px), float(py), nodes, rii, ("px", "py", "nodes", "rii"))


def _eigenvalues(j: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Smallest and largest eigenvalues of symmetric 2x2 matrices, in closed form."""
    half_trace = 0.5 * (j[..., 0, 0] + j[..., 1, 1])
    radius = np.hypot(0.5 * (j[..., 0, 0] - j[..., 1, 1]), j[..., 0, 1])
    return np.maximum(half_trace - radius, 0.0), half_trace + radius


def _inverse_or_inf(numerator: FloatArray, denominator: FloatArray) -> FloatArray:
    """``numerator / denominator`` with ``inf`` where the information is zero."""
    out = np.full(np.shape(denominator), np.inf)
    with np.errstate(over="ignore"):  # a tiny determinant: the bound is beyond the float range
        np.divide(numerator, denominator, out=out, where=denominator > 0.0)
    return out


def a_criterion(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike = 1.0) -> FloatArray:
    """A-criterion ``tr(J^{-1})``: the position-error bound (``inf`` where J is singular)."""
    p, nodes, rii = _checked(p, nodes, rii)
    j = fim_unchecked(p, nodes, rii)
    return _inverse_or_inf(j[..., 0, 0] + j[..., 1, 1], det_fim_unchecked(p, nodes, rii))


def d_criterion(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike = 1.0) -> FloatArray:
    """D-criterion ``det(J^{-1}) = 1 / det J`` (``inf`` where J is singular)."""
    det = det_fim_unchecked(*_checked(p, nodes, rii))
    return _inverse_or_inf(np.ones_like(det), det)


def e_criterion(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike = 1.0) -> FloatArray:
    """E-criterion: the largest eigenvalue of ``J^{-1}`` (``inf`` where J is singular)."""
    smallest, _ = _eigenvalues(fim_unchecked(*_checked(p, nodes, rii)))
    return _inverse_or_inf(np.ones_like(smallest), smallest)
