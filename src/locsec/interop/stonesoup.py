"""locsec's models and adversary in Stone Soup (https://github.com/dstl/Stone-Soup), and back.

Three pieces (locsec issue 13, item 6):

- **Models.** :class:`NetworkMeasurement` is a locsec :class:`~locsec.models.network.Network` as a
  Stone Soup nonlinear Gaussian measurement model: the ``S`` noise-free measurements of
  :meth:`Network.mean_measurement <locsec.models.network.Network.mean_measurement>` (the ranges of
  eq. (1) for the letter's network) with covariance ``diag(sigma_j^2)``, and the likelihood of
  :meth:`Network.log_likelihood <locsec.models.network.Network.log_likelihood>`.
  :func:`transition_model` and :func:`control_model` are the double integrator of eq. (2),
  ``x_{t+1} = A x_t + B u_t + w_t``, ``w_t ~ N(0, Q)``, as Stone Soup's own
  ``LinearGaussianTimeInvariantTransitionModel`` and ``LinearControlModel``.
- **Adversary.** :class:`StoneSoupAdversary` runs one Stone Soup bootstrap particle filter
  (``ParticlePredictor`` + ``ParticleUpdater`` + an ESS-triggered systematic resampler) per
  Monte Carlo run behind the interface locsec's filters have in a rollout (``init``, ``step``,
  ``estimate``, ``covariance``, ``filter_input``), so that
  ``locsec.sim.rollout.observe(result, plant, StoneSoupAdversary.from_filter(adversary), seed)``
  re-filters a rollout's recorded ranges with a Stone Soup tracker. It can also be the
  adversary of :func:`locsec.sim.rollout.rollout` itself (the closed loop, with the agent's
  emulation of it), for controllers that use only its estimates (not its particles).
- **Bound.** :func:`stonesoup_pcrb` runs Stone Soup's ``PCRBMetric`` along true paths, to set
  beside locsec's ``Rollout.pcrb`` (:mod:`locsec.core.information`).

State ordering
--------------
locsec orders the state ``(p_x, p_y, v_x, v_y)``; Stone Soup's constant-velocity models order it
by coordinate, ``(p_x, v_x, p_y, v_y)``. Everything here speaks Stone Soup's order on the Stone
Soup side: Stone Soup index ``i`` holds locsec index :data:`STATE_ORDER` ``[i]``, the
position is Stone Soup's :data:`POSITION_MAPPING` ``(0, 2)`` (the measurement model's
``mapping``) and the velocity :data:`VELOCITY_MAPPING` ``(1, 3)``. With the permutation matrix
``P`` (:func:`permutation`, ``x_ss = P x``) the models carry ``P A P^T``, ``P Q P^T`` and
``P B``; :func:`to_stonesoup` and :func:`from_stonesoup` convert arrays ``(..., 4)``.

The input
---------
The adversary that knows the applied input (``input_knowledge="applied"``, locsec's default)
gets it as Stone Soup's control input: the predictor's ``LinearControlModel`` with ``B`` (in
Stone Soup order: rows ``v_x``, ``v_y``) adds ``B u_t`` to every predicted particle, with no
control noise. ``"nominal"`` passes the nominal input instead, and ``"none"`` a zero input,
both with the velocity variances of ``Q`` inflated by ``unknown_input_std^2`` (the input they
do not know; :class:`~locsec.adversary.ParticleFilter`).

Not a hot path
--------------
Stone Soup holds one state object per run, so :class:`StoneSoupAdversary` loops over runs in
Python at every step (2 to 5 ms per run and step at 2000 particles on a shared 2-core machine,
``benchmarks/bench_stonesoup.py``: about 4x the batched locsec filter). It is for checking
locsec's batched filters against an independent implementation, not for sweeps.

Randomness
----------
The prior particles are drawn exactly as :meth:`ParticleFilter.init
<locsec.adversary.ParticleFilter.init>` draws them (the same standard normals from the same
stream), so both filters start from the same particle clouds. At every step each run gets its
own ``numpy.random.Generator`` spawned from the step's stream (one child per run, in run order;
for :class:`~locsec.core.streams.RunStreams`, from each block's generator): it draws that run's
process noise (passed to Stone Soup's transition model as ``random_state``) and its systematic
resampling offset. The same seed gives the same result; the draws differ from locsec's own
filter's after the prior, so the two filters agree in distribution, not particle by particle.
Stone Soup's own resamplers draw from NumPy's global generator, which locsec never uses:
:class:`GeneratorSystematicResampler` is the systematic scheme with an explicit generator.

Stone Soup is optional: ``pip install 'locsec[bench]'`` (tested with Stone Soup 1.9.1).
"""

