"""The secrecy objective over a planning window, batched over runs and belief samples.

At step ``t`` with deltas ``delta_t .. delta_{t+W-1}`` (``W = min(H, T - t)``), the predicted
positions of eq. (2) are affine in the deltas:

.. math:: p_{t+k} = p^{free}_{t+k} + \\Delta_s \\sum_{i=0}^{k-2} (k - 1 - i)\\, \\delta_{t+i},

where ``p^free`` follows the nominal inputs. The objective is P1 (5) without the Taylor
approximation, summed over the positions the deltas move (``p_{t+2} .. p_{t+W+1}``, within the
mission) and averaged over belief samples ``m`` with weights ``w_m``:

.. math:: f(\\delta) = \\sum_i \\lVert\\delta_{t+i}\\rVert^2
          + \\alpha \\sum_m w_m \\sum_k \\det J(p^{(m)}_{t+k}).

With ``H = 1`` and one sample this is the one-step problem P1 under certainty equivalence.
Optional constraints (speed bound, terminal requirement) enter by an augmented Lagrangian.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from locsec.fisher import det_fim, grad_det_fim, hess_det_fim

__all__ = ["WindowObjective"]

FloatArray = NDArray[np.float64]


@dataclass
class WindowObjective:
    """Objective and gradient of the windowed secrecy problem for many runs.

    Parameters
    ----------
    free_positions : ndarray, shape (R, M, K, 2)
        Predicted positions ``p_{t+2} .. p_{t+K+1}`` under the nominal inputs, per sample.
    sample_weights : ndarray, shape (R, M)
    gain : ndarray, shape (K, W)
        ``d p_{t+k+2} / d delta_{t+i}`` (a multiple of the identity in each coordinate).
    nodes, rii
        The network.
    alpha : float
    free_velocities : ndarray, shape (R, L, 2), optional
        Predicted velocities ``v_{t+1} .. v_{t+L}`` under the nominal inputs (speed bound).
    velocity_gain : ndarray, shape (L, W), optional
    speed_max : float
        Bound on the predicted speed (``inf``: none).
    final_free : ndarray, shape (R, 2), optional
        Predicted final position ``p_T`` under the nominal inputs (terminal requirement).
    final_gain : ndarray, shape (W,), optional
    goal : ndarray, shape (2,) or (R, 2), optional
    radius : float
        Terminal requirement ``||p_T - goal|| <= radius`` (``inf``: none).
    """

    free_positions: FloatArray
    sample_weights: FloatArray
    gain: FloatArray
    nodes: FloatArray
    rii: FloatArray
    alpha: float
    free_velocities: FloatArray | None = None
    velocity_gain: FloatArray | None = None
    speed_max: float = np.inf
    final_free: FloatArray | None = None
    final_gain: FloatArray | None = None
    goal: FloatArray | None = None
    radius: float = np.inf
    # Augmented-Lagrangian state: multipliers per run and constraint, and the penalty.
    penalty: float = 10.0
    speed_multipliers: FloatArray | None = None
    terminal_multipliers: FloatArray | None = None

    @property
    def n_deltas(self) -> int:
        return int(self.gain.shape[1])

    @property
    def has_constraints(self) -> bool:
        speed = np.isfinite(self.speed_max) and self.free_velocities is not None
        terminal = np.isfinite(self.radius) and self.final_free is not None
        return bool(speed or terminal)

    def positions(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """Predicted positions ``(r, M, K, 2)`` for deltas ``(r, W, 2)`` of the given runs."""
        shift = np.einsum("kw,rwc->rkc", self.gain, delta)
        return self.free_positions[rows] + shift[:, None]

    def secrecy_cost(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """``alpha * sum_m w_m sum_k det J(p_{t+k})``, shape ``(r,)``."""
        det = det_fim(self.positions(delta, rows), self.nodes, self.rii).sum(axis=-1)
        return self.alpha * np.einsum("rm,rm->r", self.sample_weights[rows], det)

    def constraint_values(
        self, delta: FloatArray, rows: NDArray[np.intp]
    ) -> tuple[FloatArray | None, FloatArray | None]:
        """Speed constraints ``||v||^2 - v_max^2`` ``(r, L)`` and terminal ``(r,)`` (<= 0: met)."""
        speed = terminal = None
        if np.isfinite(self.speed_max) and self.free_velocities is not None:
            vel = self.free_velocities[rows] + np.einsum("lw,rwc->rlc", self.velocity_gain, delta)
            speed = np.sum(vel * vel, axis=-1) - self.speed_max**2
        if np.isfinite(self.radius) and self.final_free is not None:
            final = self.final_free[rows] + np.einsum("w,rwc->rc", self.final_gain, delta)
            gap = final - np.broadcast_to(self.goal, self.final_free.shape)[rows]
            terminal = np.sum(gap * gap, axis=-1) - self.radius**2
        return speed, terminal

    def __call__(self, flat: FloatArray, rows: NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
        """Objective (augmented Lagrangian if constrained) and gradient for flat deltas."""
        delta = flat.reshape(flat.shape[0], self.n_deltas, 2)
        pos = self.positions(delta, rows)
        weights = self.sample_weights[rows]
        det = det_fim(pos, self.nodes, self.rii).sum(axis=-1)
        value = np.sum(delta * delta, axis=(1, 2)) + self.alpha * np.einsum(
            "rm,rm->r", weights, det
        )
        grad_pos = grad_det_fim(pos, self.nodes, self.rii)  # (r, M, K, 2)
        weighted = np.einsum("rm,rmkc->rkc", weights, grad_pos)
        grad = 2.0 * delta + self.alpha * np.einsum("kw,rkc->rwc", self.gain, weighted)
        if self.has_constraints:
            extra, extra_grad = self._lagrangian_terms(delta, rows)
            value = value + extra
            grad = grad + extra_grad
        return value, grad.reshape(flat.shape)

    def hessian(self, flat: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """Hessian ``(r, 2W, 2W)`` of :meth:`__call__` (deltas flattened as ``(W, 2)``)."""
        r = flat.shape[0]
        w = self.n_deltas
        delta = flat.reshape(r, w, 2)
        hess_pos = hess_det_fim(self.positions(delta, rows), self.nodes, self.rii)
        weighted = np.einsum("rm,rmkcd->rkcd", self.sample_weights[rows], hess_pos)
        hess = self.alpha * np.einsum("ki,kj,rkcd->ricjd", self.gain, self.gain, weighted)
        eye2 = np.eye(2)
        hess += 2.0 * np.einsum("ij,cd->icjd", np.eye(w), eye2)[None]
        rho = self.penalty
        if np.isfinite(self.speed_max) and self.free_velocities is not None:
            vgain = self.velocity_gain
            vel = self.free_velocities[rows] + np.einsum("lw,rwc->rlc", vgain, delta)
            c = np.sum(vel * vel, axis=-1) - self.speed_max**2
            hinge = np.maximum(0.0, c + self.speed_multipliers[rows] / rho)
            on = rho * (hinge > 0)
            hess += 4.0 * np.einsum("rl,li,lj,rlc,rld->ricjd", on, vgain, vgain, vel, vel)
            hess += 2.0 * np.einsum("rl,li,lj,cd->ricjd", rho * hinge, vgain, vgain, eye2)
        if np.isfinite(self.radius) and self.final_free is not None:
            fg = self.final_gain
            final = self.final_free[rows] + np.einsum("w,rwc->rc", fg, delta)
            gap = final - np.broadcast_to(self.goal, self.final_free.shape)[rows]
            c = np.sum(gap * gap, axis=-1) - self.radius**2
            hinge = np.maximum(0.0, c + self.terminal_multipliers[rows] / rho)
            on = rho * (hinge > 0)
            hess += 4.0 * np.einsum("r,i,j,rc,rd->ricjd", on, fg, fg, gap, gap)
            hess += 2.0 * np.einsum("r,i,j,cd->ricjd", rho * hinge, fg, fg, eye2)
        return hess.reshape(r, 2 * w, 2 * w)

    def _lagrangian_terms(
        self, delta: FloatArray, rows: NDArray[np.intp]
    ) -> tuple[FloatArray, FloatArray]:
        """``(rho/2) sum [max(0, c + mu/rho)^2 - (mu/rho)^2]`` and its gradient."""
        rho = self.penalty
        value = np.zeros(delta.shape[0])
        grad = np.zeros_like(delta)
        if np.isfinite(self.speed_max) and self.free_velocities is not None:
            vel = self.free_velocities[rows] + np.einsum("lw,rwc->rlc", self.velocity_gain, delta)
            c = np.sum(vel * vel, axis=-1) - self.speed_max**2
            mu = self.speed_multipliers[rows]
            hinge = np.maximum(0.0, c + mu / rho)
            value += 0.5 * rho * np.sum(hinge**2 - (mu / rho) ** 2, axis=1)
            # d c_l / d delta_w = 2 v_l * velocity_gain[l, w]
            grad += np.einsum("rl,lw,rlc->rwc", rho * hinge, self.velocity_gain, 2.0 * vel)
        if np.isfinite(self.radius) and self.final_free is not None:
            final = self.final_free[rows] + np.einsum("w,rwc->rc", self.final_gain, delta)
            gap = final - np.broadcast_to(self.goal, self.final_free.shape)[rows]
            c = np.sum(gap * gap, axis=-1) - self.radius**2
            mu = self.terminal_multipliers[rows]
            hinge = np.maximum(0.0, c + mu / rho)
            value += 0.5 * rho * (hinge**2 - (mu / rho) ** 2)
            grad += np.einsum("r,w,rc->rwc", rho * hinge, self.final_gain, 2.0 * gap)
        return value, grad

    def update_multipliers(self, delta: FloatArray) -> float:
        """One augmented-Lagrangian multiplier update; returns the largest violation."""
        rows = np.arange(delta.shape[0])
        speed, terminal = self.constraint_values(delta, rows)
        worst = 0.0
        if speed is not None:
            self.speed_multipliers = np.maximum(0.0, self.speed_multipliers + self.penalty * speed)
            worst = max(worst, float(np.max(speed, initial=0.0)))
        if terminal is not None:
            self.terminal_multipliers = np.maximum(
                0.0, self.terminal_multipliers + self.penalty * terminal
            )
            worst = max(worst, float(np.max(terminal, initial=0.0)))
        return worst
