"""Whether a state can be kept out of the keep-out zones under an input limit (eq. (2)), and the
safety filter's look-ahead that keeps it so.

With unbounded inputs every state whose fixed next segment ``p_t -> p_{t+1} = p_t + dt v_t`` is
clear of the zones (by the margin) can be saved: ``u_t = -v_t`` stops the agent at ``p_{t+1}``.
Under an input limit ``||u_t|| <= u_max`` it may have to brake for several steps, or swerve, and
a fast state towards a zone can be lost although its next segment is clear.
:func:`savable_states` searches for a saving input sequence, for many states at once: every
sequence of ``depth`` inputs on a ``grid x grid`` lattice of the admissible set (the box, or the
inscribed polygon of a 2-norm limit, as the safety filter's rows; the speed polygon on every
``v_{t+1}``), each followed by braking at the limit along the velocity until the agent stops. A
sequence saves the state when every segment it moves on stays clear of every zone by the margin;
a stopped agent stays out for ever. Finding one proves the state savable; finding none refuses it
(a state saved only by a sequence off the lattice would be refused:
``tests/models/test_start_savable.py`` measures it against a deeper search on another grid).
:func:`can_be_kept_out` is the scenario check's test of a start.

The look-ahead (:func:`look_ahead`): the one-step filter may choose an input after which the
state is no longer savable, and the agent, braking too late, enters. So after the filter's answer
the next state ``(p_{t+1}, v_{t+1})`` is searched; where it is not savable, the input is replaced
by the one nearest to the answer among the first inputs of saving sequences: the lattice and the
braking input, each kept where its next state is savable with one step fewer of search. If the
state ``x_t`` is savable (a lattice or braking first input, then ``depth - 1`` lattice inputs,
then braking), one of these is, and its next state is savable again: from a start the check
accepts, the noise-free agent never enters (``tests/sim/test_lookahead.py``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "SAVE_DEPTH",
    "SAVE_GRID",
    "can_be_kept_out",
    "look_ahead",
    "nearest_passing",
    "savable_states",
    "within_limits",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Steps of the lattice search before braking, and the lattice's points per coordinate.
SAVE_DEPTH = 2
SAVE_GRID = 17
#: Most braking steps tried (enough to stop from any speed the limits allow).
MAX_BRAKING_STEPS = 10_000
#: Search nodes expanded at once (bounds the memory of a search: about 100 bytes a node).
MAX_NODES = 1 << 17
#: The look-ahead searches its candidates nearest first, in batches ending at these ranks (then
#: the rest): the first batch with a saving candidate holds the nearest one.
CANDIDATE_BATCHES = (1, 8, 32)


def nearest_passing(
    distance: FloatArray, passes: Callable[[NDArray[np.intp], NDArray[np.intp]], BoolArray]
) -> NDArray[np.intp]:
    """The nearest candidate of each row that passes a test, searched in batches.

    Parameters
    ----------
    distance : ndarray, shape (B, C)
        Each candidate's distance from the wanted input; ``inf`` marks a candidate not allowed
        (it is never tested).
    passes : callable
        ``passes(rows, cols)`` tells, for candidate ``cols[k]`` of row ``rows[k]``, whether it
        passes (the look-ahead's saving test).

    Returns
    -------
    ndarray, shape (B,)
        The index of each row's nearest passing candidate (ties: the lower index), ``-1``
        where none passes. The candidates are tested nearest first, in batches ending at the
        ranks :data:`CANDIDATE_BATCHES` (then the rest), so a row's search stops at the first
        batch that holds a passing candidate.
    """
    order = np.argsort(distance, axis=1, kind="stable")
    chosen = np.full(len(distance), -1, np.intp)
    rank, open_ = 0, np.arange(len(distance))
    for edge in (*CANDIDATE_BATCHES, distance.shape[1]):
        stop = min(max(edge, rank), distance.shape[1])
        if open_.size == 0 or rank >= stop:
            break
        pick = order[open_, rank:stop]  # (O, k) candidate indices, nearest first
        rows = np.repeat(open_, pick.shape[1])
        cols = pick.reshape(-1)
        live = np.flatnonzero(np.isfinite(distance[rows, cols]))
        ok = np.zeros(len(rows), bool)
        ok[live] = passes(rows[live], cols[live])
        hit = ok.reshape(pick.shape)
        found = hit.any(axis=1)
        chosen[open_[found]] = pick[np.arange(len(pick)), hit.argmax(axis=1)][found]
        open_, rank = open_[~found], stop
    return chosen


def _admissible(safety: Any, grid: int) -> FloatArray:
    """The lattice of total inputs, ``(G, 2)``: the box, or the 2-norm limit's polygon."""
    line = np.linspace(-safety.u_max, safety.u_max, grid)
    lattice = np.stack(np.meshgrid(line, line), axis=-1).reshape(-1, 2)
    if safety.u_norm == "2":
        bound = safety.u_max * safety.polygon_factor
        lattice = lattice[(lattice @ safety.polygon_normals().T <= bound + 1e-12).all(axis=1)]
    return lattice


def _speed_ok(safety: Any, v: FloatArray) -> BoolArray:
    """The filter's speed rows (the inscribed polygon) on velocities ``(N, 2)``."""
    if not math.isfinite(safety.speed_max):
        return np.ones(len(v), bool)
    bound = safety.speed_max * safety.polygon_factor
    return (v @ safety.polygon_normals().T <= bound + 1e-12).all(axis=1)


def within_limits(safety: Any, v: FloatArray, u: FloatArray) -> BoolArray:
    """Whether the inputs ``u`` ``(N, 2)`` at the velocities ``v`` keep the filter's input and
    speed rows (the box or inscribed polygon of ``u_max``, the speed polygon on ``v + u``) to
    the QP's feasibility tolerance (relative 1e-9), ``(N,)``."""
    ok = np.ones(len(u), bool)
    if math.isfinite(safety.u_max):
        if safety.u_norm == "inf":
            ok &= np.abs(u).max(axis=1) <= safety.u_max * (1.0 + 1e-9) + 1e-12
        else:
            bound = safety.u_max * safety.polygon_factor
            ok &= (u @ safety.polygon_normals().T <= bound * (1.0 + 1e-9) + 1e-12).all(axis=1)
    if math.isfinite(safety.speed_max):
        bound = safety.speed_max * safety.polygon_factor
        ok &= ((v + u) @ safety.polygon_normals().T <= bound * (1.0 + 1e-9) + 1e-12).all(axis=1)
    return ok


def _clear(safety: Any, a: FloatArray, b: FloatArray) -> BoolArray:
    return safety.segment_distance(a, b).min(axis=-1) >= safety.margin


def _reach(safety: Any) -> float:
    """The braking input's size in the limit's own measure of the velocity (its inscribed disc
    for a 2-norm limit)."""
    return float(safety.u_max if safety.u_norm == "inf" else safety.u_max * safety.polygon_factor)


def _size(safety: Any, v: FloatArray) -> FloatArray:
    return np.abs(v).max(axis=1) if safety.u_norm == "inf" else np.linalg.norm(v, axis=1)


def _brake(safety: Any, v: FloatArray) -> FloatArray:
    """The velocity after one braking step at the limit along itself, ``(N, 2)``."""
    size = _size(safety, v)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(size > 0, 1.0 - np.minimum(1.0, _reach(safety) / size), 0.0)
    return v * scale[:, None]


def _brakes_out(safety: Any, p: FloatArray, v: FloatArray, dt: float) -> BoolArray:
    """Whether braking at the limit along the velocity keeps every segment clear until the
    agent stops, ``(N,)`` (``p`` and ``v`` are overwritten). The braking input ``-s v``
    (``s <= 1`` the largest the limit allows) shrinks the velocity along itself, so the speed
    rows keep holding."""
    ok = np.ones(len(p), bool)
    if math.isinf(safety.u_max):
        return ok
    reach = _reach(safety)
    live = np.flatnonzero(np.abs(v).max(axis=1) > 0)
    for _ in range(MAX_BRAKING_STEPS):
        if live.size == 0:
            break
        vl = v[live]
        size = _size(safety, vl)
        v_next = vl * (1.0 - np.minimum(1.0, reach / size))[:, None]
        p_next = p[live] + dt * v_next
        ok[live] &= _clear(safety, p[live], p_next)
        p[live], v[live] = p_next, v_next
        live = live[ok[live] & (np.abs(v_next).max(axis=1) > 0)]
    ok[live] = False  # still moving after MAX_BRAKING_STEPS: not shown to stop clear
    return ok


def _reach_clear(safety: Any, p: FloatArray, v: FloatArray, dt: float) -> BoolArray:
    """A cheap sufficient test of :func:`_brakes_out`, ``(N,)``: braking shrinks the speed by
    the fraction ``r / s`` of its start per step (``s`` the velocity's size, ``r`` the reach),
    so the braking path is ``L = dt ||v|| sum_{k=1}^{m} (1 - k r / s)`` long, ``m = floor(s / r)``;
    the signed distance is 1-Lipschitz, so a clearance of ``L`` beyond the margin keeps every
    braking segment out."""
    size, speed = _size(safety, v), np.linalg.norm(v, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(size > 0, size / _reach(safety), 0.0)
        m = np.floor(q)
        length = np.where(size > 0, dt * speed * (m - m * (m + 1.0) / (2.0 * q)), 0.0)
    clearance = safety.signed_distance(p).min(axis=-1) - safety.margin
    return (m < MAX_BRAKING_STEPS) & (clearance >= length * (1.0 + 1e-9) + 1e-12)


def _brakes(safety: Any, p: FloatArray, v: FloatArray, dt: float) -> BoolArray:
    """:func:`_brakes_out`, the cheap test first (most states are far from every zone)."""
    ok = _reach_clear(safety, p, v, dt)
    rest = np.flatnonzero(~ok)
    if rest.size:
        ok[rest] = _brakes_out(safety, p[rest].copy(), v[rest].copy(), dt)
    return ok


def _search(
    safety: Any,
    p: FloatArray,
    v: FloatArray,
    owner: NDArray[np.intp],
    levels: int,
    dt: float,
    lattice: FloatArray,
    saved: BoolArray,
) -> None:
    """Mark ``saved[owner]`` where braking from the nodes ``(p, v)`` (the position after the
    segment the velocity fixes), or ``levels`` more lattice inputs then braking, stays clear.
    Nodes go in batches of ``MAX_NODES / G`` (bounded memory); a saved owner's nodes are
    dropped."""
    batch = max(1, MAX_NODES // max(1, len(lattice)))
    for start in range(0, len(p), batch):
        o = owner[start : start + batch]
        keep = ~saved[o]
        pc, vc, o = p[start : start + batch][keep], v[start : start + batch][keep], o[keep]
        if o.size == 0:
            continue
        saved[o[_brakes(safety, pc, vc, dt)]] = True
        if levels == 0:
            continue
        keep = ~saved[o]
        pc, vc, o = pc[keep], vc[keep], o[keep]
        v_next = (vc[:, None, :] + lattice[None]).reshape(-1, 2)
        p_now = np.repeat(pc, len(lattice), axis=0)
        p_next = p_now + dt * v_next
        grow = _speed_ok(safety, v_next)
        grow[grow] = _clear(safety, p_now[grow], p_next[grow])
        o_next = np.repeat(o, len(lattice))[grow]
        _search(safety, p_next[grow], v_next[grow], o_next, levels - 1, dt, lattice, saved)


def savable_states(
    safety: Any, x: FloatArray, dt: float, depth: int = SAVE_DEPTH, grid: int = SAVE_GRID
) -> BoolArray:
    """Whether some admissible input sequence keeps each state ``x = (p_t, v_t)`` ``(N, 4)`` of
    eq. (2) clear of every zone by the margin for ever, ``(N,)`` (module docstring): the fixed
    segment ``p_t -> p_t + dt v_t``, then ``depth`` steps on the lattice, then braking to a
    stop. Without an input limit, the fixed segment alone."""
    x = np.asarray(x, float).reshape(-1, 4)
    p0, v0 = x[:, :2], x[:, 2:]
    p1 = p0 + dt * v0
    ok = _clear(safety, p0, p1)
    if math.isinf(safety.u_max):
        return ok
    saved = np.zeros(len(x), bool)
    live = np.flatnonzero(ok)
    _search(safety, p1[live], v0[live], live, depth, dt, _admissible(safety, grid), saved)
    return saved


def can_be_kept_out(
    safety: Any, x0: FloatArray, dt: float, depth: int = SAVE_DEPTH, grid: int = SAVE_GRID
) -> bool:
    """Whether some admissible input sequence keeps the start ``x0 = (p_0, v_0)`` of eq. (2)
    clear of every zone by the margin for ever (module docstring): ``depth`` steps on the
    lattice, then braking to a stop."""
    return bool(savable_states(safety, np.asarray(x0, float)[None], dt, depth, grid)[0])


def look_ahead(
    safety: Any,
    x: FloatArray,
    nominal: FloatArray,
    delta: FloatArray,
    dt: float,
    box: tuple[FloatArray, FloatArray] | None = None,
    depth: int = SAVE_DEPTH,
    grid: int = SAVE_GRID,
) -> tuple[FloatArray, BoolArray]:
    """The safety filter's look-ahead (module docstring): the changes ``delta`` ``(R, 2)`` at
    the states ``x`` ``(R, 4)``, kept where the next state ``(p_t + dt v_t, v_t + pi_t +
    delta_t)`` of eq. (2) is savable (:func:`savable_states`) and the input within the input
    and speed limits (:func:`within_limits`; an infeasible step's least-violation change may
    break them), replaced elsewhere by the change to the admissible input nearest (2-norm) to
    ``pi_t + delta_t`` among the first inputs of saving sequences. The replacement keeps the
    input and speed limits, and the box ``box = (lower, upper)`` on the change (the
    letter's ``D``) where a candidate within it saves the state; else the nearest outside it
    (safety first, as where the input limit and ``D`` conflict), and never a mission's rows
    (:func:`locsec.sim.step.applied_change` keeps the safe change). Where no candidate saves
    the state (it was not savable: a disturbance, an estimate error), the change is kept.
    Returns the changes and where they were replaced, ``(R,)``. Only with zones, segment rows
    and a finite input limit (else every state with a clear next segment is savable)."""
    out = np.array(delta, float, copy=True)
    replaced = np.zeros(len(out), bool)
    if not safety.keep_out or not safety.segments or math.isinf(safety.u_max):
        return out, replaced
    p, v = x[:, :2], x[:, 2:]
    p1 = p + dt * v
    good = within_limits(safety, v, nominal + out)
    good[good] = savable_states(safety, np.hstack([p1, v + (nominal + out)])[good], dt, depth)
    bad = np.flatnonzero(~good)
    if bad.size == 0:
        return out, replaced
    # Candidate inputs, (B, C, 2): the braking input, then the lattice, within the limits.
    pb, vb, pi, u = p1[bad], v[bad], nominal[bad], nominal[bad] + out[bad]
    lattice = _admissible(safety, grid)
    grid_inputs = np.broadcast_to(lattice, (len(bad), *lattice.shape))
    cands = np.concatenate([(_brake(safety, vb) - vb)[:, None], grid_inputs], axis=1)
    change = cands - pi[:, None]  # the change each candidate asks (applied as pi + change)
    v_next = vb[:, None] + (pi[:, None] + change)
    allowed = within_limits(
        safety, np.repeat(vb, cands.shape[1], axis=0), (pi[:, None] + change).reshape(-1, 2)
    ).reshape(cands.shape[:2])
    distance = np.where(allowed, np.linalg.norm(cands - u[:, None], axis=-1), np.inf)
    if box is not None:  # the candidates outside the box after every one within it
        lower, upper = box[0][bad][:, None], box[1][bad][:, None]
        outside = ((change < lower - 1e-12) | (change > upper + 1e-12)).any(axis=-1)
        distance = distance + np.where(outside, distance.max(initial=0.0, where=allowed) + 1.0, 0.0)

    def saves(rows: NDArray[np.intp], cols: NDArray[np.intp]) -> BoolArray:
        states = np.hstack([pb[rows], v_next[rows, cols]])
        return savable_states(safety, states, dt, max(depth - 1, 0), grid)

    chosen = nearest_passing(distance, saves)
    done = np.flatnonzero(chosen >= 0)
    out[bad[done]] = change[done, chosen[done]]
    replaced[bad[done]] = True
    return out, replaced
