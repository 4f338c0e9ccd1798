"""The mission: where the agent must end, and the filter that keeps every controller to it.

The letter's controllers bend the nominal policy with no regard for where the mission ends:
at alpha = 4.5 the letter's runs end 25 m from the end of a 30 m path. A mission
(``[mission] arrive_within = R``) requires the final position ``p_T`` within ``R`` metres of the
goal (default: the nominal policy's noise-free end point from the start), predicted from the
agent's *own* state estimate (it knows where it is; the secrecy terms keep using its emulation
of the adversary's belief).

Every controller honours it through :func:`mission_filter`, applied by the rollout after the
controller's decision (and inside the safety filter's projection when there is one):

- the final position, predicted from the agent's own state along the noise-free closed loop of
  the nominal policy, is affine in this step's change, ``p_T = f_t + G_t delta_t`` (eq. (2):
  ``G_t = (T - 1 - t) dt I`` for an open-loop nominal; a state-feedback nominal's reaction
  through its Jacobian);
- the change is projected (least squares: the smallest modification of the controller's answer)
  onto the *terminal-feasible* set ``||f_t + G_t delta_t - goal|| <= rho_t``, where
  ``rho_t = R - m + C_t``: ``m`` covers the disturbance that no later decision can correct
  (four standard deviations of the final position's spread after the last decision that moves
  it), and ``C_t = c sum_{k>t} s_min(G_k)`` is what the later decisions can still correct with
  changes of norm at most ``c = correction_max`` (``s_min``: the smallest singular value). A
  step that meets the set leaves the next one a non-empty set (by induction, in the noise-free
  prediction), so the mission never becomes infeasible through an earlier step;
- controllers that plan the arrival themselves (the optimising controllers, with a finite
  ``terminal_radius``) are projected only at the last step that moves ``p_T``
  (``C_t = inf`` before it): their plan already keeps the end reachable.

The letter's scenario has no mission (``arrive_within = inf``), so that it reproduces the letter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.errors import ValidationError, require_finite
from locsec.models.dynamics import DoubleIntegrator, JacobianModel
from locsec.models.policies import policy_jacobian

if TYPE_CHECKING:  # the plant module imports this one's Mission
    from locsec.models.plant import Plant

__all__ = [
    "MARGIN_SIGMAS",
    "Mission",
    "TerminalPrediction",
    "mission_filter",
    "mission_rows",
    "nominal_inputs",
    "nominal_path",
    "plans_arrival",
    "project_terminal",
    "terminal_prediction",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: The margin ``m`` kept for the disturbance after the last decision that moves ``p_T``: this
#: many standard deviations of the largest axis of its spread (a 2-D Gaussian stays inside
#: four standard deviations of its largest axis with probability above 0.9996).
MARGIN_SIGMAS = 4.0
#: Sides of the inscribed polygon that stands for the terminal disc in a QP (a box ``D`` or
#: safety rows): the polygon lies inside the disc, so meeting it meets the disc.
POLYGON_SIDES = 16
#: Below this norm (relative to the largest) a gain ``G_k`` moves nothing: ``p_T`` does not
#: depend on that step's change (eq. (2): the last step moves only the velocity).
_NO_GAIN = 1e-12


@dataclass(frozen=True)
class Mission:
    """Where the mission must end (``[mission]``).

    Parameters
    ----------
    arrive_within : float
        The final position ``p_T`` must lie within this distance (metres) of ``goal``
        (``inf``: no requirement, the letter).
    goal : (float, float)
        The end point (metres): the nominal policy's noise-free end point from the start unless
        the scenario gives one (:func:`nominal_path`).
    correction_max : float
        The largest change norm (m/s^2 for eq. (2)) the terminal-feasible set assumes each later
        decision may spend on correcting the end (``C_t`` of the module docstring): the
        nominal policy's largest input norm along its noise-free path unless given. 0: no later
        correction is counted on (every step keeps the end within reach by itself).
    """

    arrive_within: float = math.inf
    goal: tuple[float, float] = (0.0, 0.0)
    correction_max: float = 1.0

    def __post_init__(self) -> None:
        radius = self.arrive_within
        if isinstance(radius, bool) or math.isnan(float(radius)) or float(radius) <= 0:
            raise ValidationError("arrive_within", radius, "must be > 0 (inf for none)")
        goal = tuple(float(v) for v in self.goal)
        if len(goal) != 2:
            raise ValidationError("goal", self.goal, "must be [x, y]")
        require_finite("goal", goal)
        c = float(self.correction_max)
        if isinstance(self.correction_max, bool) or not math.isfinite(c) or c < 0:
            raise ValidationError("correction_max", self.correction_max, "must be finite, >= 0")
        object.__setattr__(self, "arrive_within", float(radius))
        object.__setattr__(self, "goal", goal)
        object.__setattr__(self, "correction_max", c)

    @property
    def is_free(self) -> bool:
        """No requirement (``arrive_within = inf``)."""
        return math.isinf(self.arrive_within)


def nominal_path(plant: Plant, start: ArrayLike) -> FloatArray:
    """The noise-free closed loop of the nominal policy: states ``(T+1, 4)``.

    ``x_0 = start``, ``x_{t+1} = plant.dynamics.step(x_t, pi(t, x_t))``: eq. (2) without the
    disturbance, the policy fed the true state, no secrecy change and no safety filter (the
    path the agent would follow if no one watched).
    """
    x = np.asarray(start, dtype=float).reshape(1, -1)
    states = [x[0]]
    for t in range(plant.steps):
        x = plant.dynamics.step(x, plant.policy(t, x))
        states.append(x[0])
    return np.stack(states)


def nominal_inputs(plant: Plant, states: FloatArray) -> FloatArray:
    """The nominal policy's inputs ``(T, 2)`` along its noise-free path ``states``."""
    return np.concatenate([plant.policy(t, states[t : t + 1]) for t in range(plant.steps)])