from __future__ import annotations

import datetime
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import logsumexp
from stonesoup.base import Property
from stonesoup.metricgenerator.manager import MultiManager
from stonesoup.metricgenerator.pcrbmetric import PCRBMetric
from stonesoup.models.control.linear import LinearControlModel
from stonesoup.models.measurement.nonlinear import NonLinearGaussianMeasurement
from stonesoup.models.transition.linear import LinearGaussianTimeInvariantTransitionModel
from stonesoup.predictor.particle import ParticlePredictor
from stonesoup.resampler.base import Resampler
from stonesoup.resampler.particle import ESSResampler
from stonesoup.types.array import CovarianceMatrix, StateVector, StateVectors
from stonesoup.types.detection import Detection
from stonesoup.types.groundtruth import GroundTruthPath, GroundTruthState
from stonesoup.types.hypothesis import SingleHypothesis
from stonesoup.types.state import GaussianState, ParticleState, State
from stonesoup.updater.particle import ParticleUpdater

from locsec.adversary.bootstrap import check_prior
from locsec.adversary.smoother import motion_noise
from locsec.core.sensing import RSS, Bearing, Range, wrap_angle
from locsec.errors import ValidationError, require_finite
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.network import Network

__all__ = [
    "EPOCH",
    "POSITION_MAPPING",
    "STATE_ORDER",
    "VELOCITY_MAPPING",
    "GeneratorSystematicResampler",
    "NetworkMeasurement",
    "StoneSoupAdversary",
    "StoneSoupBelief",
    "control_model",
    "from_stonesoup",
    "noise_std",
    "permutation",
    "stonesoup_pcrb",
    "to_stonesoup",
    "transition_model",
]

FloatArray = NDArray[np.float64]

#: Stone Soup's state index ``i`` holds locsec's index ``STATE_ORDER[i]``: (p_x, v_x, p_y, v_y).
STATE_ORDER: tuple[int, int, int, int] = (0, 2, 1, 3)
#: The position's indices in Stone Soup's order (the measurement model's ``mapping``).
POSITION_MAPPING: tuple[int, int] = (0, 2)
#: The velocity's indices in Stone Soup's order.
VELOCITY_MAPPING: tuple[int, int] = (1, 3)
#: locsec's index ``i`` holds Stone Soup's index ``_BACK[i]`` (the inverse permutation).
_BACK = tuple(int(i) for i in np.argsort(STATE_ORDER))
#: The time of step 0 of every Stone Soup track made here (steps are ``dynamics.dt`` apart).
EPOCH = datetime.datetime(2000, 1, 1)


# -- ordering ------------------------------------------------------------------------------------
def permutation() -> FloatArray:
    """``P`` with ``x_stonesoup = P @ x_locsec`` (and ``x_locsec = P.T @ x_stonesoup``)."""
    return np.eye(4)[list(STATE_ORDER)]


def to_stonesoup(x: ArrayLike) -> FloatArray:
    """States ``(..., 4)`` in locsec's order ``(p_x, p_y, v_x, v_y)`` -> Stone Soup's order."""
    return np.asarray(x, dtype=float)[..., list(STATE_ORDER)]


def from_stonesoup(x: ArrayLike) -> FloatArray:
    """States ``(..., 4)`` in Stone Soup's order ``(p_x, v_x, p_y, v_y)`` -> locsec's order."""
    return np.asarray(x, dtype=float)[..., list(_BACK)]


