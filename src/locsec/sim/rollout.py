"""Closed-loop Monte Carlo rollout: agent, adversary filter and controller, all runs at once.

Timing (Section III): at step ``t`` the agent forms its own estimate ``x_hat_t`` and the
certainty-equivalent state (the emulated adversary estimate ``x~_t`` or ``x_hat_t``), takes the
nominal input ``pi_t = pi(t, x_hat_t)`` and the change ``delta_t`` from the controller, and applies
``u_t = pi_t + delta_t`` (with ``Plant.safety``, after the safety filter: the exact projection
of the controller's answer onto the step's safe set, built from the agent's own estimate). The
state moves by eq. (2); the adversary predicts, measures
``r_{t+1}`` by eq. (1) and updates its particle filter. ``det J`` is recorded at the true position
for ``t = 0 .. T``. The step itself is :class:`locsec.sim.step.ClosedLoop` (the Gymnasium
environments take the same one); this module drives it with the controller and records it.

The agent's emulation of the adversary (footnote 3: it "replicates these estimators") is, by
default, ``emulation="independent"``: the agent runs its own copy of the adversary's filter, with
its own particles, on ranges it simulates from its own state estimate with its own noise; it does
not see the adversary's noise realisations. ``emulation="oracle"`` uses the adversary's own filter
state instead (an oracle the letter does not assume; locsec 0.1's only mode).

Randomness (:mod:`locsec.core.streams`): runs are split into fixed blocks of 10; each block draws
from its own generators spawned from ``SeedSequence(seed)``: disturbances, measurement noise, the
filter (one child per step), the controller, the agent's self-localisation error, and the
emulation's simulated range noise and filter. Every
controller sees the same disturbance and measurement-noise draws for the same seed (common random
numbers), whatever the particle count; the same seed gives bit-identical results, however the runs
are chunked for memory or spread over threads.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import replace
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.adversary import AdversaryFilter, RaoBlackwellisedFilter, motion_noise, rts_smooth
from locsec.checks import as_nonneg_scalar, require_integer, require_within
from locsec.control.base import Controller
from locsec.control.registry import controller_options
from locsec.core.information import rollout_pcrb
from locsec.core.linalg import psd_root
from locsec.core.streams import RUN_BLOCK, RunStreams, block_sizes
from locsec.errors import ValidationError, require_finite
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.mission import nominal_path, plans_arrival
from locsec.models.plant import Plant
from locsec.models.vehicles import Unicycle, from_cartesian, linearised_pcrb
from locsec.sim.results import Rollout, component_names, made_with
from locsec.sim.step import (
    ClosedLoop,
    active_mission,
    prior_centres,
    step_and_moments,
    with_true_nodes,
)
from locsec.sim.step import moments as filter_moments

__all__ = [
    "EMULATIONS",
    "Emulation",
    "adversary_label",
    "default_chunk_runs",
    "default_workers",
    "filter_beliefs",
    "nominal_path",
    "observe",
    "rollout",
]

FloatArray = NDArray[np.float64]
Emulation = Literal["independent", "oracle"]
EMULATIONS: tuple[str, ...] = ("independent", "oracle")

#: Particles x runs per chunk by default: bounds the filter's memory (16 MiB a state array).
PARTICLE_BUDGET = 2**19
#: At most this many runs per chunk, so that a 100-run study has chunks for two cores.
MAX_CHUNK_RUNS = 50


def default_chunk_runs(runs: int, n_particles: int) -> int:
    """Runs simulated together: whole random-stream blocks within ``PARTICLE_BUDGET`` particles.

    Chunking only groups blocks of runs, so it never changes the results.
    """
    fit = min(MAX_CHUNK_RUNS, PARTICLE_BUDGET // max(1, n_particles))
    return max(RUN_BLOCK, fit // RUN_BLOCK * RUN_BLOCK)


def default_workers(n_chunks: int) -> int:
    """Threads for the chunks: the machine's cores (NumPy releases the GIL in its kernels)."""
    return max(1, min(n_chunks, os.cpu_count() or 1))