def plans_arrival(controller: Any) -> bool:
    """Whether ``controller`` plans the arrival itself (a finite ``terminal_radius``): the
    rollout then projects only its last change that moves ``p_T`` (see the module docstring)."""
    return math.isfinite(float(getattr(controller, "terminal_radius", math.inf)))


@dataclass(frozen=True)
class TerminalPrediction:
    """The final position as an affine function of this step's change, for every run.

    Attributes
    ----------
    free : ndarray, shape (R, 2)
        ``f_t``: ``p_T`` with no change now nor later.
    gain : ndarray, shape (R, 2, 2)
        ``G_t = d p_T / d delta_t``.
    capacity : ndarray, shape (R,)
        ``sum_{k > t} s_min(G_k)``: how far later changes of unit norm can move ``p_T``.
    margin : ndarray, shape (R,)
        ``m``: :data:`MARGIN_SIGMAS` standard deviations of the largest axis of ``p_T``'s spread
        after the last decision that moves it (disturbance and the agent's own error then).
    moves : ndarray of bool, shape (R,)
        Whether this step's change moves ``p_T`` at all.
    last : bool
        Whether no later step moves ``p_T`` (the last correction).
    """

    free: FloatArray
    gain: FloatArray
    capacity: FloatArray
    margin: FloatArray
    moves: BoolArray
    last: bool

    def off(self, mission: Mission, delta: FloatArray, planned: bool = False) -> BoolArray:
        """Where the change ``delta`` ``(R, 2)`` leaves the predicted end out of reach: farther
        from the goal than ``arrive_within`` plus what later changes can correct (``rho_t``
        without the margin, which only keeps a reserve for the disturbance)."""
        rho = _radius(mission, self, planned) + self.margin
        end = self.free + np.einsum("rij,rj->ri", self.gain, delta)
        gap = np.linalg.norm(end - np.asarray(mission.goal), axis=-1)
        return gap > _slack(rho)


