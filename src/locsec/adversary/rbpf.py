"""The adversary's Rao-Blackwellised (marginalised) particle filter (Schön et al. 2005).

The double integrator of eq. (2), ``p' = p + dt v + w_p``, ``v' = v + u + w_v``,
``w ~ N(0, Q)``, is linear in the velocity given the position path, and the range measurements
of eq. (1) see the position only. So the filter samples particles for the position and keeps,
for each particle's position path ``p_{0:t}``, the exact Gaussian ``v_t | p_{0:t} ~ N(m_t, P_t)``
of a Kalman filter. The covariance ``P_t`` does not depend on the path (the same linear
structure for every particle), so one ``(2, 2)`` covariance per run is shared by all its
particles, and a step costs about what the bootstrap filter's does.

One step: given ``p_{0:t}``, ``(p_{t+1}, v_{t+1})`` is Gaussian with mean ``(p + dt m, m + u)``
and covariance

.. math::

    C = \\begin{pmatrix} dt^2 P + Q_{pp} & dt P + Q_{pv} \\\\
                         dt P + Q_{vp} & P + Q_{vv} \\end{pmatrix}.

The filter draws ``p_{t+1}`` from its marginal ``N(p + dt m, C_pp)`` (the proposal), conditions
the velocity on it, ``m' = m + u + C_vp C_pp^+ (p_{t+1} - p - dt m)``,
``P' = C_vv - C_vp C_pp^+ C_pv`` (a pseudo-inverse: a singular ``C_pp``, e.g. ``Q = 0`` with a
zero velocity prior std, gives a deterministic move and no NaN), weights each particle by the
range likelihood of ``p_{t+1}`` (eq. (1)) and resamples (positions and velocity means together)
as :class:`~locsec.adversary.ParticleFilter` does.

Reference: T. Schön, F. Gustafsson and P.-J. Nordlund, "Marginalized particle filters for mixed
linear/nonlinear state-space models", IEEE Trans. Signal Processing 53(7), 2005 (Section II:
the nonlinear state's dynamics act as a measurement of the linear state).

The state keeps the bootstrap filter's layout, so that everything that reads a belief's
``particles`` ``(R, N, 4)`` and ``log_weights`` ``(R, N)`` works unchanged: the velocity columns
hold the conditional means ``m``, and the extra field ``velocity_covariance`` ``(R, 2, 2)`` holds
``P``. :meth:`~locsec.adversary.base.AdversaryFilter.covariance` adds it to the velocity block.

The filter is a sibling of the bootstrap filter: both are
:class:`~locsec.adversary.base.AdversaryFilter` s (the settings, their checks, the update, the
step and the moments written once), each with its own state type.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.adversary import kernels
from locsec.adversary.base import (
    AdversaryFilter,
    check_particle_memory,
    resampled,
    reweighted_log_weights,
)
from locsec.adversary.bootstrap import FilterState
from locsec.adversary.smoother import motion_noise as smoother_motion_noise
from locsec.core.linalg import psd_root
from locsec.core.streams import RandomSource
from locsec.errors import ValidationError, require_finite
from locsec.models.dynamics import DoubleIntegrator

__all__ = ["RaoBlackwellisedFilter", "RaoBlackwellisedState"]

FloatArray = NDArray[np.float64]

#: Eigenvalues of ``C_pp`` below this fraction of the joint covariance's trace count as zero.
_SINGULAR_RTOL = 1e-12


class RaoBlackwellisedState(NamedTuple):
    """Weighted position particles with their conditional velocity Gaussians, all runs.

    Attributes
    ----------
    particles : ndarray, shape (R, N, 4)
        Positions ``p`` (columns 0-1) and conditional velocity means ``m = E[v | p_{0:t}]``
        (columns 2-3).
    log_weights : ndarray, shape (R, N)
        Normalised: ``logsumexp(log_weights, axis=1) == 0``.
    velocity_covariance : ndarray, shape (R, 2, 2)
        ``P = Cov[v | p_{0:t}]``, shared by the particles of a run.
    """

    particles: FloatArray
    log_weights: FloatArray
    velocity_covariance: FloatArray


@dataclass(frozen=True)
class RaoBlackwellisedFilter(AdversaryFilter[RaoBlackwellisedState]):
    """Rao-Blackwellised particle filter of the adversary, batched over runs (see module doc).

    The settings are :class:`~locsec.adversary.ParticleFilter`'s, with the same meanings and
    defaults, except:

    - ``roughening`` must be 0 (the velocity needs none: it is not sampled).

    ``kernel="numba"`` (or ``"auto"`` with numba installed) runs :meth:`step` and
    :meth:`moments` compiled (:func:`locsec.adversary.kernels.fused_step`), the same random numbers.

    ``input_knowledge`` ``"none"`` and ``"nominal"`` inflate the velocity block of ``Q`` by
    ``unknown_input_std^2`` as the bootstrap filter does
    (:func:`~locsec.adversary.smoother.motion_noise`).

    It shares :class:`~locsec.adversary.base.AdversaryFilter` with the bootstrap filter (same
    fields, validation, ``filter_input``, ``update``, ``step``, ``moments`` and ``estimate``),
    so that code written for either filter, such as :func:`locsec.sim.rollout.rollout`, takes
    it as it is. Its methods take and return :class:`RaoBlackwellisedState`.
    """

    def __post_init__(self) -> None:
        super().__post_init__()
        _ = self._linear_dynamics
        if self.roughening != 0:
            raise ValidationError(
                "roughening", self.roughening, "must be 0 for the Rao-Blackwellised filter"
            )
        _ = self.motion_noise

    @cached_property
    def _linear_dynamics(self) -> DoubleIntegrator:
        """``dynamics`` as the double integrator of eq. (2) that this filter needs (its ``A``),
        checked when the filter is built."""
        if not isinstance(self.dynamics, DoubleIntegrator):
            raise ValidationError(
                "filter",
                "rbpf",
                "the Rao-Blackwellised filter needs the linear double-integrator motion model, "
                f"not a {type(self.dynamics).__name__}: use filter = 'bootstrap' (or motion = "
                "'double_integrator')",
            )
        return self.dynamics

    @cached_property
    def motion_noise(self) -> FloatArray:
        """The disturbance covariance of this filter's motion model ``(4, 4)`` (``Q``, inflated
        for ``input_knowledge`` ``"none"`` and ``"nominal"``), read-only: the ``q`` of
        :func:`~locsec.adversary.rts_smooth`."""
        q = smoother_motion_noise(self.dynamics, self.input_knowledge, self.unknown_input_std)
        q.setflags(write=False)
        return q

    # -- the steps -------------------------------------------------------------------------
    def init(
        self, rng: RandomSource, runs: int, center: ArrayLike | None = None
    ) -> RaoBlackwellisedState:
        """Draw ``N`` positions per run from the prior, with equal weights.

        Every particle's velocity Gaussian is the prior's: mean ``center[2:]`` (default
        ``prior_mean[2:]``) and covariance ``diag(prior_std[2:]^2)``. ``center`` ``(R, 4)``
        gives each run's prior mean.
        """
        n = self.n_particles
        check_particle_memory(runs, n)
        if center is None:
            mean = np.broadcast_to(self.prior_mean, (runs, 4))
        else:
            mean = np.asarray(center, dtype=float)
            if mean.shape != (runs, 4):
                raise ValidationError("center", mean.shape, f"must have shape {(runs, 4)}")
            require_finite("center", mean)
        if self.kernel == "numba":
            particles = kernels.prior_particles(rng, runs, n, mean, self.prior_std, 2)
        else:
            z = rng.standard_normal((runs, n, 2))
            particles = np.empty((runs, n, 4))
            particles[..., :2] = mean[:, None, :2] + z * self.prior_std[:2]
            particles[..., 2:] = mean[:, None, 2:]
        cov = np.broadcast_to(np.diag(self.prior_std[2:] ** 2), (runs, 2, 2)).copy()
        log_w = np.full((runs, n), -np.log(n))
        return RaoBlackwellisedState(particles, log_w, cov)

    def predict(
        self, state: RaoBlackwellisedState, u: ArrayLike, rng: RandomSource
    ) -> RaoBlackwellisedState:
        """Draw ``p_{t+1}`` from its marginal and condition the velocity on it (module doc).

        ``u`` has shape ``(R, 2)``. Draws ``(R, N, 2)`` standard normals.
        """
        x = state.particles
        runs, n = x.shape[:2]
        u = np.asarray(u, dtype=float)
        noise_map, new_cov = self._transition(state.velocity_covariance)
        out = np.matmul(rng.standard_normal((runs, n, 2)), noise_map)
        out += x @ self._linear_dynamics.a.T
        input_term = np.zeros((runs, 1, 4))
        input_term[:, 0, 2:] = u
        out += input_term
        return RaoBlackwellisedState(out, state.log_weights, new_cov)

    def _transition(self, cov: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The map ``(R, 2, 4)`` from two standard normals per particle to its move (position
        draw and velocity-mean correction), and the next velocity covariance ``P'`` ``(R, 2,
        2)``, from ``P`` (module docstring): the same for every particle of a run."""
        runs = cov.shape[0]
        dt = self.dynamics.dt
        q = self.motion_noise
        c_pp = dt * dt * cov + q[:2, :2]
        c_vp = dt * cov + q[2:, :2]
        c_vv = cov + q[2:, 2:]
        # C_pp = V diag(w) V^T. A draw p' = mean + L z with L = V diag(sqrt w) moves the velocity
        # mean by C_vp C_pp^+ L z = G z, G = C_vp V diag(w^-1/2): both are one (2, 4) map of z.
        eigval, eigvec = np.linalg.eigh(c_pp)
        scale = np.trace(c_pp, axis1=1, axis2=2) + np.trace(c_vv, axis1=1, axis2=2)
        keep = eigval > _SINGULAR_RTOL * scale[:, None]
        safe = np.where(keep, eigval, 1.0)
        root = np.where(keep, np.sqrt(safe), 0.0)
        inv_root = np.where(keep, 1.0 / np.sqrt(safe), 0.0)
        gain = (c_vp @ eigvec) * inv_root[:, None, :]
        noise_map = np.empty((runs, 2, 4))
        noise_map[:, :, :2] = np.swapaxes(eigvec * root[:, None, :], 1, 2)
        noise_map[:, :, 2:] = np.swapaxes(gain, 1, 2)
        new_cov = c_vv - gain @ np.swapaxes(gain, 1, 2)
        new_cov = 0.5 * (new_cov + np.swapaxes(new_cov, 1, 2))
        return noise_map, new_cov

    def reweight(
        self, state: RaoBlackwellisedState, log_likelihood: ArrayLike
    ) -> RaoBlackwellisedState:
        """Bayes update with any per-particle log-likelihood of the positions ``(R, N)``.

        As :meth:`ParticleFilter.reweight <locsec.adversary.ParticleFilter.reweight>`
        (underflow-safe; a run whose log-likelihoods are all ``-inf`` or NaN keeps its
        weights); the velocity covariance is unchanged.
        """
        log_w = reweighted_log_weights(state.log_weights, log_likelihood)
        return RaoBlackwellisedState(state.particles, log_w, state.velocity_covariance)

    def _resample(
        self, state: RaoBlackwellisedState, rng: RandomSource, force: bool, in_place: bool
    ) -> RaoBlackwellisedState:
        """Positions and velocity means resampled together (no roughening: it is 0)."""
        out = resampled(self, state.particles, state.log_weights, rng, force, in_place)
        if out is None:
            return state
        return RaoBlackwellisedState(*out, state.velocity_covariance)

    def _step_compiled(
        self,
        state: RaoBlackwellisedState,
        u: ArrayLike,
        ranges: ArrayLike,
        rng: RandomSource,
        moments: int,
    ) -> tuple[RaoBlackwellisedState, FloatArray | None, FloatArray | None]:
        """The compiled step (and ``moments``; the covariance with ``P'`` added)."""
        noise_map, new_cov = self._transition(state.velocity_covariance)
        x, log_w, mean, cov = self._fused(state, noise_map, u, ranges, rng, moments)
        if cov is not None:
            cov[:, 2:, 2:] += new_cov
        return RaoBlackwellisedState(x, log_w, new_cov), mean, cov

    @staticmethod
    def sample_states(state: RaoBlackwellisedState, rng: RandomSource) -> FilterState:
        """Full-state particles ``(R, N, 4)``: each velocity drawn from its ``N(m, P)``.

        A bootstrap-style particle set of the same posterior (same weights), for code that
        needs samples of the velocity rather than its conditional means (e.g. a controller
        averaging over the belief's particles). Draws ``(R, N, 2)`` standard normals.
        """
        factor = psd_root(state.velocity_covariance)
        z = rng.standard_normal((*state.particles.shape[:2], 2))
        out = state.particles.copy()
        out[..., 2:] += np.matmul(z, np.swapaxes(factor, 1, 2))
        return FilterState(out, state.log_weights.copy())
