"""The adversary's bootstrap particle filter over the agent state ``(p, v)`` (Section IV).

One filter object holds the settings; its methods are pure functions of a :class:`FilterState`
batched over Monte Carlo runs: particles ``(R, N, 4)`` and log-weights ``(R, N)``. The agent's
emulation of the adversary (footnote 3) is the same filter run on the same measurements.

Settings the letter leaves open, with their defaults (see the README for which reproduce it):

- ``n_particles``: 8000 (doubling it still moves the letter's Fig. 2(b) means by up to 1.2
  standard errors for some seeds; the scenarios' default is the Rao-Blackwellised filter
  :class:`~locsec.adversary.RaoBlackwellisedFilter` at 2000 particles, which meets that
  criterion; see the README).
- prior: Gaussian, std ``(1, 1, 0.1, 0.1)`` on ``(p_x, p_y, v_x, v_y)``, centred
  (``prior_center="drawn"``, the default) on a draw from ``N(true start, std^2)`` for each run,
  so that the truth is a draw from the adversary's prior (the Bayesian setting in which the
  posterior bound holds), or (``"truth"``) on the true start itself, which no trajectory can
  make the adversary doubt.
- ``input_knowledge``: what the adversary knows of the agent's input ``u_t``:
  ``"applied"`` (the input actually applied, nominal plus secrecy change; the letter's
  favourable-to-the-adversary stance), ``"nominal"`` (the nominal policy's input only: the
  secrecy change is an unknown input to it, so its velocity noise is inflated by
  ``unknown_input_std`` as for ``"none"``; without that it could not follow any change, and its
  error would measure a filter that has lost track, not information denied) or ``"none"``
  (a constant-velocity model whose velocity noise is inflated by ``unknown_input_std``).
- ``resampling``: systematic, when the effective sample size falls below ``ess_threshold * N``.
- ``roughening``: ``0`` (off; Gordon et al.'s jitter ``K E N^{-1/4}`` after each resampling is a
  setting: with the true process noise ``Q`` in the motion model it does not change the error).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.adversary import kernels
from locsec.adversary.base import UNKNOWN_INPUT as UNKNOWN_INPUT
from locsec.adversary.base import (
    AdversaryFilter,
    InputKnowledge,
    check_particle_memory,
    effective_sample_size,
    normalise_log_weights,
    resampled,
    reweighted_log_weights,
)
from locsec.adversary.base import PriorCenter as PriorCenter
from locsec.adversary.base import check_kernel as check_kernel
from locsec.adversary.base import check_prior as check_prior
from locsec.core.streams import RandomSource
from locsec.models.dynamics import DoubleIntegrator

# check_prior, check_kernel, check_particle_memory, PriorCenter and UNKNOWN_INPUT (now in
# locsec.adversary.base) stay importable from here.
__all__ = [
    "FilterState",
    "InputKnowledge",
    "ParticleFilter",
    "effective_sample_size",
    "normalise_log_weights",
]

FloatArray = NDArray[np.float64]


class FilterState(NamedTuple):
    """Weighted particle set of all runs.

    Attributes
    ----------
    particles : ndarray, shape (R, N, 4)
    log_weights : ndarray, shape (R, N)
        Normalised: ``logsumexp(log_weights, axis=1) == 0``.
    """

    particles: FloatArray
    log_weights: FloatArray


class ParticleFilter(AdversaryFilter[FilterState]):
    """Bootstrap particle filter of the adversary, batched over runs.

    The settings (parameters) are :class:`~locsec.adversary.base.AdversaryFilter`'s, shared with
    the Rao-Blackwellised filter; so are :meth:`update`, :meth:`step`, :meth:`step_and_moments`,
    :meth:`moments`, :meth:`estimate` and :meth:`covariance`. Its methods take and return
    :class:`FilterState`: particles over the full state ``(p, v)``, each moved by eq. (2) with
    its own noise draw.
    """

    # -- the moves -------------------------------------------------------------------------
    def init(self, rng: RandomSource, runs: int, center: ArrayLike | None = None) -> FilterState:
        """Draw ``N`` particles per run from the prior, with equal weights.

        ``center`` ``(R, 4)`` gives each run's prior mean (default ``prior_mean``).
        """
        check_particle_memory(runs, self.n_particles)
        log_w = np.full((runs, self.n_particles), -np.log(self.n_particles))
        if self.kernel == "numba":
            mean = self.prior_mean if center is None else np.asarray(center, dtype=float)
            particles = kernels.prior_particles(
                rng, runs, self.n_particles, mean, self.prior_std, 4
            )
            return FilterState(particles, log_w)
        z = rng.standard_normal((runs, self.n_particles, 4))
        mean = self.prior_mean if center is None else np.asarray(center, dtype=float)[:, None]
        particles = mean + z * self.prior_std
        return FilterState(particles, log_w)

    def predict(self, state: FilterState, u: ArrayLike, rng: RandomSource) -> FilterState:
        """Propagate every particle through eq. (2) with input ``u`` of shape ``(R, 2)``."""
        x = state.particles
        u = np.asarray(u, dtype=float)
        # The noise buffer becomes the new particle array; x @ A^T is one BLAS call, far faster
        # than strided slice updates on the (R, N, 4) array.
        out = rng.standard_normal(x.shape)
        if self._diagonal_noise is not None:
            out *= self._diagonal_noise
        else:
            out = out @ self._noise_factor.T
        if not isinstance(self.dynamics, DoubleIntegrator):
            # A nonlinear robot (locsec.models.vehicles): its noise-free step, then the same draws.
            out += self.dynamics.step(x, u[:, None, :])
            return FilterState(out, state.log_weights)
        out += x @ self.dynamics.a.T
        input_term = np.zeros((x.shape[0], 1, 4))
        input_term[:, 0, 2:] = u
        out += input_term
        return FilterState(out, state.log_weights)

    def reweight(self, state: FilterState, log_likelihood: ArrayLike) -> FilterState:
        """Bayes update with any per-particle log-likelihood ``(R, N)``, normalised in log space.

        Works when every likelihood underflows (all log-likelihoods very negative): only their
        differences matter. A run whose log-likelihoods are all ``-inf`` or NaN keeps its
        previous weights instead of turning into NaN.
        """
        return FilterState(
            state.particles, reweighted_log_weights(state.log_weights, log_likelihood)
        )

    def _resample(
        self, state: FilterState, rng: RandomSource, force: bool, in_place: bool
    ) -> FilterState:
        out = resampled(self, state.particles, state.log_weights, rng, force, in_place)
        return state if out is None else FilterState(*out)

    def _step_compiled(
        self, state: FilterState, u: ArrayLike, ranges: ArrayLike, rng: RandomSource, moments: int
    ) -> tuple[FilterState, FloatArray | None, FloatArray | None]:
        """The compiled step (and ``moments``: see :func:`locsec.adversary.kernels.fused_step`)."""
        diagonal = self._diagonal_noise
        noise_map = np.diag(diagonal) if diagonal is not None else self._noise_factor.T
        x, log_w, mean, cov = self._fused(state, noise_map[None], u, ranges, rng, moments)
        return FilterState(x, log_w), mean, cov
