"""The secrecy objective over a planning window, batched over runs and belief samples.

At step ``t`` with deltas ``delta_t .. delta_{t+W-1}`` (``W = min(H, T - t)``), the planner
predicts the closed loop of eq. (2) with the nominal policy, ``u_k = pi(x_k) + delta_k``, and
linearises it about a reference path (the nominal prediction, then the previous solution):

.. math:: p_{t+k} = p^{ref}_{t+k} + \\sum_{i} G_{k,i}\\, (\\delta_{t+i} - \\delta^{ref}_{t+i}),

with ``G_{k,i} = d p_{t+k} / d delta_{t+i}`` (a 2x2 block per run). For an open-loop policy
(a time schedule) ``G_{k,i} = \\Delta_s (k - 1 - i) I`` and the prediction is exact; for a
state-feedback policy the blocks carry the policy's reaction to the deltas. The objective is P1
(5) without the Taylor approximation, summed over the positions the deltas move
(``p_{t+2} .. p_{t+W+1}``, within the mission) and averaged over belief samples ``m`` with weights
``w_m``:

.. math:: f(\\delta) = \\sum_i \\lVert\\delta_{t+i}\\rVert^2
          + \\alpha \\sum_m w_m \\sum_k \\det J(p^{(m)}_{t+k}).

With ``H = 1`` and one sample this is the one-step problem P1 under certainty equivalence.
Constraints enter by an augmented Lagrangian: a bound on every planned speed, a terminal
requirement, and a clearance from every node (``||p_{t+k} - q_j|| >= c`` for the planned
positions). The clearance keeps the planner away from the point where ``det J`` drops a
coinciding node and jumps (see :mod:`locsec.core.fisher`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, ClassVar, TypeVar

import numpy as np
from numpy.typing import NDArray

# Trusted inputs inside the solvers' loops: the unchecked kernels (the network checked its arrays).
from locsec.core.fisher import det_fim_unchecked as det_fim
from locsec.core.fisher import det_grad_fim_unchecked as det_grad_fim
from locsec.core.fisher import hess_det_fim_unchecked as hess_det_fim
from locsec.errors import ValidationError
from locsec.models.network import Network

__all__ = ["WindowObjective", "given"]

_T = TypeVar("_T")


def given(value: _T | None) -> _T:
    """``value``, an optional field or result of a window objective where its use implies it is
    set (narrowed for the type checker): a constraint's data wherever the constraint is present
    (``has_speed``: ``free_velocities``, ``velocity_gain``; ``has_terminal``: ``final_free``,
    ``final_gain``, ``goal``), its multipliers once :meth:`WindowObjective.init_multipliers`
    ran, ``plan_free`` after ``__post_init__``, a derivative asked for by its order."""
    assert value is not None, "an objective field its constraint needs is not set"
    return value


FloatArray = NDArray[np.float64]


def flatten_gain(gain: FloatArray) -> FloatArray:
    """Gains ``(r, K, W, 2, 2)`` as matrices ``(r, K, 2, 2W)`` acting on flat deltas."""
    r, k, w = gain.shape[:3]
    return gain.transpose(0, 1, 3, 2, 4).reshape(r, k, 2, 2 * w)


def _apply(gain: FloatArray, delta: FloatArray) -> FloatArray:
    """``sum_i G[k, i] delta_i`` for gains ``(r, K, W, 2, 2)`` and deltas ``(r, W, 2)``."""
    return np.matmul(flatten_gain(gain), delta.reshape(delta.shape[0], 1, -1, 1))[..., 0]


def pull_back(gain: FloatArray, g: FloatArray) -> FloatArray:
    """``sum_k G[k, i]^T g_k``: the chain rule back to the deltas, ``(r, W, 2)``."""
    flat = np.matmul(g[:, :, None, :], flatten_gain(gain))[:, :, 0].sum(axis=1)
    return flat.reshape(gain.shape[0], gain.shape[2], 2)


#: Entries of the products ``(rows, K, 2W, 2W)`` that :func:`_sandwich` makes at once before
#: summing over ``K``. A long window's rows are done in blocks within it: the same products and
#: sums (the same bits), without one call of seconds and gigabytes (H = 80 at 100 rows: 1.6 GB
#: and about 5 s, through which an interrupt waited).
SANDWICH_BLOCK_ENTRIES = 1 << 22


def sandwich_block_rows(steps: int, width: int) -> int:
    """Rows of one block of :func:`_sandwich` for ``K = steps`` and ``W = width``."""
    return max(1, SANDWICH_BLOCK_ENTRIES // max(1, int(steps) * (2 * int(width)) ** 2))


def _sandwich(gain: FloatArray, h: FloatArray) -> FloatArray:
    """``sum_k G[k, i]^T H_k G[k, j]``, shape ``(r, W, 2, W, 2)``, in blocks of rows of
    :func:`sandwich_block_rows`."""
    flat = flatten_gain(gain)
    right = np.matmul(h, flat)
    r, k, w = gain.shape[:3]
    out = np.empty((r, 2 * w, 2 * w))
    step = sandwich_block_rows(k, w)
    for lo in range(0, r, step):
        rows = slice(lo, lo + step)
        np.matmul(flat[rows].transpose(0, 1, 3, 2), right[rows]).sum(axis=1, out=out[rows])
    return out.reshape(r, w, 2, w, 2)


@dataclass
class WindowObjective:
    """Objective, gradient and Hessian of the windowed secrecy problem for many runs.

    Parameters
    ----------
    free_positions : ndarray, shape (R, M, K, 2)
        Predicted positions ``p_{t+2} .. p_{t+K+1}`` per belief sample at ``delta = 0`` of the
        linearised prediction.
    sample_weights : ndarray, shape (R, M)
    gain : ndarray, shape (R, K, W, 2, 2)
        ``d p_{t+k+2} / d delta_{t+i}``.
    nodes, rii
        The network.
    alpha : float
    plan_free : ndarray, shape (R, K, 2), optional
        The certainty-equivalent planned positions at ``delta = 0`` (default: sample 0's).
    free_velocities : ndarray, shape (R, L, 2), optional
        Predicted velocities ``v_{t+1} .. v_{t+L}`` at ``delta = 0`` (speed bound).
    velocity_gain : ndarray, shape (R, L, W, 2, 2), optional
    speed_max : float
        Bound on the predicted speed (``inf``: none).
    final_free : ndarray, shape (R, 2), optional
        Predicted final position ``p_T`` at ``delta = 0`` (terminal requirement).
    final_gain : ndarray, shape (R, W, 2, 2), optional
    goal : ndarray, shape (2,) or (R, 2), optional
    radius : float
        Terminal requirement ``||p_T - goal|| <= radius`` (``inf``: none).
    clearance : float
        Every planned position at least this far from every node (0: no requirement).
    network : Network, optional
        The network when its nodes carry sensor models (:mod:`locsec.core.sensing`): ``det J`` and
        its derivatives come from :meth:`Network.det_fim` and its kin (``rii`` is then None).
        A range network (``network.plain``) uses the range kernels with ``nodes`` and ``rii``.
    """

    free_positions: FloatArray
    sample_weights: FloatArray
    gain: FloatArray
    nodes: FloatArray
    rii: FloatArray
    alpha: float
    plan_free: FloatArray | None = None
    free_velocities: FloatArray | None = None
    velocity_gain: FloatArray | None = None
    speed_max: float = np.inf
    final_free: FloatArray | None = None
    final_gain: FloatArray | None = None
    goal: FloatArray | None = None
    radius: float = np.inf
    clearance: float = 0.0
    # Augmented-Lagrangian state: multipliers per run and constraint, and each run's penalty.
    penalty: float | FloatArray = 10.0
    speed_multipliers: FloatArray | None = None
    terminal_multipliers: FloatArray | None = None
    clearance_multipliers: FloatArray | None = None
    #: A wheeled robot's second-order correction (:mod:`locsec.control.sequential`): the
    #: curvature ``C`` ``(R, 2W, 2W)`` that the linear prediction lacks (the Lagrangian's),
    #: about the deltas ``curvature_point`` ``(R, 2W)``; adds ``d^T C d / 2``, ``d = delta -
    #: point``, to the objective. None: the linear model alone.
    curvature: FloatArray | None = None
    curvature_point: FloatArray | None = None

    #: The network, when its nodes carry sensor models (:mod:`locsec.core.sensing`): det J and its
    #: derivatives then come from it. None: the range kernels with ``nodes`` and ``rii``.
    network: Network | None = None

    def __post_init__(self) -> None:
        if self.plan_free is None:
            self.plan_free = self.free_positions[:, 0]
        if self.network is not None and self.network.plain:
            self.network = None  # the range kernels with nodes and rii: the fast path
        if self.network is None and self.rii is None:
            raise ValidationError(
                "network",
                None,
                "a network of sensor models (no range RIIs) must be passed as "
                "WindowObjective(..., network=plant.network)",
            )

    def _det(self, pos: FloatArray) -> FloatArray:
        if self.network is not None:
            return self.network.det_fim_unchecked(pos)
        return det_fim(pos, self.nodes, self.rii)

    def _det_grad(self, pos: FloatArray) -> tuple[FloatArray, FloatArray]:
        """:meth:`_det` and :meth:`_grad` (range nodes: in one pass, the same bits)."""
        if self.network is not None:
            return self.network.det_fim_unchecked(pos), self.network.grad_det_fim_unchecked(pos)
        return det_grad_fim(pos, self.nodes, self.rii)

    def _hess(self, pos: FloatArray) -> FloatArray:
        if self.network is not None:
            return self.network.hess_det_fim_unchecked(pos)
        return hess_det_fim(pos, self.nodes, self.rii)

    @property
    def n_deltas(self) -> int:
        return int(self.gain.shape[2])

    @property
    def n_positions(self) -> int:
        return int(self.gain.shape[1])

    @property
    def has_speed(self) -> bool:
        return bool(np.isfinite(self.speed_max) and self.free_velocities is not None)

    @property
    def has_terminal(self) -> bool:
        return bool(np.isfinite(self.radius) and self.final_free is not None)

    @property
    def has_clearance(self) -> bool:
        return bool(self.clearance > 0 and self.n_positions > 0)

    @property
    def has_constraints(self) -> bool:
        return self.has_speed or self.has_terminal or self.has_clearance

    def init_multipliers(self) -> None:
        """Zero multipliers for every constraint that is present."""
        runs = self.free_positions.shape[0]
        self.penalty = np.broadcast_to(np.asarray(self.penalty, dtype=float), (runs,)).copy()
        if self.has_speed:
            self.speed_multipliers = np.zeros((runs, given(self.free_velocities).shape[1]))
        if self.has_terminal:
            self.terminal_multipliers = np.zeros(runs)
        if self.has_clearance:
            self.clearance_multipliers = np.zeros((runs, self.n_positions, len(self.nodes)))

    # -- predictions -----------------------------------------------------------------------
    def positions(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """Predicted positions ``(r, M, K, 2)`` of every sample for deltas ``(r, W, 2)``."""
        return self.free_positions[rows] + _apply(self.gain[rows], delta)[:, None]

    def plan_positions(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """Planned (certainty-equivalent) positions ``(r, K, 2)``."""
        return given(self.plan_free)[rows] + _apply(self.gain[rows], delta)

    def _worst(self) -> bool:
        """Planning against the worst of the drawn node sets (:mod:`locsec.models.uncertain`)."""
        return getattr(self.network, "mode", None) == "worst"

    def _worst_terms(self, delta: FloatArray, rows: NDArray[np.intp], order: int) -> tuple:
        """The worst node set's window cost ``M_q(S_1 .. S_K)``, ``S_k = sum_m w_m sum_t
        det J_k(p_t)`` (one true node set for the whole window: the power mean of the members'
        window costs, not of each position's), with its gradient (and Hessian) in the deltas."""
        net: Any = self.network  # a NetworkEnsemble in worst mode (see _worst)
        pos = self.positions(delta, rows)
        weights, gain = self.sample_weights[rows], self.gain[rows]
        members = net.members
        totals = np.stack(
            [np.einsum("rm,rm->r", weights, m.det_fim_unchecked(pos).sum(axis=-1)) for m in members]
        )
        value, c = net._weights(totals)  # (r,), (K, r)
        if order == 0:
            return (value,)
        grads = np.stack(
            [
                pull_back(gain, np.einsum("rm,rmkc->rkc", weights, m.grad_det_fim_unchecked(pos)))
                for m in members
            ]
        )  # (K, r, W, 2)
        grad = np.einsum("kr,krwc->rwc", c, grads)
        if order == 1:
            return value, grad
        hess = sum(
            c[k][:, None, None, None, None]
            * _sandwich(gain, np.einsum("rm,rmkcd->rkcd", weights, m.hess_det_fim_unchecked(pos)))
            for k, m in enumerate(members)
        )
        c_over_s, inv_mean = net._curvature(totals, value)  # the power mean's curvature
        outer = np.einsum("kr,krwc,krvd->rwcvd", c_over_s, grads, grads)
        mean_outer = np.einsum("r,rwc,rvd->rwcvd", inv_mean, grad, grad)
        return value, grad, hess + (float(net.power) - 1.0) * (outer - mean_outer)

    def secrecy_cost(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """``alpha * sum_m w_m sum_k det J(p_{t+k})``, shape ``(r,)``."""
        if self._worst():
            return self.alpha * self._worst_terms(delta, rows, 0)[0]
        det = self._det(self.positions(delta, rows)).sum(axis=-1)
        return self.alpha * np.einsum("rm,rm->r", self.sample_weights[rows], det)

    def secrecy(self, delta: FloatArray, rows: NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
        """The secrecy term and its gradient ``(r, W, 2)`` (subclasses change the term)."""
        if self._worst():
            value, grad = self._worst_terms(delta, rows, 1)
            return self.alpha * value, self.alpha * grad
        pos = self.positions(delta, rows)
        weights = self.sample_weights[rows]
        det, grad_pos = self._det_grad(pos)  # (r, M, K), (r, M, K, 2)
        value = self.alpha * np.einsum("rm,rm->r", weights, det.sum(axis=-1))
        weighted = np.einsum("rm,rmkc->rkc", weights, grad_pos)
        return value, self.alpha * pull_back(self.gain[rows], weighted)

    def secrecy_hessian(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """Hessian ``(r, W, 2, W, 2)`` of :meth:`secrecy`."""
        if self._worst():
            return self.alpha * self._worst_terms(delta, rows, 2)[2]
        hess_pos = self._hess(self.positions(delta, rows))
        weighted = np.einsum("rm,rmkcd->rkcd", self.sample_weights[rows], hess_pos)
        return self.alpha * _sandwich(self.gain[rows], weighted)

    def value(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """The objective without constraint terms (with the curvature correction), ``(r,)``."""
        value = np.sum(delta * delta, axis=(1, 2)) + self.secrecy(delta, rows)[0]
        if self.curvature is not None:
            value = value + self._curved(delta.reshape(delta.shape[0], -1), rows)[0]
        return value

    def _curved(self, flat: FloatArray, rows: NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
        """The second-order correction ``d^T C d / 2`` and its gradient ``C d``."""
        d = flat - given(self.curvature_point)[rows]
        cd = np.einsum("rij,rj->ri", given(self.curvature)[rows], d)
        return 0.5 * np.einsum("ri,ri->r", d, cd), cd

    def _velocity(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        return given(self.free_velocities)[rows] + _apply(given(self.velocity_gain)[rows], delta)

    def _final_gap(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        final = (
            given(self.final_free)[rows]
            + _apply(given(self.final_gain)[rows][:, None], delta)[:, 0]
        )
        return final - np.broadcast_to(given(self.goal), given(self.final_free).shape)[rows]

    def _node_gaps(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """``p_{t+k} - q_j`` for the planned positions, ``(r, K, S, 2)``."""
        return self.plan_positions(delta, rows)[:, :, None, :] - self.nodes

    def constraint_values(
        self, delta: FloatArray, rows: NDArray[np.intp]
    ) -> tuple[FloatArray | None, FloatArray | None, FloatArray | None]:
        """Speed ``||v||^2 - v_max^2`` ``(r, L)``, terminal ``(r,)`` and clearance
        ``c^2 - ||p - q_j||^2`` ``(r, K, S)`` constraints (<= 0: met)."""
        speed = terminal = clear = None
        if self.has_speed:
            vel = self._velocity(delta, rows)
            speed = np.sum(vel * vel, axis=-1) - self.speed_max**2
        if self.has_terminal:
            gap = self._final_gap(delta, rows)
            terminal = np.sum(gap * gap, axis=-1) - self.radius**2
        if self.has_clearance:
            gaps = self._node_gaps(delta, rows)
            clear = self.clearance**2 - np.sum(gaps * gaps, axis=-1)
        return speed, terminal, clear

    def violation(self, delta: FloatArray) -> FloatArray:
        """Largest constraint violation per row, in the constraints' own units (metres for the
        clearance and the terminal radius, m/s for the speed); 0 when every constraint holds."""
        rows = np.arange(delta.shape[0])
        out = np.zeros(delta.shape[0])
        if self.has_speed:
            vel = self._velocity(delta, rows)
            out = np.maximum(out, (np.linalg.norm(vel, axis=-1) - self.speed_max).max(axis=1))
        if self.has_terminal:
            out = np.maximum(
                out, np.linalg.norm(self._final_gap(delta, rows), axis=-1) - self.radius
            )
        if self.has_clearance:
            dist = np.linalg.norm(self._node_gaps(delta, rows), axis=-1)
            out = np.maximum(out, (self.clearance - dist).max(axis=(1, 2)))
        return np.maximum(out, 0.0)

    # -- the solver's interface ------------------------------------------------------------
    def __call__(self, flat: FloatArray, rows: NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
        """Objective (augmented Lagrangian if constrained) and gradient for flat deltas."""
        delta = flat.reshape(flat.shape[0], self.n_deltas, 2)
        secrecy, secrecy_grad = self.secrecy(delta, rows)
        value = np.sum(delta * delta, axis=(1, 2)) + secrecy
        grad = 2.0 * delta + secrecy_grad
        if self.curvature is not None:
            extra, extra_grad = self._curved(flat, rows)
            value, grad = value + extra, grad + extra_grad.reshape(grad.shape)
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
        hess = np.array(self.secrecy_hessian(delta, rows), dtype=float)
        hess += 2.0 * np.einsum("ij,cd->icjd", np.eye(w), np.eye(2))[None]
        rho = self._rho(rows)
        eye2 = np.eye(2)
        if self.has_speed:
            vel = self._velocity(delta, rows)
            c = np.sum(vel * vel, axis=-1) - self.speed_max**2
            hinge = np.maximum(0.0, c + given(self.speed_multipliers)[rows] / rho[:, None])
            on = rho[:, None] * (hinge > 0)
            dc = 2.0 * np.einsum("rlicd,rlc->rlid", given(self.velocity_gain)[rows], vel)
            hess += np.einsum("rl,rlid,rljf->ridjf", on, dc, dc)
            weight = rho[:, None] * hinge
            hess += 2.0 * _sandwich(given(self.velocity_gain)[rows], weight[..., None, None] * eye2)
        if self.has_terminal:
            gain = given(self.final_gain)[rows][:, None]
            gap = self._final_gap(delta, rows)
            c = np.sum(gap * gap, axis=-1) - self.radius**2
            hinge = np.maximum(0.0, c + given(self.terminal_multipliers)[rows] / rho)
            on = rho * (hinge > 0)
            dc = 2.0 * pull_back(gain, gap[:, None])
            hess += np.einsum("r,rid,rjf->ridjf", on, dc, dc)
            hess += 2.0 * _sandwich(gain, (rho * hinge)[:, None, None, None] * eye2)
        if self.has_clearance:
            gain = self.gain[rows]
            gaps = self._node_gaps(delta, rows)  # (r, K, S, 2)
            c = self.clearance**2 - np.sum(gaps * gaps, axis=-1)
            hinge = np.maximum(
                0.0, c + given(self.clearance_multipliers)[rows] / rho[:, None, None]
            )
            on = rho[:, None, None] * (hinge > 0)
            # d c_kj / d delta = -2 G_k^T (p_k - q_j); second derivative -2 G_k^T G_k.
            outer = np.einsum("rks,rksc,rkse->rkce", on, gaps, gaps)
            hess += 4.0 * _sandwich(gain, outer)
            weight = (rho[:, None, None] * hinge).sum(axis=2)
            hess -= 2.0 * _sandwich(gain, weight[..., None, None] * eye2)
        hess = hess.reshape(r, 2 * w, 2 * w)
        return hess if self.curvature is None else hess + given(self.curvature)[rows]

    def _lagrangian_terms(
        self, delta: FloatArray, rows: NDArray[np.intp]
    ) -> tuple[FloatArray, FloatArray]:
        """``(rho/2) sum [max(0, c + mu/rho)^2 - (mu/rho)^2]`` and its gradient."""
        rho_rows = self._rho(rows)
        value = np.zeros(delta.shape[0])
        grad = np.zeros_like(delta)

        def add(c: FloatArray, mu: FloatArray, axes: tuple[int, ...]) -> FloatArray:
            rho = rho_rows.reshape(-1, *[1] * (c.ndim - 1))
            hinge = np.maximum(0.0, c + mu / rho)
            value[:] += 0.5 * rho_rows * np.sum(hinge**2 - (mu / rho) ** 2, axis=axes)
            return rho * hinge

        if self.has_speed:
            vel = self._velocity(delta, rows)
            c = np.sum(vel * vel, axis=-1) - self.speed_max**2
            weight = add(c, given(self.speed_multipliers)[rows], (1,))
            grad += pull_back(given(self.velocity_gain)[rows], 2.0 * weight[..., None] * vel)
        if self.has_terminal:
            gap = self._final_gap(delta, rows)
            c = np.sum(gap * gap, axis=-1) - self.radius**2
            weight = add(c[:, None], given(self.terminal_multipliers)[rows][:, None], (1,))[:, 0]
            grad += pull_back(
                given(self.final_gain)[rows][:, None], (2.0 * weight[:, None] * gap)[:, None]
            )
        if self.has_clearance:
            gaps = self._node_gaps(delta, rows)
            c = self.clearance**2 - np.sum(gaps * gaps, axis=-1)
            weight = add(c, given(self.clearance_multipliers)[rows], (1, 2))
            grad -= pull_back(self.gain[rows], 2.0 * np.einsum("rks,rksc->rkc", weight, gaps))
        return value, grad

    def complementarity(
        self, delta: FloatArray, rows: NDArray[np.intp] | None = None
    ) -> FloatArray:
        """The augmented-Lagrangian complementarity measure ``max |max(c, -mu/rho)|`` per row.

        Zero exactly when every constraint holds and each multiplier is zero wherever its
        constraint is slack; with a small augmented-Lagrangian gradient this makes the point
        a KKT point of the constrained problem (Birgin and Martinez, 2014, ch. 4).
        """
        rows = np.arange(delta.shape[0]) if rows is None else np.asarray(rows)
        rho = self._rho(rows)
        out = np.zeros(delta.shape[0])
        for c, mu in zip(
            self.constraint_values(delta, rows),
            (self.speed_multipliers, self.terminal_multipliers, self.clearance_multipliers),
            strict=True,
        ):
            if c is None:
                continue
            scale = rho.reshape(-1, *[1] * (c.ndim - 1))
            gap = np.abs(np.maximum(c, -given(mu)[rows] / scale)).reshape(len(rows), -1)
            out = np.maximum(out, gap.max(axis=1, initial=0.0))
        return out

    def update_multipliers(self, delta: FloatArray) -> FloatArray:
        """One augmented-Lagrangian multiplier update; returns each row's violation."""
        rows = np.arange(delta.shape[0])
        speed, terminal, clear = self.constraint_values(delta, rows)
        rho = self._rho(rows)
        if speed is not None:
            self.speed_multipliers = np.maximum(
                0.0, given(self.speed_multipliers) + rho[:, None] * speed
            )
        if terminal is not None:
            self.terminal_multipliers = np.maximum(
                0.0, given(self.terminal_multipliers) + rho * terminal
            )
        if clear is not None:
            self.clearance_multipliers = np.maximum(
                0.0, given(self.clearance_multipliers) + rho[:, None, None] * clear
            )
        return self.violation(delta)

    def _rho(self, rows: NDArray[np.intp]) -> FloatArray:
        """Each row's penalty, ``(r,)``."""
        return np.broadcast_to(np.asarray(self.penalty, dtype=float), (self.gain.shape[0],))[rows]

    #: Fields with one entry per run (tiled by :meth:`tile`).
    PER_RUN: ClassVar[tuple[str, ...]] = (
        "free_positions",
        "sample_weights",
        "gain",
        "plan_free",
        "free_velocities",
        "velocity_gain",
        "final_free",
        "final_gain",
        "goal",
        "penalty",
        "speed_multipliers",
        "terminal_multipliers",
        "clearance_multipliers",
        "curvature",
        "curvature_point",
    )

    def _per_run_arrays(self) -> dict[str, Any]:
        """Every per-run field as an array with one leading entry per run."""
        n = self.free_positions.shape[0]
        arrays = {}
        for name in self.PER_RUN:
            value = getattr(self, name)
            if value is None:
                continue
            value = np.asarray(value, dtype=float)
            if name == "goal":
                value = np.broadcast_to(value, (n, 2))
            elif name == "penalty":
                value = np.broadcast_to(value, (n,))
            arrays[name] = value
        return arrays

    def take(self, runs: NDArray[np.intp]) -> WindowObjective:
        """The problem of the given runs only."""
        return replace(self, **{k: v[runs] for k, v in self._per_run_arrays().items()})

    def tile(self, copies: int) -> WindowObjective:
        """The same problem repeated ``copies`` times along the run axis (one copy per start)."""
        arrays = self._per_run_arrays()
        tiled: dict[str, Any] = {k: np.concatenate([v] * copies) for k, v in arrays.items()}
        return replace(self, **tiled)
