"""The robots' look-ahead: an input after which a wheeled robot can still be kept out of the zones.

The robots' safety filter (:mod:`locsec.models.robot_safety`) keeps the segment its input moves
(``p_{t+1} -> p_{t+2}``) out of every zone, one step at a time. Under the box ``D`` on the
change the robot can neither stop nor turn at will: the box sits around the nominal input, which
keeps pulling at its speed and its waypoint (a heading tracker whose speed has dropped asks for
more acceleration, so the most braking the box allows no longer stops it), and a bicycle turns
at most at ``v tan(max_steer) / L``. A state can then be lost steps before its filter's rows
become infeasible (``docs/results/robots.json``: the bicycle at ``alpha = 1``).

A state is **certified** when one of the escape rules keeps every later segment clear of every
zone by the margin until the mission's last step ``T``, noise-free, with the nominal policy
evaluated along the way (the box moves with it) and within the speed limit: each rule brakes as
hard as the box allows towards a stop, ``a = -v / dt`` clipped, and turns to one end of the turn
range or not at all (:data:`ESCAPE_TURNS`). A certified state is savable (the rule is the saving
input sequence); an uncertified one may still be savable by another sequence.

The look-ahead (:func:`robot_look_ahead`): after the one-step filter's answer the next state is
checked (its own segment clear, its speed within the limit, the state certified); where it fails,
the change nearest to the answer among candidate first inputs whose next states are certified
replaces it: a grid of turns over the turn range (and the answer's), each with the escape rules'
braking, the box's ends and the answer's acceleration, and the escape rules' own first inputs.
Those make it invariant: if ``x_t`` was reached by a certified step, the rule that certified
``x_{t+1}`` is a candidate at ``t + 1`` whose segment is clear and whose next state the same rule
certifies, so in noise-free runs the robot, once certified, stays out until ``T``
(``tests/sim/test_lookahead_robots.py``). Where no candidate is certified, the answer is kept.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from locsec.checks import as_points
from locsec.models.robot_safety import first_position, turn_range
from locsec.models.safety import UNSAFE_TOL, Safety
from locsec.models.savable import nearest_passing
from locsec.models.vehicles import Unicycle

__all__ = [
    "ESCAPE_TURNS",
    "LOOK_AHEAD_TURNS",
    "certified_starts",
    "certified_states",
    "escape_change",
    "robot_look_ahead",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
Policy = Callable[[int, FloatArray], FloatArray]

#: The escape rules' turns: the low and the high end of the turn range, and straight on.
ESCAPE_TURNS = ("low", "high", "straight")
#: Turns of the look-ahead's candidate grid over the turn range.
LOOK_AHEAD_TURNS = 33


def _speed_bounds(
    safety: Safety, model: Unicycle, v: FloatArray, pi_a: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The acceleration changes that keep ``|v_{t+1}| <= speed_max``, ``(N,)`` twice."""
    if not math.isfinite(safety.speed_max):
        return np.full(v.shape, -np.inf), np.full(v.shape, np.inf)
    dt = model.dt
    return (-safety.speed_max - v) / dt - pi_a, (safety.speed_max - v) / dt - pi_a


def escape_change(
    safety: Safety,
    model: Unicycle,
    x: FloatArray,
    pi: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    turn: str,
) -> tuple[FloatArray, BoolArray]:
    """An escape rule's change at the states ``x`` ``(N, 4)`` with nominal ``pi`` ``(N, 2)`` and
    box ``[lower, upper]`` (module docstring): the acceleration change nearest to stopping,
    ``-v / dt - pi_a``, within the box and the speed limit, and the turn change ``turn`` (an
    entry of :data:`ESCAPE_TURNS`). Returns the change ``(N, 2)`` and where the box and the
    speed limit meet (elsewhere the rule has no admissible input)."""
    v, dt = x[:, 3], model.dt
    s_lo, s_hi = _speed_bounds(safety, model, v, pi[:, 0])
    a_lo, a_hi = np.maximum(lower[:, 0], s_lo), np.minimum(upper[:, 0], s_hi)
    accel = np.clip(-v / dt - pi[:, 0], a_lo, np.maximum(a_lo, a_hi))
    lo, hi = turn_range(model, x, pi, lower, upper)
    if turn == "low":
        steer = lo
    elif turn == "high":
        steer = hi
    else:  # a turn input of 0: omega = 0 for both robots
        steer = np.clip(-pi[:, 1], lo, hi)
    return np.stack([accel, steer], axis=-1), a_lo <= a_hi


