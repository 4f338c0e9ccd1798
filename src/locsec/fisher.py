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
``rii`` is a scalar or ``(S,)``. A node that coincides with the agent (closer than
:data:`COINCIDENT`, 1e-12 m) carries no bearing and contributes nothing (its unit vector is
undefined there); a node any farther counts in full. The gradient near a node grows like
``1 / distance`` but stays finite, so no function here returns NaN or an infinite value.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "COINCIDENT",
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

#: Distance (m) under which a node counts as coinciding with the agent and is left out.
COINCIDENT = 1e-12


def _geometry(
    p: ArrayLike, nodes: ArrayLike, rii: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Offsets ``q_j - p`` split in x and y, squared distances and broadcast RIIs.

    Returns ``dx, dy, d2, lam``, each of shape ``(..., S)``; ``lam`` is zero where the agent sits
    exactly on a node so that such a node drops out of every sum.
    """
    p = np.asarray(p, dtype=float)
    nodes = np.asarray(nodes, dtype=float)
    if p.shape[-1:] != (2,):
        raise ValueError(f"p must have shape (..., 2), got {p.shape}")
    if nodes.ndim != 2 or nodes.shape[1] != 2:
        raise ValueError(f"nodes must have shape (S, 2), got {nodes.shape}")
    dx = nodes[:, 0] - p[..., 0, None]
    dy = nodes[:, 1] - p[..., 1, None]
    d2 = dx * dx + dy * dy
    lam = np.broadcast_to(np.asarray(rii, dtype=float), d2.shape)
    on_node = d2 < COINCIDENT * COINCIDENT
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
    p: ArrayLike, nodes: ArrayLike, rii: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray, tuple[FloatArray, ...]]:
    """``Lambda, C, S`` (see the module docstring) and the per-node terms the gradient reuses."""
    dx, dy, d2, lam = _geometry(p, nodes, rii)
    cos2 = (dx * dx - dy * dy) / d2
    sin2 = 2.0 * dx * dy / d2
    total = lam.sum(axis=-1)
    c_sum = (lam * cos2).sum(axis=-1)
    s_sum = (lam * sin2).sum(axis=-1)
    return total, c_sum, s_sum, (dx, dy, d2, lam, cos2, sin2)


def _looped(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike) -> tuple | None:
    """Inputs of the node-by-node path, or None when the broadcast path is the faster one."""
    p = np.asarray(p, dtype=float)
    nodes = np.asarray(nodes, dtype=float)
    if nodes.ndim != 2 or nodes.shape[1] != 2 or p.shape[-1:] != (2,):
        return None  # let _geometry raise its message
    if nodes.shape[0] > _LOOP_NODES or p.size < 2 * _LOOP_POSITIONS:
        return None
    lam = np.broadcast_to(np.asarray(rii, dtype=float), (nodes.shape[0],))
    return p, nodes.tolist(), lam.tolist()


def _node_terms(
    px: FloatArray, py: FloatArray, qx: float, qy: float, lam: float
) -> tuple[FloatArray, ...]:
    """One node's ``dx, dy, d2, lam_eff`` over contiguous position arrays (on-node: weight 0)."""
    dx = qx - px
    dy = qy - py
    d2 = dx * dx
    d2 += dy * dy
    weight = lam * (d2 >= COINCIDENT * COINCIDENT)
    np.maximum(d2, COINCIDENT * COINCIDENT, out=d2)
    return dx, dy, d2, weight


def _sums_looped(p: FloatArray, nodes: list, lam: list) -> tuple[FloatArray, ...]:
    # Flat contiguous copies: at least 1-d, whatever the leading shape (restored by callers).
    px = p[..., 0].reshape(-1).copy()
    py = p[..., 1].reshape(-1).copy()
    total = np.zeros(px.shape)
    c_sum = np.zeros(px.shape)
    s_sum = np.zeros(px.shape)
    for (qx, qy), lam_j in zip(nodes, lam, strict=True):
        dx, dy, d2, w = _node_terms(px, py, qx, qy, lam_j)
        w /= d2
        total += w * d2
        c_sum += w * (dx * dx - dy * dy)
        s_sum += 2.0 * w * dx * dy
    return px, py, total, c_sum, s_sum


#: Node-axis block for many nodes: keeps the ``(positions, block)`` temporaries in cache.
_NODE_BLOCK = 256


def _node_blocks(nodes: ArrayLike, rii: ArrayLike) -> list[tuple[FloatArray, FloatArray]]:
    nodes = np.asarray(nodes, dtype=float)
    lam = np.broadcast_to(np.asarray(rii, dtype=float), (nodes.shape[0],))
    return [
        (nodes[k : k + _NODE_BLOCK], lam[k : k + _NODE_BLOCK])
        for k in range(0, nodes.shape[0], _NODE_BLOCK)
    ]


def _sums(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike) -> tuple[FloatArray, ...]:
    """``Lambda, C, S`` by the fastest path: node by node, one broadcast, or node blocks."""
    looped = _looped(p, nodes, rii)
    if looped is not None:
        lead = looped[0].shape[:-1]
        return tuple(a.reshape(lead) for a in _sums_looped(*looped)[2:])
    n_nodes = np.shape(nodes)[0] if np.ndim(nodes) == 2 else 0
    if n_nodes <= _NODE_BLOCK:
        return _double_angle_sums(p, nodes, rii)[:3]
    parts = [_double_angle_sums(p, q, lam)[:3] for q, lam in _node_blocks(nodes, rii)]
    return tuple(sum(part[i] for part in parts) for i in range(3))


def fim(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike = 1.0) -> FloatArray:
    """Fisher information matrix ``J(p)`` of the position from range measurements.

    Parameters
    ----------
    p : array_like, shape (..., 2)
        Agent positions.
    nodes : array_like, shape (S, 2)
        Sensing-node positions ``q_j``.
    rii : float or array_like, shape (S,)
        Range information intensities ``lambda_j`` (``1 / sigma_j**2`` for Gaussian noise).

    Returns
    -------
    ndarray, shape (..., 2, 2)
        ``J(p) = sum_j lambda_j u_j u_j^T`` (Section II-A), symmetric positive semidefinite.
    """
    total, c_sum, s_sum = _sums(p, nodes, rii)
    out = np.empty((*total.shape, 2, 2))
    out[..., 0, 0] = 0.5 * (total + c_sum)
    out[..., 1, 1] = 0.5 * (total - c_sum)
    out[..., 0, 1] = out[..., 1, 0] = 0.5 * s_sum
    return out


def det_fim(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike = 1.0) -> FloatArray:
    """Determinant of the FIM, ``det J(p)``, in O(S) (the value of eq. (3)).

    Computed as ``(Lambda**2 - C**2 - S**2) / 4`` and clipped to its exact range
    ``[0, Lambda**2 / 4]`` so that rounding never reports a negative information.

    Parameters
    ----------
    p, nodes, rii
        As in :func:`fim`.

    Returns
    -------
    ndarray, shape (...)
    """
    total, c_sum, s_sum = _sums(p, nodes, rii)
    bound = 0.25 * total * total
    return np.clip(bound - 0.25 * (c_sum * c_sum + s_sum * s_sum), 0.0, bound)


def det_fim_bound(rii: ArrayLike, n_nodes: int | None = None) -> float:
    """Upper bound ``(sum_j lambda_j)**2 / 4`` of ``det J`` over all positions."""
    lam = np.asarray(rii, dtype=float)
    if lam.ndim == 0:
        if n_nodes is None:
            raise ValueError("n_nodes is needed when rii is a scalar")
        total = float(lam) * n_nodes
    else:
        total = float(lam.sum())
    return 0.25 * total * total


def det_fim_pairwise(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike = 1.0) -> FloatArray:
    """Eq. (3): ``sum_{i<j} lambda_i lambda_j sin^2(phi_j - phi_i)``, in O(S^2).

    Kept as an independent cross-check of :func:`det_fim`; the angles come from ``arctan2``.
    """
    dx, dy, _, lam = _geometry(p, nodes, rii)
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

    Parameters
    ----------
    p, nodes, rii
        As in :func:`fim`.

    Returns
    -------
    ndarray, shape (..., 2)
    """
    p_arr = np.asarray(p, dtype=float)
    if p_arr.size == 2 and np.shape(nodes)[0] <= _LOOP_NODES:
        x, y = p_arr.ravel().tolist()
        gx, gy = grad_det_fim_one(x, y, np.asarray(nodes, float), rii)
        return np.array([gx, gy]).reshape(p_arr.shape)
    looped = _looped(p_arr, nodes, rii)
    if looped is not None:
        px, py, _, c_sum, s_sum = _sums_looped(*looped)
        gx = np.zeros(px.shape)
        gy = np.zeros(px.shape)
        for (qx, qy), lam_j in zip(looped[1], looped[2], strict=True):
            dx, dy, d2, w = _node_terms(px, py, qx, qy, lam_j)
            w /= d2 * d2  # lam (C sin 2phi - S cos 2phi) / d^2, with cos/sin 2phi = (.)/d^2
            coef = w * (c_sum * (2.0 * dx * dy) - s_sum * (dx * dx - dy * dy))
            gx += coef * dy
            gy -= coef * dx
        return np.stack([gx, gy], axis=-1).reshape(*looped[0].shape[:-1], 2)
    _, c_sum, s_sum = _sums(p_arr, nodes, rii)
    out = np.zeros((*c_sum.shape, 2))
    for block, lam_block in _node_blocks(nodes, rii):
        dx, dy, d2, lam = _geometry(p_arr, block, lam_block)
        cos2 = (dx * dx - dy * dy) / d2
        sin2 = 2.0 * dx * dy / d2
        coef = lam * (c_sum[..., None] * sin2 - s_sum[..., None] * cos2) / d2
        out[..., 0] += (coef * dy).sum(axis=-1)
        out[..., 1] -= (coef * dx).sum(axis=-1)
    return out


def hess_det_fim(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike = 1.0) -> FloatArray:
    """Hessian of ``det J`` with respect to the agent position, in O(S), shape ``(..., 2, 2)``.

    With ``a_j = grad phi_j = (dy_j, -dx_j) / d_j^2``, ``c_j = cos 2 phi_j``, ``s_j = sin 2 phi_j``:
    ``grad C = -2 sum lambda_j s_j a_j``, ``grad S = 2 sum lambda_j c_j a_j``,
    ``grad a_j = [[s_j, -c_j], [-c_j, -s_j]] / d_j^2``, and

    .. math:: \\nabla^2 \\det J = -\\tfrac12 (\\nabla C \\nabla C^T + C \\nabla^2 C
              + \\nabla S \\nabla S^T + S \\nabla^2 S),

    with ``grad^2 C = -2 sum lambda_j (2 c_j a_j a_j^T + s_j grad a_j)`` and
    ``grad^2 S = 2 sum lambda_j (-2 s_j a_j a_j^T + c_j grad a_j)``.
    """
    _, c_sum, s_sum, (dx, dy, d2, lam, cos2, sin2) = _double_angle_sums(p, nodes, rii)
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
    return -0.5 * (outer + second)


def grad_det_fim_one(
    px: float, py: float, nodes: FloatArray, rii: ArrayLike = 1.0
) -> tuple[float, float]:
    """:func:`grad_det_fim` for one position and one RII, in plain Python floats.

    A single agent's decision is dominated by NumPy's per-call overhead on 2-vectors; this path
    does the same arithmetic on floats (the tests check it against the array path).
    """
    if nodes.ndim != 2 or nodes.shape[1] != 2:
        raise ValueError(f"nodes must have shape (S, 2), got {nodes.shape}")
    lams = [float(rii)] * len(nodes) if np.ndim(rii) == 0 else np.asarray(rii, float).tolist()
    terms = []
    c_sum = s_sum = 0.0
    for (qx, qy), lam in zip(nodes.tolist(), lams, strict=True):
        dx, dy = qx - px, qy - py
        d2 = dx * dx + dy * dy
        if d2 < COINCIDENT * COINCIDENT:
            continue
        cos2, sin2 = (dx * dx - dy * dy) / d2, 2.0 * dx * dy / d2
        c_sum += lam * cos2
        s_sum += lam * sin2
        terms.append((dx, dy, d2, cos2, sin2, lam))
    gx = gy = 0.0
    for dx, dy, d2, cos2, sin2, lam in terms:
        coef = lam * (c_sum * sin2 - s_sum * cos2) / d2
        gx += coef * dy
        gy -= coef * dx
    return gx, gy


def _eigenvalues(j: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Smallest and largest eigenvalues of symmetric 2x2 matrices, in closed form."""
    half_trace = 0.5 * (j[..., 0, 0] + j[..., 1, 1])
    radius = np.hypot(0.5 * (j[..., 0, 0] - j[..., 1, 1]), j[..., 0, 1])
    return np.maximum(half_trace - radius, 0.0), half_trace + radius


def _inverse_or_inf(numerator: FloatArray, denominator: FloatArray) -> FloatArray:
    """``numerator / denominator`` with ``inf`` where the information is zero."""
    out = np.full(np.shape(denominator), np.inf)
    np.divide(numerator, denominator, out=out, where=denominator > 0.0)
    return out


def a_criterion(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike = 1.0) -> FloatArray:
    """A-criterion ``tr(J^{-1})``: the position-error bound (``inf`` where J is singular)."""
    j = fim(p, nodes, rii)
    return _inverse_or_inf(j[..., 0, 0] + j[..., 1, 1], det_fim(p, nodes, rii))


def d_criterion(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike = 1.0) -> FloatArray:
    """D-criterion ``det(J^{-1}) = 1 / det J`` (``inf`` where J is singular)."""
    det = det_fim(p, nodes, rii)
    return _inverse_or_inf(np.ones_like(det), det)


def e_criterion(p: ArrayLike, nodes: ArrayLike, rii: ArrayLike = 1.0) -> FloatArray:
    """E-criterion: the largest eigenvalue of ``J^{-1}`` (``inf`` where J is singular)."""
    smallest, _ = _eigenvalues(fim(p, nodes, rii))
    return _inverse_or_inf(np.ones_like(smallest), smallest)
