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

from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.adversary import kernels
from locsec.core.linalg import psd_sqrt
from locsec.core.resampling import RESAMPLERS, SCHEMES
from locsec.errors import ValidationError, require_finite
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.network import Network

__all__ = [
    "FilterState",
    "InputKnowledge",
    "ParticleFilter",
    "effective_sample_size",
    "normalise_log_weights",
]

InputKnowledge = Literal["applied", "nominal", "none"]
#: Input knowledge whose motion model carries an unknown input (``unknown_input_std``): none of
#: it (``"none"``), or all of it but the secrecy change (``"nominal"``).
UNKNOWN_INPUT = ("none", "nominal")
PriorCenter = Literal["drawn", "truth"]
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


@dataclass(frozen=True)
class ParticleFilter:
    """Bootstrap particle filter of the adversary, batched over runs.

    Parameters
    ----------
    dynamics : DoubleIntegrator, Unicycle or KinematicBicycle
        The motion model, eq. (2), with its disturbance covariance ``Q``; or a nonlinear robot
        of :mod:`locsec.models.vehicles`, whose particles move by its noise-free step plus
        ``N(0, Q)`` noise (``input_knowledge="none"`` inflates the ``(theta, v)`` block).
    network : Network
        The range measurement model, eq. (1).
    n_particles : int
        Particles per run ``N``.
    prior_mean : array_like, shape (4,)
        Mean of the Gaussian prior over ``(p_x, p_y, v_x, v_y)``.
    prior_std : array_like, shape (4,)
        Standard deviations of the prior (independent components; zero is allowed).
    prior_center : {"drawn", "truth"}
        Where each run's prior is centred: a draw from ``N(prior_mean, prior_std^2)`` made by
        the rollout (``"drawn"``: the true start is a draw from the adversary's prior), or
        ``prior_mean`` itself (``"truth"`` when ``prior_mean`` is the true start).
    input_knowledge : {"applied", "nominal", "none"}
        What the adversary knows of the agent's input (see the module docstring).
    unknown_input_std : float
        Extra velocity noise standard deviation for ``input_knowledge="none"`` and
        ``"nominal"`` (the input the adversary does not know).
    resampling : {"systematic", "multinomial", "residual"}
    ess_threshold : float
        Resample a run when its effective sample size is below ``ess_threshold * N``
        (``1.0``: every step; ``0.0``: never).
    roughening : float
        Roughening constant ``K`` (0 turns it off).
    kernel : {"numpy", "numba", "auto"}
        How :meth:`step` and :meth:`moments` compute: ``"numpy"`` (the reference), ``"numba"``
        (one compiled pass per run: prediction, the likelihood of every sensor model,
        weights, effective sample size and systematic resampling; :mod:`locsec.adversary.kernels`,
        the ``fast`` extra) with the same random numbers and results equal to rounding, or
        ``"auto"``: numba where it is installed and the motion model is the double integrator,
        else numpy. Stored resolved (``"numpy"`` or ``"numba"``).
    """

    dynamics: DoubleIntegrator
    network: Network
    n_particles: int = 8000
    prior_mean: FloatArray = field(default_factory=lambda: np.zeros(4))
    prior_std: FloatArray = field(default_factory=lambda: np.array([1.0, 1.0, 0.1, 0.1]))
    prior_center: PriorCenter = "drawn"
    input_knowledge: InputKnowledge = "applied"
    unknown_input_std: float = 0.5
    resampling: str = "systematic"
    ess_threshold: float = 0.5
    roughening: float = 0.0
    kernel: Literal["numpy", "numba", "auto"] = "numpy"

    def __post_init__(self) -> None:
        if not isinstance(self.n_particles, int | np.integer) or self.n_particles < 1:
            raise ValidationError("particles", self.n_particles, "must be a positive integer")
        mean, std = check_prior(
            self.prior_mean, self.prior_std, self.prior_center, self.input_knowledge
        )
        if self.resampling not in RESAMPLERS:
            raise ValidationError(
                "resampling", self.resampling, f"must be one of {sorted(RESAMPLERS)}"
            )
        for name in ("unknown_input_std", "ess_threshold", "roughening"):
            value = getattr(self, name)
            require_finite(name, value)
            if value < 0:
                raise ValidationError(name, value, "must be non-negative")
        if self.ess_threshold > 1:
            raise ValidationError("ess_threshold", self.ess_threshold, "must be in [0, 1]")
        object.__setattr__(self, "kernel", check_kernel(self.kernel, self.dynamics))
        q = np.array(self.dynamics.q)
        if self.input_knowledge in UNKNOWN_INPUT:
            q[2:, 2:] += self.unknown_input_std**2 * np.eye(2)
        object.__setattr__(self, "prior_mean", mean)
        object.__setattr__(self, "prior_std", std)
        object.__setattr__(self, "n_particles", int(self.n_particles))
        factor = psd_sqrt(q, "Q")
        diagonal = (
            np.sqrt(np.clip(np.diag(q), 0.0, None))
            if np.count_nonzero(q - np.diag(np.diag(q))) == 0
            else None
        )
        object.__setattr__(self, "_noise_factor", factor)
        object.__setattr__(self, "_diagonal_noise", diagonal)
        object.__setattr__(
            self, "_table", kernels.sensor_table(self.network) if self.kernel == "numba" else None
        )

    # -- the four steps --------------------------------------------------------------------
    def init(
        self, rng: np.random.Generator, runs: int, center: ArrayLike | None = None
    ) -> FilterState:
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

    def filter_input(self, applied: ArrayLike, nominal: ArrayLike) -> FloatArray:
        """The input the adversary's motion model uses, by ``input_knowledge``."""
        if self.input_knowledge == "applied":
            return np.asarray(applied, dtype=float)
        if self.input_knowledge == "nominal":
            return np.asarray(nominal, dtype=float)
        return np.zeros_like(np.asarray(applied, dtype=float))

    def predict(self, state: FilterState, u: ArrayLike, rng: np.random.Generator) -> FilterState:
        """Propagate every particle through eq. (2) with input ``u`` of shape ``(R, 2)``."""
        x = state.particles
        u = np.asarray(u, dtype=float)
        # The noise buffer becomes the new particle array; x @ A^T is one BLAS call, far faster
        # than strided slice updates on the (R, N, 4) array.
        out = rng.standard_normal(x.shape)
        if self._diagonal_noise is not None:  # type: ignore[attr-defined]
            out *= self._diagonal_noise  # type: ignore[attr-defined]
        else:
            out = out @ self._noise_factor.T  # type: ignore[attr-defined]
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
        log_w = state.log_weights + np.asarray(log_likelihood, dtype=float)
        bad = ~np.isfinite(log_w.max(axis=1)) | np.isnan(log_w.sum(axis=1))
        if np.any(bad):
            log_w[bad] = state.log_weights[bad]
        return FilterState(state.particles, normalise_log_weights(log_w))

    def update(self, state: FilterState, ranges: ArrayLike) -> FilterState:
        """Bayes update with range measurements ``(R, S)``, eq. (1) (finite: a NaN measurement
        would leave the weights as they were, unseen)."""
        r = np.asarray(ranges, dtype=float)
        require_finite("ranges", r)
        loglik = self.network.particle_log_likelihood(r, state.particles)
        return self.reweight(state, loglik)

    def resample(
        self, state: FilterState, rng: np.random.Generator, force: bool = False
    ) -> FilterState:
        """Resample the runs whose ESS is below the threshold (all runs if ``force``), then roughen.

        The uniforms (and jitter) of every run are drawn whether or not it resamples, so that a
        run's draws do not depend on which other runs resample; the O(N) work is done only for
        the runs that do.
        """
        return self._resample(state, rng, force, in_place=False)

    def _resample(
        self, state: FilterState, rng: np.random.Generator, force: bool, in_place: bool
    ) -> FilterState:
        runs, n = state.log_weights.shape
        scheme = SCHEMES[self.resampling]
        uniforms = rng.random((runs, scheme.uniforms_per_run(n)))
        jitter = rng.standard_normal(state.particles.shape) if self.roughening > 0 else None
        weights = np.exp(state.log_weights)
        if force:
            todo = np.ones(runs, bool)
        else:
            todo = effective_sample_size(weights) < self.ess_threshold * n
        rows = np.flatnonzero(todo)
        if rows.size == 0:
            return state
        idx = scheme.ancestors(weights[rows], uniforms[rows])
        idx += (rows * n)[:, None]
        chosen = np.take(state.particles.reshape(runs * n, 4), idx, axis=0)
        if jitter is not None:
            # Gordon et al. (1993): jitter of std K * (range of each component) * N^(-1/d).
            spread = chosen.max(axis=1, keepdims=True) - chosen.min(axis=1, keepdims=True)
            spread *= self.roughening * n ** (-1.0 / 4.0)
            chosen += spread * jitter[rows]
        if rows.size == runs:
            return FilterState(chosen, np.full((runs, n), -np.log(n)))
        particles = state.particles if in_place else state.particles.copy()
        log_w = state.log_weights if in_place else state.log_weights.copy()
        particles[rows] = chosen
        log_w[rows] = -np.log(n)
        return FilterState(particles, log_w)

    def step(
        self, state: FilterState, u: ArrayLike, ranges: ArrayLike, rng: np.random.Generator
    ) -> FilterState:
        """Predict with input ``u``, update with ``ranges``, resample if needed.

        With ``kernel="numba"`` one compiled pass (:func:`locsec.adversary.kernels.fused_step`),
        the same random numbers in the same order.
        """
        if self.kernel == "numba":
            new, _, _ = self._step_compiled(state, u, ranges, rng, 0)
            if self.resampling == "systematic":
                return new
            return self._resample(new, rng, force=False, in_place=True)
        state = self.predict(state, u, rng)
        state = self.update(state, ranges)
        # The predicted arrays are this step's own: resampling may overwrite them.
        return self._resample(state, rng, force=False, in_place=True)

    def step_and_moments(
        self, state: FilterState, u: ArrayLike, ranges: ArrayLike, rng: Any, covariance: bool = True
    ) -> tuple[FilterState, FloatArray, FloatArray | None]:
        """:meth:`step`, then :meth:`moments` of the new state: ``(state, estimate,
        covariance)`` (None without ``covariance``). The compiled kernel (systematic
        resampling) computes the moments in the same pass, each run while it is in the cache.
        """
        if self.kernel == "numba" and self.resampling == "systematic":
            return self._step_compiled(state, u, ranges, rng, 2 if covariance else 1)
        new = self.step(state, u, ranges, rng)
        return (new, *self.moments(new, covariance))

    def _step_compiled(
        self, state: FilterState, u: ArrayLike, ranges: ArrayLike, rng: Any, moments: int
    ) -> tuple[FilterState, FloatArray, FloatArray]:
        """The compiled step (and ``moments``: see :func:`locsec.adversary.kernels.fused_step`)."""
        noise_map = (
            np.diag(self._diagonal_noise)  # type: ignore[attr-defined]
            if self._diagonal_noise is not None  # type: ignore[attr-defined]
            else self._noise_factor.T  # type: ignore[attr-defined]
        )
        x, log_w, mean, cov = self._fused(state, noise_map[None], u, ranges, rng, moments)
        return FilterState(x, log_w), mean, cov  # type: ignore[return-value]

    def _fused(
        self,
        state: Any,
        noise_map: FloatArray,
        u: ArrayLike,
        ranges: ArrayLike,
        rng: Any,
        moments: int,
    ) -> tuple[FloatArray, FloatArray, FloatArray | None, FloatArray | None]:
        """:func:`locsec.adversary.kernels.fused_step` with this filter's settings (systematic
        resampling and roughening inside it; another scheme is the caller's)."""
        r = np.asarray(ranges, dtype=float)
        require_finite("ranges", r)
        n = state.log_weights.shape[1]
        systematic = self.resampling == "systematic"
        return kernels.fused_step(
            state.particles,
            state.log_weights,
            noise_map,
            self.dynamics.dt,  # type: ignore[attr-defined]
            np.asarray(u, dtype=float),
            r,
            self._table,  # type: ignore[attr-defined]
            rng,
            threshold=self.ess_threshold * n,
            systematic=systematic,
            roughening=self.roughening * n ** (-1.0 / 4.0) if systematic else 0.0,
            moments=moments,
        )

    def moments(
        self, state: FilterState, covariance: bool = True
    ) -> tuple[FloatArray, FloatArray | None]:
        """:meth:`estimate` and :meth:`covariance` of ``state`` (None without
        ``covariance``), by the compiled kernel with ``kernel="numba"`` (equal to rounding,
        with no temporary of the particle count)."""
        if self.kernel != "numba":
            return self.estimate(state), (self.covariance(state) if covariance else None)
        mean, cov = kernels.weighted_moments(state.particles, state.log_weights, covariance)
        conditional = getattr(state, "velocity_covariance", None)
        if cov is not None and conditional is not None:
            cov[:, 2:, 2:] += conditional
        return mean, cov

    @staticmethod
    def estimate(state: FilterState) -> FloatArray:
        """MMSE estimate ``sum_n w_n x_n`` of each run, shape ``(R, 4)`` (Section IV)."""
        return np.matmul(np.exp(state.log_weights)[:, None, :], state.particles)[:, 0]

    @staticmethod
    def covariance(state: FilterState) -> FloatArray:
        """Weighted posterior covariance of each run, shape ``(R, 4, 4)``.

        The one way to get a belief's covariance, for either filter: a Rao-Blackwellised state
        (:class:`~locsec.adversary.rbpf.RaoBlackwellisedState`, whose velocity columns are
        conditional means) adds its shared velocity covariance to the velocity block (the law
        of total covariance).
        """
        w = np.exp(state.log_weights)
        centred = state.particles - ParticleFilter.estimate(state)[:, None, :]
        # (w x)^T x by batched matmul: a three-operand einsum is several times slower.
        cov = np.swapaxes(w[..., None] * centred, 1, 2) @ centred
        conditional = getattr(state, "velocity_covariance", None)
        if conditional is not None:
            cov[:, 2:, 2:] += conditional
        return cov