# -- models --------------------------------------------------------------------------------------
def noise_std(network: Network) -> FloatArray:
    """Each node's measurement noise std ``(S,)``, for networks whose noise is constant.

    The letter's range network: ``network.sigma``. Sensor models (:mod:`locsec.core.sensing`):
    ``Range`` with ``exponent = 0``, ``Bearing`` (rad) and ``RSS`` (dB) have constant noise;
    a distance-dependent ``Range`` or a ``TDOA`` group (whose differences share their
    reference's noise) have no constant diagonal covariance and raise
    :class:`~locsec.errors.ValidationError`.
    """
    if not isinstance(network, Network):
        raise ValidationError("network", network, "must be a locsec.models.network.Network")
    if network.plain:
        return np.array(network.sigma, dtype=float)
    std = np.empty(network.n_nodes)
    for j, model in enumerate(network.sensors):
        if (type(model) is Range and model.exponent == 0.0) or type(model) is Bearing:
            std[j] = model.sigma
        elif type(model) is RSS:
            std[j] = model.sigma_db
        else:
            raise ValidationError(
                f"network.sensors[{j}]",
                model,
                "has no constant noise covariance (distance-dependent range noise or TDOA): "
                "not a Stone Soup Gaussian model",
            )
    return std


class NetworkMeasurement(NonLinearGaussianMeasurement):
    r"""A locsec network as a Stone Soup measurement model: one measurement per node.

    .. math:: y = h(p) + v, \quad v \sim N(0, \mathrm{diag}(\sigma_j^2)),

    with ``h(p)`` = :meth:`Network.mean_measurement
    <locsec.models.network.Network.mean_measurement>` of the position ``p = x[mapping]``: the
    ranges ``||p - q_j||`` of eq. (1) for the letter's network (bearings, received powers for the
    constant-noise sensor models of :mod:`locsec.core.sensing`, see :func:`noise_std`). ``logpdf``
    is :meth:`Network.log_likelihood <locsec.models.network.Network.log_likelihood>` (bearing
    residuals wrapped), vectorised over the particles of a ``ParticleState``; ``pdf``, ``covar`` and
    ``rvs`` are Stone Soup's Gaussian ones on ``noise_covar = diag(sigma_j^2)``, which the
    network sets (do not pass it). The Jacobian is analytic for the range network (rows
    ``u_j^T = (p - q_j)^T / ||p - q_j||`` in the position columns), Stone Soup's numerical one
    otherwise.

    Parameters
    ----------
    network : Network
    ndim_state : int
        State dimension (default 4: ``(p_x, v_x, p_y, v_y)``).
    mapping : sequence of 2 ints
        Indices of ``(p_x, p_y)`` in the state (default :data:`POSITION_MAPPING`).
    """

    network: Network = Property(doc="The locsec network (nodes and their measurement models)")
    ndim_state: int = Property(default=4, doc="Number of state dimensions")
    mapping: Sequence[int] = Property(
        default=POSITION_MAPPING, doc="Indices of (p_x, p_y) in the state vector"
    )
    noise_covar: CovarianceMatrix = Property(
        default=None, doc="diag(sigma_j^2), set from the network (not an argument)"
    )

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        # (Any: noise_std refuses what is not a Network, None included)
        network: Any = kwargs["network"] if "network" in kwargs else (args[0] if args else None)
        if len(args) > 3 or kwargs.get("noise_covar") is not None:
            raise ValidationError("noise_covar", kwargs.get("noise_covar"), "is set by the network")
        # Stone Soup checks noise_covar in its __init__: derive it from the network first.
        kwargs["noise_covar"] = np.diag(noise_std(network) ** 2)
        super().__init__(*args, **kwargs)
        mapping = tuple(int(i) for i in self.mapping)
        if len(mapping) != 2 or len(set(mapping)) != 2:
            raise ValidationError("mapping", self.mapping, "must be two distinct state indices")
        if min(mapping) < 0 or max(mapping) >= self.ndim_state:
            raise ValidationError(
                "mapping", self.mapping, f"must index a state of {self.ndim_state} dimensions"
            )
        self.mapping = mapping

    @property
    def ndim_meas(self) -> int:
        """One measurement per node, ``S``."""
        return int(self.network.n_nodes)

    def _positions(self, state: Any) -> FloatArray:
        """The positions ``(n, 2)`` of a state's ``n`` state vectors (columns)."""
        sv = np.asarray(state.state_vector, dtype=float)
        if sv.ndim != 2 or sv.shape[0] != self.ndim_state:
            raise ValidationError(
                "state.state_vector", sv.shape, f"must have {self.ndim_state} rows"
            )
        return sv[list(self.mapping), :].T

    def function(
        self, state: Any, noise: bool | ArrayLike = False, **kwargs: Any
    ) -> StateVector | StateVectors:
        """``h(x) (+ v)``, shape ``(S, n)`` for a state with ``n`` columns (StateVector if 1).

        ``noise``: False (none), True (a draw of :meth:`rvs`, with ``kwargs`` such as
        ``random_state``), or an array ``(S, n)`` to add. Bearings are wrapped to ``[-pi, pi)``.
        """
        p = self._positions(state)
        out = self.network.mean_measurement(p).T
        if isinstance(noise, bool) or noise is None:
            if noise:
                out = out + np.asarray(self.rvs(num_samples=p.shape[0], **kwargs), dtype=float)
        else:
            out = out + np.asarray(noise, dtype=float)
        bearing = np.array([k == "bearing" for k in self.network.kinds])
        if bearing.any():
            out[bearing] = wrap_angle(out[bearing])
        return StateVector(out) if out.shape[1] == 1 else StateVectors(out)

    def logpdf(self, state1: Any, state2: Any, **kwargs: Any) -> float | FloatArray:
        """``log p(y | x)`` of the measurement ``state1`` (``S`` entries) for every state
        vector of ``state2``: a float for one, an array ``(n,)`` for ``n`` particles."""
        r = np.asarray(state1.state_vector, dtype=float).reshape(-1)
        if r.shape != (self.ndim_meas,):
            raise ValidationError(
                "measurement", r, f"must have one entry per node ({self.ndim_meas})"
            )
        out = self.network.log_likelihood(r, self._positions(state2))
        return float(out[0]) if out.size == 1 else out

    def jacobian(self, state: Any, **kwargs: Any) -> FloatArray:
        """``d h / d x``, shape ``(S, ndim_state)``, at a single state."""
        if not self.network.plain:
            return np.asarray(super().jacobian(state, **kwargs), dtype=float)
        p = self._positions(state)[0]
        diff = p - self.network.nodes
        out = np.zeros((self.ndim_meas, self.ndim_state))
        out[:, list(self.mapping)] = diff / np.linalg.norm(diff, axis=1, keepdims=True)
        return out


