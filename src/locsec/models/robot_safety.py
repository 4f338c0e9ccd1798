"""Keep-out zones and a speed limit for the wheeled robots, exactly, step by step.

The double integrator's safe set is linear in the change ``delta`` (:meth:`Safety.constraints`);
a robot's is not: under the Euler step of :mod:`locsec.models.vehicles` the input of step ``t``
(acceleration ``a``, turn input ``u_1``) first moves the position at ``t + 2``,

.. math:: p_{t+2} - p_{t+1} = dt\\, v_{t+1}\\, e(\\theta_{t+1}), \\quad
          v_{t+1} = v_t + dt\\, a, \\quad \\theta_{t+1} = \\theta_t + dt\\, \\omega(v_t, u_1),

a straight segment from ``p_{t+1} = p_t + dt v_t e(theta_t)`` (fixed by the state). The zone
condition is the segment rule of the double integrator: ``p_{t+2}`` stays in the zone's
supporting half-plane at the point nearest ``p_{t+1}`` (outward unit normal ``g``), shifted by
the margin, above the HO-CBF floor ``f = max((2 - g1 - g2) h_{t+1} - (1 - g1)(1 - g2) h_t, 0)``:

.. math:: h_{t+1} + dt\\, v_{t+1}\\, g \\cdot e(\\theta_{t+1}) \\ge f .

The half-plane is convex, so the whole segment stays out. For a fixed turn input the condition
is linear in ``a`` (``v_{t+1}`` is), so the safe accelerations of one turn input are an
interval (with the speed limit ``|v_{t+1}| <= speed_max``, the box ``D`` and any extra linear
rows, e.g. the mission's). :func:`robot_safety_filter` takes the change nearest to the
controller's target over a grid of turn inputs (plus the target's own), each with the nearest
safe acceleration: the true nonlinear condition holds at every answer it calls safe (no
linearisation), and the answer is the nearest safe change to within the grid's spacing in the
turn input. Where no candidate is safe (a bounded turn and acceleration cannot avoid the zone),
the candidate of least violation is applied and the step flagged infeasible, as for the double
integrator.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from locsec.models.safety import Safety
from locsec.models.vehicles import KinematicBicycle, Unicycle

__all__ = [
    "TURN_CANDIDATES",
    "first_position",
    "robot_change_check",
    "robot_safety_filter",
    "robot_unsafe_state",
    "turn_range",
]

FloatArray = NDArray[np.float64]

#: Turn inputs tried per decision, evenly over the admissible range (plus the target's own).
TURN_CANDIDATES = 721


def first_position(model: Unicycle, x: FloatArray) -> FloatArray:
    """``p_{t+1} = p_t + dt v_t e(theta_t)``, fixed by the state ``(..., 4)`` (no input acts)."""
    x = np.asarray(x, dtype=float)
    step = model.dt * x[..., 3]
    return x[..., :2] + step[..., None] * np.stack([np.cos(x[..., 2]), np.sin(x[..., 2])], -1)


def robot_unsafe_state(safety: Safety, model: Unicycle, x: FloatArray) -> NDArray[np.bool_]:
    """Where a robot's state ``(R, 4)`` is outside the set its filter keeps invariant, ``(R,)``:
    its fixed segment ``p_t -> p_{t+1}`` (:func:`first_position`) within the margin of a zone
    (:meth:`Safety.unsafe_state` with segments: the robot's filter is the segment rule)."""
    return safety.unsafe_state(x, model.dt, first_position(model, x), segments=True)


def turn_range(
    model: Unicycle, state: FloatArray, pi: FloatArray, lower: FloatArray, upper: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The range of the turn change ``delta_1`` searched, ``(R,)`` twice: the box, cut to the
    steering range for the bicycle (beyond it the steering saturates) and, where unbounded, to
    one turn of the heading around the nominal's (every heading is reached once)."""
    lo, hi = lower[:, 1].copy(), upper[:, 1].copy()
    if isinstance(model, KinematicBicycle):
        lo = np.maximum(lo, -model.max_steer - pi[:, 1])
        hi = np.minimum(hi, model.max_steer - pi[:, 1])
    else:
        half = math.pi / model.dt  # a turn rate of pi/dt turns the heading by pi in one step
        lo = np.maximum(lo, -half)
        hi = np.minimum(hi, half)
    return lo, np.maximum(hi, lo)


def robot_safety_filter(
    safety: Safety,
    model: Unicycle,
    own: FloatArray,
    nominal: FloatArray,
    target: FloatArray,
    d_max: float = math.inf,
    extra: tuple[FloatArray, FloatArray] | None = None,
    candidates: int = TURN_CANDIDATES,
) -> tuple[FloatArray, NDArray[np.bool_], FloatArray]:
    """The change applied to a robot's input under ``safety`` (module docstring).

    Parameters
    ----------
    safety : Safety
        Keep-out zones, margin, HO-CBF gains and the speed limit (``u_max`` is the double
        integrator's and is refused with robots by the scenario check).
    model : Unicycle
        The robot (:class:`Unicycle` or :class:`KinematicBicycle`).
    own : ndarray, shape (R, 4)
        The agent's own state estimate ``(p_x, p_y, theta, v)``.
    nominal : ndarray, shape (R, 2)
        The nominal input ``pi_t``.
    target : ndarray, shape (R, 2)
        The change the controller wants.
    d_max : float
        The box ``D`` on each component of the change.
    extra : (A, b), optional
        Linear rows ``A delta <= b`` ``(R, M, 2)``, ``(R, M)`` that join the safe set.
    candidates : int
        Turn inputs tried per decision.

    Returns
    -------
    delta : ndarray, shape (R, 2)
    infeasible : ndarray of bool, shape (R,)
        No candidate met every row: the least-violation candidate was applied.
    slack : ndarray, shape (R,)
        Its violation (metres of the zone condition, m/s of the speed limit).
    """
    state = np.asarray(own, dtype=float)
    pi = np.asarray(nominal, dtype=float)
    want = np.asarray(target, dtype=float)
    runs, dt = state.shape[0], model.dt
    lower, upper, _ = safety.input_box(pi, d_max)
    lo, hi = turn_range(model, state, pi, lower, upper)
    grid = np.linspace(0.0, 1.0, candidates)
    turns = lo[:, None] + (hi - lo)[:, None] * grid  # (R, K)
    # The target's own turn (in the box), and for the bicycle the changes nearest the target
    # that steer at either saturation edge (beyond it the steering has the edge's effect).
    box_lo, box_hi = lower[:, 1], upper[:, 1]
    chosen = [np.clip(want[:, 1], box_lo, box_hi)]
    if isinstance(model, KinematicBicycle):
        for edge in (model.max_steer - pi[:, 1], -model.max_steer - pi[:, 1]):
            edge = np.clip(edge, box_lo, box_hi)
            chosen.append(np.clip(want[:, 1], np.minimum(edge, box_hi), np.maximum(edge, box_hi)))
            chosen.append(np.clip(want[:, 1], np.minimum(edge, box_lo), np.maximum(edge, box_lo)))
    turns = np.concatenate([np.stack(chosen, axis=1), turns], axis=1)
    v, theta = state[:, 3], state[:, 2]
    # Each candidate's interval of acceleration changes [a_lo, a_hi], (R, K), and the
    # violation of its best acceleration (0 where the interval is not empty).
    a_lo = np.broadcast_to(lower[:, :1], turns.shape).copy()
    a_hi = np.broadcast_to(upper[:, :1], turns.shape).copy()
    # v_{t+1} = v + dt (pi_a + delta_a) = base + dt delta_a
    base = (v + dt * pi[:, 0])[:, None]
    coeff: list[FloatArray] = []  # each row: c1 * delta_a + c0 >= 0
    const: list[FloatArray] = []
    if safety.keep_out:
        p0, p1 = state[:, :2], first_position(model, state)
        h0 = safety.barrier(p0)
        h1, grad, _ = safety.barrier_derivatives(p1)
        floor = np.maximum(safety.hocbf_bound(h0, h1), 0.0)  # (R, Z)
        omega = model.turn_rate(v[:, None], pi[:, 1:2] + turns)  # (R, K)
        heading = theta[:, None] + dt * omega
        e = np.stack([np.cos(heading), np.sin(heading)], axis=-1)  # (R, K, 2)
        k = np.einsum("rzi,rki->rkz", grad, e)  # g . e(theta_{t+1})
        # h1 + dt (base + dt delta_a) k - floor >= 0
        coeff.append(dt * dt * k)
        const.append((h1 - floor)[:, None, :] + dt * base[..., None] * k)
    if math.isfinite(safety.speed_max):
        ones = np.ones((*turns.shape, 1))
        coeff += [dt * ones, -dt * ones]  # |base + dt delta_a| <= speed_max
        const += [
            (safety.speed_max + base)[..., None] * ones,
            (safety.speed_max - base)[..., None] * ones,
        ]
    if extra is not None:
        rows_a, rows_b = extra  # A delta <= b: -A_0 delta_a + (b - A_1 delta_1) >= 0
        coeff.append(np.broadcast_to(-rows_a[:, None, :, 0], (*turns.shape, rows_a.shape[1])))
        const.append(rows_b[:, None, :] - rows_a[:, None, :, 1] * turns[..., None])
    c1: FloatArray | None = None
    c0: FloatArray | None = None
    if coeff:
        c1 = np.concatenate(coeff, axis=-1)
        c0 = np.concatenate(const, axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = -c0 / c1
        up = c1 > 0
        down = c1 < 0
        a_lo = np.maximum(a_lo, np.where(up, bound, -np.inf).max(axis=-1))
        a_hi = np.minimum(a_hi, np.where(down, bound, np.inf).min(axis=-1))
        flat_bad = ((c1 == 0) & (c0 < 0)).any(axis=-1)
    else:  # no zone, no limit, no extra row: only the box
        flat_bad = np.zeros(turns.shape, bool)
    feasible = (a_lo <= a_hi) & ~flat_bad
    accel = np.clip(want[:, :1], a_lo, np.maximum(a_lo, a_hi))
    cost = (accel - want[:, :1]) ** 2 + (turns - want[:, 1:2]) ** 2
    cost = np.where(feasible, cost, np.inf)
    best = np.argmin(cost, axis=1)
    infeasible = ~np.isfinite(cost[np.arange(runs), best])
    slack = np.zeros(runs)
    if infeasible.any() and c1 is not None and c0 is not None:
        # The least violation: each candidate's acceleration that maximises its worst row
        # (a concave piecewise-linear function of delta_a on the box: tried at the box's ends
        # and at every row's zero), then the candidate whose worst row is largest.
        bad = np.flatnonzero(infeasible)
        sub1, sub0 = c1[bad], c0[bad]
        with np.errstate(divide="ignore", invalid="ignore"):
            zeros = np.where(sub1 != 0, -sub0 / sub1, np.nan)
        box_lo = np.broadcast_to(lower[bad, :1, None], (*sub1.shape[:2], 1))
        box_hi = np.broadcast_to(upper[bad, :1, None], (*sub1.shape[:2], 1))
        trial = np.concatenate([box_lo, box_hi, zeros], axis=-1)
        trial = np.clip(np.nan_to_num(trial, nan=0.0, posinf=1e12, neginf=-1e12), box_lo, box_hi)
        worst = (sub1[..., None, :] * trial[..., :, None] + sub0[..., None, :]).min(axis=-1)
        pick = np.argmax(worst, axis=-1)  # (b, K): the acceleration per candidate
        value = np.take_along_axis(worst, pick[..., None], -1)[..., 0]
        turn_pick = np.argmax(value, axis=1)
        rows = np.arange(bad.size)
        accel[bad, turn_pick] = trial[rows, turn_pick, pick[rows, turn_pick]]
        best[bad] = turn_pick
        slack[bad] = np.maximum(-value[rows, turn_pick], 0.0)
    index = np.arange(runs)
    delta = np.stack([accel[index, best], turns[index, best]], axis=-1)
    return delta, infeasible, slack


def robot_change_check(
    safety: Safety, model: Unicycle, own: FloatArray, nominal: FloatArray, delta: FloatArray
) -> FloatArray:
    """The zone condition's value at ``delta``, ``(R, Z)``: the signed distance of the true
    ``p_{t+2}`` to each zone's shifted supporting half-plane at ``p_{t+1}`` minus the HO-CBF
    floor (>= 0: safe), computed from the robot's own step (an independent check of
    :func:`robot_safety_filter`)."""
    state = np.asarray(own, dtype=float)
    p1 = model.step(state, np.zeros_like(nominal))[..., :2]
    p2 = model.predict_position(state, np.asarray(nominal) + np.asarray(delta), steps=2)
    h0 = safety.barrier(state[:, :2])
    h1, grad, _ = safety.barrier_derivatives(p1)
    floor = np.maximum(safety.hocbf_bound(h0, h1), 0.0)
    return h1 + np.einsum("rzi,ri->rz", grad, p2 - p1) - floor
