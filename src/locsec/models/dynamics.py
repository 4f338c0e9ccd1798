"""Linear agent dynamics, eq. (2): a planar double integrator with additive Gaussian noise."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.checks import as_points
from locsec.core.linalg import psd_sqrt
from locsec.errors import ValidationError, require_finite

__all__ = ["DoubleIntegrator", "JacobianModel", "MotionModel"]


def noise_matrix(q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``Q`` as a read-only 4x4 matrix from a scalar, 4 diagonal entries or a 4x4 matrix, and its
    factor ``L L^T = Q`` (:func:`psd_sqrt`), for every motion model with a 4-vector state."""
    q = np.asarray(q, dtype=float)
    if q.ndim == 0:
        q = float(q) * np.eye(4)
    elif q.shape == (4,):
        q = np.diag(q)
    elif q.shape != (4, 4):
        raise ValidationError("q", q, "must be a scalar, 4 diagonal entries or a 4x4 matrix")
    q = q.copy()
    chol = psd_sqrt(q, "q")
    q.setflags(write=False)
    chol.setflags(write=False)
    return q, chol


@runtime_checkable
class MotionModel(Protocol):
    """What the plant, the adversary's filters and the controllers use of a motion model.

    The double integrator of eq. (2) (:class:`DoubleIntegrator`) and the wheeled robots of
    :mod:`locsec.models.vehicles` (:class:`~locsec.models.vehicles.Unicycle`,
    :class:`~locsec.models.vehicles.KinematicBicycle`) all provide it: a 4-vector state whose
    position is ``x[..., :2]``, 2 inputs, and an additive disturbance ``w ~ N(0, Q)``. What only
    eq. (2) has (the matrices ``A`` and ``B`` of the posterior recursion, the RTS smoother and the
    planners) is read after narrowing with ``isinstance(dynamics, DoubleIntegrator)``.

    Attributes
    ----------
    dt : float
        Sampling period in seconds.
    q : ndarray, shape (4, 4)
        Disturbance covariance ``Q``.
    noise_factor : ndarray, shape (4, 4)
        ``L`` with ``L L^T = Q``.
    """

    @property
    def dt(self) -> float: ...

    @property
    def q(self) -> NDArray[np.float64]: ...

    @property
    def noise_factor(self) -> NDArray[np.float64]: ...

    def step(
        self, x: ArrayLike, u: ArrayLike, noise: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """One step ``x_{t+1}`` from ``x_t`` ``(..., 4)`` and ``u_t`` ``(..., 2)``, batched;
        ``noise`` ``(..., 4)``: standard-normal draws (the disturbance ``noise @ L.T``)."""
        ...

    def predict_position(self, x: ArrayLike, u: ArrayLike, steps: int = 2) -> NDArray[np.float64]:
        """The noise-free position ``steps`` ahead when ``u`` is applied now and nothing after."""
        ...

    def position_jacobian(self, x: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
        """``d p_{t+2} / d u_t``, shape ``(..., 2, 2)``: the Taylor step of P2 (13) uses it."""
        ...


@runtime_checkable
class JacobianModel(MotionModel, Protocol):
    """A motion model that gives the Jacobians of its noise-free step: what the optimal
    controllers' closed-loop prediction (:func:`locsec.control.prediction.closed_loop`)
    linearises a nonlinear model with. The wheeled robots of :mod:`locsec.models.vehicles`
    provide it; the double integrator has its constant ``A`` and ``B`` instead.

    Methods
    -------
    state_jacobian(x, u)
        ``F = d x_{t+1} / d x_t``, shape ``(..., 4, 4)``.
    input_jacobian(x, u)
        ``G = d x_{t+1} / d u_t``, shape ``(..., 4, 2)``.
    """

    def state_jacobian(self, x: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
        """``F = d x_{t+1} / d x_t`` of the noise-free step, shape ``(..., 4, 4)``."""
        ...

    def input_jacobian(self, x: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
        """``G = d x_{t+1} / d u_t`` of the noise-free step, shape ``(..., 4, 2)``."""
        ...


class SampledModel:
    """What every motion model with fields ``dt`` and ``q`` shares (eq. (2), the robots of
    :mod:`locsec.models.vehicles`): ``dt > 0`` checked, ``Q`` in its 4x4 form (:func:`noise_matrix`)
    and its factor :attr:`noise_factor`. A mixin of frozen dataclasses."""

    dt: float
    q: NDArray[np.float64]
    if TYPE_CHECKING:  # set by __post_init__ (not a dataclass field)
        _noise_factor: NDArray[np.float64]

    def __post_init__(self) -> None:
        require_finite("dt", self.dt)
        if self.dt <= 0:
            raise ValidationError("dt", self.dt, "must be positive")
        q, chol = noise_matrix(self.q)
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "_noise_factor", chol)

    @property
    def noise_factor(self) -> NDArray[np.float64]:
        """``L`` with ``L L^T = Q``; ``w = z @ L.T`` for standard-normal ``z``."""
        return self._noise_factor


@dataclass(frozen=True)
class DoubleIntegrator(SampledModel):
    """Agent dynamics of eq. (2).

    .. math:: p_{t+1} = p_t + \\Delta_s v_t, \\quad v_{t+1} = v_t + u_t, \\quad
              x_{t+1} = A x_t + B u_t + w_t,\\ w_t \\sim N(0, Q),

    with state ``x = (p_x, p_y, v_x, v_y)``, ``A = [[I, dt I], [0, I]]`` and ``B = [0; I]``
    exactly as in the letter (the input adds to the velocity, whatever the sampling period).

    Parameters
    ----------
    dt : float
        Sampling period ``Delta_s`` in seconds (the letter: 1).
    q : float or array_like, shape (4,) or (4, 4)
        Disturbance covariance ``Q``: a scalar (times the identity), a diagonal, or a full PSD
        matrix (the letter: ``1e-4 I``).
    """

    dt: float = 1.0
    q: NDArray[np.float64] = field(default_factory=lambda: 1e-4 * np.eye(4))

    @property
    def a(self) -> NDArray[np.float64]:
        """State matrix ``A`` of eq. (2)."""
        a = np.eye(4)
        a[0, 2] = a[1, 3] = self.dt
        return a

    @property
    def b(self) -> NDArray[np.float64]:
        """Input matrix ``B = [0; I]`` of eq. (2)."""
        return np.vstack([np.zeros((2, 2)), np.eye(2)])

    def step(
        self, x: ArrayLike, u: ArrayLike, noise: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """One step of eq. (2), batched over leading axes.

        Parameters
        ----------
        x : array_like, shape (..., 4)
            States ``(p_x, p_y, v_x, v_y)``.
        u : array_like, shape (..., 2)
            Control inputs.
        noise : array_like, shape (..., 4), optional
            Standard-normal draws; the disturbance is ``noise @ L.T``. None: no disturbance.
        """
        x = as_points("x", x, 4)
        u = as_points("u", u, 2)
        w = None if noise is None else np.asarray(noise, dtype=float) @ self.noise_factor.T
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1], () if w is None else w.shape[:-1])
        out = np.empty((*lead, 4))
        out[..., :2] = x[..., :2] + self.dt * x[..., 2:]
        out[..., 2:] = x[..., 2:] + u
        if w is not None:
            out += w
        return out

    def predict_position(self, x: ArrayLike, u: ArrayLike, steps: int = 2) -> NDArray[np.float64]:
        """Noise-free position ``steps`` ahead when ``u`` is applied now and nothing after.

        For ``steps=2`` this is the letter's certainty-equivalent prediction
        ``p + 2 dt v + dt u`` (with dt = 1: ``p~_{t-1} + 2 v~_{t-1} + pi_{t-1}``, Section III).
        """
        x = as_points("x", x, 4)
        u = as_points("u", u, 2)
        return x[..., :2] + steps * self.dt * x[..., 2:] + (steps - 1) * self.dt * u

    def position_jacobian(self, x: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
        """``B = d p_{t+2} / d u_t = dt I``, shape ``(..., 2, 2)`` broadcast over ``x`` and ``u``.

        The input-to-position Jacobian two steps ahead that the Taylor step of P2 (13) uses;
        constant for eq. (2) (the nonlinear robots of :mod:`locsec.models.vehicles` have their own).
        """
        x = as_points("x", x, 4)
        u = as_points("u", u, 2)
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        return np.broadcast_to(self.dt * np.eye(2), (*lead, 2, 2)).copy()
