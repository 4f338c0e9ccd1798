"""Nonlinear robots: the unicycle and the kinematic bicycle, and a heading tracker for them.

The letter's agent is a double integrator, eq. (2)
(:class:`locsec.models.dynamics.DoubleIntegrator`). A wheeled robot is not: its state is ``x =
(p_x, p_y, theta, v)`` (position, heading in radians, speed along the heading), a 4-vector like the
double integrator's so that every array of the rollout keeps its shape, and the position is
``x[..., :2]`` for both. The discrete step is the forward-Euler step with sampling period ``dt``:

.. math:: p_{t+1} = p_t + dt\\, v_t e(\\theta_t), \\quad
          \\theta_{t+1} = \\theta_t + dt\\, \\omega_t, \\quad v_{t+1} = v_t + dt\\, a_t,
          \\quad x_{t+1} \\leftarrow x_{t+1} + w_t,\\ w_t \\sim N(0, Q),

with ``e(theta) = (cos theta, sin theta)``. The inputs are the acceleration ``a`` (m/s^2) and the
turn rate ``omega`` (rad/s, :class:`Unicycle`) or the steering angle ``delta_f`` (rad,
:class:`KinematicBicycle`, rear-axle reference point, ``omega = v tan(delta_f) / L``). Unlike
eq. (2), the inputs are rates scaled by ``dt`` (physical units); the heading is not wrapped (it
is continuous along a path, so a particle filter's weighted mean of it is meaningful).

The secrecy controller of P2 (13) needs how the input of step ``t`` moves the position at
``t + 2`` (it first moves it there). For the Euler step,

.. math:: p_{t+2} = p_t + dt\\, v_t e(\\theta_t) + dt\\, v_{t+1} e(\\theta_{t+1}),

so ``B = d p_{t+2} / d u_t`` has the columns ``dt^2 e(theta_{t+1})`` (acceleration) and
``dt v_{t+1} (d theta_{t+1} / d u_1) e_perp(theta_{t+1})`` (turn),
``e_perp = (-sin, cos)`` (:meth:`Unicycle.position_jacobian`); the double integrator's is ``dt I``.
``B`` is singular at zero speed: a robot at rest cannot be steered sideways.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.checks import as_points
from locsec.errors import ValidationError, require_finite
from locsec.models.dynamics import SampledModel
from locsec.models.network import Network
from locsec.models.policies import waypoint_schedule, waypoint_target

__all__ = [
    "HeadingTracker",
    "KinematicBicycle",
    "Unicycle",
    "from_cartesian",
    "linearised_pcrb",
    "to_cartesian",
]

FloatArray = NDArray[np.float64]


def to_cartesian(x: ArrayLike) -> FloatArray:
    """``(p_x, p_y, theta, v) -> (p_x, p_y, v cos theta, v sin theta)``, batched.

    The double-integrator state of the same motion (e.g. a mismatched adversary's prior).
    """
    x = as_points("x", x, 4)
    out = np.array(x, dtype=float, copy=True)
    out[..., 2] = x[..., 3] * np.cos(x[..., 2])
    out[..., 3] = x[..., 3] * np.sin(x[..., 2])
    return out


def from_cartesian(x: ArrayLike) -> FloatArray:
    """``(p_x, p_y, v_x, v_y) -> (p_x, p_y, atan2(v_y, v_x), |v|)``, batched (heading 0 at rest).

    A double-integrator estimate read as a vehicle state (the inverse of :func:`to_cartesian`
    for a positive speed and a heading in ``(-pi, pi]``).
    """
    x = as_points("x", x, 4)
    out = np.array(x, dtype=float, copy=True)
    out[..., 2] = np.arctan2(x[..., 3], x[..., 2])
    out[..., 3] = np.hypot(x[..., 2], x[..., 3])
    return out


@dataclass(frozen=True)
class Unicycle(SampledModel):
    """Unicycle robot: state ``(p_x, p_y, theta, v)``, inputs ``(a, omega)``, forward Euler.

    Parameters
    ----------
    dt : float
        Sampling period in seconds.
    q : float or array_like, shape (4,) or (4, 4)
        Disturbance covariance ``Q`` on ``(p_x, p_y, theta, v)``: a scalar (times the identity),
        a diagonal or a full PSD matrix.
    """

    dt: float = 1.0
    q: FloatArray = field(default_factory=lambda: 1e-4 * np.eye(4))
    kind = "unicycle"

    # -- the turn rate of the second input (the bicycle overrides these two) -----------------
    def turn_rate(self, v: FloatArray, u1: FloatArray) -> FloatArray:
        """``omega`` from the speed ``v`` and the second input ``u1``: ``u1`` itself."""
        return np.broadcast_to(u1, np.broadcast_shapes(np.shape(v), np.shape(u1)))

    def turn_rate_derivative(self, v: FloatArray, u1: FloatArray) -> FloatArray:
        """``d omega / d u1``: 1."""
        return np.ones(np.broadcast_shapes(np.shape(v), np.shape(u1)))

    def turn_rate_speed_derivative(self, v: FloatArray, u1: FloatArray) -> FloatArray:
        """``d omega / d v``: 0."""
        return np.zeros(np.broadcast_shapes(np.shape(v), np.shape(u1)))

    # -- dynamics ----------------------------------------------------------------------------
    def step(self, x: ArrayLike, u: ArrayLike, noise: ArrayLike | None = None) -> FloatArray:
        """One Euler step (module docstring), batched over leading axes.

        Parameters
        ----------
        x : array_like, shape (..., 4)
            States ``(p_x, p_y, theta, v)``.
        u : array_like, shape (..., 2)
            Inputs ``(a, omega)`` (bicycle: ``(a, delta_f)``).
        noise : array_like, shape (..., 4), optional
            Standard-normal draws; the disturbance is ``noise @ L.T``. None: no disturbance.
        """
        x = as_points("x", x, 4)
        u = as_points("u", u, 2)
        w = None if noise is None else np.asarray(noise, dtype=float) @ self.noise_factor.T
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1], () if w is None else w.shape[:-1])
        theta, v = x[..., 2], x[..., 3]
        out = np.empty((*lead, 4))
        out[..., 0] = x[..., 0] + self.dt * v * np.cos(theta)
        out[..., 1] = x[..., 1] + self.dt * v * np.sin(theta)
        out[..., 2] = theta + self.dt * self.turn_rate(v, u[..., 1])
        out[..., 3] = v + self.dt * u[..., 0]
        if w is not None:
            out += w
        return out

    def state_jacobian(self, x: ArrayLike, u: ArrayLike) -> FloatArray:
        """``F = d x_{t+1} / d x_t`` of the noise-free step, shape ``(..., 4, 4)``."""
        x = as_points("x", x, 4)
        u = as_points("u", u, 2)
        dt = self.dt
        theta, v = x[..., 2], x[..., 3]
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        out = np.zeros((*lead, 4, 4))
        out[..., 0, 0] = out[..., 1, 1] = out[..., 2, 2] = out[..., 3, 3] = 1.0
        out[..., 0, 2] = -dt * v * np.sin(theta)
        out[..., 0, 3] = dt * np.cos(theta)
        out[..., 1, 2] = dt * v * np.cos(theta)
        out[..., 1, 3] = dt * np.sin(theta)
        out[..., 2, 3] = dt * self.turn_rate_speed_derivative(v, u[..., 1])
        return out

    def input_jacobian(self, x: ArrayLike, u: ArrayLike) -> FloatArray:
        """``G = d x_{t+1} / d u_t`` of the noise-free step, shape ``(..., 4, 2)``: the inputs
        move only the heading (through the turn rate) and the speed, one step later."""
        x = as_points("x", x, 4)
        u = as_points("u", u, 2)
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        out = np.zeros((*lead, 4, 2))
        out[..., 2, 1] = self.dt * self.turn_rate_derivative(x[..., 3], u[..., 1])
        out[..., 3, 0] = self.dt
        return out

    def predict_position(self, x: ArrayLike, u: ArrayLike, steps: int = 2) -> FloatArray:
        """Noise-free position ``steps`` ahead when ``u`` is applied now and zero input after.

        (Zero input: constant speed and heading, the double integrator's "nothing after". For
        ``steps = 2`` the later inputs do not matter: ``u_{t+1}`` first moves ``p_{t+3}``.)
        """
        x = as_points("x", x, 4)
        u = as_points("u", u, 2)
        if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
            raise ValidationError("steps", steps, "must be a positive integer")
        state = self.step(x, u)
        zero = np.zeros(2)
        for _ in range(int(steps) - 1):
            state = self.step(state, zero)
        return state[..., :2]

    def position_jacobian(self, x: ArrayLike, u: ArrayLike) -> FloatArray:
        """``B = d p_{t+2} / d u_t``, shape ``(..., 2, 2)`` (module docstring).

        Columns: the derivative with respect to the acceleration ``a``,
        ``dt^2 e(theta_{t+1})``, and with respect to the second input,
        ``dt v_{t+1} (d theta_{t+1} / d u_1) e_perp(theta_{t+1})``.
        """
        x = as_points("x", x, 4)
        u = as_points("u", u, 2)
        dt = self.dt
        theta, v = x[..., 2], x[..., 3]
        theta1 = theta + dt * self.turn_rate(v, u[..., 1])
        v1 = v + dt * u[..., 0]
        c, s = np.cos(theta1), np.sin(theta1)
        side = dt * v1 * dt * self.turn_rate_derivative(v, u[..., 1])
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        out = np.empty((*lead, 2, 2))
        out[..., 0, 0] = dt * dt * c
        out[..., 1, 0] = dt * dt * s
        out[..., 0, 1] = -side * s
        out[..., 1, 1] = side * c
        return out


@dataclass(frozen=True)
class KinematicBicycle(Unicycle):
    """Kinematic bicycle (rear-axle reference): inputs ``(a, delta_f)``, a unicycle with
    ``omega = v tan(delta_f) / L``.

    Parameters
    ----------
    dt, q
        As :class:`Unicycle`.
    wheelbase : float
        ``L`` in metres (> 0).
    max_steer : float
        The steering angle is saturated at ``+-max_steer`` radians, in ``(0, pi/2)`` (the
        derivative is zero beyond it).
    """

    wheelbase: float = 1.0
    max_steer: float = np.pi / 3
    kind = "bicycle"

    def __post_init__(self) -> None:
        super().__post_init__()
        require_finite("wheelbase", self.wheelbase)
        if self.wheelbase <= 0:
            raise ValidationError("wheelbase", self.wheelbase, "must be positive")
        require_finite("max_steer", self.max_steer)
        if not 0 < self.max_steer < np.pi / 2:
            raise ValidationError("max_steer", self.max_steer, "must be in (0, pi/2) radians")
        object.__setattr__(self, "wheelbase", float(self.wheelbase))
        object.__setattr__(self, "max_steer", float(self.max_steer))

    def turn_rate(self, v: FloatArray, u1: FloatArray) -> FloatArray:
        """``omega = v tan(clip(delta_f, -max_steer, max_steer)) / L``."""
        return v * np.tan(np.clip(u1, -self.max_steer, self.max_steer)) / self.wheelbase

    def turn_rate_derivative(self, v: FloatArray, u1: FloatArray) -> FloatArray:
        """``d omega / d delta_f = v / (L cos^2 delta_f)`` (0 where the steering saturates)."""
        free = np.abs(u1) < self.max_steer
        return np.where(free, v / (self.wheelbase * np.cos(u1) ** 2), 0.0)

    def turn_rate_speed_derivative(self, v: FloatArray, u1: FloatArray) -> FloatArray:
        """``d omega / d v = tan(clip(delta_f)) / L``."""
        rate = np.tan(np.clip(u1, -self.max_steer, self.max_steer)) / self.wheelbase
        return np.broadcast_to(rate, np.broadcast_shapes(np.shape(v), np.shape(u1)))


def linearised_pcrb(
    states: ArrayLike,
    inputs: ArrayLike,
    network: Network,
    dynamics: Unicycle,
    prior_std: ArrayLike,
) -> FloatArray:
    """Position PCRB ``sqrt(trace([J_t^{-1}]_pp))`` ``(R, T+1)`` of a wheeled robot, linearised
    along its path.

    The recursion of :mod:`locsec.core.information` (Tichavsky, Muravchik and Nehorai 1998, additive
    Gaussian noise) with the transition Jacobian ``F_t = d f / d x`` at ``(x_t, u_t)``
    (:meth:`Unicycle.state_jacobian`) in place of eq. (2)'s ``F``:
    ``J_{t+1} = (Q + F_t J_t^{-1} F_t^T)^{-1} + blockdiag(J(p_{t+1}), 0)``, ``J_0 = P_0^{-1}``.
    The exact bound takes the expectation of the Jacobians over the state's distribution; this
    evaluates them on the given path (exact as ``Q`` and the prior shrink), the usual
    approximation. Run in covariance form on a square root, as :mod:`locsec.core.information`.

    Parameters
    ----------
    states : array_like, shape (R, T+1, 4)
        True states ``(p_x, p_y, theta, v)``.
    inputs : array_like, shape (R, T, 2)
        Applied inputs ``u_0 .. u_{T-1}``.
    network : Network
    dynamics : Unicycle or KinematicBicycle
    prior_std : array_like, shape (4,)
        Prior standard deviations on ``(p_x, p_y, theta, v)``.
    """
    from locsec.core.information import (
        N_POS,
        covariance_recursion,
        likelihood_information,
        position_rmse,
    )

    x = np.asarray(states, dtype=float)
    u = np.asarray(inputs, dtype=float)
    if x.ndim != 3 or x.shape[-1] != 4:
        raise ValidationError("states", x.shape, "must have shape (R, T+1, 4)")
    if u.shape != (x.shape[0], x.shape[1] - 1, 2):
        raise ValidationError(
            "inputs", u.shape, f"must have shape {(x.shape[0], x.shape[1] - 1, 2)}"
        )
    std = np.asarray(prior_std, dtype=float)
    f = dynamics.state_jacobian(x[:, :-1], u)  # (R, T, 4, 4)
    meas = likelihood_information(x[:, 1:, :N_POS], network)  # (R, T, 2, 2)
    # The posterior recursion of core.information, with the Jacobian of each step.
    return position_rmse(covariance_recursion(meas, f, dynamics.q, np.diag(std * std)))


@dataclass(frozen=True)
class HeadingTracker:
    """Nominal policy of a wheeled robot: proportional heading and speed control towards
    time-tagged waypoints, ``pi(t, x_hat)`` from the agent's estimate ``(p, theta, v)``.

    At step ``t`` the target ``w`` is the first waypoint whose ``arrive_by`` step is later than
    ``t`` (the last one afterwards, as :class:`locsec.models.policies.WaypointTracker`), and

    .. math:: a = \\mathrm{clip}(k_v (v_{ref} - v), \\pm u_{max}), \\quad
              u_1 = \\mathrm{clip}(k_\\theta\\, \\mathrm{wrap}(\\angle(w - p) - \\theta),
              \\pm turn_{max}),

    with ``wrap`` into ``[-pi, pi)``; ``u_1`` is the turn rate of a unicycle or the steering
    angle of a bicycle (the same sign for a forward speed).

    Parameters
    ----------
    waypoints : array_like, shape (K, 2)
    arrive_by : sequence of int, length K
        Steps by which each waypoint should be reached, strictly increasing.
    speed : float
        Cruise speed ``v_ref`` (m/s, >= 0).
    heading_gain : float
        ``k_theta`` (per step, >= 0).
    speed_gain : float
        ``k_v`` (per second, >= 0).
    u_max : float
        Bound on the acceleration (> 0).
    turn_max : float
        Bound on the second input (turn rate in rad/s, or steering angle in rad; > 0).
    """

    waypoints: FloatArray
    arrive_by: tuple[int, ...]
    speed: float = 1.0
    heading_gain: float = 1.0
    speed_gain: float = 0.5
    u_max: float = 2.0
    turn_max: float = 1.0

    def __post_init__(self) -> None:
        wp, arrive = waypoint_schedule(self.waypoints, self.arrive_by)
        for name in ("speed", "heading_gain", "speed_gain", "u_max", "turn_max"):
            value = getattr(self, name)
            require_finite(name, value)
            if value < 0 or (value == 0 and name in ("u_max", "turn_max")):
                raise ValidationError(name, value, "must be >= 0" if value < 0 else "must be > 0")
            object.__setattr__(self, name, float(value))
        wp.setflags(write=False)
        object.__setattr__(self, "waypoints", wp)
        object.__setattr__(self, "arrive_by", arrive)

    def target_at(self, t: int) -> FloatArray:
        """Waypoint targeted at step ``t``, shape ``(2,)``."""
        return waypoint_target(self.waypoints, self.arrive_by, t)

    def __call__(self, t: int, estimate: FloatArray) -> FloatArray:
        x = np.asarray(estimate, dtype=float)
        d = self.target_at(t) - x[..., :2]
        error = np.arctan2(d[..., 1], d[..., 0]) - x[..., 2]
        error = (error + np.pi) % (2 * np.pi) - np.pi
        u = np.empty((*x.shape[:-1], 2))
        u[..., 0] = np.clip(self.speed_gain * (self.speed - x[..., 3]), -self.u_max, self.u_max)
        u[..., 1] = np.clip(self.heading_gain * error, -self.turn_max, self.turn_max)
        return u
