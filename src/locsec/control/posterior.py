"""The posterior secrecy objective: what the adversary's filter will know, not det J alone.

The letter's objective is the instantaneous ``det J`` at each position; the adversary's filter
accumulates information over the mission (Section II-A names the Bayesian alternatives). This
objective predicts the adversary's Bayesian information along the planned path with the
recursion of Tichavsky, Muravchik and Nehorai (1998) for the dynamics (2),

.. math:: J_{k+1} = (Q + F J_k^{-1} F^T)^{-1} + E\\, M(p_{k+1})\\, E^T,

from the agent's belief of the adversary's current information ``J_t`` (the inverse covariance
of the emulated filter's particles), where ``M(p) = sum_j u_j u_j^T / sigma_j^2`` is the position
information of the range likelihood (1) and ``E = [I; 0]``. It maximises the predicted position
bound ``tr([J^{-1}]_pp)`` (m^2) of the last position the window moves (``target="final"``: at the
mission's end when the window reaches it) or its mean over the window's positions
(``target="mean"``):

.. math:: f(\\delta) = \\sum_i \\lVert\\delta_{t+i}\\rVert^2
          - \\alpha \\sum_k w_k \\operatorname{tr}([J_{t+k}^{-1}]_{pp}).

The gradient is exact (forward-mode through the recursion, ``dJ^{-1} = -J^{-1} dJ J^{-1}``);
the Hessian is the central difference of that gradient. The planned positions are the
certainty-equivalent ones (belief samples enter only through ``J_t``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from locsec.control.objective import WindowObjective, _flat

__all__ = ["PosteriorObjective", "range_information", "range_information_derivative"]

FloatArray = NDArray[np.float64]
#: Distances below this (metres) are floored in the information's derivative (the planners keep
#: ``node_clearance`` from every node; only line-search trial points come closer).
_MIN_DISTANCE = 1e-9
#: Central-difference step of the Hessian (in the deltas, m/s^2).
_HESSIAN_STEP = 1e-5


def range_information(p: FloatArray, nodes: FloatArray, info: FloatArray) -> FloatArray:
    """``M(p) = sum_j info_j u_j u_j^T`` for positions ``(..., 2)``: shape ``(..., 2, 2)``."""
    diff = nodes - p[..., None, :]
    dist = np.maximum(np.linalg.norm(diff, axis=-1, keepdims=True), _MIN_DISTANCE)
    u = diff / dist
    return np.einsum("j,...jc,...jd->...cd", info, u, u)


def range_information_derivative(p: FloatArray, nodes: FloatArray, info: FloatArray) -> FloatArray:
    """``d M / d p_e`` for positions ``(..., 2)``: shape ``(..., 2[e], 2, 2)``.

    With ``u = (q - p) / r``, ``d u / d p = -(I - u u^T) / r``, so
    ``d (u u^T) / d p_e = a_e u^T + u a_e^T`` with ``a_e = -(e_e - u_e u) / r``.
    """
    diff = nodes - p[..., None, :]
    dist = np.maximum(np.linalg.norm(diff, axis=-1), _MIN_DISTANCE)  # (..., S)
    u = diff / dist[..., None]
    eye = np.eye(2)
    # a[..., j, e, c] = -(delta_ec - u_e u_c) / r_j
    a = -(eye - u[..., :, :, None] * u[..., :, None, :]) / dist[..., None, None]
    outer = np.einsum("...jec,...jd->...jecd", a, u)
    outer = outer + np.swapaxes(outer, -1, -2)
    return np.einsum("j,...jecd->...ecd", info, outer)


@dataclass
class PosteriorObjective(WindowObjective):
    """The windowed problem with the posterior secrecy term (see the module docstring).

    Parameters (beyond :class:`~locsec.control.objective.WindowObjective`'s)
    ----------
    info0 : ndarray, shape (R, 4, 4)
        The agent's belief of the adversary's information ``J_t`` after the measurement at t.
    first_position : ndarray, shape (R, 2)
        ``p_{t+1}``, which no delta of this window moves.
    transition, process_noise : ndarray, shape (4, 4)
        ``F`` and ``Q`` of eq. (2).
    meas_info : ndarray, shape (S,)
        ``1 / sigma_j^2``: the information of the range likelihood the adversary uses.
    target_weights : ndarray, shape (K,)
        Weights ``w_k`` of the predicted bounds of ``p_{t+2} .. p_{t+K+1}``.
    """

    info0: FloatArray | None = None
    first_position: FloatArray | None = None
    transition: FloatArray | None = None
    process_noise: FloatArray | None = None
    meas_info: FloatArray | None = None
    target_weights: FloatArray | None = None

    PER_RUN = (*WindowObjective.PER_RUN, "info0", "first_position")

    def predicted_bounds(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """``tr([J_{t+k}^{-1}]_pp)`` of the planned positions ``p_{t+2} .. p_{t+K+1}``, (r, K)."""
        return self._recursion(delta, rows, derivatives=False)[0]

    def secrecy(self, delta: FloatArray, rows: NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
        bounds, dbounds = self._recursion(delta, rows, derivatives=True)
        w = self.target_weights
        value = -self.alpha * bounds @ w
        grad = -self.alpha * np.einsum("k,rkn->rn", w, dbounds)
        return value, grad.reshape(delta.shape)

    def secrecy_hessian(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        r, w = delta.shape[:2]
        n = 2 * w
        h = _HESSIAN_STEP
        steps = np.concatenate([np.eye(n), -np.eye(n)]) * h  # (2n, n)
        trial = delta.reshape(r, 1, n) + steps[None]  # (r, 2n, n)
        rep = np.repeat(rows, 2 * n)
        _, grad = self.secrecy(trial.reshape(r * 2 * n, w, 2), rep)
        grad = grad.reshape(r, 2, n, n)
        hess = (grad[:, 0] - grad[:, 1]) / (2 * h)  # rows: the perturbed variable
        hess = 0.5 * (hess + hess.transpose(0, 2, 1))
        return hess.reshape(r, w, 2, w, 2)

    def _recursion(
        self, delta: FloatArray, rows: NDArray[np.intp], derivatives: bool
    ) -> tuple[FloatArray, FloatArray | None]:
        r, w = delta.shape[:2]
        n = 2 * w
        f, q = self.transition, self.process_noise
        positions = self.plan_positions(delta, rows)  # (r, K, 2)
        gains = _flat(self.gain[rows])  # (r, K, 2, n): d p_k / d delta
        info = self.info0[rows].copy()
        dinfo = np.zeros((r, n, 4, 4)) if derivatives else None

        def add_measurement(j, dj, p, dp):
            m = range_information(p, self.nodes, self.meas_info)
            j[:, :2, :2] += m
            if dj is not None and dp is not None:
                dm = range_information_derivative(p, self.nodes, self.meas_info)  # (r,2,2,2)
                dj[:, :, :2, :2] += np.einsum("ren,recd->rncd", dp, dm)

        def predict(j, dj):
            cov = np.linalg.inv(j)
            pred = f @ cov @ f.T + q
            j_next = np.linalg.inv(pred)
            j_next = 0.5 * (j_next + np.swapaxes(j_next, -1, -2))
            if dj is None:
                return j_next, None
            # d cov = -cov dJ cov; d pred = F d cov F^T; d J' = -J' d pred J'
            dcov = -np.einsum("rab,rnbc,rcd->rnad", cov, dj, cov)
            dpred = np.einsum("ab,rnbc,dc->rnad", f, dcov, f)
            dj_next = -np.einsum("rab,rnbc,rcd->rnad", j_next, dpred, j_next)
            return j_next, dj_next

        info, dinfo = predict(info, dinfo)
        add_measurement(info, None, self.first_position[rows], None)
        bounds = np.empty((r, positions.shape[1]))
        dbounds = np.empty((r, positions.shape[1], n)) if derivatives else None
        for k in range(positions.shape[1]):
            info, dinfo = predict(info, dinfo)
            add_measurement(info, dinfo, positions[:, k], gains[:, k] if derivatives else None)
            cov = np.linalg.inv(info)
            bounds[:, k] = cov[:, 0, 0] + cov[:, 1, 1]
            if derivatives:
                # d tr(E^T J^-1 E) = -tr(E^T J^-1 dJ J^-1 E)
                dcov = -np.einsum("rab,rnbc,rcd->rnad", cov, dinfo, cov)
                dbounds[:, k] = dcov[:, :, 0, 0] + dcov[:, :, 1, 1]
        return bounds, dbounds