def transition_model(
    dynamics: DoubleIntegrator,
    input_knowledge: str = "applied",
    unknown_input_std: float = 0.5,
    seed: int | None = None,
) -> LinearGaussianTimeInvariantTransitionModel:
    """Eq. (2) without its input, ``x_{t+1} = A x_t + w_t``, as a Stone Soup linear model.

    Stone Soup order: ``transition_matrix = P A P^T``, ``covariance_matrix = P Q P^T`` with
    ``Q`` the adversary's motion noise (:func:`locsec.adversary.motion_noise`: ``dynamics.q``,
    plus ``unknown_input_std^2`` on the velocities for ``input_knowledge`` ``"none"`` and
    ``"nominal"``). The model is
    time-invariant: one call is one step of ``dynamics.dt`` whatever the time interval.
    """
    if not isinstance(dynamics, DoubleIntegrator):
        raise ValidationError("dynamics", dynamics, "must be a locsec DoubleIntegrator")
    perm = permutation()
    q = motion_noise(dynamics, input_knowledge, unknown_input_std)
    return LinearGaussianTimeInvariantTransitionModel(
        transition_matrix=perm @ dynamics.a @ perm.T,
        covariance_matrix=perm @ q @ perm.T,
        seed=seed,
    )


def control_model(dynamics: DoubleIntegrator) -> LinearControlModel:
    """The input term ``B u`` of eq. (2) as Stone Soup's ``LinearControlModel``: ``P B``
    (the input adds to the velocity), no control noise."""
    if not isinstance(dynamics, DoubleIntegrator):
        raise ValidationError("dynamics", dynamics, "must be a locsec DoubleIntegrator")
    return LinearControlModel(
        control_matrix=permutation() @ dynamics.b, control_noise=np.zeros((2, 2))
    )


