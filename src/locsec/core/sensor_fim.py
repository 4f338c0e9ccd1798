"""The Fisher information of a network of sensor models and ``det J`` with its derivatives.

The engine behind :class:`locsec.models.network.Network` for sensor models
(:mod:`locsec.core.sensing`: range with distance-dependent noise, bearing, received power, TDOA
groups): node ``j`` adds ``a_j(d) u u^T + b_j(d) u_perp u_perp^T``, each TDOA group subtracts
``v v^T / W``, all in one O(S) pass per position over the nodes in blocks, with the first and
second derivatives of ``J`` and of ``det J`` by the chain rule. A node within the coincidence
radius of :mod:`locsec.core.fisher_scale` carries no bearing and is left out; values beyond the
float range saturate at ``+-FLOAT_MAX``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from locsec.core.fisher_scale import COINCIDENT, FLOAT_MAX, inverse_scale
from locsec.core.sensing import Coefficients, information_terms

__all__ = ["TdoaGroups", "sensor_fim"]

FloatArray = NDArray[np.float64]

#: Node-position terms per block of the general (sensor-model) kernels: bounds the temporaries.
_BLOCK_TERMS = 1 << 16
#: Nodes summed per block, whatever the number of positions: a position's bits must not depend
#: on the batch it is evaluated in (chunking, per-run networks, the environments).
_NODE_BLOCK = 64


@dataclass(frozen=True)
class TdoaGroups:
    """The TDOA groups: reference index, member indices (reference included), weights."""

    refs: tuple[int, ...]
    members: tuple[NDArray[np.intp], ...]
    weights: tuple[FloatArray, ...]  # w_j = 1 / sigma_j^2 of the members
    totals: tuple[float, ...]  # W = sum of the weights


def sensor_fim(
    p: FloatArray,
    order: int,
    network_nodes: FloatArray,
    coefficients: Coefficients,
    groups: TdoaGroups,
    nodes: FloatArray | None = None,
) -> tuple[Any, ...]:
    """``J``, ``dJ/dp``, ``d2J/dp2``, ``det J``, its gradient and Hessian (up to ``order``).

    ``network_nodes`` ``(S, 2)`` are the network's nodes, ``coefficients`` and ``groups``
    its sensor models' (:class:`~locsec.core.sensing.Coefficients` per node, the TDOA
    groups). ``nodes`` ``(*lead, S, 2)``, if given, are each position's own node positions
    (the sensor models stay the network's): one pass for many runs' node sets
    (:class:`locsec.models.uncertain.RunNetwork`); default ``network_nodes`` for every
    position.

    One pass over the nodes in blocks. With ``t = a + b``, ``e = a - b``, ``c_j = cos 2 phi_j``
    and ``s_j = sin 2 phi_j`` (``phi_j`` the angle of ``u_j``), the independent part of ``J``
    is ``[[T + C, S], [S, T - C]] / 2`` with ``T = sum t_j``, ``C = sum e_j c_j``,
    ``S = sum e_j s_j``; with ``grad d = -u``, ``grad phi = g = u_perp / d`` (``u_perp =
    (u_y, -u_x)``), ``grad g = [[s, -c], [-c, -s]] / d^2`` and ``grad^2 d = d g g^T``, the
    sums' first and second derivatives follow by the chain rule. Each TDOA group subtracts
    ``v v^T / W`` (``v = sum w_j u_j``, ``grad u = -(I - u u^T) / d``), and ``det J =
    J_xx J_yy - J_xy^2`` with its derivatives from those of the entries. Returns None for
    what ``order`` does not ask for (``J`` always; ``det J`` always).
    """
    n_nodes = int(network_nodes.shape[-2])
    lead = p.shape[:-1]
    pf = p.reshape(-1, 2)
    n_pos = pf.shape[0]
    if nodes is not None:
        nodes = np.broadcast_to(nodes, (*lead, n_nodes, 2)).reshape(n_pos, -1, 2)
    per = max(1, _BLOCK_TERMS // max(1, min(n_nodes, _NODE_BLOCK)))
    if n_pos > per:  # positions in chunks (each position's sums are its own: same bits)
        parts = [
            sensor_fim(
                pf[k : k + per],
                order,
                network_nodes,
                coefficients,
                groups,
                None if nodes is None else nodes[k : k + per],
            )
            for k in range(0, n_pos, per)
        ]
        return tuple(
            None if part[0] is None else np.concatenate(part).reshape(*lead, *part[0].shape[1:])
            for part in zip(*parts, strict=True)
        )
    if nodes is None:
        nodes = network_nodes
    thr = COINCIDENT / inverse_scale(
        pf, nodes
    )  # per position (its own nodes): coincident ones dropped
    thr2 = (thr * thr)[:, None]
    coef = coefficients
    n_groups = len(groups.refs)
    # Sums: T, C, S and their gradients (P, 2) and Hessians (P, 2, 2).
    tsum = np.zeros(n_pos)
    csum = np.zeros(n_pos)
    ssum = np.zeros(n_pos)
    if order >= 1:
        g_t, g_c, g_s = (np.zeros((n_pos, 2)) for _ in range(3))
    if order >= 2:
        h_t, h_c, h_s = (np.zeros((n_pos, 2, 2)) for _ in range(3))
    v = np.zeros((n_groups, n_pos, 2))
    # (Any: None where ``order`` does not ask for them, used only where it does)
    dv: Any = np.zeros((n_groups, n_pos, 2, 2)) if order >= 1 else None  # [c, e]
    d2v: Any = np.zeros((n_groups, n_pos, 2, 2, 2)) if order >= 2 else None  # [c, e, f]
    group_w = np.zeros((n_groups, n_nodes))
    for k, (idx, w) in enumerate(zip(groups.members, groups.weights, strict=True)):
        group_w[k, idx] = w
    block = _NODE_BLOCK
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for lo in range(0, n_nodes, block):
            sl = slice(lo, lo + block)
            q = nodes[..., sl, :]  # (B, 2), or (P, B, 2) with each position's own
            dx = q[..., 0] - pf[:, 0, None]
            dy = q[..., 1] - pf[:, 1, None]
            d2 = dx * dx + dy * dy
            far = d2 >= thr2
            d2 = np.where(far, d2, 1.0)
            d = np.sqrt(d2)
            ux, uy = dx / d, dy / d
            ux = np.where(far, ux, 0.0)
            uy = np.where(far, uy, 0.0)
            c2 = ux * ux - uy * uy
            s2 = 2.0 * ux * uy
            blk = Coefficients(*(np.asarray(x)[sl] for x in coef))
            terms = information_terms(d, blk, order)
            a = np.where(far, terms.a, 0.0)
            b = np.where(far, terms.b, 0.0)
            t, e = a + b, a - b
            tsum += t.sum(-1)
            csum += (e * c2).sum(-1)
            ssum += (e * s2).sum(-1)
            wk = group_w[:, sl]  # (G, B)
            if n_groups:
                fw = far[None] * wk[:, None, :]  # (G, P, B)
                v[..., 0] += (fw * ux).sum(-1)
                v[..., 1] += (fw * uy).sum(-1)
            if order < 1:
                continue
            dt = np.where(far, terms.da + terms.db, 0.0)
            de = np.where(far, terms.da - terms.db, 0.0)
            inv_d = np.where(far, 1.0 / d, 0.0)
            gx, gy = uy * inv_d, -ux * inv_d  # grad phi
            # grad T = -sum t' u, grad C = sum(-e' c u - 2 e s g),
            # grad S = sum(-e' s u + 2 e c g)
            g_t[:, 0] -= (dt * ux).sum(-1)
            g_t[:, 1] -= (dt * uy).sum(-1)
            g_c[:, 0] -= (de * c2 * ux + 2.0 * e * s2 * gx).sum(-1)
            g_c[:, 1] -= (de * c2 * uy + 2.0 * e * s2 * gy).sum(-1)
            g_s[:, 0] += (-de * s2 * ux + 2.0 * e * c2 * gx).sum(-1)
            g_s[:, 1] += (-de * s2 * uy + 2.0 * e * c2 * gy).sum(-1)
            if n_groups:
                # dv_c/dp_e = -sum w (delta_ce - u_c u_e) / d
                fwd = fw * inv_d[None]
                dv[..., 0, 0] -= (fwd * (1.0 - ux * ux)).sum(-1)
                dv[..., 1, 1] -= (fwd * (1.0 - uy * uy)).sum(-1)
                cross = (fwd * (ux * uy)).sum(-1)
                dv[..., 0, 1] += cross
                dv[..., 1, 0] += cross
            if order < 2:
                continue
            d2t = np.where(far, terms.d2a + terms.d2b, 0.0)
            d2e = np.where(far, terms.d2a - terms.d2b, 0.0)
            kxx, kxy, kyy = s2 * inv_d * inv_d, -c2 * inv_d * inv_d, -s2 * inv_d * inv_d

            geo = (ux, uy, gx, gy, kxx, kxy, kyy)
            for h, sums in (
                (h_t, _outer_sum(geo, d2t, dt * d, 0.0, 0.0)),
                (
                    h_c,
                    _outer_sum(
                        geo, d2e * c2, de * c2 * d - 4.0 * e * c2, 2.0 * de * s2, -2.0 * e * s2
                    ),
                ),
                (
                    h_s,
                    _outer_sum(
                        geo, d2e * s2, de * s2 * d - 4.0 * e * s2, -2.0 * de * c2, 2.0 * e * c2
                    ),
                ),
            ):
                h[:, 0, 0] += sums[0]
                h[:, 0, 1] += sums[1]
                h[:, 1, 0] += sums[1]
                h[:, 1, 1] += sums[2]
            if n_groups:
                # d2v_c / dp_e dp_f
                #   = -sum w (d_cf u_e + d_ef u_c + d_ce u_f - 3 u_c u_e u_f) / d^2
                fwd2 = fw * (inv_d * inv_d)[None]
                u = (ux, uy)
                for c in range(2):
                    for e_ in range(2):
                        for f in range(2):
                            expr = -3.0 * u[c] * u[e_] * u[f]
                            if c == f:
                                expr = expr + u[e_]
                            if e_ == f:
                                expr = expr + u[c]
                            if c == e_:
                                expr = expr + u[f]
                            d2v[..., c, e_, f] -= (fwd2 * expr).sum(-1)
        jxx = 0.5 * (tsum + csum)
        jyy = 0.5 * (tsum - csum)
        jxy = 0.5 * ssum
        if order >= 1:
            djxx = 0.5 * (g_t + g_c)  # (P, 2[e])
            djyy = 0.5 * (g_t - g_c)
            djxy = 0.5 * g_s
        if order >= 2:
            d2jxx = 0.5 * (h_t + h_c)  # (P, 2[e], 2[f])
            d2jyy = 0.5 * (h_t - h_c)
            d2jxy = 0.5 * h_s
        for k, total in enumerate(groups.totals):
            vk = v[k]
            jxx = jxx - vk[:, 0] * vk[:, 0] / total
            jyy = jyy - vk[:, 1] * vk[:, 1] / total
            jxy = jxy - vk[:, 0] * vk[:, 1] / total
            if order >= 1:
                dvk = dv[k]  # [P, c, e]
                djxx = djxx - 2.0 * dvk[:, 0, :] * vk[:, 0, None] / total
                djyy = djyy - 2.0 * dvk[:, 1, :] * vk[:, 1, None] / total
                djxy = (
                    djxy - (dvk[:, 0, :] * vk[:, 1, None] + vk[:, 0, None] * dvk[:, 1, :]) / total
                )
            if order >= 2:
                d2vk = d2v[k]  # [P, c, e, f]

                d2jxx = d2jxx - _second(vk, dvk, d2vk, 0, 0) / total
                d2jyy = d2jyy - _second(vk, dvk, d2vk, 1, 1) / total
                d2jxy = d2jxy - _second(vk, dvk, d2vk, 0, 1) / total
        fim = np.empty((n_pos, 2, 2))
        fim[:, 0, 0], fim[:, 1, 1] = jxx, jyy
        fim[:, 0, 1] = fim[:, 1, 0] = jxy
        det = np.maximum(jxx * jyy - jxy * jxy, 0.0)
        dfim = grad = d2fim = hess = None
        if order >= 1:
            dfim = np.empty((n_pos, 2, 2, 2))  # [e, a, b]
            dfim[:, :, 0, 0], dfim[:, :, 1, 1] = djxx, djyy
            dfim[:, :, 0, 1] = dfim[:, :, 1, 0] = djxy
            grad = djxx * jyy[:, None] + jxx[:, None] * djyy - 2.0 * jxy[:, None] * djxy
        if order >= 2:
            hess = (
                d2jxx * jyy[:, None, None]
                + djxx[:, :, None] * djyy[:, None, :]
                + djyy[:, :, None] * djxx[:, None, :]
                + jxx[:, None, None] * d2jyy
                - 2.0 * (djxy[:, :, None] * djxy[:, None, :] + jxy[:, None, None] * d2jxy)
            )
            hess = 0.5 * (hess + np.swapaxes(hess, -1, -2))
    out = [
        _finite(fim).reshape(*lead, 2, 2),
        None if dfim is None else _finite(dfim).reshape(*lead, 2, 2, 2),
        d2fim,
        _finite(det, nan=FLOAT_MAX).reshape(lead),
        None if grad is None else _finite(grad).reshape(*lead, 2),
        None if hess is None else _finite(hess).reshape(*lead, 2, 2),
    ]
    return tuple(out)


def _outer_sum(
    geo: tuple[FloatArray, ...], w_uu: Any, w_gg: Any, w_ug: Any, w_k: Any
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Node sums of ``w_uu u u^T + w_gg g g^T + w_ug (u g^T + g u^T) + w_k K``: xx, xy, yy."""
    ux, uy, gx, gy, kxx, kxy, kyy = geo
    xx = w_uu * ux * ux + w_gg * gx * gx + 2.0 * w_ug * ux * gx + w_k * kxx
    yy = w_uu * uy * uy + w_gg * gy * gy + 2.0 * w_ug * uy * gy + w_k * kyy
    xy = w_uu * ux * uy + w_gg * gx * gy + w_ug * (ux * gy + gx * uy) + w_k * kxy
    return xx.sum(-1), xy.sum(-1), yy.sum(-1)


def _second(v: FloatArray, dv: FloatArray, d2v: FloatArray, a: int, b: int) -> FloatArray:
    """``d2 (v_a v_b) / dp_e dp_f``, ``(P, 2, 2)``, from ``v``, ``dv[c, e]``, ``d2v[c, e, f]``."""
    return (
        d2v[:, a] * v[:, b, None, None]
        + dv[:, a, :, None] * dv[:, b, None, :]
        + dv[:, a, None, :] * dv[:, b, :, None]
        + v[:, a, None, None] * d2v[:, b]
    )


def _finite(x: FloatArray, nan: float = 0.0) -> FloatArray:
    """Values beyond the float range saturated at ``+-FLOAT_MAX`` (``nan``: where inf - inf)."""
    if np.isfinite(x).all():
        return x
    return np.nan_to_num(x, nan=nan, posinf=FLOAT_MAX, neginf=-FLOAT_MAX)
