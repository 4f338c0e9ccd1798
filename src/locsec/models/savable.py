"""Whether a start can be kept out of the keep-out zones under an input limit (eq. (2)).

With unbounded inputs every start whose fixed first segment ``p_0 -> p_1 = p_0 + dt v_0`` is
clear of the zones (by the margin) can be saved: ``u_0 = -v_0`` stops the agent at ``p_1``.
Under an input limit ``||u_t|| <= u_max`` it may have to brake for several steps, or swerve, and
a fast start towards a zone can be lost although its first segment is clear.
:func:`can_be_kept_out` searches for a saving input sequence: every sequence of ``depth`` inputs
on a ``grid x grid`` lattice of the admissible set (the box, or the inscribed polygon of a 2-norm
limit, as the safety filter's rows; the speed polygon on every ``v_{t+1}``), each followed by
braking at the limit along the velocity until the agent stops. A sequence saves the start when
every segment it moves on stays clear of every zone by the margin; a stopped agent stays out for
ever. Finding one proves the start savable; finding none refuses it (a start saved only by a
sequence off the lattice would be refused: ``tests/models/test_start_savable.py`` measures it
against a deeper search on another grid).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["SAVE_DEPTH", "SAVE_GRID", "can_be_kept_out"]

FloatArray = NDArray[np.float64]

#: Steps of the lattice search before braking, and the lattice's points per coordinate.
SAVE_DEPTH = 2
SAVE_GRID = 17
#: Most braking steps tried (enough to stop from any speed the limits allow).
MAX_BRAKING_STEPS = 10_000


def _admissible(safety: Any, grid: int) -> FloatArray:
    """The lattice of total inputs, ``(G, 2)``: the box, or the 2-norm limit's polygon."""
    line = np.linspace(-safety.u_max, safety.u_max, grid)
    lattice = np.stack(np.meshgrid(line, line), axis=-1).reshape(-1, 2)
    if safety.u_norm == "2":
        bound = safety.u_max * safety.polygon_factor
        lattice = lattice[(lattice @ safety.polygon_normals().T <= bound + 1e-12).all(axis=1)]
    return lattice


def _speed_ok(safety: Any, v: FloatArray) -> NDArray[np.bool_]:
    """The filter's speed rows (the inscribed polygon) on velocities ``(N, 2)``."""
    if not math.isfinite(safety.speed_max):
        return np.ones(len(v), bool)
    bound = safety.speed_max * safety.polygon_factor
    return (v @ safety.polygon_normals().T <= bound + 1e-12).all(axis=1)


def _clear(safety: Any, a: FloatArray, b: FloatArray) -> NDArray[np.bool_]:
    return safety.segment_distance(a, b).min(axis=-1) >= safety.margin


def _brakes_out(safety: Any, p: FloatArray, v: FloatArray, dt: float) -> NDArray[np.bool_]:
    """Whether braking at the limit along the velocity keeps every segment clear until the
    agent stops, ``(N,)`` (``p`` and ``v`` are overwritten). The braking input ``-s v``
    (``s <= 1`` the largest the limit allows) shrinks the velocity along itself, so the speed
    rows keep holding."""
    ok = np.ones(len(p), bool)
    if math.isinf(safety.u_max):
        return ok
    reach = safety.u_max if safety.u_norm == "inf" else safety.u_max * safety.polygon_factor
    live = np.flatnonzero(np.abs(v).max(axis=1) > 0)
    for _ in range(MAX_BRAKING_STEPS):
        if live.size == 0:
            break
        vl = v[live]
        size = np.abs(vl).max(axis=1) if safety.u_norm == "inf" else np.linalg.norm(vl, axis=1)
        v_next = vl * (1.0 - np.minimum(1.0, reach / size))[:, None]
        p_next = p[live] + dt * v_next
        ok[live] &= _clear(safety, p[live], p_next)
        p[live], v[live] = p_next, v_next
        live = live[ok[live] & (np.abs(v_next).max(axis=1) > 0)]
    ok[live] = False  # still moving after MAX_BRAKING_STEPS: not shown to stop clear
    return ok


def can_be_kept_out(
    safety: Any, x0: FloatArray, dt: float, depth: int = SAVE_DEPTH, grid: int = SAVE_GRID
) -> bool:
    """Whether some admissible input sequence keeps the start ``x0 = (p_0, v_0)`` of eq. (2)
    clear of every zone by the margin for ever (module docstring): ``depth`` steps on the
    lattice, then braking to a stop."""
    p = np.asarray(x0[:2], float)[None]
    v = np.asarray(x0[2:], float)[None]
    p1 = p + dt * v
    if not _clear(safety, p, p1)[0]:
        return False
    p = p1
    if _brakes_out(safety, p.copy(), v.copy(), dt)[0]:
        return True
    lattice = _admissible(safety, grid)
    for _ in range(depth):
        v_next = (v[:, None, :] + lattice[None]).reshape(-1, 2)
        p_now = np.repeat(p, len(lattice), axis=0)
        p_next = p_now + dt * v_next
        keep = _speed_ok(safety, v_next)
        keep[keep] = _clear(safety, p_now[keep], p_next[keep])
        p, v = p_next[keep], v_next[keep]
        if len(p) == 0:
            return False
        if _brakes_out(safety, p.copy(), v.copy(), dt).any():
            return True
    return False