# -- the particle filter -------------------------------------------------------------------------
class GeneratorSystematicResampler(Resampler):
    """Systematic resampling with an explicit ``numpy.random.Generator``.

    ``N`` points ``(U + k) / N``, ``k = 0 .. N-1``, one uniform ``U`` from ``rng``, each picking
    the particle whose cumulative normalised weight first exceeds it; the new weights are
    ``1 / N``. (Stone Soup's own resamplers draw from NumPy's global generator.)
    """

    rng: np.random.Generator = Property(doc="Source of the uniform offset")

    def resample(self, particles: Any, nparts: int | None = None) -> Any:
        if not isinstance(particles, ParticleState):
            particles = ParticleState(None, particle_list=particles)
        n = len(particles) if nparts is None else int(nparts)
        log_w = np.asarray(particles.log_weight, dtype=float)
        cum = np.cumsum(np.exp(log_w - logsumexp(log_w)))
        cum /= cum[-1]  # the last is 1 exactly, whatever the rounding
        points = (self.rng.random() + np.arange(n)) / n
        idx = np.minimum(np.searchsorted(cum, points, side="right"), len(cum) - 1)
        out = particles[idx]
        out.log_weight = np.full(n, -np.log(n))
        return out


class StoneSoupBelief(NamedTuple):
    """The belief of :class:`StoneSoupAdversary`: one Stone Soup ``ParticleState`` per run,
    in Stone Soup's state order."""

    states: tuple[Any, ...]


def _run_generators(rng: Any, runs: int) -> list[np.random.Generator]:
    """One child generator per run, spawned in run order from a step's stream."""
    if isinstance(rng, np.random.Generator):
        return list(rng.spawn(runs))
    generators, sizes = getattr(rng, "generators", None), getattr(rng, "sizes", None)
    if generators is None or sizes is None or int(sum(sizes)) != runs:
        raise ValidationError(
            "rng", rng, f"must be a numpy Generator or locsec RunStreams over {runs} runs"
        )
    return [child for gen, n in zip(generators, sizes, strict=True) for child in gen.spawn(n)]


