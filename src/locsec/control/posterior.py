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

The planned positions are the certainty-equivalent ones (belief samples enter only through
``J_t``).

Numerical form
--------------
The recursion runs in covariance form, ``C_k = J_k^{-1}``, with no 4x4 inverse: predict
``P_k = F C_{k-1} F^T + Q``, then add ``M_k = M(p_k)`` with a 2x2 solve,

.. math:: C_k = P_k - P_k E\\, W_k\\, E^T P_k, \\qquad W_k = (I + M_k E^T P_k E)^{-1} M_k

(the information form's ``(P_k^{-1} + E M_k E^T)^{-1}``). Its tangent is
``dC_k = \\Phi_k\\, dC_{k-1}\\, \\Phi_k^T - Z_k\\, dM_k\\, Z_k^T`` with ``Z_k = C_k E`` and
``\\Phi_k = (I - Z_k M_k E^T) F``. The gradient of ``phi = sum_k w_k tr(E^T C_k E)`` in the
positions is reverse mode: the adjoint ``A_k = d phi / d C_k`` obeys
``A_{k-1} = w_{k-1} E E^T + \\Phi_k^T A_k \\Phi_k`` and ``d phi / d p_{k,e} =
-tr(Z_k^T A_k Z_k\\, dM_k/dp_e)``. The Hessian is exact too: forward-over-reverse, the tangent of
that adjoint sweep along every position direction at once (``dZ_k = dC_k E``,
``d\\Phi_k = -(dZ_k M_k + Z_k dM_k) E^T F``,
``dA_{k-1} = \\Phi_k^T dA_k \\Phi_k + d\\Phi_k^T A_k \\Phi_k + \\Phi_k^T A_k d\\Phi_k``), with the
second derivative of ``M`` on the diagonal blocks; only the blocks of position ``k`` against
the positions ``j <= k`` are swept (the rest by symmetry). A sensor-model network's ``d^2 M``
is the central difference of its analytic ``dM`` (the range kernel's is in closed form).

Secrecy targets
---------------
Instead of trading effort against ``alpha``, the plan may be the least-effort one that reaches a
predicted bound (``bound_targets``): ``min sum_i ||delta_i||^2`` subject to
``g_i(delta) = sum_k W_ik sqrt(tr([C_k]_pp)) >= B_i`` (metres, the units of an RMSE; row ``i`` of
``W`` picks the window's last position, or averages over its positions), inequality constraints
``c_i = B_i - g_i <= 0`` of the same augmented Lagrangian as the window objective's own
constraints. Their derivatives come from the same sweeps: with ``s = sqrt``,
``grad g_i = sum_k W_ik s'(b_k) grad b_k`` (one adjoint sweep with the weights
``W_ik s'(b_k)``) and ``hess g_i = sum_k W_ik [s'(b_k) hess b_k + s''(b_k) grad b_k grad b_k^T]``
(the same forward-over-reverse sweep, and the Jacobian of every ``b_k``: the traces of the
forward tangents). A cold start's target multipliers are its first-order (least-squares)
estimate (:meth:`PosteriorObjective.estimate_target_multipliers`). A target whose multiplier,
the price of a metre of bound in effort, would exceed :data:`TARGET_PRICE_MAX` is priced
instead: best effort, ``min effort - TARGET_PRICE_MAX g``, and not converged.

A deviation budget
------------------
The per-run deviation ``max_t ||p_t - p^nom_t||`` from the nominal twin (the run of the nominal
policy on the same random numbers) may be bounded in the plan, as the open-loop bound
(:mod:`locsec.studies.bound`) bounds it: ``||p_k - p^twin_k||^2 <= d^2`` at every planned
position, inequality constraints ``c_k`` of the same augmented Lagrangian
(``deviation_max``). The twin's planned positions ``p^twin_k`` are given: the planned offset is
``p_k - p^twin_k = (plan_free_k - p^twin_k) + sum_i G_{k,i} delta_i``, so
``grad c_k = 2 G_k^T (p_k - p^twin_k)`` and ``hess c_k = 2 G_k^T G_k``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import NDArray

from locsec.control.objective import WindowObjective, flatten_gain, given, pull_back
from locsec.core.information import (
    range_information,
    range_information_derivative,
    range_information_second_derivative,
)

__all__ = [
    "PosteriorObjective",
    "held_prices",
    "range_information",
    "range_information_derivative",
    "range_information_second_derivative",
]

FloatArray = NDArray[np.float64]
#: Central-difference step (metres) of ``d^2 M`` for a network of sensor models.
_SECOND_STEP = 1e-5
#: Predicted bounds (m^2) are floored here in the targets' square roots.
_MIN_BOUND = 1e-24
#: The secrecy targets' augmented-Lagrangian penalty relative to the window objective's (a
#: target in metres against an effort of tens of (m/s^2)^2).
TARGET_PENALTY = 10.0
#: The highest price a target may cost: effort ``sum ||delta||^2`` ((m/s^2)^2) per metre of
#: bound, a cap on its multiplier. A target dearer than this (above all one out of reach, where
#: the least effort grows without bound as the bound nears what the window can reach; without a
#: box ``D`` the window's supremum is not attained) is not met: once its multiplier reaches the
#: cap, the plan minimises ``effort - TARGET_PRICE_MAX g`` (best effort at a bounded price: the
#: bound raised as long as a metre of it costs less effort than this), and the decision is not
#: converged.
TARGET_PRICE_MAX = 1e4


def _solve2(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a^{-1} b`` for 2x2 matrices ``(..., 2, 2)`` in closed form (``det a >= 1`` here)."""
    det = a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
    adj = np.empty_like(a)
    adj[..., 0, 0], adj[..., 1, 1] = a[..., 1, 1], a[..., 0, 0]
    adj[..., 0, 1], adj[..., 1, 0] = -a[..., 0, 1], -a[..., 1, 0]
    return (adj @ b) / det[..., None, None]


def _update(pred: FloatArray, m: FloatArray) -> FloatArray:
    """``(P^{-1} + E M E^T)^{-1}`` of predicted covariances ``(r, 4, 4)`` (module docstring)."""
    cross = pred[:, :, :2]  # P E
    w = _solve2(np.eye(2) + m @ pred[:, :2, :2], m)
    w = 0.5 * (w + np.swapaxes(w, -1, -2))
    cov = pred - cross @ w @ np.swapaxes(cross, -1, -2)
    return 0.5 * (cov + np.swapaxes(cov, -1, -2))


class _Tape(NamedTuple):
    """The forward sweep along the planned positions ``p_{t+2} .. p_{t+K+1}``."""

    bounds: FloatArray  # (r, K): tr([C_k]_pp)
    covs: FloatArray  # (r, K, 4, 4): C_k
    phis: FloatArray | None  # (r, K, 4, 4): Phi_k
    info: FloatArray | None  # (r, K, 2, 2): M_k
    dinfo: FloatArray | None  # (r, K, 2[e], 2, 2)
    d2info: FloatArray | None  # (r, K, 2[e], 2[f], 2, 2)
    tangents: list[FloatArray] | None  # k: dC_k along the directions (j, f), j <= k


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
    start_covariance : ndarray, shape (R, 4, 4), optional
        ``C_{t+1}``, the predicted covariance after the measurement at ``p_{t+1}`` (computed
        from ``info0`` when not given).
    bound_weights : ndarray, shape (G, K), optional
        Secrecy targets (module docstring): row ``i`` weighs the predicted bounds
        ``sqrt(tr([C_k]_pp))`` (metres) of ``p_{t+2} .. p_{t+K+1}`` into ``g_i``.
    bound_targets : ndarray, shape (R, G), optional
        The targets ``B_i`` (metres): the constraints ``g_i >= B_i`` (0: always met).
    bound_multipliers : ndarray, shape (R, G), optional
        Their augmented-Lagrangian multipliers (default zero), at most
        :data:`TARGET_PRICE_MAX`.
    bound_priced : ndarray of bool, shape (R, G), optional
        Targets at the capped price (best effort, see :data:`TARGET_PRICE_MAX`).
    bound_price_max : ndarray, shape (R, G), optional
        Each target's price cap (effort per metre of bound), at most :data:`TARGET_PRICE_MAX`
        (the default): the controller's ``price_hold`` holds later decisions to the price the
        first one set.
    twin_positions : ndarray, shape (R, K, 2), optional
        The nominal twin's positions at ``p_{t+2} .. p_{t+K+1}`` (deviation budget).
    deviation_max : float
        The deviation budget ``d`` (m): every planned position within ``d`` of the twin's
        (``inf``: none; module docstring).
    deviation_multipliers : ndarray, shape (R, K), optional
        Their augmented-Lagrangian multipliers.
    """

    info0: FloatArray | None = None
    first_position: FloatArray | None = None
    transition: FloatArray | None = None
    process_noise: FloatArray | None = None
    meas_info: FloatArray | None = None
    target_weights: FloatArray | None = None
    start_covariance: FloatArray | None = None
    bound_weights: FloatArray | None = None
    bound_targets: FloatArray | None = None
    bound_multipliers: FloatArray | None = None
    bound_priced: NDArray[np.bool_] | None = None
    bound_price_max: FloatArray | None = None
    twin_positions: FloatArray | None = None
    deviation_max: float = np.inf
    deviation_multipliers: FloatArray | None = None

    PER_RUN: ClassVar[tuple[str, ...]] = (
        *WindowObjective.PER_RUN,
        "info0",
        "first_position",
        "start_covariance",
        "bound_targets",
        "bound_multipliers",
        "bound_priced",
        "bound_price_max",
        "twin_positions",
        "deviation_multipliers",
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.bound_priced is not None:  # take() and tile() pass every per-run field as float
            self.bound_priced = np.asarray(self.bound_priced, dtype=bool)
        if self.start_covariance is None and self.info0 is not None:
            # The first position p_{t+1} is fixed: its update is done once.
            f, q = given(self.transition), given(self.process_noise)
            pred = f @ np.linalg.inv(self.info0) @ f.T + q
            pred = 0.5 * (pred + np.swapaxes(pred, -1, -2))
            self.start_covariance = _update(pred, self._information(given(self.first_position)))

    # -- the information and its derivatives -----------------------------------------------
    def _information(self, p: FloatArray) -> FloatArray:
        """``M(p)`` of the adversary's likelihood, ``(..., 2, 2)``: for sensor models
        (``network`` set) the network's :meth:`~locsec.models.network.Network.measurement_fim`."""
        if self.network is not None:
            return self.network.measurement_fim(p)
        return range_information(p, self.nodes, given(self.meas_info))

    def _information_derivative(self, p: FloatArray) -> FloatArray:
        """``d M / d p_e``, ``(..., 2[e], 2, 2)``."""
        if self.network is not None:
            return self.network.measurement_fim_derivative(p)
        return range_information_derivative(p, self.nodes, given(self.meas_info))

    def _information_second_derivative(self, p: FloatArray) -> FloatArray:
        """``d^2 M / d p_e d p_f``, ``(..., 2[e], 2[f], 2, 2)``."""
        if self.network is None:
            return range_information_second_derivative(p, self.nodes, given(self.meas_info))
        h = _SECOND_STEP
        cols = [
            (self._information_derivative(p + h * e) - self._information_derivative(p - h * e))
            / (2 * h)
            for e in np.eye(2)
        ]  # cols[f][..., e, :, :]
        second = np.stack(cols, axis=-3)  # (..., 2[e], 2[f], 2, 2)
        return 0.5 * (second + np.swapaxes(second, -3, -4))

    # -- the sweeps ------------------------------------------------------------------------
    def _forward(self, delta: FloatArray, rows: NDArray[np.intp], order: int) -> _Tape:
        """The recursion along the planned positions; with ``order >= 1`` what the adjoint
        needs, with ``order >= 2`` the tangents along every position direction."""
        return self._sweep(self.plan_positions(delta, rows), rows, order)

    def bounds_along(self, positions: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """``tr([J^{-1}]_pp)`` ``(r, L)`` along any positions ``(r, L, 2)`` from ``p_{t+2}`` on
        (e.g. the no-change plan to the mission's end), from this decision's belief."""
        return self._sweep(positions, rows, 0).bounds

    def _sweep(self, positions: FloatArray, rows: NDArray[np.intp], order: int) -> _Tape:
        f, q = given(self.transition), given(self.process_noise)
        r, steps = positions.shape[:2]
        info = self._information(positions)
        covs = np.empty((r, steps, 4, 4))
        phis = np.empty((r, steps, 4, 4)) if order >= 1 else None
        tangents: list[FloatArray] | None = [] if order >= 2 else None
        dinfo = self._information_derivative(positions) if order >= 1 else None
        d2info = self._information_second_derivative(positions) if order >= 2 else None
        cov = given(self.start_covariance)[rows]
        tangent = np.empty((r, 0, 4, 4))
        for k in range(steps):
            pred = f @ cov @ f.T + q
            cov = _update(pred, info[:, k])
            covs[:, k] = cov
            if order < 1:
                continue
            z = cov[:, :, :2]
            phi = f - z @ info[:, k] @ f[:2]
            given(phis)[:, k] = phi
            if order < 2:
                continue
            # dC_k = Phi_k dC_{k-1} Phi_k^T - Z_k dM_k Z_k^T (the new directions: p_k's own).
            moved = phi[:, None] @ tangent @ np.swapaxes(phi, -1, -2)[:, None]
            own = -(z[:, None] @ given(dinfo)[:, k] @ np.swapaxes(z, -1, -2)[:, None])
            tangent = np.concatenate([moved, own], axis=1)
            given(tangents).append(tangent)
        bounds = covs[..., 0, 0] + covs[..., 1, 1]
        return _Tape(bounds, covs, phis, info, dinfo, d2info, tangents)

    def _reverse(
        self, tape: _Tape, weights: FloatArray, hessian: bool
    ) -> tuple[FloatArray, FloatArray | None]:
        """Gradient ``(r, K, 2)`` and (with ``hessian``) Hessian ``(r, 2K, 2K)`` of
        ``sum_k w_k tr([C_k]_pp)`` in the planned positions, for weights ``(r, K)``."""
        covs, phis, dinfo = tape.covs, given(tape.phis), given(tape.dinfo)  # order >= 1
        r, steps = covs.shape[:2]
        n = 2 * steps
        f_top_t = given(self.transition)[:2].T  # (E^T F)^T
        grad = np.empty((r, steps, 2))
        adjoint = np.zeros((r, 4, 4))
        hess = np.zeros((r, n, n)) if hessian else None
        d_adjoint = np.zeros((r, n, 4, 4)) if hessian else None  # dA_k, directions j <= k
        for k in range(steps - 1, -1, -1):
            adjoint[:, 0, 0] += weights[:, k]
            adjoint[:, 1, 1] += weights[:, k]
            z = covs[:, k, :, :2]
            z_t = np.swapaxes(z, -1, -2)
            az = adjoint @ z  # (r, 4, 2)
            nk = z_t @ az  # Z^T A Z, (r, 2, 2)
            grad[:, k] = -np.einsum("rcd,recd->re", nk, dinfo[:, k])
            if hessian:
                dirs = 2 * (k + 1)
                dz = given(tape.tangents)[k][..., :2]  # dZ_k (r, D, 4, 2)
                x = np.swapaxes(dz, -1, -2) @ az[:, None]
                dn = (
                    x
                    + np.swapaxes(x, -1, -2)
                    + z_t[:, None] @ given(d_adjoint)[:, :dirs] @ z[:, None]
                )
                row = -np.einsum("rdcg,recg->red", dn, dinfo[:, k])  # (r, 2[e], D)
                row[:, :, 2 * k :] -= np.einsum("rcd,refcd->ref", nk, given(tape.d2info)[:, k])
                block = row[:, :, 2 * k :]
                given(hess)[:, 2 * k : dirs, 2 * k : dirs] = 0.5 * (
                    block + np.swapaxes(block, -1, -2)
                )
                given(hess)[:, 2 * k : dirs, : 2 * k] = row[:, :, : 2 * k]
                given(hess)[:, : 2 * k, 2 * k : dirs] = np.swapaxes(row[:, :, : 2 * k], -1, -2)
            if k == 0:
                break
            phi = phis[:, k]
            phi_t = np.swapaxes(phi, -1, -2)
            if hessian:
                # dA_{k-1} along the directions j <= k - 1 (they leave M_k alone):
                # dPhi_k = -dZ_k M_k E^T F, and dA_{k-1} = Phi^T dA_k Phi + Y + Y^T with
                # Y = dPhi_k^T A_k Phi_k.
                prev = 2 * k
                aphi = (adjoint @ phi)[:, None]
                y = np.swapaxes(dz[:, :prev], -1, -2) @ aphi
                y = -(f_top_t @ (given(tape.info)[:, k][:, None] @ y))
                moved = phi_t[:, None] @ given(d_adjoint)[:, :prev] @ phi[:, None]
                given(d_adjoint)[:, :prev] = moved + y + np.swapaxes(y, -1, -2)
            adjoint = phi_t @ adjoint @ phi
        return grad, hess

    def _to_deltas(self, rows: NDArray[np.intp], hess: FloatArray) -> FloatArray:
        """``G^T H G`` ``(r, 2W, 2W)`` of a Hessian ``(r, 2K, 2K)`` in the planned positions."""
        gain = flatten_gain(self.gain[rows])
        r, k, _, n = gain.shape
        gain = gain.reshape(r, 2 * k, n)
        out = np.swapaxes(gain, -1, -2) @ hess @ gain
        return 0.5 * (out + np.swapaxes(out, -1, -2))

    # -- the secrecy term ------------------------------------------------------------------
    def predicted_bounds(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """``tr([J_{t+k}^{-1}]_pp)`` of the planned positions ``p_{t+2} .. p_{t+K+1}``, (r, K)."""
        return self._forward(delta, rows, 0).bounds

    def secrecy(self, delta: FloatArray, rows: NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
        r = delta.shape[0]
        if self.alpha == 0 or self.n_positions == 0:
            return np.zeros(r), np.zeros_like(delta)
        tape = self._forward(delta, rows, 1)
        weights = np.broadcast_to(given(self.target_weights), tape.bounds.shape)
        value = -self.alpha * tape.bounds @ given(self.target_weights)
        dpositions, _ = self._reverse(tape, weights, hessian=False)
        # The bounds' gradient in the planned positions, pulled back to the deltas (chain rule
        # through the linearised prediction p_k = p_k^free + sum_i G_{k,i} delta_i).
        return value, -self.alpha * pull_back(self.gain[rows], dpositions)

    def secrecy_hessian(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        r, w = delta.shape[:2]
        if self.alpha == 0 or self.n_positions == 0:
            return np.zeros((r, w, 2, w, 2))
        tape = self._forward(delta, rows, 2)
        weights = np.broadcast_to(given(self.target_weights), tape.bounds.shape)
        hess = given(self._reverse(tape, weights, hessian=True)[1])
        return (-self.alpha * self._to_deltas(rows, hess)).reshape(r, w, 2, w, 2)

    # -- secrecy targets -------------------------------------------------------------------
    @property
    def has_targets(self) -> bool:
        return bool(
            self.bound_targets is not None
            and self.bound_weights is not None
            and given(self.bound_weights).shape[0] > 0
            and self.n_positions > 0
        )

    @property
    def has_constraints(self) -> bool:
        return super().has_constraints or self.has_targets or self.has_deviation

    @property
    def has_deviation(self) -> bool:
        """Whether a deviation budget bounds the planned positions (module docstring)."""
        return bool(
            np.isfinite(self.deviation_max)
            and self.twin_positions is not None
            and self.n_positions > 0
        )

    def deviations(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """Planned offsets from the nominal twin, ``p_k - p^twin_k`` ``(r, K, 2)``."""
        return self.plan_positions(delta, rows) - given(self.twin_positions)[rows]

    def deviation_constraints(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """``||p_k - p^twin_k||^2 - d^2`` ``(r, K)`` (``<= 0``: within the budget)."""
        dev = self.deviations(delta, rows)
        return np.sum(dev * dev, axis=-1) - self.deviation_max**2

    def _deviation_terms(
        self, delta: FloatArray, rows: NDArray[np.intp], order: int
    ) -> tuple[FloatArray, FloatArray | None, FloatArray | None]:
        """The budget's augmented-Lagrangian term, its gradient ``(r, W, 2)`` (order >= 1) and
        Hessian ``(r, 2W, 2W)`` (order 2), as :meth:`_target_terms`."""
        dev = self.deviations(delta, rows)
        c = np.sum(dev * dev, axis=-1) - self.deviation_max**2
        rho = self._rho(rows)[:, None]
        mu = given(self.deviation_multipliers)[rows]
        hinge = np.maximum(0.0, c + mu / rho)
        value = 0.5 * rho[:, 0] * np.sum(hinge**2 - (mu / rho) ** 2, axis=1)
        if order < 1:
            return value, None, None
        lam = rho * hinge  # (r, K): d value / d c_k
        grad = pull_back(self.gain[rows], 2.0 * lam[..., None] * dev)
        if order < 2:
            return value, grad, None
        flat = flatten_gain(self.gain[rows])  # (r, K, 2, 2W)
        dc = 2.0 * np.einsum("rkc,rkcn->rkn", dev, flat)
        on = rho * (hinge > 0)
        hess = np.einsum("rk,rkn,rkm->rnm", on, dc, dc)
        hess += 2.0 * np.einsum("rk,rkcn,rkcm->rnm", lam, flat, flat)
        return value, grad, 0.5 * (hess + np.swapaxes(hess, -1, -2))

    def init_multipliers(self) -> None:
        super().init_multipliers()
        if self.has_targets:
            self.bound_multipliers = np.zeros(given(self.bound_targets).shape)
            self.bound_priced = np.zeros(given(self.bound_targets).shape, dtype=bool)
        if self.has_deviation:
            self.deviation_multipliers = np.zeros(given(self.twin_positions).shape[:2])

    def target_values(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """The targeted bounds ``g_i`` ``(r, G)`` (metres) of the plan ``delta``."""
        bounds = self._forward(delta, rows, 0).bounds
        return np.sqrt(np.maximum(bounds, _MIN_BOUND)) @ given(self.bound_weights).T

    def target_constraints(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """``B_i - g_i`` ``(r, G)`` (``<= 0``: the target is reached)."""
        return given(self.bound_targets)[rows] - self.target_values(delta, rows)

    def _target_rho(self, rows: NDArray[np.intp]) -> FloatArray:
        return TARGET_PENALTY * self._rho(rows)[:, None]

    def _price_max(self, rows: NDArray[np.intp]) -> FloatArray:
        """Each target's price cap ``(r, G)`` (:data:`TARGET_PRICE_MAX` unless held lower)."""
        shape = (len(rows), given(self.bound_weights).shape[0])
        if self.bound_price_max is None:
            return np.full(shape, TARGET_PRICE_MAX)
        return np.minimum(np.asarray(self.bound_price_max)[rows], TARGET_PRICE_MAX)

    def _target_terms(
        self, delta: FloatArray, rows: NDArray[np.intp], order: int
    ) -> tuple[FloatArray, FloatArray | None, FloatArray | None]:
        """The targets' augmented-Lagrangian term ``(rho/2) sum [max(0, c + mu/rho)^2 -
        (mu/rho)^2]``, its gradient ``(r, W, 2)`` (order >= 1) and Hessian ``(r, 2W, 2W)``
        (order 2)."""
        tape = self._forward(delta, rows, order)
        root = np.sqrt(np.maximum(tape.bounds, _MIN_BOUND))  # (r, K)
        c = given(self.bound_targets)[rows] - root @ given(self.bound_weights).T  # (r, G)
        rho = self._target_rho(rows)
        mu = given(self.bound_multipliers)[rows]
        priced = given(self.bound_priced)[rows]
        cap = self._price_max(rows)
        hinge = np.maximum(0.0, c + mu / rho)
        # A target at the capped price: the linear term cap * c (best effort).
        terms = np.where(priced, cap * c, 0.5 * rho * (hinge**2 - (mu / rho) ** 2))
        value = terms.sum(axis=1)
        if order < 1:
            return value, None, None
        lam = np.where(priced, cap, rho * hinge)  # (r, G): d value / d c
        slope = 0.5 / root  # s'(b)
        # d value / d b_k = -sum_i lam_i W_ik s'(b_k): one adjoint sweep with these weights.
        weights = -(lam @ given(self.bound_weights)) * slope
        dpositions, hess = self._reverse(tape, weights, hessian=order >= 2)
        grad = pull_back(self.gain[rows], dpositions)
        if order < 2:
            return value, grad, None
        jac = self._bound_jacobian(tape)  # (r, K, 2K)
        # grad c_i = -sum_k W_ik s'(b_k) grad b_k, and the curvature of the square roots:
        # -sum_i lam_i sum_k W_ik s''(b_k) grad b_k grad b_k^T with s'' = -1 / (4 b^(3/2)).
        dc = -np.einsum("gk,rk,rkn->rgn", given(self.bound_weights), slope, jac)
        on = np.where(priced, 0.0, rho * (hinge > 0))
        hess = hess + np.einsum("rg,rgn,rgm->rnm", on, dc, dc)
        curvature = (lam @ given(self.bound_weights)) * (0.25 / root**3)
        hess = hess + np.einsum("rk,rkn,rkm->rnm", curvature, jac, jac)
        return value, grad, self._to_deltas(rows, hess)

    @staticmethod
    def _bound_jacobian(tape: _Tape) -> FloatArray:
        """``d tr([C_k]_pp) / d p_{j,f}`` ``(r, K, 2K)``: the traces of the forward tangents."""
        r, steps = tape.bounds.shape
        jac = np.zeros((r, steps, 2 * steps))
        for k, tangent in enumerate(given(tape.tangents)):  # order >= 2
            jac[:, k, : 2 * (k + 1)] = tangent[..., 0, 0] + tangent[..., 1, 1]
        return jac

    def __call__(self, flat: FloatArray, rows: NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
        value, grad = super().__call__(flat, rows)
        if self.has_targets:
            extra, extra_grad, _ = self._target_terms(flat.reshape(grad.shape[0], -1, 2), rows, 1)
            value = value + extra
            grad = grad + given(extra_grad).reshape(grad.shape)
        if self.has_deviation:
            extra, extra_grad, _ = self._deviation_terms(
                flat.reshape(grad.shape[0], -1, 2), rows, 1
            )
            value = value + extra
            grad = grad + given(extra_grad).reshape(grad.shape)
        return value, grad

    def hessian(self, flat: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        hess = super().hessian(flat, rows)
        if self.has_targets:
            hess = hess + given(self._target_terms(flat.reshape(flat.shape[0], -1, 2), rows, 2)[2])
        if self.has_deviation:
            hess = hess + given(
                self._deviation_terms(flat.reshape(flat.shape[0], -1, 2), rows, 2)[2]
            )
        return hess

    def violation(self, delta: FloatArray) -> FloatArray:
        """Largest violation per row, a target's shortfall and the deviation budget's excess
        (metres) included."""
        out = self._deviation_violation(delta, super().violation(delta))
        if self.has_targets:
            rows = np.arange(delta.shape[0])
            own = self.target_constraints(delta, rows)
            # A target at a price the controller held (price_hold) is best effort by design, as
            # an alpha plan is: its shortfall is no violation (memory["target_met"] still says).
            if self.bound_priced is not None:
                held = self.bound_priced[rows] & (self._price_max(rows) < TARGET_PRICE_MAX)
                own = np.where(held, 0.0, own)
            own = own.max(axis=1)
            out = np.maximum(out, np.maximum(own, 0.0))
        return out

    def _deviation_violation(self, delta: FloatArray, out: FloatArray) -> FloatArray:
        """``out`` raised to the deviation budget's excess ``max_k ||p_k - p^twin_k|| - d``."""
        if not self.has_deviation:
            return out
        dev = self.deviations(delta, np.arange(delta.shape[0]))
        excess = np.linalg.norm(dev, axis=-1).max(axis=1) - self.deviation_max
        return np.maximum(out, excess)

    def complementarity(
        self, delta: FloatArray, rows: NDArray[np.intp] | None = None
    ) -> FloatArray:
        out = super().complementarity(delta, rows)
        if self.has_deviation:
            rows = np.arange(delta.shape[0]) if rows is None else np.asarray(rows)
            c = self.deviation_constraints(delta, rows)
            mu = given(self.deviation_multipliers)[rows]
            gap = np.abs(np.maximum(c, -mu / self._rho(rows)[:, None]))
            out = np.maximum(out, gap.max(axis=1))
        if self.has_targets:
            rows = np.arange(delta.shape[0]) if rows is None else np.asarray(rows)
            c = self.target_constraints(delta, rows)
            gap = np.abs(
                np.maximum(c, -given(self.bound_multipliers)[rows] / self._target_rho(rows))
            )
            gap = np.where(given(self.bound_priced)[rows], 0.0, gap)  # best effort: no multiplier
            out = np.maximum(out, gap.max(axis=1))
        return out

    def target_gradients(
        self, delta: FloatArray, rows: NDArray[np.intp]
    ) -> tuple[FloatArray, FloatArray]:
        """The targeted bounds ``g`` ``(r, G)`` and their gradients ``(r, G, W, 2)`` (one
        adjoint sweep per target)."""
        tape = self._forward(delta, rows, 1)
        root = np.sqrt(np.maximum(tape.bounds, _MIN_BOUND))
        grads = [
            pull_back(self.gain[rows], self._reverse(tape, w * (0.5 / root), hessian=False)[0])
            for w in given(self.bound_weights)
        ]
        return root @ given(self.bound_weights).T, np.stack(grads, axis=1)

    def estimate_target_multipliers(self, delta: FloatArray) -> None:
        """Start the targets' multipliers at each row's first-order estimate for the point
        ``delta`` ``(R, W, 2)``: the least-squares ``mu`` of ``grad effort = sum_i mu_i
        grad g_i - nu grad c_terminal`` (the terminal requirement's share taken out), clipped
        to ``[0, TARGET_PRICE_MAX]``. At a KKT point of the least-effort problem (e.g. an alpha
        plan asked for its own bound) these are its multipliers, so the augmented Lagrangian
        stays there instead of sliding off it from zero multipliers."""
        rows = np.arange(delta.shape[0])
        _, grads = self.target_gradients(delta, rows)
        basis = grads.reshape(len(rows), grads.shape[1], -1)  # (R, G, 2W)
        if self.has_terminal:
            gap = self._final_gap(delta, rows)
            dterm = 2.0 * pull_back(given(self.final_gain)[rows][:, None], gap[:, None])
            basis = np.concatenate([basis, -dterm.reshape(len(rows), 1, -1)], axis=1)
        effort = 2.0 * delta.reshape(len(rows), -1)
        # Normal equations of the small least-squares problems, regularised for a basis that
        # vanishes (a start where no target moves).
        gram = basis @ np.swapaxes(basis, -1, -2)
        gram += (
            1e-12 * (1.0 + np.trace(gram, axis1=1, axis2=2))[:, None, None] * np.eye(gram.shape[-1])
        )
        mu = np.linalg.solve(gram, (basis @ effort[..., None]))[..., 0]
        self.bound_multipliers = np.clip(mu[:, : grads.shape[1]], 0.0, self._price_max(rows))

    def update_multipliers(self, delta: FloatArray) -> FloatArray:
        """One multiplier update; returns each row's violation for the AL's stopping test.

        A target whose multiplier reaches :data:`TARGET_PRICE_MAX` short of the target is
        priced from then on (best effort; its shortfall leaves the stopping test once a point
        was solved so, and stays in :meth:`violation`); one met under its price is not any more.
        """
        base = WindowObjective.update_multipliers(self, delta)  # self.violation: with targets
        if self.has_deviation:
            rows = np.arange(delta.shape[0])
            c = self.deviation_constraints(delta, rows)
            step = self._rho(rows)[:, None] * c
            self.deviation_multipliers = np.maximum(0.0, given(self.deviation_multipliers) + step)
        if not self.has_targets:
            return base
        rows = np.arange(delta.shape[0])
        c = self.target_constraints(delta, rows)
        was = given(self.bound_priced).copy()
        cap = self._price_max(rows)
        mu = np.clip(given(self.bound_multipliers) + self._target_rho(rows) * c, 0.0, cap)
        self.bound_multipliers = np.where(was, cap, mu)
        self.bound_priced = np.where(was, c > 0, (mu >= cap) & (c > 0))
        others = self._deviation_violation(delta, WindowObjective.violation(self, delta))
        shortfall = np.where(was & given(self.bound_priced), 0.0, np.maximum(c, 0.0)).max(axis=1)
        return np.maximum(others, shortfall)


def held_prices(previous: FloatArray | None, multipliers: FloatArray, ctrl: Any) -> FloatArray:
    """The targets' held price caps ``(R, G)`` after a decision (``price_hold``): a run keeps
    the cap its first paying decision set; a run whose target cost nothing so far (multiplier
    0) or was priced at the global cap sets none yet (``TARGET_PRICE_MAX``)."""
    caps = np.full(multipliers.shape, TARGET_PRICE_MAX) if previous is None else previous
    unset = caps >= TARGET_PRICE_MAX
    paying = (multipliers > 0) & (multipliers < TARGET_PRICE_MAX)
    return np.where(unset & paying, ctrl.price_hold * multipliers, caps)
