"""The Gymnasium environment ``locsec/Secrecy-v0``: one agent evading a localisation network.

The environment is :func:`locsec.sim.rollout.rollout` taken apart one step at a time. It holds no
dynamics, measurement model or filter of its own: each :meth:`SecrecyEnv.step` is the rollout's
transition, :meth:`locsec.sim.step.ClosedLoop.advance`, with the action as the decision:

1. the agent's own estimate ``x_hat_t = x_t + e_t`` and the nominal input
   ``pi_t = plant.policy(t, x_hat_t)`` (both in the observation of step ``t``);
2. the action is the secrecy change ``delta_t`` of eq. (4), kept to the mission and made safe
   (below); ``u_t = pi_t + delta_t``;
3. ``x_{t+1} = plant.dynamics.step(x_t, u_t, w_t)`` (eq. (2)), and the nominal twin's step;
4. ranges ``r_{t+1} = plant.network.sample(p_{t+1})`` (eq. (1)); the adversary's particle filter
   (``scenario.build_adversary``: the bootstrap or the Rao-Blackwellised filter, by the
   scenario's ``adversary.filter``) ``adversary.step(belief, adversary.filter_input(u_t, pi_t),
   r_{t+1})``;
5. the agent's emulation of that filter (footnote 3, ``emulation="independent"``): its own copy of
   the filter, its own particles, on ranges it simulates from its own estimate of ``p_{t+1}``
   with its own noise (``emulation="oracle"``: the adversary's own filter state);
6. ``det J(p_{t+1})`` by ``plant.network.det_fim`` at the true position, and the posterior
   Cramer-Rao bound of the adversary along the true path (:mod:`locsec.core.information`).

An episode of ``T`` steps (the scenario's ``steps``) seeded with ``reset(seed=s)`` and driven by
actions ``delta_0 .. delta_{T-1}`` is bit for bit the run of ``rollout(plant, C, adversary, start,
runs=1, seed=s)`` for a controller ``C`` that returns the same deltas: the same random streams
(:mod:`locsec.core.streams`, spawned from ``SeedSequence(s)``) are drawn in the same order.

Spaces
------
action : ``Box(-b, b, (2,), float64)``
    The change ``delta_t`` (m/s^2). ``b`` is the scenario's box bound ``D``
    (``controller.d_max``) when it is finite; when it is infinite (the letter's ``D = inf``)
    ``b = action_bound``, default :data:`DEFAULT_ACTION_BOUND` = 2 m/s^2 (the letter's largest
    nominal input component is 1.8; its Taylor controller's changes at ``alpha = 4.5`` have a
    99th percentile of about 1.5 per component, so about 1 % of its steps are clipped).
    Actions outside the box are clipped to it (the reward charges the clipped change); a
    non-finite action raises :class:`~locsec.errors.ValidationError`. Wrap with
    ``gymnasium.wrappers.RescaleAction`` for a ``[-1, 1]`` box.
observation : ``Dict``
    ``own`` (4,): the agent's own state estimate ``x_hat_t`` (the truth plus the scenario's
    ``self_localization_std`` error); ``adversary`` (4,): the emulated adversary estimate
    ``(p~_t, v~_t)``; ``covariance`` (4, 4): the emulated filter's weighted particle covariance;
    ``nominal`` (2,): ``pi_t``; ``t``: ``Discrete(T + 1)``, the step. Float entries are unbounded
    ``float64`` boxes (positions are not bounded by the problem). For a flat vector use
    ``gymnasium.wrappers.FlattenObservation`` (``t`` becomes one-hot: 37 entries for the
    letter). Controllers acting as policies (:mod:`locsec.envs.baselines`) also read the
    environment's ``emulated_belief`` (the agent's own emulated filter state) and
    ``controller_rng`` (the rollout's controller stream).

Reward
------
``reward="det_j"`` (the letter's objective, P1 (5) summed over the mission):
``r_t = -(||delta_t||^2 + alpha det J(p_{t+1}))``; ``delta_t`` first moves ``p_{t+2}``, so the
return ``-(sum_t ||delta_t||^2 + alpha sum_{t=1}^{T} det J(p_t))`` is what the agent controls.
``reward="posterior"``: ``r_t = -(||delta_t||^2 - alpha (b_{t+1} - b_t))`` with ``b_t`` the
adversary's position PCRB ``sqrt(tr [J_t^{-1}]_pp)`` (m) along the true path
(:func:`locsec.core.information.position_pcrb`; the return telescopes to
``-(sum ||delta||^2 - alpha (b_T - b_0))``). ``alpha`` defaults to the scenario's
``controller.alpha``.

The episode ends (``terminated=True``) after the ``T``-th step: the mission length is part of
the problem (the step is in the observation), not a time limit. ``info`` carries ``det_j``
(``det J(p_{t+1})``, at reset ``det J(p_0)``), ``adversary_error`` (the adversary's real position
error ``||p^_t - p_t||``, m), ``state`` (the true state), ``estimate`` (the adversary's real
estimate), ``pcrb`` (the position PCRB ``b_t``, when it is computed: ``pcrb=True``, the default
for ``reward="posterior"``) and, after a step, ``nominal`` (``pi_t``, the input the change was
added to) and ``delta`` (the change applied).

Safety and mission
------------------
With ``[safety]`` (:mod:`locsec.models.safety`) or a mission (``[mission] arrive_within``,
:mod:`locsec.models.mission`) the action is a controller's proposed change: it goes through the
rollout's mission and safety filters (:func:`locsec.sim.step.applied_change`: the projections
from the agent's own state estimate, with the scenario's ``controller.d_max`` as the box; the
action is not taken for a plan of the arrival, so the mission is projected at every step), so
the episode is still the rollout's; ``info["delta"]`` is the change applied,
``info["infeasible"]`` flags a step whose safety constraints could not all hold,
``info["unsafe_state"]`` one taken in a true state outside the filter's invariant set
(:attr:`locsec.sim.results.Rollout.unsafe_state`), ``info["looked_ahead"]`` one whose
one-step answer the filter's look-ahead replaced
(:attr:`locsec.sim.results.Rollout.looked_ahead`), and the reward counts the applied change.
With a mission, ``info`` also carries ``deviation`` (the episode's
largest distance so far from its nominal twin, ``max_{s <= t} ||p_s - p^n_s||``, m: the twin
is the nominal policy's run on the same disturbance, as :attr:`locsec.sim.results.Rollout.twin`
and :func:`locsec.sim.metrics.deviation_per_run`) and ``arrived`` (True at the final step when
``||p_T - goal|| <= arrive_within``, as :func:`locsec.sim.metrics.arrived`; False before it).

Seeding
-------
``reset(seed=s)`` gives episode ``s`` (the rollout's seed ``s``); ``reset()`` without a seed draws
the next episode's seed from the environment's ``np_random`` (itself seeded by the last
``reset(seed=...)``), so a seeded reset followed by unseeded ones is one reproducible sequence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from locsec.adversary import FilterState, ParticleFilter, RaoBlackwellisedFilter
from locsec.checks import as_array
from locsec.config.messages import by_source
from locsec.config.scenario import Scenario, load_scenario
from locsec.control.base import Decision
from locsec.core.information import covariance_recursion, likelihood_information, position_rmse
from locsec.core.streams import RunStreams, block_sizes
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.plant import Plant
from locsec.sim.rollout import EMULATIONS
from locsec.sim.step import ClosedLoop

__all__ = [
    "DEFAULT_ACTION_BOUND",
    "REWARDS",
    "EnvSetup",
    "Reward",
    "SecrecyEnv",
    "make_setup",
    "observation_space",
]

FloatArray = NDArray[np.float64]
Reward = Literal["det_j", "posterior"]
REWARDS: tuple[str, ...] = ("det_j", "posterior")

#: Bound of each action component (m/s^2) when the scenario's box bound ``D`` is infinite.
DEFAULT_ACTION_BOUND = 2.0
#: Children of each block's SeedSequence: the rollout's 8 (disturbance, measurement, filter,
#: controller, self-localisation, emulated ranges, emulated filter, prior centre), then the
#: environment's own (the agent's error at the last step when there is no emulation stream).
_CHILDREN = 10
#: Largest seed of an episode drawn from ``np_random`` (SeedSequence takes any non-negative int).
SEED_HIGH = 2**63 - 1


@dataclass(frozen=True)
class EnvSetup:
    """Everything an environment is built from, checked once (see :func:`make_setup`).

    Attributes
    ----------
    scenario : Scenario
        The scenario with the constructor's overrides applied.
    plant : Plant
        ``scenario.build_plant()``: network, dynamics (2), nominal policy, ``T``.
    adversary : ParticleFilter or RaoBlackwellisedFilter
        ``scenario.build_adversary(plant)``; the agent's emulation has the same settings.
    start : ndarray, shape (4,)
    alpha : float
        Weight of the secrecy term of the reward.
    reward : {"det_j", "posterior"}
    action_bound : float
        Half-width of the action box.
    emulation : {"independent", "oracle"}
    self_localization_std : float
    pcrb : bool
        Whether each step runs the posterior recursion along the true path (``info["pcrb"]``).
    """

    scenario: Scenario
    plant: Plant
    adversary: ParticleFilter | RaoBlackwellisedFilter
    start: FloatArray
    alpha: float
    reward: Reward
    action_bound: float
    emulation: str
    self_localization_std: float
    pcrb: bool = False

    @property
    def steps(self) -> int:
        """Steps ``T`` of an episode."""
        return self.plant.steps


def make_setup(
    scenario: str | Path | Scenario = "letter",
    *,
    reward: Reward = "det_j",
    alpha: float | None = None,
    n_particles: int | None = None,
    action_bound: float | None = None,
    emulation: str | None = None,
    self_localization_std: float | None = None,
    pcrb: bool | None = None,
) -> EnvSetup:
    """Build and check an environment's pieces from a scenario.

    Parameters
    ----------
    scenario : str, path or Scenario
        ``"letter"`` (the built-in case study of Section IV), a scenario file, or a scenario.
    reward : {"det_j", "posterior"}
        The letter's objective or the posterior-bound alternative (module docstring).
    alpha : float, optional
        Secrecy weight (default: the scenario's ``controller.alpha``).
    n_particles : int, optional
        Particles of the adversary's filter and of its emulation (default: the scenario's
        ``adversary.particles``).
    action_bound : float, optional
        Half-width of the action box when the scenario's ``controller.d_max`` is infinite
        (default :data:`DEFAULT_ACTION_BOUND`); given with a finite ``d_max``, the smaller of
        the two.
    emulation : {"independent", "oracle"}, optional
        Default: the scenario's ``adversary.emulation``.
    self_localization_std : float, optional
        Default: the scenario's ``monte_carlo.self_localization_std``.
    pcrb : bool, optional
        Run the adversary's posterior recursion along the true path at each step and report
        the bound in ``info["pcrb"]`` (default: only for ``reward="posterior"``, which needs
        it; it costs about a quarter of a 256-episode vector step at small particle counts).

    Raises
    ------
    ValidationError
        Naming the argument (or the scenario field) and its value.
    """
    if isinstance(scenario, Scenario):
        base = scenario
    elif isinstance(scenario, str | Path):
        base = load_scenario(scenario)
    else:
        raise ValidationError(
            "scenario", type(scenario).__name__, "must be 'letter', a scenario file or a Scenario"
        )
    if reward not in REWARDS:
        raise ValidationError("reward", reward, "must be 'det_j' or 'posterior'")
    if pcrb is not None and not isinstance(pcrb, bool):
        raise ValidationError("pcrb", pcrb, "must be true or false")
    if pcrb is False and reward == "posterior":
        raise ValidationError("pcrb", pcrb, "must be true for reward='posterior'")
    if emulation is not None and emulation not in EMULATIONS:
        raise ValidationError("emulation", emulation, "must be 'independent' or 'oracle'")
    arguments = {
        "controller.alpha": ("alpha", alpha),
        "adversary.particles": ("n_particles", n_particles),
        "adversary.emulation": ("emulation", emulation),
        "monte_carlo.self_localization_std": ("self_localization_std", self_localization_std),
    }
    updates = {path: value for path, (_, value) in arguments.items() if value is not None}
    # The scenario's own validation (strict types, bounds) checks the overrides once; their
    # problems are named by the argument, the scenario's own by its field.
    try:
        chosen = base.with_updates(updates) if updates else base
    except ValidationError as exc:
        named = {path: arguments[path][0] for path in updates}
        raise by_source(exc, None, named) from None
    d_max = chosen.controller.d_max
    if action_bound is not None:
        bad = isinstance(action_bound, bool) or not isinstance(
            action_bound, int | float | np.integer | np.floating
        )
        if bad or not (0.0 < float(action_bound) < math.inf):
            raise ValidationError("action_bound", action_bound, "must be a finite number > 0")
        bound = min(float(action_bound), d_max)
    else:
        bound = d_max if math.isfinite(d_max) else DEFAULT_ACTION_BOUND
    if bound <= 0.0:
        raise ValidationError(
            "controller.d_max", d_max, "must be > 0 for an action box (0 leaves no action)"
        )
    plant = chosen.build_plant()
    wants_bound = reward == "posterior" if pcrb is None else bool(pcrb)
    if wants_bound and chosen.dynamics.kind != "double_integrator":
        raise ValidationError(
            "reward" if reward == "posterior" else "pcrb",
            reward if reward == "posterior" else pcrb,
            "the environment's posterior recursion is for the double integrator (eq. (2)); "
            f"this scenario's robot is a {chosen.dynamics.kind}",
        )
    return EnvSetup(
        scenario=chosen,
        plant=plant,
        adversary=chosen.build_adversary(plant),
        start=chosen.build_start(),
        alpha=float(chosen.controller.alpha),
        reward=reward,
        action_bound=float(bound),
        emulation=chosen.adversary.emulation,
        self_localization_std=float(chosen.monte_carlo.self_localization_std),
        pcrb=reward == "posterior" if pcrb is None else pcrb,
    )


def observation_space(setup: EnvSetup) -> spaces.Dict:
    """The observation space of one episode (module docstring)."""

    def box(*shape: int) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, shape, np.float64)

    return spaces.Dict(
        {
            "own": box(4),
            "adversary": box(4),
            "covariance": box(4, 4),
            "nominal": box(2),
            "t": spaces.Discrete(setup.steps + 1),
        }
    )


def action_space(setup: EnvSetup) -> spaces.Box:
    """``Box(-b, b, (2,))`` with ``b = setup.action_bound``."""
    b = setup.action_bound
    return spaces.Box(-b, b, (2,), np.float64)


def check_memory(setup: EnvSetup, episodes: int) -> None:
    """Refuse (before anything is drawn) a batch whose filters would not fit in memory.

    Every episode of a batch holds its filter (and the emulation's) at once, so the estimate is
    :func:`locsec.studies.estimate.estimate_rollouts` with every chunk alive; the limit is
    :func:`locsec.memory.memory_limit` (``locsec.memory.set_memory_limit`` raises it).
    """
    from locsec import memory
    from locsec.studies import estimate

    filters = 2 if setup.emulation == "independent" else 1
    estimated = estimate.estimate_rollouts(
        filters,
        episodes,
        setup.steps,
        setup.adversary.n_particles * filters,
        setup.plant.network.n_nodes,
        workers=episodes,
        what=f"num_envs = {episodes} episode(s) of n_particles = {setup.adversary.n_particles}",
    )
    memory.check_memory(estimated, option="locsec.memory.set_memory_limit(gib)")


def check_reset_options(options: object, allowed: tuple[str, ...] = ()) -> dict[str, Any]:
    """``reset(options=...)``: None or a dict of the keys this environment reads (none are
    ignored silently)."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValidationError("options", options, "must be a dict or None")
    unknown = [k for k in options if k not in allowed]
    if unknown:
        known = f"only {list(allowed)} are read" if allowed else "this environment reads none"
        raise ValidationError.collect(
            [ValidationError(f"options.{k}", options[k], f"unknown ({known})") for k in unknown]
        )
    return options


def check_seed(seed: object) -> int:
    """A non-negative integer seed (no booleans) as an int."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValidationError("seed", seed, "must be a non-negative integer or None")
    return int(seed)


def check_actions(actions: object, runs: int, bound: float, name: str) -> FloatArray:
    """Actions as finite floats of shape ``(runs, 2)``, clipped to the box."""
    arr = as_array(name, actions)
    want = (2,) if name == "action" else (runs, 2)
    if arr.shape != want:
        raise ValidationError(name, arr, f"must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValidationError(name, arr, "must be finite")
    return np.clip(arr.reshape(runs, 2), -bound, bound)


class Episodes:
    """``R`` episodes stepped together: :class:`locsec.sim.step.ClosedLoop`, one step per call.

    The state of ``R`` runs of :func:`locsec.sim.rollout.rollout` with seed ``seed`` between two
    decisions (the rollout's own transition, on its random streams); the action is the
    decision. Adds what the environment reports: the reward, ``det J`` and the posterior bound
    at each step, and the mission's deviation and arrival.

    Parameters
    ----------
    setup : EnvSetup
    sizes : list of int
        Runs of each random-stream block (:func:`locsec.core.streams.block_sizes`).
    seeds : list of numpy.random.SeedSequence
        The blocks' seeds: ``SeedSequence(seed).spawn(n_blocks)[k]`` for block ``k`` of the
        rollout with seed ``seed`` (see :meth:`from_seed`).
    """

    @classmethod
    def from_seed(cls, setup: EnvSetup, runs: int, seed: int) -> Episodes:
        """The ``runs`` episodes of the rollout with seed ``seed``, as one batch."""
        sizes = block_sizes(runs)
        return cls(setup, sizes, np.random.SeedSequence(int(seed)).spawn(len(sizes)))

    def __init__(
        self, setup: EnvSetup, sizes: list[int], seeds: list[np.random.SeedSequence]
    ) -> None:
        self.setup = setup
        plant, adversary = setup.plant, setup.adversary
        self.sizes = list(sizes)
        self.runs = runs = sum(self.sizes)
        independent = setup.emulation == "independent"
        # The observation carries the emulation's covariance (the adversary's, for the oracle).
        self.loop = ClosedLoop(
            plant,
            adversary,
            setup.start,
            self.sizes,
            seeds,
            setup.self_localization_std,
            independent,
            covariance=not independent,
            emulated_covariance=True,
        )
        #: The controller's stream of the rollout (for baseline policies; the env draws none).
        self.controller_rng = self.loop.controller_rng
        self.d_max = setup.scenario.controller.d_max
        # Covariance form of the posterior recursion (singular-prior safe), P_0 = diag(std^2).
        prior_var = np.asarray(adversary.prior_std, dtype=float) ** 2
        self.bound_cov = np.broadcast_to(np.diag(prior_var), (runs, 4, 4)).copy()
        self.pcrb = position_rmse(self.bound_cov) if setup.pcrb else None
        self.det_j = self.loop.truth.det_fim(self.loop.state[:, :2])
        self.deviation = np.zeros(runs)  # the twin starts where the agent does
        self.loop.head()

    @property
    def emu_belief(self) -> Any:
        """The agent's emulated filter state."""
        return self.loop.emu_belief

    @property
    def done(self) -> bool:
        """Whether the ``T`` steps have been taken."""
        return self.loop.done

    # -- one step -------------------------------------------------------------------------
    def step(self, delta: FloatArray) -> tuple[FloatArray, dict[str, FloatArray]]:
        """Apply ``u_t = pi_t + delta_t`` (``delta`` ``(R, 2)``, already checked and clipped).

        Returns
        -------
        reward : ndarray, shape (R,)
        info : dict of arrays with leading axis R
        """
        setup, loop = self.setup, self.loop
        # The action is the decision: kept to the mission and made safe as the rollout does.
        step = loop.advance(Decision(delta), self.d_max)
        delta = step.delta
        x_next = loop.state
        self.det_j = loop.truth.det_fim(x_next[:, :2])
        gap = np.linalg.norm(x_next[:, :2] - loop.twin[:, :2], axis=-1)
        self.deviation = np.maximum(self.deviation, gap)
        previous_pcrb = self.pcrb
        if setup.pcrb:  # one step of the posterior recursion along the true path (Tichavsky
            # et al., 1998), the rollout's
            dyn = setup.plant.dynamics
            assert isinstance(dyn, DoubleIntegrator)  # make_setup refuses the bound for a robot
            meas = likelihood_information(x_next[:, None, :2], loop.truth)
            self.bound_cov = covariance_recursion(meas, dyn.a, dyn.q, self.bound_cov)[:, 1]
            self.pcrb = position_rmse(self.bound_cov)
        effort = np.einsum("ri,ri->r", delta, delta)
        if setup.reward == "det_j":  # P1 (5): ||delta||^2 + alpha det J(p_{t+1})
            reward = -(effort + setup.alpha * self.det_j)
        else:  # a larger bound is less adversary information
            # (reward "posterior" runs the recursion: make_setup refuses it with pcrb=False)
            assert self.pcrb is not None and previous_pcrb is not None
            reward = -(effort - setup.alpha * (self.pcrb - previous_pcrb))
        loop.head()
        info = self.info()
        info["nominal"] = step.nominal
        info["delta"] = delta
        if step.infeasible is not None:
            info["infeasible"] = step.infeasible
        if step.unsafe_state is not None:
            info["unsafe_state"] = step.unsafe_state
        if step.looked_ahead is not None:
            info["looked_ahead"] = step.looked_ahead
        return reward, info

    # -- what the agent sees, what the evaluator sees ----------------------------------------
    def observation(self) -> dict[str, Any]:
        """Batched observation arrays (leading axis R; ``t`` an int64 array)."""
        loop = self.loop
        return {
            "own": loop.own.copy(),
            "adversary": loop.emulated.copy(),
            "covariance": loop.emulated_covariance.copy(),
            "nominal": loop.nominal.copy(),
            "t": np.full(self.runs, loop.t, dtype=np.int64),
        }

    def info(self) -> dict[str, NDArray[Any]]:
        """Batched evaluation quantities (see the module docstring)."""
        loop = self.loop
        estimate = loop.estimate.copy()
        error = np.linalg.norm(estimate[:, :2] - loop.state[:, :2], axis=-1)
        info: dict[str, NDArray[Any]] = {
            "det_j": self.det_j.copy(),
            "adversary_error": error,
            "state": loop.state.copy(),
            "estimate": estimate,
        }
        if self.pcrb is not None:
            info["pcrb"] = self.pcrb.copy()
        mission = loop.mission
        if mission is not None:
            info["deviation"] = self.deviation.copy()
            offset = np.linalg.norm(loop.state[:, :2] - np.asarray(mission.goal), axis=-1)
            info["arrived"] = (offset <= mission.arrive_within) & loop.done
        return info


class SecrecyEnv(gymnasium.Env[dict[str, Any], FloatArray]):
    """One agent, one adversarial network: ``gymnasium.make("locsec/Secrecy-v0")``.

    See the module docstring for the spaces, the reward, the episode and the seeding.

    Parameters
    ----------
    scenario : str, path or Scenario
        ``"letter"`` or a scenario file (e.g. ``scenarios/waypoints.toml``).
    reward, alpha, n_particles, action_bound, emulation, self_localization_std, pcrb
        As in :func:`make_setup`.
    render_mode : None
        No rendering.

    Attributes
    ----------
    setup : EnvSetup
    plant : Plant
        The scenario's plant (for controllers acting as policies).
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (as gymnasium.Env declares it)

    def __init__(
        self,
        scenario: str | Path | Scenario = "letter",
        *,
        reward: Reward = "det_j",
        alpha: float | None = None,
        n_particles: int | None = None,
        action_bound: float | None = None,
        emulation: str | None = None,
        self_localization_std: float | None = None,
        pcrb: bool | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise ValidationError("render_mode", render_mode, "must be None (no rendering)")
        self.setup = make_setup(
            scenario,
            reward=reward,
            alpha=alpha,
            n_particles=n_particles,
            action_bound=action_bound,
            emulation=emulation,
            self_localization_std=self_localization_std,
            pcrb=pcrb,
        )
        check_memory(self.setup, 1)
        self.plant = self.setup.plant
        self.observation_space = observation_space(self.setup)
        # (gymnasium types a Box as Box[floating | integer] whatever its dtype: float64 here)
        self.action_space = action_space(self.setup)  # type: ignore[assignment]
        self.render_mode = None
        self._episodes: Episodes | None = None

    # -- the agent-side state a controller may use ----------------------------------------------
    @property
    def emulated_belief(self) -> FilterState:
        """The agent's emulated filter state (particles ``(1, N, 4)``), for belief controllers."""
        return self._require_episode().emu_belief

    @property
    def controller_rng(self) -> RunStreams:
        """The rollout's controller stream of this episode (for randomised baselines)."""
        return self._require_episode().controller_rng

    def _require_episode(self) -> Episodes:
        if self._episodes is None:
            raise gymnasium.error.ResetNeeded("call reset() before using the environment")
        return self._episodes

    # -- the Gymnasium API -----------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        if seed is not None:
            seed = check_seed(seed)
        check_reset_options(options)
        super().reset(seed=seed)
        episode_seed = seed if seed is not None else int(self.np_random.integers(SEED_HIGH))
        self._episodes = Episodes.from_seed(self.setup, 1, episode_seed)
        return self._observation(), _single(self._episodes.info())

    def step(self, action: FloatArray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        episodes = self._require_episode()
        if episodes.done:
            raise gymnasium.error.ResetNeeded("the episode is over: call reset()")
        delta = check_actions(action, 1, self.setup.action_bound, "action")
        reward, info = episodes.step(delta)
        return self._observation(), float(reward[0]), episodes.done, False, _single(info)

    def _observation(self) -> dict[str, Any]:
        obs = self._require_episode().observation()
        return {
            "own": obs["own"][0],
            "adversary": obs["adversary"][0],
            "covariance": obs["covariance"][0],
            "nominal": obs["nominal"][0],
            "t": int(obs["t"][0]),
        }


def _single(info: dict[str, FloatArray]) -> dict[str, Any]:
    """Run 0 of batched info arrays: bools for flags, floats for scalars, arrays otherwise."""

    def one(v: NDArray[Any]) -> Any:
        if v.ndim > 1:
            return v[0].copy()
        return bool(v[0]) if v.dtype == np.bool_ else float(v[0])

    return {k: one(v) for k, v in info.items()}