def terminal_prediction(
    plant: Plant, t: int, own: FloatArray, nominal: FloatArray, self_std: float = 0.0
) -> TerminalPrediction:
    """:class:`TerminalPrediction` of step ``t`` from the agent's own states ``own`` ``(R, 4)``
    and this step's nominal input ``nominal`` ``(R, 2)``.

    The closed loop ``u_k = pi(k, x_k)`` (``k > t``; ``u_t = nominal``) is run noise-free from
    ``own`` to the mission's end and linearised along that path (exact for eq. (2) with an
    open-loop or affine nominal; a wheeled robot's through its state and input Jacobians).
    """
    dyn, steps = plant.dynamics, plant.steps
    runs = own.shape[0]
    if not isinstance(dyn, DoubleIntegrator | JacobianModel):
        raise ValidationError(
            "plant.dynamics", type(dyn).__name__, "gives no Jacobians of its step to predict p_T"
        )
    x = own
    phis: list[FloatArray] = []
    bees: list[FloatArray] = []
    for k in range(t, steps):
        u = nominal if k == t else plant.policy(k, x)
        if isinstance(dyn, DoubleIntegrator):  # eq. (2): constant A and B
            a, b = np.broadcast_to(dyn.a, (runs, 4, 4)), np.broadcast_to(dyn.b, (runs, 4, 2))
        else:
            a, b = dyn.state_jacobian(x, u), dyn.input_jacobian(x, u)
        # x_{k+1} = f(x_k, pi(x_k)): the policy reacts to the state from the next step on.
        phi = a if k == t else a + b @ policy_jacobian(plant.policy, k, x)
        phis.append(phi)
        bees.append(b)
        x = dyn.step(x, u)
    # Backwards: psi_k = d x_T / d x_{k+1}, so that G_k = [psi_k b_k]_p.
    psi = np.broadcast_to(np.eye(4), (runs, 4, 4)).copy()
    gains: list[FloatArray] = [np.empty(0)] * len(phis)
    psis: list[FloatArray] = [np.empty(0)] * len(phis)
    for i in range(len(phis) - 1, -1, -1):
        psis[i] = psi
        gains[i] = (psi @ bees[i])[:, :2, :]
        psi = psi @ phis[i]
    norms = [np.linalg.norm(g, ord=2, axis=(1, 2)) for g in gains]
    scale = max([float(n.max()) for n in norms] + [0.0])
    moving = [n > _NO_GAIN * max(scale, 1.0) for n in norms]
    last_moving = max((i for i, m in enumerate(moving) if m.any()), default=-1)
    # The disturbance after the last decision that moves p_T, and the agent's error then.
    q = np.asarray(dyn.q, dtype=float)
    cov = np.zeros((runs, 2, 2))
    first = max(last_moving, 0)
    for i in range(first, len(phis)):
        tail = psis[i][:, :2, :]
        cov += tail @ q @ np.swapaxes(tail, -1, -2)
    if self_std > 0 and last_moving >= 0:
        # The agent's own error at that decision moves its prediction by psi_(T, k) e.
        whole = psis[last_moving] @ phis[last_moving]
        cov += self_std**2 * whole[:, :2, :] @ np.swapaxes(whole[:, :2, :], -1, -2)
    spread = np.sqrt(np.clip(np.linalg.eigvalsh(cov)[:, -1], 0.0, None))
    capacity = np.zeros(runs)
    for i in range(1, len(phis)):
        capacity += np.linalg.svd(gains[i], compute_uv=False)[:, -1]
    return TerminalPrediction(
        free=x[:, :2].copy(),
        gain=gains[0] if gains else np.zeros((runs, 2, 2)),
        capacity=capacity,
        margin=MARGIN_SIGMAS * spread,
        moves=moving[0] if moving else np.zeros(runs, bool),
        last=last_moving <= 0,
    )


def _slack(rho: FloatArray) -> FloatArray:
    """``rho`` with room for rounding: a change projected onto the boundary, predicted again
    from the state it led to, lands on it up to rounding (1e-9 relative)."""
    return rho + 1e-9 * (1.0 + np.where(np.isfinite(rho), rho, 0.0))


def _radius(mission: Mission, pred: TerminalPrediction, planned: bool) -> FloatArray:
    """``rho_t``: the terminal-feasible radius of this step (module docstring)."""
    base = np.maximum(mission.arrive_within - pred.margin, 0.0)
    if planned and not pred.last:
        return np.full(base.shape, np.inf)
    return base + mission.correction_max * pred.capacity


