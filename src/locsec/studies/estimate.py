"""Memory and time estimates of whole studies, before anything is computed.

They are checked against the memory limit of :mod:`locsec.memory`; the bounds of the inputs
themselves are in :mod:`locsec.checks`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

from locsec.memory import BASE_BYTES, PARTICLE_BYTES, Estimate

__all__ = [
    "GENERATOR_BYTES",
    "ROLLOUT_SECONDS",
    "RUN_STEP_BYTES",
    "STEP_SECONDS",
    "SWEEP_POINT_BYTES",
    "controller_cost",
    "estimate_film",
    "estimate_grid",
    "estimate_picture",
    "estimate_rollouts",
    "estimate_study",
    "estimate_sweep_points",
    "least_violation_candidates",
    "safety_cost",
    "safety_rows",
    "solver_budget",
]

#: Bytes per run and step of a stored rollout (states, estimates, inputs, det J) and of a
#: chunk's pre-drawn noise, without the per-node measurement noise.
RUN_STEP_BYTES = 8 * (4 + 4 + 2 + 2 + 1 + 4 + 4) + 1
#: Bytes per block of 10 runs and step for the filter's random generators.
GENERATOR_BYTES = 1500
#: Bytes of one resolved sweep point (the validated scenario, its values and its job).
SWEEP_POINT_BYTES = 20_000
#: Seconds of Python work per time step of one chunk of runs, whatever its particles (the
#: streams, the bookkeeping, a Taylor decision; an optimising controller takes longer): `locsec
#: run` of the letter scenario at 3000 steps, 2 runs and 1 particle took 4.2 s for its
#: 3 x 3000 chunk-steps (0.46 ms each) on the 2-core development machine.
STEP_SECONDS = 5e-4
#: Seconds of each rollout whatever its size (setting up the filter and its streams, the
#: smoother and the bound after the steps): ``benchmarks/estimate_calibration.py`` measured
#: 0.2 to 6.7 s for the 3 rollouts of the nominal, random and Taylor runs of the shipped
#: scenarios at 2 runs and 50 particles (median about 3 s, on a loaded 2-core machine).
ROLLOUT_SECONDS = 0.7


def estimate_rollouts(
    rollouts: int,
    runs: int,
    steps: int,
    particles: int,
    nodes: int,
    workers: int | None = None,
    what: str = "this run",
) -> Estimate:
    """Memory and work of ``rollouts`` Monte Carlo rollouts kept in memory together.

    Parameters
    ----------
    rollouts : int
        Rollouts whose arrays are stored at the end (an experiment keeps all of them).
    runs, steps, particles, nodes : int
        ``R``, ``T``, ``N`` and ``S``.
    workers : int, optional
        Chunks simulated at the same time (default: the machine's cores).
    what : str
        What is estimated, for messages.

    Returns
    -------
    Estimate
    """
    from locsec.sim.rollout import RUN_BLOCK, default_chunk_runs

    runs, steps, particles, nodes = int(runs), int(steps), int(particles), int(nodes)
    chunk = min(runs, default_chunk_runs(runs, particles))
    chunks = max(1, math.ceil(runs / max(1, chunk)))
    workers = max(1, min(chunks, workers or os.cpu_count() or 1))
    blocks = math.ceil(chunk / RUN_BLOCK)
    per_chunk = (
        chunk * particles * PARTICLE_BYTES
        + chunk * steps * (RUN_STEP_BYTES + 8 * nodes)
        + blocks * (steps + 1) * GENERATOR_BYTES
    )
    stored = rollouts * runs * (steps + 1) * RUN_STEP_BYTES
    memory = BASE_BYTES + stored + workers * per_chunk
    overhead = rollouts * steps * chunks * STEP_SECONDS  # Python work: one thread (the GIL)
    return Estimate(memory, rollouts * runs * steps * particles, what, overhead)


def estimate_sweep_points(points: int) -> Estimate:
    """Memory of resolving ``points`` sweep points (before any runs)."""
    return Estimate(BASE_BYTES + points * SWEEP_POINT_BYTES, 0, f"{points} sweep points")


# -- what the controllers, the safety filter, the map and the film add (issue 24) ----------------
#: Starts every planning decision is solved from (:func:`locsec.control.multistart.plan_starts`).
PLAN_STARTS = 5
#: Bytes per entry of a planning decision's largest temporaries: the Hessian sandwich
#: ``(rows, K, 2W, 2W)`` of :func:`locsec.control.objective._sandwich` and its sum (2 x 8 bytes).
PLAN_ENTRY_BYTES = 16
#: Bytes per (row, belief sample, window position, node) of the objective's node terms
#: (gaps, ranges, gradients and Hessians per node, about 10 doubles).
NODE_TERM_BYTES = 80
#: Seconds of one planning decision whatever its size (its solver iterations' Python work):
#: fitted to `locsec run` of the letter at 40 steps, 2 runs, 50 particles with the horizon
#: controller at H = 5, 10, 20 (9.4, 12.5 and 72 s on the loaded 2-core development machine;
#: ``benchmarks/estimate_calibration.py`` measures the ratios on every shipped scenario).
DECISION_SECONDS = 0.15
#: Seconds per unit of a decision's window work ``rows K (2W)^2 + rows M K S`` (its typical
#: iterations included), fitted to the same runs.
PLAN_UNIT_SECONDS = 7e-6
#: Seconds per (run, node set, node) of a Taylor decision planned against drawn node sets.
TAYLOR_NODE_SECONDS = 2e-7
#: Bytes per (run, candidate) of the safety filter's least-violation search: a run whose rows
#: contradict each other enumerates ``4 + 2m(m-1) + m(m-1)(m-2)/6`` candidate points (box
#: corners, row pairs on box edges, row triples; :mod:`locsec.core.qp`), about 12 arrays of them.
LEAST_VIOLATION_BYTES = 96
#: Seconds per (run, candidate, row) of the least-violation search (each candidate's violation of
#: every row): 4.9e-8 to 7.2e-8 measured at m = 60 .. 120 rows (0.7 s and 7.3 s for 4 runs of
#: contradicting rows, ``core.qp.solve_qp``), so its time grows as ``m^4``.
LEAST_VIOLATION_SECONDS = 7e-8
#: Bytes per grid point and node of the ``det J`` field (:func:`locsec.output.maps.det_j_grid`,
#: one batched call: gaps, ranges and the Fisher entries per node).
GRID_POINT_NODE_BYTES = 96
#: Bytes per pixel of a film's frame in flight (the canvas RGBA, its RGB copy, the palette frame,
#: the saved background and the GIF writer's previous frame and delta).
FRAME_PIXEL_BYTES = 16
#: Seconds per pixel of a frame (blitting, the RGB copy, quantising, LZW): 550 x 280 frames took
#: about 0.08 s each in ``benchmarks/animation_memory.py``.
FRAME_PIXEL_SECONDS = 5e-7
#: Bytes per particle and step that a film keeps (positions and weight, :class:`AnimationData`).
FILM_PARTICLE_BYTES = 24


#: The planning controllers' default iteration limit
#: (:class:`locsec.control.optimal.OptimalController`, ``max_iter``).
DEFAULT_MAX_ITER = 100


def solver_budget(max_iter: int, max_halvings: int = 40) -> int:
    """Objective evaluations one row of :mod:`locsec.control.solver` may spend in one solve: its
    work budget (``max_iter`` times :data:`~locsec.control.solver.EVALS_PER_ITERATION`) plus
    the two line searches of the iteration that crosses it, and the first evaluation."""
    from locsec.control.solver import EVALS_PER_ITERATION

    return int(max_iter) * EVALS_PER_ITERATION + 2 * int(max_halvings) + 1


def least_violation_candidates(rows: int) -> int:
    """Candidate points of the least-violation search over ``rows`` safety rows."""
    m = int(rows)
    return 4 + 2 * m * (m - 1) + m * (m - 1) * (m - 2) // 6


def safety_rows(scenario: Any) -> int:
    """Rows ``m`` of the safety filter per decision (zones, speed and input polygon sides)."""
    safety = scenario.build_safety_or_none()
    return 0 if safety is None else int(safety.n_rows)


def safety_cost(scenario: Any, runs: int) -> tuple[int, float]:
    """Peak bytes and seconds of the safety filter's least-violation search at one step of
    ``runs`` runs.

    The search runs only where a run's rows contradict each other; it is counted at its worst
    (every run of a chunk of :func:`locsec.core.qp` at once, every run searching) so that a
    request whose search cannot fit is refused before it starts, and its time (``m^4``: the
    candidates times the rows) is in the estimate.
    """
    m = safety_rows(scenario)
    if m < 3:
        return 0, 0.0
    chunk = min(int(runs), max(1, 2**18 // (4 * m + 8)))
    candidates = least_violation_candidates(m)
    seconds = int(runs) * candidates * m * LEAST_VIOLATION_SECONDS
    return chunk * candidates * LEAST_VIOLATION_BYTES, seconds


def _window_units(steps: int, horizon: int, rows: int, samples: int, nodes: int) -> list[int]:
    """The window work ``rows K (2W)^2 + rows M K S`` of each decision ``t = 0 .. T-1``."""
    out = []
    for t in range(int(steps)):
        w = min(int(horizon), steps - t)
        k = max(1, min(w, steps - t - 1))
        out.append(rows * k * 4 * w * w + rows * samples * k * nodes)
    return out


def controller_cost(
    scenario: Any, name: str | None = None, options: Mapping[str, Any] | None = None
) -> tuple[int, float, str]:
    """Peak bytes (one chunk of runs), seconds (one rollout) and a phrase of a controller's
    decisions: the planning window ``W`` (its Hessian over ``K x 2W x 2W`` per start), the
    belief samples ``M``, the nodes times the drawn node sets of ``nodes = "expected"/"worst"``.

    Parameters
    ----------
    scenario : Scenario
    name : str, optional
        The controller (default: the scenario's); its ``options`` (default: the scenario's own
        when ``name`` is the scenario's).
    """
    from locsec.control.registry import PLANNING_CONTROLLERS
    from locsec.sim.rollout import default_chunk_runs

    spec = scenario.controller
    name = name or spec.name
    opts = dict(spec.options if name == spec.name else {})
    opts.update(options or {})
    runs, steps = int(scenario.monte_carlo.runs), int(scenario.steps)
    particles = int(scenario.adversary.particles)
    chunk = min(runs, default_chunk_runs(runs, particles))
    chunks = max(1, math.ceil(runs / max(1, chunk)))
    draws = int(spec.node_draws) if spec.nodes in ("expected", "worst") else 1
    nodes = len(scenario.network.nodes) * draws
    if name in PLANNING_CONTROLLERS:
        horizon = int(opts.get("horizon", {"horizon": 5}.get(name, 1)))
        belief = opts.get("belief", "particles" if name == "expected" else "point")
        samples = {"point": 1, "unscented": 9}.get(
            belief, min(int(opts.get("samples", 64)), particles)
        )
        rows = PLAN_STARTS * chunk
        units = _window_units(steps, horizon, rows, samples, nodes)
        peak = max(units, default=0)
        w0 = min(horizon, steps)
        k0 = max(1, min(w0, steps - 1))
        memory = rows * k0 * (4 * w0 * w0 * PLAN_ENTRY_BYTES + samples * nodes * NODE_TERM_BYTES)
        seconds = chunks * (steps * DECISION_SECONDS + sum(units) * PLAN_UNIT_SECONDS)
        # The solver's work budget per start (locsec.control.solver): the fit above is at the
        # default iteration limit; a larger limit allows that much more work per decision.
        budget = solver_budget(int(opts.get("max_iter", DEFAULT_MAX_ITER)))
        seconds *= max(1.0, budget / solver_budget(DEFAULT_MAX_ITER))
        phrase = (
            f"{name}: window {min(horizon, steps)} x {steps} decisions, {samples} belief "
            f"samples, {nodes} nodes, {peak:.2g} units per decision, at most {budget} "
            "objective evaluations per start and solve"
        )
        return memory, seconds, phrase
    if name == "taylor" and draws > 1:
        memory = chunk * nodes * NODE_TERM_BYTES
        seconds = runs * steps * nodes * TAYLOR_NODE_SECONDS
        return memory, seconds, f"taylor: {draws} node sets x {len(scenario.network.nodes)} nodes"
    return 0, 0.0, ""


def estimate_study(
    scenario: Any,
    rollouts: int,
    controlled: Sequence[tuple[str, Mapping[str, Any]]] = (),
    what: str = "this run",
) -> Estimate:
    """Memory and time of ``rollouts`` rollouts of the scenario, ``controlled`` of them by the
    controllers named (with their options): :func:`estimate_rollouts` plus each controller's
    decisions (:func:`controller_cost`) and the safety filter's least-violation search
    (:func:`safety_cost`), the largest chunk of each counted once per worker.
    """
    from locsec.sim.rollout import default_chunk_runs

    runs = int(scenario.monte_carlo.runs)
    base = estimate_rollouts(
        rollouts,
        runs,
        scenario.steps,
        scenario.adversary.particles,
        len(scenario.network.nodes),
        what=what,
    )
    chunk = min(runs, default_chunk_runs(runs, int(scenario.adversary.particles)))
    workers = max(1, min(math.ceil(runs / max(1, chunk)), os.cpu_count() or 1))
    extra_bytes, seconds, phrases = 0, 0.0, []
    for name, options in controlled:
        b, s, phrase = controller_cost(scenario, name, options)
        extra_bytes = max(extra_bytes, b)
        seconds += s
        if phrase and phrase not in phrases:
            phrases.append(phrase)
    search, _ = safety_cost(scenario, chunk)
    # Every rollout (the nominal and random ones too) filters every step of every run.
    seconds += int(rollouts) * int(scenario.steps) * safety_cost(scenario, runs)[1]
    if search:
        phrases.append(
            f"safety: {safety_rows(scenario)} rows, "
            f"{least_violation_candidates(safety_rows(scenario)):.3g} least-violation candidates"
        )
    memory = base.memory + workers * max(extra_bytes, search)
    label = what if not phrases else f"{what} ({'; '.join(phrases)})"
    seconds += int(rollouts) * ROLLOUT_SECONDS
    return Estimate(memory, base.particle_steps, label, base.step_seconds + seconds)


def estimate_grid(points: int, nodes: int, what: str) -> Estimate:
    """Memory of the ``det J`` field on ``points`` grid points over ``nodes`` nodes."""
    return Estimate(
        BASE_BYTES + int(points) * int(nodes) * GRID_POINT_NODE_BYTES,
        0,
        f"{what} ({points} grid points x {nodes} nodes)",
    )


def estimate_film(steps: int, particles: int, pixels: int, what: str) -> Estimate:
    """Memory and time of a film of ``steps + 1`` frames of ``pixels`` pixels: the frames are
    streamed (:mod:`locsec.output.gif`), so only the particles of every step grow with them."""
    frames = int(steps) + 1
    memory = BASE_BYTES + frames * int(particles) * FILM_PARTICLE_BYTES
    memory += int(pixels) * FRAME_PIXEL_BYTES
    return Estimate(
        memory,
        0,
        f"{what} ({frames} frames x {pixels} pixels)",
        frames * int(pixels) * FRAME_PIXEL_SECONDS,
    )


#: Pixels of a film's frame at the default 100 dpi (11 x 5.6 inches).
FILM_PIXELS = 1100 * 560


def estimate_picture(
    scenario: Any,
    command: str,
    runs: int,
    particles: int,
    resolution: int,
    what: str,
    pixels: int = FILM_PIXELS,
    controller: str | None = None,
) -> Estimate:
    """Memory and time of ``locsec map`` (``command = "map"``) or ``animate``: the rollout of
    ``runs`` runs with the scenario's controller (:func:`estimate_study`), the ``det J`` grid of
    up to ``resolution^2`` points over the nodes (:func:`estimate_grid`) and, for a film, its
    ``T + 1`` frames of ``pixels`` pixels (:func:`estimate_film`), the largest part counted on
    top of the rollout's."""
    study = estimate_study(
        scenario.with_updates(
            {"monte_carlo.runs": int(runs), "adversary.particles": int(particles)}
        ),
        1,
        [(controller or scenario.controller.name, {})],
        what,
    )
    nodes = len(scenario.network.nodes)
    grid = estimate_grid(int(resolution) ** 2, nodes, what)
    parts = [grid]
    if command == "animate":
        parts.append(estimate_film(scenario.steps, particles, pixels, what))
    memory = study.memory + sum(p.memory - BASE_BYTES for p in parts)
    labels = [study.what] + [p.what.removeprefix(what).strip(" ()") for p in parts]
    seconds = study.step_seconds + sum(p.step_seconds for p in parts)
    return Estimate(memory, study.particle_steps, f"{labels[0]} ({'; '.join(labels[1:])})", seconds)