def _clear(safety: Safety, model: Unicycle, x_next: FloatArray) -> BoolArray:
    """Whether the segment ``p_{t+1} -> p_{t+2}`` that the state ``x_{t+1}`` ``(N, 4)`` fixes is
    clear of every zone by the margin, and its speed within the limit."""
    seg = safety.segment_distance(x_next[:, :2], first_position(model, x_next)).min(axis=-1)
    ok = seg >= safety.margin - UNSAFE_TOL
    if math.isfinite(safety.speed_max):
        ok &= np.abs(x_next[:, 3]) <= safety.speed_max * (1 + 1e-12)
    return ok


def certified_states(
    safety: Safety,
    model: Unicycle,
    x: FloatArray,
    policy: Policy,
    t: int,
    steps: int,
    d_max: float,
) -> BoolArray:
    """Whether the states ``x_t`` ``(N, 4)`` (taken at step ``t``, before decision ``t``) are
    certified (module docstring): some escape rule, applied at ``t .. steps - 1`` to the
    nominal policy's inputs ``policy(s, x_s)`` with the box ``D = d_max``, keeps every segment
    ``p_{s+1} -> p_{s+2}`` clear of the zones by the margin and every speed within the limit,
    noise-free. ``(N,)``; True for every state at ``t >= steps`` (no decision left)."""
    x = np.asarray(x, dtype=float)
    done = np.zeros(len(x), bool)
    if t >= steps:
        return ~done
    for turn in ESCAPE_TURNS:
        live = np.flatnonzero(~done)
        state = x[live]
        for s in range(t, steps):
            if live.size == 0:
                break
            pi = np.asarray(policy(s, state), dtype=float)
            lower, upper, _ = safety.input_box(pi, d_max)
            change, admissible = escape_change(safety, model, state, pi, lower, upper, turn)
            state = model.step(state, pi + change)
            keep = admissible & _clear(safety, model, state)
            live, state = live[keep], state[keep]
        done[live] = True
    return done