def project_terminal(
    mission: Mission, pred: TerminalPrediction, target: FloatArray, planned: bool = False
) -> tuple[FloatArray, BoolArray]:
    """The change nearest to ``target`` ``(R, 2)`` whose predicted end lies within ``rho_t``.

    Exact (least squares) for a gain that is a multiple of the identity (eq. (2)); for another
    gain the step along the line to the nearest feasible point of the ellipse found by
    bisection on the multiplier of ``||f + G d - goal||^2 <= rho^2``. Returns the change and
    where the end could not be brought within ``rho_t`` (no gain: this step does not move it).
    """
    rho = _radius(mission, pred, planned)
    goal = np.asarray(mission.goal)
    gap = pred.free + np.einsum("rij,rj->ri", pred.gain, target) - goal
    outside = (np.linalg.norm(gap, axis=-1) > _slack(rho)) & np.isfinite(rho)
    delta = target.copy()
    missed = outside & ~pred.moves
    todo = np.flatnonzero(outside & pred.moves)
    if todo.size == 0:
        return delta, missed
    g, f, c, r = pred.gain[todo], pred.free[todo] - goal, target[todo], rho[todo]
    # min ||d - c||^2 s.t. ||f + G d||^2 <= r^2: d(lam) = (I + lam G^T G)^{-1} (c - lam G^T f),
    # ||f + G d(lam)|| decreasing in lam; bisection on lam in log space, vectorised.
    gtg = np.swapaxes(g, -1, -2) @ g
    gtf = np.einsum("rji,rj->ri", g, f)
    eye = np.eye(2)

    def point(lam: FloatArray) -> FloatArray:
        m = eye + lam[:, None, None] * gtg
        return np.linalg.solve(m, (c - lam[:, None] * gtf)[..., None])[..., 0]

    def excess(lam: FloatArray) -> FloatArray:
        d = point(lam)
        return np.linalg.norm(f + np.einsum("rij,rj->ri", g, d), axis=-1) - r

    lo, hi = np.zeros(todo.size), np.ones(todo.size)
    for _ in range(200):  # grow hi until feasible (the limit lam -> inf is the min-norm point)
        grow = excess(hi) > 0
        if not grow.any():
            break
        hi[grow] *= 16.0
    for _ in range(100):
        mid = np.sqrt(lo * hi) if np.all(lo > 0) else 0.5 * (lo + hi)
        over = excess(mid) > 0
        lo, hi = np.where(over, mid, lo), np.where(over, hi, mid)
    delta[todo] = point(hi)
    return delta, missed


def mission_rows(
    mission: Mission, pred: TerminalPrediction, planned: bool = False
) -> tuple[FloatArray, FloatArray]:
    """The terminal-feasible set as linear rows ``A delta <= b`` ``(R, M, 2)``, ``(R, M)``: an
    inscribed polygon of :data:`POLYGON_SIDES` sides of the disc ``||f + G d - goal|| <= rho``
    (sufficient), for a projection that also meets a box or safety rows. Rows of runs with no
    requirement at this step have ``b = inf`` (absent)."""
    rho = _radius(mission, pred, planned)
    angles = 2.0 * np.pi * np.arange(POLYGON_SIDES) / POLYGON_SIDES
    normals = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (M, 2)
    # n . (f + G d - goal) <= rho cos(pi / M)  <=>  (n G) d <= rho cos - n . (f - goal)
    a = np.einsum("mi,rij->rmj", normals, pred.gain)
    inner = rho * math.cos(math.pi / POLYGON_SIDES)
    b = inner[:, None] - (pred.free - np.asarray(mission.goal)) @ normals.T
    absent = ~np.isfinite(rho) | ~pred.moves
    b[absent] = np.inf
    a[absent] = 0.0
    return a, b


#: Re-linearisations of a wheeled robot's (nonlinear) prediction around the projected change.
RELINEARISE = 6


def mission_filter(
    mission: Mission,
    plant: Plant,
    t: int,
    own: FloatArray,
    nominal: FloatArray,
    target: FloatArray,
    d_max: float = math.inf,
    planned: bool = False,
    self_std: float = 0.0,
) -> tuple[FloatArray, BoolArray]:
    """``target`` ``(R, 2)`` projected onto step ``t``'s terminal-feasible set and the box
    ``|delta_i| <= d_max``; returns the change and where the end is out of reach
    (:meth:`TerminalPrediction.off`).

    The later corrections the set counts on are capped by the box (a change of norm ``D``
    fits in it in every direction). Eq. (2)'s prediction is affine in the change: one
    projection is exact. A wheeled robot's is not: the prediction is linearised again around
    the projected change, :data:`RELINEARISE` times at most.
    """
    if math.isfinite(d_max) and d_max < mission.correction_max:
        mission = Mission(mission.arrive_within, mission.goal, d_max)
    linear = hasattr(plant.dynamics, "a")
    ref = np.zeros_like(target)
    delta = target
    for _ in range(1 if linear else RELINEARISE):
        pred = terminal_prediction(plant, t, own, nominal + ref, self_std)
        if math.isfinite(d_max):
            from locsec.core.qp import solve_qp

            a, b = mission_rows(mission, pred, planned)
            step = solve_qp(target - ref, a, b, -d_max - ref, d_max - ref, kernel="numpy").delta
        else:
            step = project_terminal(mission, pred, target - ref, planned)[0]
        delta = ref + step
        if linear or np.max(np.abs(step), initial=0.0) <= 1e-9 * (1.0 + np.abs(ref).max()):
            break
        ref = delta
    pred = terminal_prediction(plant, t, own, nominal + delta, self_std)
    return delta, pred.off(mission, np.zeros_like(delta), planned)
