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

from locsec.control.objective import WindowObjective, _pull
from locsec.information import range_information, range_information_derivative

__all__ = ["PosteriorObjective", "range_information", "range_information_derivative"]

FloatArray = NDArray[np.float64]
#: Central-difference step of the Hessian (in the deltas, m/s^2).
_HESSIAN_STEP = 1e-5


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

    def _information(self, p: FloatArray) -> FloatArray:
        """``M(p)`` of the adversary's likelihood, ``(..., 2, 2)``: for sensor models
        (``network`` set) the network's :meth:`~locsec.network.Network.measurement_fim`."""
        if self.network is not None:
            return self.network.measurement_fim(p)
        return range_information(p, self.nodes, self.meas_info)

    def _information_derivative(self, p: FloatArray) -> FloatArray:
        """``d M / d p_e``, ``(..., 2[e], 2, 2)``."""
        if self.network is not None:
            return self.network.measurement_fim_derivative(p)
        return range_information_derivative(p, self.nodes, self.meas_info)

    def predicted_bounds(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """``tr([J_{t+k}^{-1}]_pp)`` of the planned positions ``p_{t+2} .. p_{t+K+1}``, (r, K)."""
        return self._recursion(delta, rows, derivatives=False)[0]

    def secrecy(self, delta: FloatArray, rows: NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
        bounds, dpositions = self._recursion(delta, rows, derivatives=True)
        value = -self.alpha * bounds @ self.target_weights
        # The bounds' gradient in the planned positions, pulled back to the deltas (chain rule
        # through the linearised prediction p_k = p_k^free + sum_i G_{k,i} delta_i).
        return value, -self.alpha * _pull(self.gain[rows], dpositions)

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
        """The predicted bounds ``(r, K)`` and, with ``derivatives``, the gradient of
        ``sum_k w_k bound_k`` in the planned positions ``(r, K, 2)``.

        The gradient is reverse mode (the adjoint of the recursion), so it costs a few 4x4
        products per step whatever the window's length: with ``C = J^{-1}`` and
        ``J^- = (F C F^T + Q)^{-1}``, an adjoint ``A = d phi / d J^+`` after the measurement
        goes back through the prediction as ``C F^T J^- A J^- F C`` (from ``dJ^{-1} =
        -J^{-1} dJ J^{-1}`` twice); the bound ``tr(E^T J^{-1} E)`` adds ``-J^{-1} E E^T J^{-1}``,
        and the measurement's position information gives ``d phi / d p_e = tr(A_pp dM/dp_e)``.
        """
        f, q = self.transition, self.process_noise
        positions = self.plan_positions(delta, rows)  # (r, K, 2)
        steps = positions.shape[1]

        def predict(j: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
            cov = np.linalg.inv(j)
            j_next = np.linalg.inv(f @ cov @ f.T + q)
            return cov, 0.5 * (j_next + np.swapaxes(j_next, -1, -2))

        _, info = predict(self.info0[rows])
        info[:, :2, :2] += self._information(self.first_position[rows])
        bounds = np.empty((r := positions.shape[0], steps))
        tape = []
        for k in range(steps):
            before, predicted = predict(info)
            info = predicted.copy()
            info[:, :2, :2] += self._information(positions[:, k])
            cov = np.linalg.inv(info)
            bounds[:, k] = cov[:, 0, 0] + cov[:, 1, 1]
            tape.append((before, predicted, cov))
        if not derivatives:
            return bounds, None
        dm = self._information_derivative(positions)  # (r, K, 2, 2, 2)
        dpositions = np.empty((r, steps, 2))
        adjoint = np.zeros((r, 4, 4))
        for k in range(steps - 1, -1, -1):
            before, predicted, cov = tape[k]
            side = cov[:, :, :2]  # J^{-1} E
            adjoint -= self.target_weights[k] * (side @ np.swapaxes(side, -1, -2))
            dpositions[:, k] = np.einsum("rcd,recd->re", adjoint[:, :2, :2], dm[:, k])
            back = predicted @ f @ before  # J^- F C
            adjoint = np.swapaxes(back, -1, -2) @ adjoint @ back
        return bounds, dpositions