def check_prior(
    prior_mean: ArrayLike, prior_std: ArrayLike, prior_center: str, input_knowledge: str
) -> tuple[FloatArray, FloatArray]:
    """The prior ``(mean, std)`` as 4-vectors, checked with the prior centre and the input
    knowledge (every filter of the adversary takes these settings)."""
    mean = np.array(prior_mean, dtype=float).reshape(-1)
    std = np.array(prior_std, dtype=float).reshape(-1)
    if mean.shape != (4,):
        raise ValidationError("prior_mean", mean, "must have 4 entries (px, py, vx, vy)")
    if std.shape != (4,):
        raise ValidationError("prior_std", std, "must have 4 entries (px, py, vx, vy)")
    require_finite("prior_mean", mean)
    require_finite("prior_std", std)
    if np.any(std < 0):
        raise ValidationError("prior_std", std, "must be non-negative")
    if prior_center not in ("drawn", "truth"):
        raise ValidationError("prior_center", prior_center, "must be 'drawn' or 'truth'")
    if input_knowledge not in ("applied", "nominal", "none"):
        raise ValidationError(
            "input_knowledge", input_knowledge, "must be 'applied', 'nominal' or 'none'"
        )
    return mean, std


def check_kernel(kernel: str, dynamics: Any) -> str:
    """The ``kernel`` setting checked and resolved (:func:`locsec.adversary.kernels.resolve`):
    ``"auto"`` becomes ``"numba"`` or ``"numpy"``; ``"numba"`` needs numba and the double
    integrator."""
    if kernel not in kernels.KERNELS:
        raise ValidationError("kernel", kernel, "must be 'numpy', 'numba' or 'auto'")
    linear = isinstance(dynamics, DoubleIntegrator)
    if kernel == "numba" and not kernels.available():
        raise ValidationError("kernel", kernel, "needs numba: pip install 'locsec[fast]'")
    if kernel == "numba" and not linear:
        raise ValidationError(
            "kernel",
            kernel,
            "the numba kernel is for the double-integrator motion model; use kernel = "
            f"'numpy' or 'auto' with the {type(dynamics).__name__} motion model",
        )
    return kernels.resolve(kernel, linear)


def check_particle_memory(runs: int, n_particles: int) -> None:
    """Refuse (``LocsecError``) particle arrays of ``runs x n_particles`` beyond the memory limit
    (:func:`locsec.memory.memory_limit`), before NumPy would fail on them."""
    from locsec import memory

    need = memory.BASE_BYTES + int(runs) * int(n_particles) * memory.PARTICLE_BYTES
    estimate = memory.Estimate(need, 0, f"a filter of {runs} x {n_particles} particles")
    memory.check_memory(estimate, option="locsec.memory.set_memory_limit(gib)")


def normalise_log_weights(log_w: FloatArray) -> FloatArray:
    """``log_w - logsumexp(log_w, axis=1)``, in place, shifting by the row maximum first."""
    top = log_w.max(axis=1, keepdims=True)
    log_w -= top
    log_w -= np.log(np.exp(log_w).sum(axis=1, keepdims=True))
    return log_w


def effective_sample_size(weights: ArrayLike) -> FloatArray:
    """``1 / sum_n w_n^2`` of normalised weights ``(R, N)``, shape ``(R,)``."""
    w = np.asarray(weights, dtype=float)
    return 1.0 / np.einsum("rn,rn->r", w, w)