def robot_look_ahead(
    safety: Safety,
    model: Unicycle,
    own: FloatArray,
    nominal: FloatArray,
    delta: FloatArray,
    d_max: float,
    policy: Policy,
    t: int,
    steps: int,
    turns: int = LOOK_AHEAD_TURNS,
) -> tuple[FloatArray, BoolArray]:
    """The robots' look-ahead (module docstring) on the filter's changes ``delta`` ``(R, 2)`` at
    decision ``t`` of ``steps``, from the agent's own states ``own`` ``(R, 4)`` and nominal
    inputs ``nominal`` ``(R, 2)``: kept where the next state's segment is clear, its speed
    within the limit and the state certified (:func:`certified_states`), else replaced by the
    nearest (2-norm in the change) candidate within the box ``D`` whose next state is. Where no
    candidate is, the change is kept (the state was lost: a disturbance, an estimate error, a
    start the check let through). Returns the changes and where they were replaced, ``(R,)``.
    Only with keep-out zones."""
    out = np.array(delta, dtype=float, copy=True)
    replaced = np.zeros(len(out), bool)
    if not safety.keep_out:
        return out, replaced
    x = np.asarray(own, dtype=float)
    pi = np.asarray(nominal, dtype=float)
    x1 = model.step(x, pi + out)
    good = _clear(safety, model, x1)
    good[good] = certified_states(safety, model, x1[good], policy, t + 1, steps, d_max)
    bad = np.flatnonzero(~good)
    if bad.size == 0:
        return out, replaced
    xb, pib, want = x[bad], pi[bad], out[bad]
    lower, upper, _ = safety.input_box(pib, d_max)
    cands = _candidates(safety, model, xb, pib, want, lower, upper, turns)  # (B, C, 2)
    s_lo, s_hi = _speed_bounds(safety, model, xb[:, 3], pib[:, 0])
    a = cands[..., 0]
    allowed = (a >= np.maximum(lower[:, :1], s_lo[:, None]) - 1e-12) & (
        a <= np.minimum(upper[:, :1], s_hi[:, None]) + 1e-12
    )
    distance = np.where(allowed, np.linalg.norm(cands - want[:, None], axis=-1), np.inf)

    def saves(rows: NDArray[np.intp], cols: NDArray[np.intp]) -> BoolArray:
        nxt = model.step(xb[rows], pib[rows] + cands[rows, cols])
        ok = _clear(safety, model, nxt)
        ok[ok] = certified_states(safety, model, nxt[ok], policy, t + 1, steps, d_max)
        return ok

    chosen = nearest_passing(distance, saves)
    done = np.flatnonzero(chosen >= 0)
    out[bad[done]] = cands[done, chosen[done]]
    replaced[bad[done]] = True
    return out, replaced


def _candidates(
    safety: Safety,
    model: Unicycle,
    x: FloatArray,
    pi: FloatArray,
    want: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    turns: int,
) -> FloatArray:
    """The look-ahead's candidate changes ``(B, C, 2)`` (module docstring): the escape rules'
    own first inputs, then every turn of the grid (and the answer's own) with each
    acceleration (the rules' braking, the box's ends, the answer's)."""
    rules = [escape_change(safety, model, x, pi, lower, upper, turn)[0] for turn in ESCAPE_TURNS]
    lo, hi = turn_range(model, x, pi, lower, upper)
    grid = lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, turns)
    steer = np.concatenate([np.clip(want[:, 1:], lo[:, None], hi[:, None]), grid], axis=1)
    accels = np.stack([rules[0][:, 0], lower[:, 0], upper[:, 0], want[:, 0]], axis=1)
    accels = np.clip(accels, lower[:, :1], upper[:, :1])
    a = np.repeat(accels, steer.shape[1], axis=1)
    w = np.tile(steer, (1, accels.shape[1]))
    grid_cands = np.stack([a, w], axis=-1)
    return np.concatenate([np.stack(rules, axis=1), grid_cands], axis=1)


def certified_starts(
    safety: Safety,
    model: Unicycle,
    x0: FloatArray,
    policy: Policy,
    steps: int,
    d_max: float,
) -> BoolArray:
    """Whether the look-ahead can keep the robot out from each start ``x0`` ``(R, 4)``, ``(R,)``:
    the first decision's change it makes from the true start (the nominal input's where that is
    certified, else the nearest certified candidate, :func:`robot_look_ahead`) leads to a state
    whose segment is clear and which an escape rule certifies (:func:`certified_states`).

    The scenario check's test of a robot's start (the first segment ``p_0 -> p_1`` is tested
    before it). From a start where it holds, noise-free runs stay out until ``steps``: each
    later state is reached by a certified step (the look-ahead's invariance). Where it fails no
    input the look-ahead tries saves the robot; a sequence outside its candidates might.
    """
    x = as_points("x0", x0, 4).reshape(-1, 4)
    pi = np.asarray(policy(0, x), dtype=float)
    change, _ = robot_look_ahead(safety, model, x, pi, np.zeros_like(pi), d_max, policy, 0, steps)
    x1 = model.step(x, pi + change)
    ok = _clear(safety, model, x1)
    ok[ok] = certified_states(safety, model, x1[ok], policy, 1, steps, d_max)
    return ok
