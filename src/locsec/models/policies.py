"""Nominal control policies ``pi`` (Section II): what the agent would do without secrecy.

A policy is any callable ``policy(t, estimate) -> u`` mapping the step ``t`` and the agent's own
state estimate ``estimate`` of shape ``(R, 4)`` to nominal inputs of shape ``(R, 2)``. Policies
are stateless, so a controller may call them on predicted states to look ahead. The planners
predict the closed loop ``u_k = pi(x_k) + delta_k``; they need the policy's Jacobian
``d pi / d x`` along the prediction, from the policy's ``jacobian(t, estimate)`` method when it
has one and by central finite differences (:func:`policy_jacobian`) otherwise.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.errors import ValidationError, require_finite

__all__ = ["NominalPolicy", "Schedule", "WaypointTracker", "policy_jacobian"]

FloatArray = NDArray[np.float64]


class NominalPolicy(Protocol):
    """``pi(t, x_hat)``: nominal input ``(R, 2)`` at step ``t`` for estimates ``(R, 4)``."""

    def __call__(self, t: int, estimate: FloatArray) -> FloatArray: ...


def policy_jacobian(policy: NominalPolicy, t: int, estimate: FloatArray) -> FloatArray:
    """``d pi(t, x) / d x`` at each estimate, shape ``(R, 2, 4)``.

    Uses ``policy.jacobian`` when the policy has one; otherwise central finite differences with a
    step of ``1e-6 * max(1, |x_i|)`` (exact for policies that are affine between their kinks).
    """
    x = np.asarray(estimate, dtype=float)
    exact = getattr(policy, "jacobian", None)
    if exact is not None:
        return np.asarray(exact(t, x), dtype=float)
    runs = x.shape[0]
    step = 1e-6 * np.maximum(1.0, np.abs(x))  # (R, 4)
    jac = np.empty((runs, 2, 4))
    for i in range(4):
        e = np.zeros_like(x)
        e[:, i] = step[:, i]
        jac[:, :, i] = (policy(t, x + e) - policy(t, x - e)) / (2.0 * step[:, i, None])
    return jac


@dataclass(frozen=True)
class Schedule:
    """Piecewise-constant open-loop input: ``u_t = inputs[k]`` for ``starts[k] <= t < starts[k+1]``.

    The letter's case study (Section IV) is ``Schedule([0, 6], [(0.5, 0.5), (0.9, -1.8)])``.

    Parameters
    ----------
    starts : sequence of int
        First step of each segment, strictly increasing, the first one 0.
    inputs : array_like, shape (K, 2)
        Input of each segment.
    """

    starts: tuple[int, ...]
    inputs: FloatArray

    def __post_init__(self) -> None:
        starts = tuple(int(s) for s in self.starts)
        inputs = np.array(self.inputs, dtype=float).reshape(-1, 2)
        if not starts or starts[0] != 0:
            raise ValidationError("schedule[0].start", starts[0] if starts else None, "must be 0")
        if any(b <= a for a, b in pairwise(starts)):
            raise ValidationError("schedule.start", list(starts), "must be strictly increasing")
        if len(starts) != inputs.shape[0]:
            raise ValidationError("schedule", len(starts), "needs one input per start")
        require_finite("schedule.u", inputs)
        inputs.setflags(write=False)
        object.__setattr__(self, "starts", starts)
        object.__setattr__(self, "inputs", inputs)

    def input_at(self, t: int) -> FloatArray:
        """The input of step ``t``, shape ``(2,)``."""
        k = int(np.searchsorted(self.starts, t, side="right")) - 1
        return self.inputs[max(k, 0)]

    def __call__(self, t: int, estimate: FloatArray) -> FloatArray:
        return np.broadcast_to(self.input_at(t), (np.shape(estimate)[0], 2)).copy()

    def jacobian(self, t: int, estimate: FloatArray) -> FloatArray:
        """Open loop: ``d pi / d x = 0``, shape ``(R, 2, 4)``."""
        return np.zeros((np.shape(estimate)[0], 2, 4))


def waypoint_schedule(
    waypoints: ArrayLike, arrive_by: Sequence[int]
) -> tuple[FloatArray, tuple[int, ...]]:
    """Checked time-tagged waypoints: ``(K, 2)`` finite positions and K strictly increasing
    arrival steps (the trackers of this module and of :mod:`locsec.models.vehicles`)."""
    wp = np.array(waypoints, dtype=float).reshape(-1, 2)
    arrive = tuple(int(a) for a in arrive_by)
    if wp.shape[0] == 0:
        raise ValidationError("waypoints", [], "needs at least one waypoint")
    require_finite("waypoints", wp)
    if len(arrive) != wp.shape[0]:
        raise ValidationError("arrive_by", list(arrive), "needs one step per waypoint")
    if any(b <= a for a, b in pairwise(arrive)):
        raise ValidationError("arrive_by", list(arrive), "must be strictly increasing")
    return wp, arrive


def waypoint_target(waypoints: FloatArray, arrive_by: Sequence[int], t: int) -> FloatArray:
    """The waypoint targeted at step ``t`` (the first not yet due; the last after the end)."""
    k = int(np.searchsorted(arrive_by, t, side="right"))
    return waypoints[min(k, len(arrive_by) - 1)]


@dataclass(frozen=True)
class WaypointTracker:
    """State feedback towards time-tagged waypoints: a real function ``pi(x_hat)``.

    At step ``t`` the target is the first waypoint whose ``arrive_by`` step is later than ``t``
    (the last one afterwards), and the input is a saturated PD law on the double integrator
    ``u = clip(gain (w - p_hat) - damping v_hat, -u_max, u_max)``.

    Parameters
    ----------
    waypoints : array_like, shape (K, 2)
    arrive_by : sequence of int, length K
        Step by which each waypoint should be reached, strictly increasing.
    gain, damping : float
        Position and velocity gains (per step).
    u_max : float
        Bound on each input component.
    """

    waypoints: FloatArray
    arrive_by: tuple[int, ...]
    gain: float = 0.3
    damping: float = 0.8
    u_max: float = 2.0

    def __post_init__(self) -> None:
        wp, arrive = waypoint_schedule(self.waypoints, self.arrive_by)
        for name in ("gain", "damping", "u_max"):
            require_finite(f"{name}", getattr(self, name))
            if getattr(self, name) < 0:
                raise ValidationError(f"{name}", getattr(self, name), "must be >= 0")
        wp.setflags(write=False)
        object.__setattr__(self, "waypoints", wp)
        object.__setattr__(self, "arrive_by", arrive)

    def target_at(self, t: int) -> FloatArray:
        """Waypoint targeted at step ``t``, shape ``(2,)``."""
        return waypoint_target(self.waypoints, self.arrive_by, t)

    def __call__(self, t: int, estimate: FloatArray) -> FloatArray:
        x = np.asarray(estimate, dtype=float)
        u = self.gain * (self.target_at(t) - x[:, :2]) - self.damping * x[:, 2:]
        return np.clip(u, -self.u_max, self.u_max)

    def jacobian(self, t: int, estimate: FloatArray) -> FloatArray:
        """``d pi / d x``, shape ``(R, 2, 4)``: ``[-gain I, -damping I]`` where the input is not
        saturated, zero in a saturated component."""
        x = np.asarray(estimate, dtype=float)
        u = self.gain * (self.target_at(t) - x[:, :2]) - self.damping * x[:, 2:]
        free = (np.abs(u) < self.u_max).astype(float)  # (R, 2)
        jac = np.zeros((x.shape[0], 2, 4))
        for c in range(2):
            jac[:, c, c] = -self.gain * free[:, c]
            jac[:, c, 2 + c] = -self.damping * free[:, c]
        return jac
