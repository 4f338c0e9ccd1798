"""What every particle filter of the adversary shares: its settings, their checks, the step.

The bootstrap filter (:class:`~locsec.adversary.ParticleFilter`, state
:class:`~locsec.adversary.FilterState`) and the Rao-Blackwellised filter
(:class:`~locsec.adversary.RaoBlackwellisedFilter`, state
:class:`~locsec.adversary.RaoBlackwellisedState`) are siblings: each subclasses
:class:`AdversaryFilter` with its own state type ``S`` and implements the four moves that differ
(:meth:`~AdversaryFilter.init`, :meth:`~AdversaryFilter.predict`, :meth:`~AdversaryFilter.reweight`,
and the resampling and compiled steps); the settings, their validation, the input the adversary
knows, :meth:`~AdversaryFilter.update`, :meth:`~AdversaryFilter.step`,
:meth:`~AdversaryFilter.step_and_moments` and the moments are written once here. Code that runs
either filter (the rollout, the environments, the Stone Soup bridge) takes an
``AdversaryFilter`` and tells a locsec filter from another adversary with
``isinstance(adversary, AdversaryFilter)``.

The operations both states need on their ``particles`` ``(R, N, 4)`` and ``log_weights``
``(R, N)`` are functions: :func:`reweighted_log_weights` (Bayes' rule in log space) and
:func:`resampled` (the resampling of the runs below the ESS threshold).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Generic, Literal, Protocol, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.adversary import kernels
from locsec.core.linalg import psd_sqrt
from locsec.core.resampling import RESAMPLERS, SCHEMES
from locsec.core.streams import RandomSource
from locsec.errors import ValidationError, require_finite
from locsec.models.dynamics import DoubleIntegrator, MotionModel
from locsec.models.network import Network

__all__ = [
    "UNKNOWN_INPUT",
    "AdversaryFilter",
    "Belief",
    "InputKnowledge",
    "PriorCenter",
    "check_kernel",
    "check_particle_memory",
    "check_prior",
    "effective_sample_size",
    "normalise_log_weights",
    "resampled",
    "reweighted_log_weights",
]

InputKnowledge = Literal["applied", "nominal", "none"]
#: Input knowledge whose motion model carries an unknown input (``unknown_input_std``): none of
#: it (``"none"``), or all of it but the secrecy change (``"nominal"``).
UNKNOWN_INPUT = ("none", "nominal")
PriorCenter = Literal["drawn", "truth"]
FloatArray = NDArray[np.float64]


class Belief(Protocol):
    """A weighted particle set of all runs: what every filter state holds.

    ``particles`` ``(R, N, 4)`` and normalised ``log_weights`` ``(R, N)``; a Rao-Blackwellised
    state adds ``velocity_covariance`` ``(R, 2, 2)`` (read by :meth:`AdversaryFilter.covariance`).
    """

    @property
    def particles(self) -> FloatArray: ...

    @property
    def log_weights(self) -> FloatArray: ...


S = TypeVar("S", bound=Belief)


@dataclass(frozen=True)
class AdversaryFilter(ABC, Generic[S]):
    """The settings and the shared steps of the adversary's particle filters, batched over runs.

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
        What the adversary knows of the agent's input (see :mod:`locsec.adversary.bootstrap`).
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

    dynamics: MotionModel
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
        object.__setattr__(self, "prior_mean", mean)
        object.__setattr__(self, "prior_std", std)
        object.__setattr__(self, "n_particles", int(self.n_particles))
        # Computed now (cached), so that a Q that is not PSD is refused when the filter is built.
        _ = self._noise_factor, self._diagonal_noise, self._table

    # -- what the settings fix, computed once -----------------------------------------------
    @cached_property
    def _motion_q(self) -> FloatArray:
        """``Q`` of the motion model, its velocity block inflated for an unknown input."""
        q = np.array(self.dynamics.q)
        if self.input_knowledge in UNKNOWN_INPUT:
            q[2:, 2:] += self.unknown_input_std**2 * np.eye(2)
        return q

    @cached_property
    def _noise_factor(self) -> FloatArray:
        """``L`` with ``L L^T = Q`` (checked PSD: :func:`~locsec.core.linalg.psd_sqrt`)."""
        return psd_sqrt(self._motion_q, "Q")

    @cached_property
    def _diagonal_noise(self) -> FloatArray | None:
        """The noise standard deviations when ``Q`` is diagonal (a cheaper draw), else None."""
        q = self._motion_q
        if np.count_nonzero(q - np.diag(np.diag(q))) == 0:
            return np.sqrt(np.clip(np.diag(q), 0.0, None))
        return None

    @cached_property
    def _table(self) -> kernels.SensorTable | None:
        """The compiled kernel's sensor table (``kernel="numba"`` only)."""
        return kernels.sensor_table(self.network) if self.kernel == "numba" else None

    # -- the moves each filter defines on its state -----------------------------------------
    @abstractmethod
    def init(self, rng: RandomSource, runs: int, center: ArrayLike | None = None) -> S:
        """Draw ``N`` particles per run from the prior, with equal weights (``center``
        ``(R, 4)``: each run's prior mean, default ``prior_mean``)."""

    @abstractmethod
    def predict(self, state: S, u: ArrayLike, rng: RandomSource) -> S:
        """Propagate every particle through eq. (2) with input ``u`` of shape ``(R, 2)``."""

    @abstractmethod
    def reweight(self, state: S, log_likelihood: ArrayLike) -> S:
        """Bayes update with any per-particle log-likelihood ``(R, N)``
        (:func:`reweighted_log_weights`)."""

    @abstractmethod
    def _resample(self, state: S, rng: RandomSource, force: bool, in_place: bool) -> S:
        """:meth:`resample`; ``in_place``: the state's arrays may be overwritten."""

    @abstractmethod
    def _step_compiled(
        self, state: S, u: ArrayLike, ranges: ArrayLike, rng: RandomSource, moments: int
    ) -> tuple[S, FloatArray | None, FloatArray | None]:
        """The compiled step and ``moments`` (:func:`locsec.adversary.kernels.fused_step`): the
        estimate for ``moments >= 1``, the covariance for ``moments == 2``, else None."""

    # -- the shared steps -------------------------------------------------------------------
    def filter_input(self, applied: ArrayLike, nominal: ArrayLike) -> FloatArray:
        """The input the adversary's motion model uses, by ``input_knowledge``."""
        if self.input_knowledge == "applied":
            return np.asarray(applied, dtype=float)
        if self.input_knowledge == "nominal":
            return np.asarray(nominal, dtype=float)
        return np.zeros_like(np.asarray(applied, dtype=float))

    def update(self, state: S, ranges: ArrayLike) -> S:
        """Bayes update with range measurements ``(R, S)``, eq. (1) (finite: a NaN measurement
        would leave the weights as they were, unseen)."""
        r = np.asarray(ranges, dtype=float)
        require_finite("ranges", r)
        loglik = self.network.particle_log_likelihood(r, state.particles)
        return self.reweight(state, loglik)

    def resample(self, state: S, rng: RandomSource, force: bool = False) -> S:
        """Resample the runs whose ESS is below the threshold (all runs if ``force``), then roughen.

        The uniforms (and jitter) of every run are drawn whether or not it resamples, so that a
        run's draws do not depend on which other runs resample; the O(N) work is done only for
        the runs that do.
        """
        return self._resample(state, rng, force, in_place=False)

    def step(self, state: S, u: ArrayLike, ranges: ArrayLike, rng: RandomSource) -> S:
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
        self, state: S, u: ArrayLike, ranges: ArrayLike, rng: RandomSource, covariance: bool = True
    ) -> tuple[S, FloatArray, FloatArray | None]:
        """:meth:`step`, then :meth:`moments` of the new state: ``(state, estimate,
        covariance)`` (None without ``covariance``). The compiled kernel (systematic
        resampling) computes the moments in the same pass, each run while it is in the cache.
        """
        if self.kernel == "numba" and self.resampling == "systematic":
            new, mean, cov = self._step_compiled(state, u, ranges, rng, 2 if covariance else 1)
            assert mean is not None  # moments >= 1: the kernel computed the estimate
            return new, mean, cov
        new = self.step(state, u, ranges, rng)
        return (new, *self.moments(new, covariance))

    def _fused(
        self,
        state: Belief,
        noise_map: FloatArray,
        u: ArrayLike,
        ranges: ArrayLike,
        rng: RandomSource,
        moments: int,
    ) -> tuple[FloatArray, FloatArray, FloatArray | None, FloatArray | None]:
        """:func:`locsec.adversary.kernels.fused_step` with this filter's settings (systematic
        resampling and roughening inside it; another scheme is the caller's)."""
        r = np.asarray(ranges, dtype=float)
        require_finite("ranges", r)
        n = state.log_weights.shape[1]
        systematic = self.resampling == "systematic"
        table = self._table
        assert table is not None  # built for kernel="numba", the only caller of the fused step
        return kernels.fused_step(
            state.particles,
            state.log_weights,
            noise_map,
            self.dynamics.dt,
            np.asarray(u, dtype=float),
            r,
            table,
            rng,
            threshold=self.ess_threshold * n,
            systematic=systematic,
            roughening=self.roughening * n ** (-1.0 / 4.0) if systematic else 0.0,
            moments=moments,
        )

    def moments(
        self, state: Belief, covariance: bool = True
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
    def estimate(state: Belief) -> FloatArray:
        """MMSE estimate ``sum_n w_n x_n`` of each run, shape ``(R, 4)`` (Section IV)."""
        out: FloatArray = np.matmul(np.exp(state.log_weights)[:, None, :], state.particles)[:, 0]
        return out

    @staticmethod
    def covariance(state: Belief) -> FloatArray:
        """Weighted posterior covariance of each run, shape ``(R, 4, 4)``.

        The one way to get a belief's covariance, for either filter: a Rao-Blackwellised state
        (:class:`~locsec.adversary.rbpf.RaoBlackwellisedState`, whose velocity columns are
        conditional means) adds its shared velocity covariance to the velocity block (the law
        of total covariance).
        """
        w = np.exp(state.log_weights)
        centred = state.particles - AdversaryFilter.estimate(state)[:, None, :]
        # (w x)^T x by batched matmul: a three-operand einsum is several times slower.
        cov: FloatArray = np.swapaxes(w[..., None] * centred, 1, 2) @ centred
        conditional = getattr(state, "velocity_covariance", None)
        if conditional is not None:
            cov[:, 2:, 2:] += conditional
        return cov


# -- shared helpers: the weights and the resampling of any state's arrays ---------------------
def reweighted_log_weights(log_weights: FloatArray, log_likelihood: ArrayLike) -> FloatArray:
    """Bayes' rule in log space: ``log_weights + log_likelihood``, normalised per run.

    Works when every likelihood underflows (all log-likelihoods very negative): only their
    differences matter. A run whose log-likelihoods are all ``-inf`` or NaN keeps its
    previous weights instead of turning into NaN.
    """
    log_w = log_weights + np.asarray(log_likelihood, dtype=float)
    bad = ~np.isfinite(log_w.max(axis=1)) | np.isnan(log_w.sum(axis=1))
    if np.any(bad):
        log_w[bad] = log_weights[bad]
    return normalise_log_weights(log_w)


def resampled(
    settings: AdversaryFilter[Any],
    particles: FloatArray,
    log_weights: FloatArray,
    rng: RandomSource,
    force: bool,
    in_place: bool,
) -> tuple[FloatArray, FloatArray] | None:
    """``(particles, log_weights)`` with the runs below the ESS threshold resampled (all runs if
    ``force``) by ``settings.resampling``, then roughened (``settings.roughening``); None when
    no run resamples.

    The uniforms (and jitter) of every run are drawn whether or not it resamples, so that a
    run's draws do not depend on which other runs resample. ``in_place``: the arrays may be
    overwritten.
    """
    runs, n = log_weights.shape
    scheme = SCHEMES[settings.resampling]
    uniforms = rng.random((runs, scheme.uniforms_per_run(n)))
    jitter = rng.standard_normal(particles.shape) if settings.roughening > 0 else None
    weights = np.exp(log_weights)
    if force:
        todo = np.ones(runs, bool)
    else:
        todo = effective_sample_size(weights) < settings.ess_threshold * n
    rows = np.flatnonzero(todo)
    if rows.size == 0:
        return None
    idx = scheme.ancestors(weights[rows], uniforms[rows])
    idx += (rows * n)[:, None]
    chosen = np.take(particles.reshape(runs * n, 4), idx, axis=0)
    if jitter is not None:
        # Gordon et al. (1993): jitter of std K * (range of each component) * N^(-1/d).
        spread = chosen.max(axis=1, keepdims=True) - chosen.min(axis=1, keepdims=True)
        spread *= settings.roughening * n ** (-1.0 / 4.0)
        chosen += spread * jitter[rows]
    if rows.size == runs:
        return chosen, np.full((runs, n), -np.log(n))
    out_particles = particles if in_place else particles.copy()
    out_log_w = log_weights if in_place else log_weights.copy()
    out_particles[rows] = chosen
    out_log_w[rows] = -np.log(n)
    return out_particles, out_log_w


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


def check_kernel(kernel: str, dynamics: MotionModel) -> str:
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
    out: FloatArray = 1.0 / np.einsum("rn,rn->r", w, w)
    return out