@dataclass(frozen=True)
class StoneSoupAdversary:
    """A Stone Soup bootstrap particle filter per run, with locsec's adversary interface.

    Settings as :class:`~locsec.adversary.ParticleFilter` (the systematic scheme, resampling
    when the effective sample size falls below ``ess_threshold * N``, no roughening); build one
    from a locsec filter with :meth:`from_filter`. The motion model is :func:`transition_model`
    with :func:`control_model` (see the module docstring for the input and the random
    numbers), the likelihood :class:`NetworkMeasurement`. Each step is, per run, Stone Soup's
    ``ParticlePredictor.predict`` (control input ``u_t``), a ``Detection`` of the ``S`` ranges
    and ``ParticleUpdater.update`` with an ``ESSResampler`` around
    :class:`GeneratorSystematicResampler`: a Python loop over runs (interop, not a hot path).

    Parameters
    ----------
    dynamics : DoubleIntegrator
    network : Network
    n_particles : int
    prior_mean, prior_std : array_like, shape (4,)
        The Gaussian prior in locsec's order ``(p_x, p_y, v_x, v_y)``.
    prior_center : {"drawn", "truth"}
    input_knowledge : {"applied", "nominal", "none"}
    unknown_input_std : float
    ess_threshold : float
    """

    dynamics: DoubleIntegrator
    network: Network
    n_particles: int = 2000
    prior_mean: FloatArray = field(default_factory=lambda: np.zeros(4))
    prior_std: FloatArray = field(default_factory=lambda: np.array([1.0, 1.0, 0.1, 0.1]))
    prior_center: Literal["drawn", "truth"] = "drawn"
    input_knowledge: Literal["applied", "nominal", "none"] = "applied"
    unknown_input_std: float = 0.5
    ess_threshold: float = 0.5

    if TYPE_CHECKING:  # the Stone Soup models, set by __post_init__ (not dataclass fields)
        _measurement: NetworkMeasurement = field(init=False, repr=False, compare=False)
        _predictor: ParticlePredictor = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = self.n_particles
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValidationError("n_particles", n, "must be a positive integer")
        mean, std = check_prior(
            self.prior_mean, self.prior_std, self.prior_center, self.input_knowledge
        )
        for name in ("unknown_input_std", "ess_threshold"):
            value = getattr(self, name)
            require_finite(name, value)
            if not 0 <= value or (name == "ess_threshold" and value > 1):
                raise ValidationError(
                    name, value, "must be in [0, 1]" if name == "ess_threshold" else "must be >= 0"
                )
        object.__setattr__(self, "n_particles", int(n))
        object.__setattr__(self, "prior_mean", mean)
        object.__setattr__(self, "prior_std", std)
        measurement = NetworkMeasurement(network=self.network)
        predictor = ParticlePredictor(
            transition_model=transition_model(
                self.dynamics, self.input_knowledge, self.unknown_input_std
            ),
            control_model=control_model(self.dynamics),
        )
        object.__setattr__(self, "_measurement", measurement)
        object.__setattr__(self, "_predictor", predictor)

    @classmethod
    def from_filter(cls, adversary: Any, n_particles: int | None = None) -> StoneSoupAdversary:
        """The Stone Soup twin of a locsec :class:`~locsec.adversary.ParticleFilter` (or
        :class:`~locsec.adversary.RaoBlackwellisedFilter`): the same model, prior, input
        knowledge and resampling rule (systematic only, no roughening), ``n_particles`` if
        given."""
        if getattr(adversary, "resampling", "systematic") != "systematic":
            raise ValidationError(
                "adversary.resampling", adversary.resampling, "only 'systematic' is available"
            )
        if getattr(adversary, "roughening", 0.0) != 0.0:
            raise ValidationError(
                "adversary.roughening", adversary.roughening, "roughening is not available"
            )
        return cls(
            dynamics=adversary.dynamics,
            network=adversary.network,
            n_particles=adversary.n_particles if n_particles is None else n_particles,
            prior_mean=adversary.prior_mean,
            prior_std=adversary.prior_std,
            prior_center=adversary.prior_center,
            input_knowledge=adversary.input_knowledge,
            unknown_input_std=adversary.unknown_input_std,
            ess_threshold=adversary.ess_threshold,
        )

    @property
    def measurement_model(self) -> NetworkMeasurement:
        """The Stone Soup measurement model of :attr:`network`."""
        return self._measurement

    @property
    def predictor(self) -> ParticlePredictor:
        """The Stone Soup particle predictor (transition and control models)."""
        return self._predictor

    def init(self, rng: Any, runs: int, center: ArrayLike | None = None) -> StoneSoupBelief:
        """``N`` particles per run from the prior, equal weights, at time :data:`EPOCH`.

        The standard normals are those of :meth:`ParticleFilter.init
        <locsec.adversary.ParticleFilter.init>` (``rng.standard_normal((R, N, 4))``), so the
        clouds equal a locsec filter's for the same stream. ``center`` ``(R, 4)``: each run's
        prior mean (default ``prior_mean``).
        """
        z = rng.standard_normal((runs, self.n_particles, 4))
        mean = self.prior_mean if center is None else np.asarray(center, dtype=float)[:, None]
        particles = to_stonesoup(mean + z * self.prior_std)
        log_w = np.full(self.n_particles, -np.log(self.n_particles))
        return StoneSoupBelief(
            tuple(
                ParticleState(
                    StateVectors(particles[r].T), log_weight=log_w.copy(), timestamp=EPOCH
                )
                for r in range(runs)
            )
        )

    def filter_input(self, applied: ArrayLike, nominal: ArrayLike) -> FloatArray:
        """The input the motion model uses, by ``input_knowledge`` (as the locsec filters)."""
        if self.input_knowledge == "applied":
            return np.asarray(applied, dtype=float)
        if self.input_knowledge == "nominal":
            return np.asarray(nominal, dtype=float)
        return np.zeros_like(np.asarray(applied, dtype=float))

    def step(
        self, belief: StoneSoupBelief, u: ArrayLike, ranges: ArrayLike, rng: Any
    ) -> StoneSoupBelief:
        """Predict every run with input ``u`` ``(R, 2)``, update with ``ranges`` ``(R, S)``,
        resample where the ESS is low: Stone Soup's predictor and updater, one run at a time."""
        runs = len(belief.states)
        u = np.asarray(u, dtype=float).reshape(runs, 2)
        ranges = np.asarray(ranges, dtype=float).reshape(runs, self.network.n_nodes)
        generators = _run_generators(rng, runs)
        step = datetime.timedelta(seconds=self.dynamics.dt)
        threshold = self.ess_threshold * self.n_particles
        out = []
        for r, prior in enumerate(belief.states):
            now = prior.timestamp + step
            prediction = self.predictor.predict(
                prior,
                timestamp=now,
                control_input=State(StateVector(u[r]), timestamp=prior.timestamp),
                random_state=generators[r],
            )
            detection = Detection(
                StateVector(ranges[r]), timestamp=now, measurement_model=self.measurement_model
            )
            updater = ParticleUpdater(
                measurement_model=self.measurement_model,
                resampler=ESSResampler(
                    threshold=threshold,
                    resampler=GeneratorSystematicResampler(rng=generators[r]),
                ),
            )
            posterior = updater.update(SingleHypothesis(prediction, detection))
            posterior.parent = None  # keep no chain of earlier clouds
            out.append(posterior)
        return StoneSoupBelief(tuple(out))

    @staticmethod
    def estimate(belief: StoneSoupBelief) -> FloatArray:
        """Weighted particle mean of each run (Stone Soup's ``ParticleState.mean``), ``(R, 4)``
        in locsec's order."""
        means = np.stack([np.asarray(s.mean, dtype=float).reshape(-1) for s in belief.states])
        return from_stonesoup(means)

    @staticmethod
    def covariance(belief: StoneSoupBelief) -> FloatArray:
        """Weighted particle covariance of each run (``ParticleState.covar``), ``(R, 4, 4)``
        in locsec's order."""
        back = list(_BACK)
        covs = np.stack([np.asarray(s.covar, dtype=float) for s in belief.states])
        return covs[:, back][:, :, back]


