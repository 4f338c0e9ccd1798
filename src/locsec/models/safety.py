r"""Safety constraints on the secrecy change: keep-out zones, a speed limit and an input limit.

Every constraint becomes a linear inequality ``a . delta_t <= b`` on the change ``delta_t`` of
eq. (4), per run and step, so that the letter's P2 (13) stays a QP
(:func:`locsec.core.qp.solve_p2` solves it exactly). The rows come from
:meth:`Safety.constraints`; the QP knows nothing of zones.

Timing (eq. (2)): with ``u_t = pi_t + delta_t``,

.. math:: p_{t+1} = p_t + \Delta_s v_t, \qquad
          p_{t+2} = p_t + 2\Delta_s v_t + \Delta_s(\pi_t + \delta_t), \qquad
          v_{t+1} = v_t + \pi_t + \delta_t,

so ``delta_t`` first moves the position two steps later (``d p_{t+2} / d delta_t = dt I``) and
the velocity one step later.

Keep-out zones: a discrete-time high-order control barrier function
--------------------------------------------------------------------
Each zone ``Z`` (a disc or a convex polygon) has the barrier

.. math:: h(p) = \operatorname{sd}_Z(p) - m,

the signed Euclidean distance to the zone (positive outside, minus the depth inside) less the
``margin`` ``m``; ``h >= 0`` is the safe set. ``h(p_{t+2})`` is the first barrier value that
``delta_t`` moves: relative degree 2. With ``psi_0 = h``,
``psi_1(k) = h_{k+1} - (1 - g_1) h_k`` and the condition ``psi_1(k+1) >= (1 - g_2) psi_1(k)``
(the discrete-time high-order CBF of Xiong, Zhai and Zhang, 2022; the MPC-DCBF of Zeng, Zhang
and Sreenath, 2021), the step ``t`` must satisfy

.. math:: h(p_{t+2}) \ge (2 - g_1 - g_2)\, h(p_{t+1}) - (1 - g_1)(1 - g_2)\, h(p_t).
   :label: hocbf

*Why it keeps the agent out.* If :eq:`hocbf` holds at every step (no noise), then
``psi_1(k) >= (1 - g_2)^k psi_1(0)`` and ``h_{k+1} >= (1 - g_1) h_k + psi_1(k)``, so
``h_0 >= 0`` and ``psi_1(0) = h_1 - (1 - g_1) h_0 >= 0`` give ``h_k >= 0`` for every ``k``,
for gains ``0 < g_1, g_2 <= 1``. (``psi_1(0) >= 0`` asks that the position one step ahead, which
no input can change any more, is not already too close.)

*Linearisation.* The signed distance to a convex set is convex (the supremum of the affine
functions ``n . p - sigma_Z(n)`` over unit ``n``), so with ``g`` a (sub)gradient of
``sd_Z`` at the nominal prediction ``p^ = p_t + 2 dt v_t + dt pi_t``,

.. math:: h(p^ + \Delta_s \delta) \ge h(p^) + \Delta_s\, g \cdot \delta .

Requiring the right-hand side to satisfy :eq:`hocbf` is one linear row,
``-g . delta <= (h(p^) - rhs) / dt``, and it implies the exact condition: the linearisation only
makes the constraint conservative, by at most ``dt^2 ||delta||^2 / (2 d)`` for a disc (``d`` the
distance from its centre), and not at all for a polygon's edge region. ``g`` is the unit vector
from the zone's nearest point to ``p^`` outside the zone, and the outward normal of the nearest
edge inside (for a disc, the radial unit vector): the supporting half-plane of the zone at the
point nearest to the predicted position. The barrier values at ``p_t`` and ``p_{t+1}`` are exact.

*Default gains* ``g_1 = g_2 = 0.5`` (:data:`DEFAULT_GAINS`). With ``g_1 = g_2 = g`` and the
condition met with equality the barrier follows the critically damped recursion
``Delta^2 h_k = -2 g Delta h_k - g^2 h_k``: a head-on approach at speed ``s`` towards a wall is
first constrained at ``h < 2 s dt / g`` and needs a braking input of at most ``kappa(g) s`` per
step, with ``kappa = 0.13, 0.25, 0.45, 1`` for ``g = 0.3, 0.5, 0.8, 1`` (``g = 1`` only asks
``h(p_{t+2}) >= 0`` and may need the whole speed cancelled in one step). ``g = 0.5`` asks a
quarter of the approach speed per step (1-1.5 at the letter's peak speeds of 4-6 m/s, within
its own nominal inputs of up to 2) and starts braking four steps' travel away; smaller gains
start earlier and brake more gently, which suits a tight input limit.

Speed and input limits
----------------------
``||v_{t+1}|| <= speed_max`` is imposed directly (``delta_t`` moves ``v_{t+1}``), through the
inscribed regular polygon of ``sides`` sides (outward normals at angles ``2 pi k / sides``,
offset ``speed_max cos(pi / sides)``): it lies inside the disc, so the true speed never exceeds
the limit, and it cuts at most the fraction ``1 - cos(pi / sides)`` off it (7.6 % for the
default 8 sides, 1.9 % for 16). ``u_max`` bounds the total input ``pi_t + delta_t``: in the
infinity norm it is a box on ``delta_t`` (:meth:`Safety.input_box`, merged with the letter's
``|delta_i| <= D``), in the 2-norm the same inscribed polygon.

Constraints hold at the sampling instants, for the state the rows are built from; use the
agent's own state estimate (not the emulated adversary's), and a margin that covers its error
and the two steps of disturbance before ``p_{t+2}``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.checks import COORD_MAX, as_nonneg_scalar, as_points
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.zones import Disc, Polygon, Zone, segment_distances

__all__ = [
    "DEFAULT_GAINS",
    "DEFAULT_MARGIN",
    "DEFAULT_SIDES",
    "UNSAFE_TOL",
    "Constraints",
    "PlanConstraints",
    "Safety",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Distance (m) the agent keeps from every zone: about 5 standard deviations of the two-step
#: position disturbance of the letter's ``Q = 1e-4 I`` (0.017 m per coordinate).
DEFAULT_MARGIN = 0.1
#: HO-CBF gains ``(g_1, g_2)`` of :eq:`hocbf` (see the module docstring).
DEFAULT_GAINS = (0.5, 0.5)
#: Sides of the inscribed polygon of a 2-norm limit (speed, 2-norm input limit).
DEFAULT_SIDES = 8
#: Most sides accepted.
MAX_SIDES = 1024
#: A state counts as outside the safe set (:meth:`Safety.unsafe_state`) when its condition is
#: below ``-UNSAFE_TOL`` metres of barrier: the safety filter meets its rows to a relative
#: ``1e-10`` (:data:`locsec.core.qp.FEASIBILITY_RTOL`), so a state it left on the boundary is safe.
UNSAFE_TOL = 1e-8


class Constraints(NamedTuple):
    """The linear constraints of one step for every run (:meth:`Safety.constraints`).

    Attributes
    ----------
    A : ndarray, shape (R, M, 2)
        Rows of unit length; ``A[r] @ delta <= b[r]``.
    b : ndarray, shape (R, M)
    lower, upper : ndarray, shape (R, 2)
        The box on ``delta``: the letter's ``|delta_i| <= D`` and, for ``u_norm = "inf"``,
        ``|pi_i + delta_i| <= u_max``.
    conflict : ndarray of bool, shape (R,)
        Where the input limit and ``D`` leave no common value (the nominal input exceeds
        ``u_max`` by more than ``D``); there the input limit wins (``lower = upper`` at the
        change nearest to 0 that meets it). Count these runs as infeasible.
    labels : tuple of str
        What each of the ``M`` rows is: ``"keep_out[k]"``, ``"speed[k]"``, ``"u_max[k]"``.
    scale : ndarray, shape (M,)
        A row's violation (distance in ``delta``) times this is in the constraint's own unit:
        metres of barrier for a zone (``dt``), m/s for the speed and the input limit (1).
    """

    A: FloatArray
    b: FloatArray
    lower: FloatArray
    upper: FloatArray
    conflict: BoolArray
    labels: tuple[str, ...]
    scale: FloatArray


class PlanConstraints(NamedTuple):
    """The constraints of every planned step, evaluated along a planned trajectory
    (:meth:`Safety.plan_constraints`); every value ``<= 0`` where the constraint holds.

    Attributes
    ----------
    zone : ndarray, shape (R, K, Z)
        The exact HO-CBF condition :eq:`hocbf` of planned step ``k`` (the step whose change
        first moves ``p_{t+k+2}``) for every zone, in metres of barrier:
        ``(2 - g1 - g2) h(p_{t+k+1}) - (1 - g1)(1 - g2) h(p_{t+k}) - h(p_{t+k+2})``.
    zone_grad : ndarray, shape (R, K, Z, 3, 2)
        Its derivatives with respect to ``p_{t+k}``, ``p_{t+k+1}`` and ``p_{t+k+2}``.
    zone_hess : ndarray, shape (R, K, Z, 3, 2, 2)
        Its second derivatives with respect to each of the three positions (each term of the
        condition depends on one position only, so there are no cross terms).
    speed : ndarray, shape (R, L, M_v)
        The speed rows ``n_i . v_{t+k+1} - speed_max cos(pi / sides)`` (m/s), the same
        inscribed polygon as :meth:`Safety.constraints`; ``M_v = 0`` without a speed limit.
    speed_normals : ndarray, shape (M_v, 2)
    inputs : ndarray, shape (R, L, M_u)
        The input rows ``n_i . u_{t+k} - bound`` (m/s per step): ``+-e_x, +-e_y`` with bound
        ``u_max`` for ``u_norm = "inf"``, the inscribed polygon for ``"2"``; ``M_u = 0``
        without an input limit.
    input_normals : ndarray, shape (M_u, 2)
    """

    zone: FloatArray
    zone_grad: FloatArray
    zone_hess: FloatArray
    speed: FloatArray
    speed_normals: FloatArray
    inputs: FloatArray
    input_normals: FloatArray


@dataclass(frozen=True)
class Safety:
    """Keep-out zones, a speed limit and an input limit (see the module docstring).

    Parameters
    ----------
    keep_out : tuple of Disc or Polygon
        Keep-out zones.
    speed_max : float
        Bound on the speed ``||v_{t+1}||`` (m/s, ``>= 0``; ``inf``: none).
    u_max : float
        Bound on the total input ``||pi_t + delta_t||`` (``>= 0``; ``inf``: none).
    u_norm : {"inf", "2"}
        The norm of ``u_max``: per coordinate (a box), or Euclidean (the inscribed polygon).
    margin : float
        Distance in metres kept from every zone (``>= 0``).
    gains : (float, float)
        HO-CBF gains ``(g_1, g_2)``, each in ``(0, 1]``.
    sides : int
        Sides of the inscribed polygon of a 2-norm limit, 3 to 1024.
    segments : bool
        Keep the whole segment ``p_{t+1} -> p_{t+2}`` out of every zone, not only its end
        (default): the zone row of step ``t`` holds ``p_{t+2}`` in the supporting half-plane of
        the zone (shifted by the margin) at the point nearest ``p_{t+1}``, see
        :meth:`constraints`. False: the samples only (the HO-CBF tangent at the prediction).
    """

    keep_out: tuple[Zone, ...] = ()
    speed_max: float = math.inf
    u_max: float = math.inf
    u_norm: Literal["inf", "2"] = "inf"
    margin: float = DEFAULT_MARGIN
    gains: tuple[float, float] = DEFAULT_GAINS
    sides: int = DEFAULT_SIDES
    segments: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.segments, bool | np.bool_):
            raise ValidationError("segments", self.segments, "must be true or false")
        object.__setattr__(self, "segments", bool(self.segments))
        zones = tuple(self.keep_out)
        for k, zone in enumerate(zones):
            if not isinstance(zone, Disc | Polygon):
                raise ValidationError(f"keep_out[{k}]", zone, "must be a Disc or a Polygon")
        object.__setattr__(self, "keep_out", zones)
        for name in ("speed_max", "u_max"):
            object.__setattr__(
                self, name, as_nonneg_scalar(name, getattr(self, name), allow_inf=True)
            )
        if self.u_norm not in ("inf", "2"):
            raise ValidationError("u_norm", self.u_norm, "must be 'inf' or '2'")
        margin = as_nonneg_scalar("margin", self.margin)
        if margin > COORD_MAX:
            raise ValidationError("margin", margin, f"must be at most {COORD_MAX:g}")
        object.__setattr__(self, "margin", margin)
        gains = tuple(self.gains)
        if len(gains) != 2:
            raise ValidationError("gains", self.gains, "must be two numbers (g1, g2)")
        checked = []
        for k, g in enumerate(gains):
            g = as_nonneg_scalar(f"gains[{k}]", g)
            if not 0.0 < g <= 1.0:
                raise ValidationError(f"gains[{k}]", g, "must be in (0, 1]")
            checked.append(g)
        object.__setattr__(self, "gains", (checked[0], checked[1]))
        sides = self.sides
        if isinstance(sides, bool) or not isinstance(sides, int | np.integer):
            raise ValidationError("sides", sides, "must be an integer")
        if not 3 <= sides <= MAX_SIDES:
            raise ValidationError("sides", sides, f"must be in [3, {MAX_SIDES}]")
        object.__setattr__(self, "sides", int(sides))

    # -- what it holds ----------------------------------------------------------------------
    @property
    def is_empty(self) -> bool:
        """No zone and no limit: every step's constraints are just the letter's box."""
        return not self.keep_out and math.isinf(self.speed_max) and math.isinf(self.u_max)

    @property
    def labels(self) -> tuple[str, ...]:
        """What each row of :meth:`constraints` is, in order (zones, speed, 2-norm input)."""
        out = [f"keep_out[{k}]" for k in range(len(self.keep_out))]
        if math.isfinite(self.speed_max):
            out += [f"speed[{k}]" for k in range(self.sides)]
        if math.isfinite(self.u_max) and self.u_norm == "2":
            out += [f"u_max[{k}]" for k in range(self.sides)]
        return tuple(out)

    @property
    def n_rows(self) -> int:
        """Number of rows ``M`` of :meth:`constraints`."""
        return len(self.labels)

    def polygon_normals(self) -> FloatArray:
        """Outward unit normals ``(sides, 2)`` of the inscribed polygon of a 2-norm limit."""
        angle = 2.0 * np.pi * np.arange(self.sides) / self.sides
        return np.stack([np.cos(angle), np.sin(angle)], axis=1)

    @property
    def polygon_factor(self) -> float:
        """``cos(pi / sides)``: the inscribed polygon's offset relative to the radius."""
        return math.cos(math.pi / self.sides)

    # -- barrier functions -------------------------------------------------------------------
    def signed_distance(self, p: ArrayLike) -> FloatArray:
        """Signed distance of positions ``(..., 2)`` to every zone, ``(..., Z)`` (no margin;
        negative inside). Its minimum over time is a run's closest approach to each zone."""
        pts = as_points("p", p, 2)
        if not self.keep_out:
            return np.zeros((*pts.shape[:-1], 0))
        return np.stack([zone.signed_distance(pts) for zone in self.keep_out], axis=-1)

    def barrier(self, p: ArrayLike) -> FloatArray:
        """``h(p) = sd(p) - margin`` for every zone, ``(..., Z)``; ``h >= 0`` is safe."""
        return self.signed_distance(p) - self.margin

    def barrier_derivatives(self, p: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``h`` ``(..., Z)``, its (sub)gradient ``(..., Z, 2)`` and Hessian ``(..., Z, 2, 2)``
        (for planners that carry the barrier along a predicted path)."""
        pts = as_points("p", p, 2)
        lead = pts.shape[:-1]
        if not self.keep_out:
            return np.zeros((*lead, 0)), np.zeros((*lead, 0, 2)), np.zeros((*lead, 0, 2, 2))
        parts = [zone.derivatives(pts) for zone in self.keep_out]
        h = np.stack([v for v, _, _ in parts], axis=-1) - self.margin
        grad = np.stack([g for _, g, _ in parts], axis=-2)
        hess = np.stack([hh for _, _, hh in parts], axis=-3)
        return h, grad, hess

    def hocbf_bound(self, h_now: ArrayLike, h_next: ArrayLike) -> FloatArray:
        """The right-hand side of :eq:`hocbf`: the least ``h(p_{t+2})`` allowed,
        ``(2 - g1 - g2) h(p_{t+1}) - (1 - g1)(1 - g2) h(p_t)``."""
        g1, g2 = self.gains
        return (2.0 - g1 - g2) * np.asarray(h_next) - (1.0 - g1) * (1.0 - g2) * np.asarray(h_now)

    def segment_distance(self, a: ArrayLike, b: ArrayLike) -> FloatArray:
        """The smallest signed distance of the segments ``a -> b`` (each ``(..., 2)``) to every
        zone, ``(..., Z)`` (no margin; negative: the segment enters the zone that deep).

        Under eq. (2) the position moves on the straight segment between samples, so a run's
        closest approach to a zone is the minimum of this over its steps, never above the
        samples' (:meth:`signed_distance`). Exact for a disc (the segment's nearest point to the
        centre); exact for a polygon too (:func:`locsec.models.zones.segment_distance`: the
        deepest point of the edge lines' maximum where the segment meets it, else the distance
        between the two convex sets, attained at a vertex of one).
        """
        start = as_points("a", a, 2)
        end = as_points("b", b, 2)
        if start.shape != end.shape:
            raise ValidationError("b", end.shape, f"must have the shape of a {start.shape}")
        if not self.keep_out:
            return np.zeros((*start.shape[:-1], 0))
        return segment_distances(self.keep_out, start, end)

    def start_problem(
        self, x0: ArrayLike, dt: float, p1: ArrayLike | None = None
    ) -> tuple[int, str] | None:
        """Why no input keeps the agent out from the state ``x0 = (p_0, v_0)``, or None.

        The first position a decision moves is ``p_2`` (eq. (2)), so ``p_1 = p_0 + dt v_0`` and
        the segment ``p_0 -> p_1`` are fixed by the start. With :attr:`segments` (default) the
        start needs ``h(p_0) >= 0`` and that fixed segment out of every zone by the margin: from
        then on each step's row holds the next segment in a half-plane clear of the zone, so
        with unbounded inputs every later step is feasible. Samples only, the HO-CBF
        :eq:`hocbf` keeps the agent out from ``h(p_0) >= 0`` and ``psi_1(0) = h(p_1) -
        (1 - g_1) h(p_0) >= 0`` (module docstring). Returns the zone's index and the reason of
        the first violated condition. Under an input limit ``u_max`` (with segments, eq. (2)) the
        start must also be savable: some admissible input sequence keeps every segment out
        (:func:`locsec.models.savable.can_be_kept_out`: a lattice search, then braking at the
        limit); a speed limit alone never makes a zone unavoidable (``u_0 = -v_0`` stops the
        agent at ``p_1``). ``p1``: the first position when the motion model is not eq. (2) (a
        robot's ``p_0 + dt v_0 e(theta_0)``, :func:`locsec.models.robot_safety.first_position`;
        the scenario check then also asks that the robots' look-ahead certify the start:
        :func:`locsec.models.robot_savable.certified_starts`).
        """
        state = as_points("x0", x0, 4, ndim=1)
        if not self.keep_out:
            return None
        p0 = state[:2]
        eq2 = p1 is None  # the double integrator's first position (else a robot's)
        p1 = p0 + dt * state[2:] if p1 is None else as_points("p1", p1, 2, ndim=1)
        h0, h1 = self.barrier(p0), self.barrier(p1)
        sd0 = self.signed_distance(p0)
        for k in range(len(self.keep_out)):
            if sd0[k] < 0:
                return k, "is inside the zone: no safe path starts there"
            if h0[k] < 0:
                return k, (
                    f"is {sd0[k]:.6g} m from the zone, within safety.margin = {self.margin:g} m: "
                    "the safe set starts at the margin; move the start out or lower the margin"
                )
        seg = self.segment_distance(p0, p1) - self.margin
        psi = h1 - (1.0 - self.gains[0]) * h0
        for k in range(len(self.keep_out)):
            if self.segments and seg[k] < 0:
                closest = seg[k] + self.margin
                how = (
                    f"enters the zone {-closest:.6g} m deep"
                    if closest < 0
                    else f"comes {closest:.6g} m from the zone, within safety.margin = "
                    f"{self.margin:g} m"
                )
                return k, (
                    f"moves the agent to p_1 = ({p1[0]:.6g}, {p1[1]:.6g}) along "
                    f"a segment that {how}, before any input acts: slow or turn the start"
                )
            # With segments each row keeps the next segment out of the half-plane whatever
            # psi_1 is (its floor is 0); the samples-only HO-CBF needs psi_1(0) >= 0.
            if not self.segments and psi[k] < 0:
                return k, (
                    f"leaves the HO-CBF no safe input: p_1 = p_0 + dt v_0 = ({p1[0]:.6g}, "
                    f"{p1[1]:.6g}) is fixed by the start and psi_1(0) = h(p_1) - (1 - g1) h(p_0) "
                    f"= {psi[k]:.6g} < 0 (safety.gains g1 = {self.gains[0]:g}): slow the start, "
                    "move it out, or raise g1"
                )
        if self.segments and eq2 and math.isfinite(self.u_max):
            from locsec.models.savable import SAVE_DEPTH, SAVE_GRID, can_be_kept_out

            if not can_be_kept_out(self, state, dt):
                k = int(np.argmin(h1))
                return k, (
                    f"cannot be kept out under safety.u_max = {self.u_max:g} ({self.u_norm}-norm)"
                    + (
                        f" and safety.speed_max = {self.speed_max:g}"
                        if math.isfinite(self.speed_max)
                        else ""
                    )
                    + f": from p_1 = p_0 + dt v_0 = ({p1[0]:.6g}, {p1[1]:.6g}), fixed by the "
                    f"start, no admissible input sequence ({SAVE_DEPTH} steps on a "
                    f"{SAVE_GRID} x {SAVE_GRID} grid of inputs, then braking at the limit) keeps "
                    "every segment clear of the zones by the margin: slow the start, move it "
                    "out, or raise safety.u_max"
                )
        return None

    def safe_set_value(
        self,
        x: ArrayLike,
        dt: float,
        p1: ArrayLike | None = None,
        segments: bool | None = None,
    ) -> FloatArray:
        """How far the states ``x`` ``(R, 4)`` are inside the set the filter keeps invariant,
        ``(R,)`` in metres of barrier (negative: outside; ``inf`` without zones).

        ``p_{t+1}`` is fixed by the state (eq. (2): ``p_t + dt v_t``; ``p1`` ``(R, 2)`` for
        another motion model, a robot's ``p_t + dt v_t e(theta_t)``). With segments (the
        default :attr:`segments`; ``segments`` overrides it) the value is the smallest over the
        zones of the fixed segment's clearance less the margin,
        ``min_s sd(p_t + s (p_{t+1} - p_t)) - m`` (it includes ``h(p_t)`` and ``h(p_{t+1})``):
        from a state where it is ``>= 0`` each step's row keeps the next segment out, so with
        unbounded inputs and no noise it stays ``>= 0``. Samples only, the HO-CBF's safe set
        ``min(h(p_t), psi_1(t))`` with ``psi_1(t) = h(p_{t+1}) - (1 - g_1) h(p_t)``
        (:eq:`hocbf` keeps both ``>= 0``). The conditions of :meth:`start_problem` at ``t = 0``.
        """
        state = as_points("x", x, 4, ndim=2)
        if not self.keep_out:
            return np.full(state.shape[0], np.inf)
        p0 = state[:, :2]
        p_next = p0 + dt * state[:, 2:] if p1 is None else as_points("p1", p1, 2, ndim=2)
        if p_next.shape != p0.shape:
            raise ValidationError("p1", p_next.shape, f"must have the shape {p0.shape}")
        if self.segments if segments is None else segments:
            value = self.segment_distance(p0, p_next) - self.margin
        else:
            h0 = self.barrier(p0)
            value = np.minimum(h0, self.barrier(p_next) - (1.0 - self.gains[0]) * h0)
        return value.min(axis=1)

    def unsafe_state(
        self,
        x: ArrayLike,
        dt: float,
        p1: ArrayLike | None = None,
        segments: bool | None = None,
    ) -> BoolArray:
        """Where a decision is taken outside the safe set, ``(R,)``: :meth:`safe_set_value`
        below ``-UNSAFE_TOL`` (:data:`UNSAFE_TOL`). A disturbance (or the agent's own
        estimate error, or an infeasible step) can put the true state there; no input then
        restores the filter's guarantee for the next segment (with segments) or the HO-CBF's
        invariance (samples only)."""
        return self.safe_set_value(x, dt, p1, segments) < -UNSAFE_TOL

    # -- limits ----------------------------------------------------------------------------
    def input_box(
        self, nominal: ArrayLike, d_max: float = math.inf
    ) -> tuple[FloatArray, FloatArray, BoolArray]:
        """The box on ``delta`` ``(R, 2)`` twice, and where the input limit overrides ``D``.

        ``[-D, D]`` intersected, for ``u_norm = "inf"``, with ``[-u_max - pi, u_max - pi]``;
        where the two do not meet (``|pi_i| > u_max + D``) the box is the single change nearest
        to 0 that meets the input limit, and ``conflict`` is True.
        """
        pi = as_points("nominal", nominal, 2, ndim=2)
        d_max = as_nonneg_scalar("d_max", d_max, allow_inf=True)
        lower = np.full(pi.shape, -d_max)
        upper = np.full(pi.shape, d_max)
        conflict = np.zeros(pi.shape[0], bool)
        if math.isfinite(self.u_max) and self.u_norm == "inf":
            lo_u, hi_u = -self.u_max - pi, self.u_max - pi
            lower = np.maximum(lower, lo_u)
            upper = np.minimum(upper, hi_u)
            empty = lower > upper
            if empty.any():
                nearest = np.clip(0.0, lo_u, hi_u)
                lower = np.where(empty, nearest, lower)
                upper = np.where(empty, nearest, upper)
                conflict = empty.any(axis=1)
        return lower, upper, conflict

    def speed_excess(self, v: ArrayLike) -> FloatArray:
        """``||v|| - speed_max`` of velocities ``(..., 2)`` (``-inf`` without a limit)."""
        vel = as_points("v", v, 2)
        return np.hypot(vel[..., 0], vel[..., 1]) - self.speed_max

    def input_excess(self, u: ArrayLike) -> FloatArray:
        """``||u|| - u_max`` of inputs ``(..., 2)`` in the limit's norm (``-inf`` without)."""
        inp = as_points("u", u, 2)
        if self.u_norm == "inf":
            size = np.max(np.abs(inp), axis=-1)
        else:
            size = np.hypot(inp[..., 0], inp[..., 1])
        return size - self.u_max

    # -- the rows of every planned step ------------------------------------------------------
    def plan_constraints(
        self, positions: ArrayLike, velocities: ArrayLike, inputs: ArrayLike
    ) -> PlanConstraints:
        r"""The constraints of every step of a planned trajectory, with their derivatives.

        A planner that carries the constraints along its plan (:mod:`locsec.control.constrained`)
        needs them at every planned step, not only the first. Along a plan the keep-out
        condition :eq:`hocbf` of step ``k`` involves three planned positions,
        ``p_{t+k}, p_{t+k+1}, p_{t+k+2}`` (the first two are fixed only at ``k = 0``), so it is
        returned exactly (not linearised) with its first and second derivatives in each of
        them: a planner linearises it about its own iterate. The speed and input rows are
        those of :meth:`constraints` applied to every planned velocity and input (linear in
        them).

        Parameters
        ----------
        positions : array_like, shape (R, K + 2, 2)
            Planned positions ``p_t .. p_{t+K+1}`` (``K >= 0`` planned keep-out steps).
        velocities : array_like, shape (R, L, 2)
            Planned velocities ``v_{t+1} .. v_{t+L}``.
        inputs : array_like, shape (R, L, 2)
            Planned total inputs ``u_t .. u_{t+L-1}`` (``pi + delta``).

        Returns
        -------
        PlanConstraints
        """
        pos = as_points("positions", positions, 2, ndim=3)
        vel = as_points("velocities", velocities, 2, ndim=3)
        inp = as_points("inputs", inputs, 2, ndim=3)
        if pos.shape[1] < 2:
            raise ValidationError("positions", pos.shape, "needs p_t and p_{t+1} at least")
        if vel.shape != inp.shape or vel.shape[0] != pos.shape[0]:
            raise ValidationError(
                "inputs", inp.shape, f"must match velocities {vel.shape} and the runs of positions"
            )
        return self._plan_constraints(pos, vel, inp)

    def _plan_constraints(
        self, pos: FloatArray, vel: FloatArray, inp: FloatArray
    ) -> PlanConstraints:
        """:meth:`plan_constraints` for trusted arrays (a planner's inner loop)."""
        g1, g2 = self.gains
        weights = np.array([-(1.0 - g1) * (1.0 - g2), 2.0 - g1 - g2, -1.0])
        k = pos.shape[1] - 2
        if self.keep_out:
            parts = [zone.derivatives(pos) for zone in self.keep_out]
            h = np.stack([v for v, _, _ in parts], axis=-1) - self.margin  # (R, K+2, Z)
            grad = np.stack([g for _, g, _ in parts], axis=-2)  # (R, K+2, Z, 2)
            hess = np.stack([hh for _, _, hh in parts], axis=-3)  # (R, K+2, Z, 2, 2)
        else:
            lead = pos.shape[:2]
            h, grad, hess = (
                np.zeros((*lead, 0)),
                np.zeros((*lead, 0, 2)),
                np.zeros((*lead, 0, 2, 2)),
            )
        window = np.stack([h[:, j : j + k] for j in range(3)], axis=-1)  # (R, K, Z, 3)
        zone = window @ weights
        zone_grad = np.stack([weights[j] * grad[:, j : j + k] for j in range(3)], axis=-2)
        zone_hess = np.stack([weights[j] * hess[:, j : j + k] for j in range(3)], axis=-3)
        normals = self.polygon_normals()
        speed_normals = np.zeros((0, 2))
        speed = np.zeros((*vel.shape[:2], 0))
        if math.isfinite(self.speed_max):
            speed_normals = normals
            speed = vel @ normals.T - self.speed_max * self.polygon_factor
        input_normals = np.zeros((0, 2))
        excess = np.zeros((*inp.shape[:2], 0))
        if math.isfinite(self.u_max):
            if self.u_norm == "inf":
                input_normals = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
                excess = inp @ input_normals.T - self.u_max
            else:
                input_normals = normals
                excess = inp @ normals.T - self.u_max * self.polygon_factor
        return PlanConstraints(
            zone, zone_grad, zone_hess, speed, speed_normals, excess, input_normals
        )

    # -- the rows of one step -------------------------------------------------------------
    def constraints(
        self,
        x: ArrayLike,
        nominal: ArrayLike,
        dynamics: DoubleIntegrator,
        d_max: float = math.inf,
        at: ArrayLike | None = None,
    ) -> Constraints:
        """Linear constraints ``A delta <= b`` and the box of step ``t`` for every run.

        Parameters
        ----------
        x : array_like, shape (R, 4)
            The state the constraints are built from (the agent's own estimate
            ``(p_t, v_t)``; safety concerns the true position, not the adversary's view).
        nominal : array_like, shape (R, 2)
            The nominal input ``pi_t``.
        dynamics : DoubleIntegrator
            Eq. (2): the sampling period ``dt``.
        d_max : float
            The letter's box ``D`` on ``delta`` (``inf``: none).
        at : array_like, shape (R, 2), optional
            The change ``delta_0`` at whose position ``p^ + dt delta_0`` the zones' barriers are
            linearised (default 0: the nominal prediction). Every tangent of the convex signed
            distance lies below it, so the rows are sufficient conditions whatever ``at`` is.

        Returns
        -------
        Constraints
            Rows in the order of :attr:`labels`: one per zone (the linearised HO-CBF
            :eq:`hocbf` at ``p^ + dt delta_0``, ``p^ = p_t + 2 dt v_t + dt pi_t``), then the
            speed polygon on ``v_t + pi_t + delta``, then the 2-norm input polygon on
            ``pi_t + delta``.
        """
        state = as_points("x", x, 4, ndim=2)
        pi = as_points("nominal", nominal, 2, ndim=2)
        if pi.shape[0] != state.shape[0]:
            raise ValidationError(
                "nominal", pi.shape, f"must have one row per state ({state.shape[0]})"
            )
        if not isinstance(dynamics, DoubleIntegrator):
            raise ValidationError("dynamics", dynamics, "must be a DoubleIntegrator")
        runs, dt = state.shape[0], dynamics.dt
        lower, upper, conflict = self.input_box(pi, d_max)
        rows_a: list[FloatArray] = []
        rows_b: list[FloatArray] = []
        scale: list[float] = []
        p0, v0 = state[:, :2], state[:, 2:]
        if self.keep_out:
            p1 = p0 + dt * v0
            p2 = p1 + dt * (v0 + pi)  # the nominal prediction p^ (delta = 0)
            h0 = self.barrier(p0)
            if self.segments:
                # The tangent of the convex signed distance at p_{t+1} is the distance to the
                # zone's supporting half-plane at the point nearest p_{t+1}, shifted by the
                # margin; it lies below h everywhere and equals it at p_{t+1}. Keeping p_{t+2}
                # in that half-plane keeps the whole segment out (a half-plane is convex), and
                # at the HO-CBF's bound it implies the samples' condition. Exact in delta.
                h1, grad, _ = self.barrier_derivatives(p1)
                floor = np.maximum(self.hocbf_bound(h0, h1), 0.0)
                tangent = h1 + np.einsum("rzi,ri->rz", grad, p2 - p1)
                rows_a.append(-grad)
                rows_b.append((tangent - floor) / dt)
            elif at is None:
                h1 = self.barrier(p1)
                h2, grad, _ = self.barrier_derivatives(p2)
                # h(p^ + dt delta) >= h(p^) + dt g . delta >= rhs, a unit row: -g . delta <= ...
                rows_a.append(-grad)
                rows_b.append((h2 - self.hocbf_bound(h0, h1)) / dt)
            else:  # the tangent at p^ + dt delta_0: h >= h' + dt g' . (delta - delta_0)
                h1 = self.barrier(p1)
                d0 = as_points("at", at, 2, ndim=2)
                h2, grad, _ = self.barrier_derivatives(p2 + dt * d0)
                rows_a.append(-grad)
                rows_b.append(
                    (h2 - self.hocbf_bound(h0, h1)) / dt - np.einsum("rzi,ri->rz", grad, d0)
                )
            scale += [dt] * len(self.keep_out)
        normals = self.polygon_normals()
        if math.isfinite(self.speed_max):
            v1 = v0 + pi  # v_{t+1} at delta = 0
            rows_a.append(np.broadcast_to(normals, (runs, self.sides, 2)))
            rows_b.append(self.speed_max * self.polygon_factor - v1 @ normals.T)
            scale += [1.0] * self.sides
        if math.isfinite(self.u_max) and self.u_norm == "2":
            rows_a.append(np.broadcast_to(normals, (runs, self.sides, 2)))
            rows_b.append(self.u_max * self.polygon_factor - pi @ normals.T)
            scale += [1.0] * self.sides
        if rows_a:
            a = np.concatenate(rows_a, axis=1)
            b = np.concatenate(rows_b, axis=1)
        else:
            a, b = np.zeros((runs, 0, 2)), np.zeros((runs, 0))
        return Constraints(a, b, lower, upper, conflict, self.labels, np.array(scale))