def rollout(
    plant: Plant,
    controller: Controller,
    adversary: AdversaryFilter,
    start: ArrayLike,
    runs: int = 100,
    seed: int = 0,
    self_localization_std: float = 0.0,
    chunk_runs: int | None = None,
    progress: Callable[[int], None] | None = None,
    workers: int | None = None,
    emulation: Emulation = "independent",
) -> Rollout:
    """Run ``runs`` closed-loop Monte Carlo runs of one controller.

    Parameters
    ----------
    plant : Plant
        Network, dynamics, nominal policy and number of steps ``T``.
    controller : Controller
    adversary : ParticleFilter or RaoBlackwellisedFilter (an AdversaryFilter)
        The adversary's filter; the agent's emulation of it has the same settings (footnote 3).
    start : array_like, shape (4,)
        Initial state ``x_0`` (the letter: at rest at the origin).
    runs : int
        Monte Carlo runs ``R``.
    seed : int
        Root of every random stream (see the module docstring).
    self_localization_std : float
        Standard deviation of the agent's own state-estimate error (0: it knows its state).
    chunk_runs : int, optional
        Runs simulated together (default :func:`default_chunk_runs`; rounded to whole blocks of
        10). Results do not depend on it.
    progress : callable, optional
        Called with a number of runs' worth of work done: after each decision of a chunk, its
        share of the chunk's runs (whole numbers that add up to the runs), so that a bar moves
        with every decision, not only when a chunk of slow decisions ends. With several
        ``workers`` it is called from their threads, one call at a time (a lock).
    workers : int, optional
        Threads that run the chunks (default: the machine's cores). Results do not depend on it.
    emulation : {"independent", "oracle"}
        How the agent emulates the adversary's filter (see the module docstring).

    Returns
    -------
    Rollout
    """
    _require_parts(plant=plant, adversary=adversary, controller=controller)
    require_integer("runs", runs, 1)
    require_within("runs", runs, "runs")
    require_integer("seed", seed, 0)
    require_within("seed", seed, "seed")
    # 0 never means "the default": None does.
    require_integer("chunk_runs", chunk_runs, 1, optional=True)
    require_integer("workers", workers, 1, optional=True)
    if workers is not None:
        require_within("workers", workers, "workers")
    if progress is not None and not callable(progress):
        raise ValidationError("progress", progress, "must be a callable (or None)")
    self_localization_std = as_nonneg_scalar("self_localization_std", self_localization_std)
    require_within("self_localization_std", self_localization_std, "std")
    start = np.asarray(start, dtype=float).reshape(-1)
    if start.shape != (4,):
        raise ValidationError("start", start, "must have 4 entries (px, py, vx, vy)")
    require_finite("start", start)
    if emulation not in EMULATIONS:
        raise ValidationError("emulation", emulation, "must be 'independent' or 'oracle'")
    sizes = block_sizes(runs)
    seeds = np.random.SeedSequence(int(seed)).spawn(len(sizes))
    plan_plant = planning_plant(plant, controller)
    per_chunk = max(1, (chunk_runs or default_chunk_runs(runs, adversary.n_particles)) // RUN_BLOCK)
    chunks = [range(k, min(k + per_chunk, len(sizes))) for k in range(0, len(sizes), per_chunk)]
    workers = workers or default_workers(len(chunks))

    said_lock = threading.Lock()  # the chunks' threads report to one callback

    def say(done: int) -> None:
        if progress is not None:
            with said_lock:
                progress(done)

    def one(chunk: range) -> dict[str, FloatArray]:
        n = sum(sizes[b] for b in chunk)
        said = [0]

        def tick(t: int) -> None:  # after decision t of plant.steps: its share of n runs
            done = n * (t + 1) // plant.steps
            if done > said[0]:
                say(done - said[0])
                said[0] = done

        part = _rollout_chunk(
            plant,
            controller,
            adversary,
            start,
            [sizes[b] for b in chunk],
            [seeds[b] for b in chunk],
            self_localization_std,
            emulation,
            plan_plant,
            tick,
        )
        if said[0] < n:  # no decision at all (steps = 0)
            say(n - said[0])
        return part

    parts: list[dict[str, FloatArray]] = [{} for _ in chunks]
    if workers == 1:
        for k, chunk in enumerate(chunks):
            parts[k] = one(chunk)
    else:
        pool = ThreadPoolExecutor(max_workers=workers)
        try:
            futures = {pool.submit(one, chunk): k for k, chunk in enumerate(chunks)}
            for future in as_completed(futures):
                k = futures[future]
                parts[k] = future.result()
        except BaseException:
            # Ctrl-C (or an error): drop the queued chunks and do not wait for the running ones.
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()
    fields: dict[str, Any] = {  # (keyword arguments of Rollout)
        name: np.concatenate([p[name] for p in parts])
        for name in parts[0]
        if name != "decision_seconds"
    }
    if "true_nodes" in fields:
        fields["true_nodes"] = np.ascontiguousarray(fields["true_nodes"])
    fields["smoothed"] = _smooth(adversary, plant, fields)
    mission = active_mission(plant)
    return Rollout(
        decision_seconds=np.stack([p["decision_seconds"] for p in parts]),
        controller=controller.name,
        alpha=float(controller.settings.alpha),
        emulation=emulation,
        adversary=adversary_label(adversary),
        goal=np.array(mission.goal) if mission else nominal_path(plant, start)[-1, :2],
        arrive_within=mission.arrive_within if mission else np.inf,
        controller_options=controller_options(controller),
        **made_with(plant, adversary, runs, seed, self_localization_std),
        **fields,
    )


def adversary_label(adversary: Any) -> str:
    """``"applied"``, ``"nominal"`` or ``"none"`` (the input knowledge), ``+rbpf`` for the
    Rao-Blackwellised filter."""
    label = str(adversary.input_knowledge)
    return label + "+rbpf" if isinstance(adversary, RaoBlackwellisedFilter) else label


def _smooth(adversary: Any, plant: Plant, fields: dict[str, FloatArray]) -> FloatArray | None:
    """RTS-smoothed means of the adversary's track (see :attr:`Rollout.smoothed`), smoothed with
    the adversary's own motion model; None for a nonlinear one (the smoother is linear)."""
    if not isinstance(adversary.dynamics, DoubleIntegrator):
        return None
    inputs = adversary.filter_input(fields["nominal"] + fields["deltas"], fields["nominal"])
    q = motion_noise(adversary.dynamics, adversary.input_knowledge, adversary.unknown_input_std)
    # A particle covariance is PSD up to rounding of the squared coordinates (far from the origin
    # with a collapsed cloud its smallest eigenvalue can be -1e-4): clip to the PSD cone.
    root = psd_root(fields["covariances"])
    cov = root @ np.swapaxes(root, -1, -2)
    return rts_smooth(fields["estimates"], cov, inputs, adversary.dynamics, q).means


def observe(
    result: Rollout, plant: Plant, adversary: Any, seed: int, smooth: bool = True
) -> Rollout:
    """The same runs as seen by another adversary: ``result`` with its ``estimates``,
    ``covariances``, ``smoothed`` and ``adversary`` replaced.

    The new adversary filters the recorded measurements ``result.ranges`` of the recorded
    true paths with the inputs its knowledge gives it, drawing its particles from the same
    random streams as the rollout's own adversary (common random numbers; the same filter and
    seed give back ``result``'s estimates bit for bit). The agent's trajectory is not changed:
    it planned against the rollout's adversary, and this one only watches.

    Parameters
    ----------
    result : Rollout
        A rollout made by :func:`rollout` (it records ``ranges``).
    plant : Plant
        The plant of that rollout.
    adversary : ParticleFilter or RaoBlackwellisedFilter
    seed : int
        The rollout's seed.
    smooth : bool
        Also compute the smoothed track.
    """
    if not isinstance(result, Rollout):
        raise ValidationError("result", type(result).__name__, "must be a Rollout (of rollout())")
    _require_parts(plant=plant, adversary=adversary)
    require_integer("seed", seed, 0)
    require_within("seed", seed, "seed")
    if not isinstance(smooth, bool | np.bool_):
        raise ValidationError("smooth", smooth, "must be True or False")
    _require_same_world(result, plant, adversary)
    runs, steps = result.runs, result.steps
    estimates = np.empty((runs, steps + 1, 4))
    covariances = np.empty((runs, steps + 1, 4, 4))
    for t, (_, mean, cov) in enumerate(_beliefs(result, adversary, seed, moments=True)):
        estimates[:, t], covariances[:, t] = mean, cov
    fields = {
        "nominal": result.nominal,
        "deltas": result.deltas,
        "estimates": estimates,
        "covariances": covariances,
    }
    smoothed = _smooth(adversary, plant, fields) if smooth else None
    return replace(
        result,
        estimates=estimates,
        covariances=covariances,
        smoothed=smoothed,
        adversary=adversary_label(adversary),
        filter_names=component_names(getattr(adversary, "dynamics", None))[0],
    )


#: What the rollout and observe use of an adversary filter.
ADVERSARY_INTERFACE = ("init", "step", "filter_input", "network", "dynamics", "input_knowledge")


def _require_parts(**parts: Any) -> None:
    """The rollout's objects are locsec's (a name or None is not one): ValidationError naming
    the argument, never an AttributeError deep inside."""
    for name, value in parts.items():
        if name == "plant" and not isinstance(value, Plant):
            raise ValidationError(name, type(value).__name__, "must be a Plant (build_plant())")
        if name == "controller" and not (
            callable(getattr(value, "decide", None)) and hasattr(value, "settings")
        ):
            raise ValidationError(
                name, type(value).__name__, "must be a controller (Scenario.build_controller())"
            )
        # A filter by its interface: locsec's, or a bridge's (locsec.interop.stonesoup).
        if name == "adversary" and not all(hasattr(value, a) for a in ADVERSARY_INTERFACE):
            raise ValidationError(
                name,
                type(value).__name__,
                "must be an adversary filter (Scenario.build_adversary(), or an object with "
                + ", ".join(ADVERSARY_INTERFACE)
                + ")",
            )


def _require_same_world(result: Rollout, plant: Plant, adversary: Any) -> None:
    """``observe``'s plant and filter describe the world ``result`` was recorded in: its
    steps, time step and nodes (a filter of other nodes would weigh the ranges of others)."""
    made = result.provenance
    if plant.steps != result.steps:
        raise ValidationError(
            "plant", plant.steps, f"has other steps than the result's {result.steps}"
        )
    nodes = np.shape(result.ranges)[-1] if result.ranges is not None else made.get("nodes")
    for name, net in (("plant", plant.network), ("adversary", adversary.network)):
        if nodes is not None and net.n_nodes != nodes:
            raise ValidationError(
                name, net.n_nodes, f"has other nodes than the result's ranges ({nodes} nodes)"
            )
    if not np.isclose(adversary.dynamics.dt, plant.dynamics.dt, rtol=0, atol=0):
        raise ValidationError(
            "adversary",
            adversary.dynamics.dt,
            f"has another dt than the plant's {plant.dynamics.dt}",
        )


def filter_beliefs(result: Rollout, adversary: Any, seed: int) -> Iterator[Any]:
    """The adversary's filter belief at each step ``t = 0 .. T`` of ``result``'s runs.

    The filter of :func:`observe`: ``adversary`` filters the recorded measurements
    ``result.ranges`` with the inputs its knowledge gives it, drawing its particles from the
    rollout's own random streams (stream 2 of each block, one child per step; the prior centres
    from stream 7), so that the rollout's adversary and seed give back its beliefs bit for bit.
    Yields the belief after ``init`` (``t = 0``), then after each step's measurement.

    Parameters
    ----------
    result : Rollout
        A rollout made by :func:`rollout` (it records ``ranges``).
    adversary : ParticleFilter or RaoBlackwellisedFilter
    seed : int
        The rollout's seed.

    Yields
    ------
    FilterState or RaoBlackwellisedState
        Particles ``(R, N, 4)`` and log-weights ``(R, N)`` of every run.
    """
    for belief, _, _ in _beliefs(result, adversary, seed, moments=False):
        yield belief


def _beliefs(
    result: Rollout, adversary: Any, seed: int, moments: bool
) -> Iterator[tuple[Any, Any, Any]]:
    """:func:`filter_beliefs`'s beliefs, each with its estimate and covariance if ``moments``
    (a locsec filter's :meth:`~locsec.adversary.ParticleFilter.step_and_moments`: with the
    compiled kernel, in the step's own pass; another adversary's ``estimate`` and
    ``covariance``)."""
    if result.ranges is None:
        raise ValidationError("result.ranges", None, "is not recorded in this rollout")
    runs, steps = result.runs, result.steps
    sizes = block_sizes(runs)
    children = [s.spawn(8) for s in np.random.SeedSequence(int(seed)).spawn(len(sizes))]
    filter_rngs = _step_streams(children, 2, sizes, steps)
    center = prior_centres(adversary, children, sizes, runs)
    measuring = adversary
    if result.true_nodes is not None:  # the adversary filters with its own true nodes
        measuring = with_true_nodes(adversary, result.true_nodes)

    belief = measuring.init(filter_rngs[0], runs, center)
    yield (belief, *(filter_moments(adversary, belief) if moments else (None, None)))
    for t in range(steps):
        filter_input = adversary.filter_input(result.controls[:, t], result.nominal[:, t])
        args = (belief, filter_input, result.ranges[:, t], filter_rngs[t + 1])
        if moments:
            belief, mean, cov = step_and_moments(measuring, *args)
            yield belief, mean, cov
        else:
            belief = measuring.step(*args)
            yield belief, None, None


def planning_plant(plant: Plant, controller: Any, seed: int = 0) -> Plant:
    """The plant a controller decides with: ``plant`` with the network it plans against.

    With uncertain nodes (``plant.node_uncertainty``) and ``controller.settings.nodes`` set to
    ``"expected"`` or ``"worst"``, the network is a :class:`locsec.models.uncertain.NetworkEnsemble`
    of ``node_draws`` node sets drawn from ``seed`` (0 for every rollout and for the
    environment's controller policies: the agent's plan is a fixed design, independent of the
    runs' true nodes); otherwise ``plant`` itself (the nominal positions).
    """
    settings = getattr(controller, "settings", None)
    mode = getattr(settings, "nodes", "nominal")
    if plant.node_uncertainty is None or mode == "nominal":
        return plant
    from locsec.models.uncertain import planning_network

    assert settings is not None  # (its nodes are not "nominal")
    network = planning_network(
        plant.network,
        plant.node_uncertainty,
        mode,
        settings.node_draws,
        settings.worst_power,
        seed,
    )
    return replace(plant, network=network)


def _step_streams(children: list, which: int, sizes: list[int], steps: int) -> list[RunStreams]:
    """One stream per step ``t = 0..T`` over the blocks, from each block's child ``which``
    (2: the adversary's filter, 6: the agent's emulation of it)."""
    seeds = [c[which].spawn(steps + 1) for c in children]
    return [
        RunStreams([np.random.default_rng(f[t]) for f in seeds], sizes) for t in range(steps + 1)
    ]


def _rollout_chunk(
    plant: Plant,
    controller: Controller,
    adversary: AdversaryFilter,
    start: FloatArray,
    sizes: list[int],
    seeds: list[np.random.SeedSequence],
    self_std: float,
    emulation: Emulation = "independent",
    plan_plant: Plant | None = None,
    tick: Callable[[int], None] | None = None,
) -> dict[str, FloatArray]:
    """The runs of ``sizes`` (blocks seeded by ``seeds``): the closed loop of
    :class:`locsec.sim.step.ClosedLoop` with ``controller`` deciding, recorded step by step;
    ``tick(t)`` after decision ``t``."""
    steps = plant.steps
    net, dyn = plant.network, plant.dynamics
    plan_plant = plant if plan_plant is None else plan_plant
    runs = sum(sizes)
    uses_emulation = getattr(controller, "uses_emulation", True)
    loop = ClosedLoop(
        plant,
        adversary,
        start,
        sizes,
        seeds,
        self_std,
        emulation == "independent" and uses_emulation,
    )
    if loop.true_nodes is not None and emulation == "oracle" and uses_emulation:
        raise ValidationError(
            "emulation",
            "oracle",
            "is the adversary's own filter, which uses the true nodes: with uncertain nodes "
            "the agent would see them; use 'independent'",
        )
    states = np.empty((runs, steps + 1, 4))
    estimates = np.empty((runs, steps + 1, 4))
    covariances = np.empty((runs, steps + 1, 4, 4))
    measured = np.empty((runs, steps, net.n_nodes))
    emulated = np.empty((runs, steps + 1, 4))
    nominal = np.empty((runs, steps, 2))
    deltas = np.empty((runs, steps, 2))
    twin = np.empty((runs, steps + 1, 4))
    converged = np.ones((runs, steps), dtype=bool)
    stuck = np.zeros((runs, steps), dtype=bool)
    plan_clearance = np.full((runs, steps), np.inf)
    infeasible = np.zeros((runs, steps), dtype=bool)
    unsafe = np.zeros((runs, steps), dtype=bool)
    looked_ahead = np.zeros((runs, steps), dtype=bool)
    slack = np.zeros((runs, steps))
    off_mission = np.zeros((runs, steps), dtype=bool)
    decision_seconds = np.empty(steps)
    # A double-integrator adversary of a wheeled robot (adversary.motion = "double_integrator").
    mismatched = isinstance(adversary.dynamics, DoubleIntegrator) and not isinstance(
        dyn, DoubleIntegrator
    )
    d_max = controller.settings.d_max
    planned = plans_arrival(controller)
    uses_own = getattr(controller, "uses_own_state", False)
    adversary_ce = controller.settings.certainty_equivalent == "adversary"
    memory = None
    for t in range(steps + 1):
        states[:, t], twin[:, t] = loop.state, loop.twin
        estimates[:, t], covariances[:, t] = loop.estimate, loop.covariance
        emulated[:, t] = loop.emulated
        if t == steps:
            break
        own, pi_t = loop.head()
        x_ce = loop.emulated if adversary_ce else own
        if mismatched and adversary_ce:  # a (p, v) estimate read as (p, theta, v)
            x_ce = from_cartesian(x_ce)
        tic = time.perf_counter()
        decision = controller.decide(
            plan_plant,
            t,
            x_ce,
            pi_t,
            loop.controller_rng,
            memory,
            loop.emu_belief,
            **({"own": own} if uses_own else {}),
        )
        decision_seconds[t] = time.perf_counter() - tic
        memory = decision.memory
        if decision.converged is not None:
            converged[:, t] = decision.converged
        if decision.stuck is not None:
            stuck[:, t] = decision.stuck
        if decision.plan is not None and decision.plan.shape[1] > 0:
            plan_clearance[:, t] = net.ranges(decision.plan).min(axis=(1, 2))
        step = loop.advance(decision, d_max, planned)
        if step.infeasible is not None:
            infeasible[:, t], slack[:, t] = step.infeasible, step.slack
        if step.unsafe_state is not None:
            unsafe[:, t] = step.unsafe_state
        if step.looked_ahead is not None:
            looked_ahead[:, t] = step.looked_ahead
        if step.off_mission is not None:
            off_mission[:, t] = step.off_mission
        nominal[:, t], deltas[:, t], measured[:, t] = step.nominal, step.delta, step.ranges
        if tick is not None:
            tick(t)
    truth, safety = loop.truth, loop.safety
    det_j = truth.det_fim(states[..., :2])
    safety_fields: dict[str, FloatArray] = {}
    if safety is not None:
        safety_fields = {
            "infeasible": infeasible,
            "unsafe_state": unsafe,
            "looked_ahead": looked_ahead,
            "slack": slack,
            "zone_clearance": safety.signed_distance(states[..., :2]).min(axis=1)
            if safety.keep_out
            else np.empty((runs, 0)),
            # Between samples the agent moves on straight segments (eq. (2)).
            "segment_clearance": safety.segment_distance(states[:, :-1, :2], states[:, 1:, :2]).min(
                axis=1
            )
            if safety.keep_out
            else np.empty((runs, 0)),
        }
    if loop.true_nodes is not None:
        safety_fields["true_nodes"] = loop.true_nodes
    if loop.mission is not None:
        safety_fields["off_mission"] = off_mission
    if isinstance(dyn, DoubleIntegrator):
        safety_fields["pcrb"] = rollout_pcrb(states, truth, dyn, adversary.prior_std)
    else:  # a wheeled robot: the recursion linearised along the true path
        assert isinstance(dyn, Unicycle)  # (the bicycle is a Unicycle)
        safety_fields["pcrb"] = linearised_pcrb(
            states, nominal + deltas, truth, dyn, adversary.prior_std
        )
    return {
        **safety_fields,
        "states": states,
        "nominal": nominal,
        "deltas": deltas,
        "estimates": estimates,
        "covariances": covariances,
        "ranges": measured,
        "emulated": emulated,
        "det_j": det_j,
        "converged": converged,
        "stuck": stuck,
        "plan_clearance": plan_clearance,
        # Closest approach of each run to each (true) node: min over t = 0..T.
        "node_clearance": truth.ranges(states[..., :2]).min(axis=1),
        "twin": twin,
        "decision_seconds": decision_seconds,
    }