# -- the posterior Cramer-Rao bound --------------------------------------------------------------
def stonesoup_pcrb(
    states: ArrayLike,
    network: Network,
    dynamics: DoubleIntegrator,
    prior_std: ArrayLike,
) -> FloatArray:
    """Stone Soup's ``PCRBMetric`` position bound along true paths, ``(R, T+1)``.

    For each path ``(T+1, 4)`` of ``states`` ``(R, T+1, 4)`` (locsec order, e.g.
    ``Rollout.states``) Stone Soup runs the Riccati recursion of Tichavsky et al. (1998),
    ``J_t = (F J_{t-1}^{-1} F^T + Q)^{-1} + H^T R^{-1} H``, from ``J_0 = P_0^{-1}``,
    ``P_0 = diag(prior_std^2)``, with :func:`transition_model` and :class:`NetworkMeasurement`
    (``H`` its Jacobian at the true position, all nodes at once), and reports
    ``sqrt(trace([J_t^{-1}]_pp))``: the quantity of ``Rollout.pcrb``. Every ``prior_std`` must
    be positive (Stone Soup inverts ``P_0``). One ``MultiManager`` and ``compute_metric`` per
    path.
    """
    x = np.asarray(states, dtype=float)
    if x.ndim != 3 or x.shape[-1] != 4 or x.shape[1] < 1:
        raise ValidationError("states", x.shape, "must have shape (R, T+1, 4)")
    require_finite("states", x)
    std = np.asarray(prior_std, dtype=float).reshape(-1)
    if std.shape != (4,) or not np.all(std > 0) or not np.all(np.isfinite(std)):
        raise ValidationError(
            "prior_std", std, "must be 4 positive numbers (Stone Soup inverts P0)"
        )
    measurement = NetworkMeasurement(network=network)
    step = datetime.timedelta(seconds=dynamics.dt)
    ss = to_stonesoup(x)
    prior_cov = np.diag(to_stonesoup(std) ** 2)
    out = np.empty(x.shape[:2])
    for r in range(x.shape[0]):
        path = GroundTruthPath(
            [
                GroundTruthState(StateVector(ss[r, k]), timestamp=EPOCH + k * step)
                for k in range(x.shape[1])
            ]
        )
        generator = PCRBMetric(
            prior=GaussianState(StateVector(ss[r, 0]), prior_cov, timestamp=EPOCH),
            transition_model=transition_model(dynamics),
            measurement_model=measurement,
            # One "sensor": the model measures every node itself (it has no translation offset).
            sensor_locations=StateVectors(np.zeros((2, 1))),
            position_mapping=POSITION_MAPPING,
            truths_key="truths",
        )
        manager = MultiManager([generator])
        manager.add_data({"truths": [path]})
        (metric,) = generator.compute_metric(manager)
        out[r] = np.asarray(metric.value["position_RMSE"], dtype=float)
    return out
