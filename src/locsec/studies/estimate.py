"""Memory and time estimates of whole studies, before anything is computed.

They are checked against the memory limit of :mod:`locsec.memory`; the bounds of the inputs
themselves are in :mod:`locsec.checks`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

from locsec.memory import BASE_BYTES, PARTICLE_BYTES, Estimate, duration_text

__all__ = [
    "CALIBRATED_NODES",
    "COMPILED_BYTES",
    "COMPILE_SECONDS",
    "DISC_BLOCK_UNITS",
    "FILTER_NODE_SECONDS",
    "FIRST_CALL_SECONDS",
    "GENERATOR_BYTES",
    "LOOK_AHEAD_ZONE_SECONDS",
    "NUMPY_FILTER_NODE_SECONDS",
    "ROLLOUT_SECONDS",
    "RUN_NODE_SECONDS",
    "RUN_STEP_BYTES",
    "STEP_SECONDS",
    "STORED_NODE_BYTES",
    "SWEEP_POINT_BYTES",
    "TYPICAL_EVALUATIONS",
    "budget_seconds",
    "compiled_cache_missing",
    "controller_cost",
    "estimate_rollouts",
    "estimate_study",
    "estimate_sweep_points",
    "filter_kernel",
    "least_violation_candidates",
    "least_violation_seconds",
    "look_ahead_seconds",
    "one_off_seconds",
    "planning_solves",
    "safety_cost",
    "safety_rows",
    "solver_budget",
    "stored_bytes",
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
#: Seconds of each rollout whatever its size (setting up the plant, the filter and its streams,
#: the smoother and the bound after the steps): ``benchmarks/estimate_calibration.py`` measured
#: the second ``plan.run()`` of a process (the one-off costs of :data:`FIRST_CALL_SECONDS` paid)
#: of the letter's nominal, random and Taylor runs at 2 runs and 50 particles, 10 steps: about
#: 0.04 s CPU for the 3 rollouts, their 30 chunk-steps (:data:`STEP_SECONDS`) included.
ROLLOUT_SECONDS = 0.01
#: Seconds paid once per process by the first step of the compiled filter (``kernel`` numba,
#: :mod:`locsec.adversary.numba_filter`): importing numba (and the scipy.linalg it checks for
#: BLAS) and loading the cached kernels. The letter's nominal run at 2 runs and 50 particles,
#: in a fresh process: 0.65 to 0.85 s CPU for the first ``plan.run()`` against 0.04 to 0.07 s for
#: the second (``benchmarks/estimate_calibration.py``, every double-integrator scenario); the
#: unicycle's NumPy bootstrap filter has no such cost (0.05 s both).
FIRST_CALL_SECONDS = 0.7
#: Seconds of compiling the filter's kernels when numba's cache of them is missing (the first run
#: after installing or changing :mod:`locsec.adversary.numba_filter`): 26 s for the letter's
#: first nominal run in a fresh worktree, then 1.5 s with the cache (2-core machine, load 2).
COMPILE_SECONDS = 25.0
#: Seconds per particle-step of the NumPy filter kernel beyond the 1e-7 s that
#: :meth:`locsec.memory.Estimate.describe` counts (the compiled kernel's rate): the unicycle's
#: bootstrap filter at 100 runs x 2000 particles, 20 steps, took 3.8 s for 1.2e7 particle-steps
#: (3.1e-7 s each; the compiled Rao-Blackwellised letter, 6e6 in 0.35 s).
NUMPY_PARTICLE_SECONDS = 2e-7
#: The nodes of the scenarios the per-particle-step constants were measured on (the letter's 3):
#: the filter's likelihood costs more per particle-step with every node beyond them.
CALIBRATED_NODES = 3
#: CPU seconds per particle-step and node beyond :data:`CALIBRATED_NODES`, of the compiled kernel
#: and of the NumPy kernel: `locsec run` of the letter with 3000 nodes drawn over 2 km
#: (20 runs, 2000 particles) took 2.5 s (compiled) and 16.4 s (NumPy) CPU more than with its 3
#: nodes, for 1.2e6 particle-steps (loaded machine; 20000 nodes at 200 particles alike).
FILTER_NODE_SECONDS = 7e-10
NUMPY_FILTER_NODE_SECONDS = 4.7e-9
#: CPU seconds per rollout, run, step and node outside the filter (the true ranges and their
#: noise, the controllers' det J over the nodes): 20000 nodes, 200 particles, 10 to 40 runs.
RUN_NODE_SECONDS = 1.6e-7
#: Bytes per rollout, run, step and node of a stored rollout (its ranges and the measurement
#: noise): peak RSS grew by 15.4 MiB a run with 20000 nodes (3 rollouts of 10 steps).
STORED_NODE_BYTES = 24
#: Bytes the compiled kernel's process holds beyond one that never loads it (numba, llvmlite,
#: scipy.linalg and the kernels), counted in :data:`~locsec.memory.BASE_BYTES`: peak RSS 176 MiB
#: for the letter's run at 2 runs x 50 particles, 52 MiB for the unicycle's
#: (``benchmarks/estimate_calibration.py``).
COMPILED_BYTES = 100 * 2**20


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
    stored = stored_bytes(rollouts, runs, steps, nodes)
    memory = BASE_BYTES + stored + workers * per_chunk
    overhead = rollouts * steps * chunks * STEP_SECONDS  # Python work: one thread (the GIL)
    overhead += rollouts * runs * steps * nodes * RUN_NODE_SECONDS
    particle_steps = rollouts * runs * steps * particles
    overhead += particle_steps * max(0, nodes - CALIBRATED_NODES) * FILTER_NODE_SECONDS
    return Estimate(memory, particle_steps, what, overhead)


def stored_bytes(rollouts: int, runs: int, steps: int, nodes: int) -> int:
    """Bytes of ``rollouts`` stored rollouts of ``runs`` runs, ``steps`` steps and ``nodes``
    nodes (:data:`RUN_STEP_BYTES` per run and step, :data:`STORED_NODE_BYTES` per node)."""
    return (
        int(rollouts)
        * int(runs)
        * ((int(steps) + 1) * RUN_STEP_BYTES + int(steps) * int(nodes) * STORED_NODE_BYTES)
    )


def estimate_sweep_points(points: int) -> Estimate:
    """Memory of resolving ``points`` sweep points (before any runs)."""
    return Estimate(BASE_BYTES + points * SWEEP_POINT_BYTES, 0, f"{points} sweep points")


# -- what the controllers, the safety filter, the map and the film add (issue 24) ----------------
#: Starts every planning decision is solved from (:func:`locsec.control.multistart.plan_starts`).
PLAN_STARTS = 5
#: Bytes per entry of a planning decision's largest temporaries: the Hessian sandwich
#: ``(rows, K, 2W, 2W)`` of :func:`locsec.control.objective._sandwich` and its sum (2 x 8 bytes).
#: The sandwich makes them in blocks of rows beyond ``SANDWICH_BLOCK_ENTRIES``; they are still
#: counted whole here, an upper bound for the longest windows (the gains and the Hessian, which
#: are not blocked, are smaller than the whole products for every window of 2 steps or more).
PLAN_ENTRY_BYTES = 16
#: Bytes per (row, belief sample, window position, node) of the objective's node terms
#: (gaps, ranges, gradients and Hessians per node, about 10 doubles).
NODE_TERM_BYTES = 80
#: CPU seconds of one solve of a planning decision whatever its size (its solver iterations'
#: Python work): fitted with :data:`PLAN_UNIT_SECONDS` to the horizon controller on the letter
#: at 40 steps, 2 runs, 50 particles, H = 5, 10, 20 (0.74, 1.24 and 8.1 s CPU for the run's
#: 3 rollouts; 17, 30 and 200 ms per decision).
DECISION_SECONDS = 0.012
#: Seconds per row (start times run) of a chunk and solve: the exact controller at 100 runs x
#: 1000 particles (2 chunks of 250 rows, ``benchmarks/estimate_calibration.py``) took 0.145 s CPU
#: per decision and chunk on the letter, 0.04 s on the bearing scenario, against 0.012 s at 10
#: rows (the letter's iterations are more).
ROW_SOLVE_SECONDS = 2e-4
#: Seconds per unit of a decision's window work ``rows K (2W)^2`` (its typical iterations
#: included), fitted to the same runs.
PLAN_UNIT_SECONDS = 1e-6
#: Seconds per unit of the node terms' work ``rows M K S`` (belief samples times nodes), fitted
#: by ``benchmarks/fit_node_units.py`` (least squares of the log ratio, the rest of the estimate
#: held) to the 15 planning cases at 100 runs x 1000 particles of
#: ``benchmarks/results/estimate_subset_100x1000.json`` (letter, waypoints, uncertain_nodes,
#: unicycle, unicycle_keep_out; exact, horizon, expected), measured after det J and its gradient
#: shared one pass over the nodes and the line search tried 4 halvings a call: 1.85e-6. The
#: earlier 5e-6 (the expected controller on the bearing and uncertain-nodes scenarios before
#: those changes) put the expected controller at 1.9 to 3.3 times its measured time.
NODE_UNIT_SECONDS = 1.9e-6
#: Seconds per solve and drawn node set beyond the first (``nodes = "expected"/"worst"``):
#: the uncertain-nodes scenario (16 draws) at 2 runs x 50 particles, exact controller: 0.1 s
#: CPU per decision against the letter's 0.012 s.
NODE_SET_SECONDS = 6e-3
#: Objective evaluations of a typical solve, which the constants above count: the exact
#: controller's 9 solves of the letter at 2 runs x 50 particles made 78 evaluations
#: (cProfile of ``plan.run()``); a solve that spends its budget (:func:`solver_budget`, 481 at
#: the default limit) takes that many more (:func:`budget_seconds`).
TYPICAL_EVALUATIONS = 9
#: Solves of a decision whose nominal is a state feedback (``waypoints``, ``heading``) over a
#: window of more than one step: the plan is re-linearised along the solution until it is the
#: closed loop's (:meth:`locsec.control.optimal.OptimalController.decide`, at most 4 more
#: rounds). The waypoints scenario at 2 runs x 50 particles
#: (``benchmarks/estimate_calibration.py``): the horizon controller took 180 ms CPU per decision
#: against the letter's 25 ms (the exact controller, one step: 21 ms against 18 ms).
FEEDBACK_SOLVES = 6.0
#: Solves of a wheeled robot's decision of one step (the exact and expected controllers; its
#: prediction is nonlinear everywhere: the trust-region Newton rounds of
#: :mod:`locsec.control.sequential`): the unicycle scenario, same runs, 56 and 75 ms CPU per
#: decision against the letter's 18 and 20 ms.
ROBOT_SOLVES = 3.5
#: The same over a window of more than one step (the horizon controller: more rounds, each with
#: the curvature's models). Calibrated (benchmarks/results/robots_2x50.json,
#: robots_100x1000.json): with 3.5, the horizon's time was estimated at 0.28 and 0.08 of the
#: measured at 2 runs x 50 particles (unicycle, unicycle_keep_out) and 0.75 at 100 x 1000;
#: with 10 (robots_horizon_after.json), 1.00 and 0.18, and 1.84 and 0.16 at 100 x 1000 (the
#: keep-out example's runs end on kinks of the closed loop, which take all the rounds).
#: That is at the box :data:`ROBOT_BOX`; the rounds grow with the box (:func:`planning_solves`).
ROBOT_WINDOW_SOLVES = 10.0
#: The box ``d_max`` of the robots' window solves above. The linear model's error, and the
#: rounds that correct it, grow with the box: solves per horizon decision (H = 5, 2 runs x 50
#: particles, one process): unicycle 3.0 at d_max = 0.15 and 9.65 at 0.5; unicycle_keep_out
#: 3.1 at 0.15 and 12.0 at 0.5: about in proportion to the box (x3.2 and x3.9 for x3.3).
ROBOT_BOX = 0.15
#: Rounds of the robots' trust-region refinement at most (the solves of a decision, with the
#: first): :data:`locsec.control.optimal._REFINE_ROBOT` + 1.
ROBOT_MAX_SOLVES = 41.0
#: Share of the rows solved again in each re-linearisation round after the first (only the runs
#: whose plan is off; an assumption, checked by the unicycle's expected controller at 100 runs x
#: 1000 particles: 21.6 s CPU, against 67 s estimated with every row in every round).
RESOLVED_SHARE = 0.5
#: Seconds per safety row and decision of a plan that carries the safety filter's rows
#: (``plan_constraints``, the double integrator; a robot's rows are not counted: on the unicycle
#: keep-out example its trust-region rounds dominate, docs/results/robots_planned.json),
#: and per row, decision and window position,
#: at few rows (starts times runs) of a chunk; they double at :data:`PLAN_ROW_DOUBLING` rows.
#: The keep-out scenario (9 rows) against the letter (``benchmarks/estimate_calibration.py``),
#: exact (W = 1) and horizon (W = 5): +0.07 s and +0.12 s CPU per decision at 2 runs x 50
#: particles (10 rows), +0.18 s and +0.38 s per decision and chunk at 100 runs x 1000 (250).
PLAN_ROW_SECONDS = 5.9e-3
PLAN_ROW_STEP_SECONDS = 1.3e-3
PLAN_ROW_DOUBLING = 120
#: Seconds of a Taylor decision planned against drawn node sets (``nodes = "expected"/"worst"``),
#: fitted to 1 and 20 runs x 256 draws x 300 and 1000 nodes, 2 steps (0.44 to 2.2 s; 4096 draws
#: x 1000 nodes: 12.5 s, the fit 13.3 s): per (chunk, step, node set), a fixed cost and one per
#: node; per (run, step, node set, node), the vectorised terms.
TAYLOR_SET_SECONDS = 5e-4
TAYLOR_SET_NODE_SECONDS = 1e-6
TAYLOR_NODE_SECONDS = 1e-7
#: Bytes per (run, candidate) of the safety filter's least-violation search: a run whose rows
#: contradict each other enumerates ``4 + 2m(m-1) + m(m-1)(m-2)/6`` candidate points (box
#: corners, row pairs on box edges, row triples; :mod:`locsec.core.qp`), about 12 arrays of them.
LEAST_VIOLATION_BYTES = 96
#: Seconds per (run, candidate, row) of the least-violation search (each candidate's violation of
#: every row): 4.9e-8 to 7.2e-8 measured at m = 60 .. 120 rows (0.7 s and 7.3 s for 4 runs of
#: contradicting rows, ``core.qp.solve_qp``), so its time grows as ``m^4``. It runs only for the
#: runs whose rows contradict each other at a step; the estimate names this worst case, and
#: counts the projection that runs at every step (:data:`SAFETY_STEP_SECONDS`).
LEAST_VIOLATION_SECONDS = 7e-8
#: Seconds of the safety filter per step of one chunk of runs (building the rows, the exact
#: projection of :mod:`locsec.core.qp`, the fixed point of ``sim.step.relinearised``), and per row
#: at that step: the keep-out scenario's nominal run with 1, 10, 30 and 100 discs on a 2 m grid
#: over the path (9, 18, 38 and 108 rows) at 2, 20 and 100 runs, 20 particles, CPU time of the
#: second ``plan.run()`` less the letter's: 1.7, 5, 6.3 and 17.5 ms per step at 2 runs
#: (``a + b runs``), so about 1 ms + 0.15 ms per row.
SAFETY_STEP_SECONDS = 1e-3
SAFETY_STEP_ROW_SECONDS = 1.5e-4
#: Seconds per run, step and row, and per run, step and row squared (the candidates of the
#: projection: the rows the box projection violates times the rows, each checked against every
#: row): the same runs' ``b`` = 2.7e-5, 1e-4, 3e-4 and 1.3e-3 s per run and step at 9 .. 108 rows.
SAFETY_RUN_ROW_SECONDS = 2.2e-6
SAFETY_RUN_PAIR_SECONDS = 9e-8
#: Seconds of a wheeled robot's look-ahead (:mod:`locsec.models.robot_savable`) per chunk of
#: runs, decision, later step and polygon zone: each decision certifies its next state by
#: simulating the escape rules to the mission's end, each step testing every zone's segment
#: distance (the Python work of small arrays: the discs at once, the polygons one by one).
#: Fitted to an attack's scene (50 steps, 11 discs and 10 triangles, 2 runs): 9.3 s CPU per
#: rollout against 1275 x 10.2 units. All the discs together count :data:`DISC_BLOCK_UNITS`.
LOOK_AHEAD_ZONE_SECONDS = 7e-4
#: The discs' share of a step of the look-ahead, in polygons: 76-118 us for 1-30 discs against
#: 494 us for one triangle (``locsec.models.zones.segment_distances``, 2 runs, loaded machine).
DISC_BLOCK_UNITS = 0.2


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


def least_violation_seconds(scenario: Any, runs: int) -> float:
    """Seconds of the least-violation search at one step of ``runs`` runs if every run's rows
    contradicted each other (its worst case: the candidates times the rows, ``m^4``)."""
    m = safety_rows(scenario)
    if m < 3:
        return 0.0
    return int(runs) * least_violation_candidates(m) * m * LEAST_VIOLATION_SECONDS


def look_ahead_seconds(scenario: Any, chunks: int = 1) -> float:
    """Seconds of one rollout's robot look-ahead (:data:`LOOK_AHEAD_ZONE_SECONDS`: it grows as
    the steps squared times the polygon zones); 0 for the double integrator, whose look-ahead is a
    lattice search of a few steps (counted with the safety filter)."""
    from locsec.models.zones import Disc

    safety = scenario.build_safety_or_none()
    if scenario.dynamics.kind == "double_integrator" or safety is None or not safety.keep_out:
        return 0.0
    discs = sum(1 for zone in safety.keep_out if isinstance(zone, Disc))
    units = len(safety.keep_out) - discs + (DISC_BLOCK_UNITS if discs else 0.0)
    steps = int(scenario.steps)
    return int(chunks) * units * steps * (steps + 1) / 2 * LOOK_AHEAD_ZONE_SECONDS


def safety_cost(scenario: Any, runs: int, chunks: int = 1) -> tuple[int, float]:
    """Peak bytes of the safety filter's least-violation search, and seconds of the safety
    filter, at one step of ``runs`` runs in ``chunks`` chunks.

    The search runs only where a run's rows contradict each other; its memory is counted at its
    worst (every run of a chunk of :func:`locsec.core.qp` at once, every run searching) so that
    a request whose search cannot fit is refused before it starts. The time is what runs at
    every step: per chunk, the rows built and the projection's Python work
    (:data:`SAFETY_STEP_SECONDS`, :data:`SAFETY_STEP_ROW_SECONDS` per row), and per run, the
    rows checked and the candidates of the exact projection (:data:`SAFETY_RUN_ROW_SECONDS`,
    :data:`SAFETY_RUN_PAIR_SECONDS` per row squared). The search's worst case
    (:func:`least_violation_seconds`) is named in :func:`estimate_study`'s message.
    """
    m = safety_rows(scenario)
    if m == 0:
        return 0, 0.0
    seconds = int(chunks) * (SAFETY_STEP_SECONDS + m * SAFETY_STEP_ROW_SECONDS)
    seconds += int(runs) * (m * SAFETY_RUN_ROW_SECONDS + m * m * SAFETY_RUN_PAIR_SECONDS)
    if m < 3:
        return 0, seconds
    chunk = min(int(runs), max(1, 2**18 // (4 * m + 8)))
    return chunk * least_violation_candidates(m) * LEAST_VIOLATION_BYTES, seconds


def filter_kernel(scenario: Any) -> str:
    """The kernel the scenario's filter steps with, ``"numba"`` or ``"numpy"``
    (:func:`locsec.adversary.base.check_kernel`, without building the filter): ``"auto"`` is
    numba where it is installed and the filter's motion model is the double integrator."""
    from locsec.adversary import kernels

    linear = scenario.dynamics.kind == "double_integrator"
    linear = linear or scenario.adversary.motion == "double_integrator"
    return kernels.resolve(scenario.adversary.kernel, linear)


def compiled_cache_missing() -> bool:
    """Whether numba will compile the filter's kernels in this process: its cache of
    :mod:`locsec.adversary.numba_filter` in the source tree's ``__pycache__`` (numba's cache
    when that folder is writable and ``NUMBA_CACHE_DIR`` is not set) holds no index. Elsewhere
    (a read-only install, a cache folder of one's own) the cache is taken to be there."""
    import importlib.util
    from pathlib import Path

    if os.environ.get("NUMBA_CACHE_DIR"):
        return False
    spec = importlib.util.find_spec("locsec.adversary.numba_filter")
    if spec is None or spec.origin is None:
        return False
    folder = Path(spec.origin).parent / "__pycache__"
    writable = os.access(folder if folder.is_dir() else folder.parent, os.W_OK)
    return writable and not any(folder.glob("numba_filter.*.nbi"))


def one_off_seconds(scenario: Any) -> float:
    """Seconds a process pays once, whatever its rollouts: the compiled filter's first call
    (:data:`FIRST_CALL_SECONDS`, and :data:`COMPILE_SECONDS` without numba's cache)."""
    if filter_kernel(scenario) != "numba":
        return 0.0
    return FIRST_CALL_SECONDS + (COMPILE_SECONDS if compiled_cache_missing() else 0.0)


def _window_units(
    steps: int, horizon: int, rows: int, samples: int, nodes: int
) -> list[tuple[int, int]]:
    """The window work ``rows K (2W)^2`` and the node terms' work ``rows M K S`` of each
    decision ``t = 0 .. T-1``."""
    out = []
    for t in range(int(steps)):
        w = min(int(horizon), steps - t)
        k = max(1, min(w, steps - t - 1))
        out.append((rows * k * 4 * w * w, rows * samples * k * nodes))
    return out


def planning_solves(scenario: Any, horizon: int = 1) -> float:
    """Solves per planning decision of a window of ``horizon``: 1, or the typical rounds of
    a wheeled robot (:data:`ROBOT_SOLVES`, over a longer window :data:`ROBOT_WINDOW_SOLVES` at the
    box :data:`ROBOT_BOX`, in proportion to the box, at most :data:`ROBOT_MAX_SOLVES`) and of a
    state feedback nominal over a window of more than one step
    (:data:`FEEDBACK_SOLVES`; one step plans ``p_{t+2}``, which the feedback does not reach)."""
    if scenario.dynamics.kind != "double_integrator":
        if int(horizon) <= 1:
            return ROBOT_SOLVES
        box = float(scenario.controller.d_max) / ROBOT_BOX  # inf: every round
        return min(max(ROBOT_WINDOW_SOLVES * box, ROBOT_SOLVES), ROBOT_MAX_SOLVES)
    return 1.0 if scenario.nominal.kind == "schedule" or int(horizon) <= 1 else FEEDBACK_SOLVES


def controller_cost(
    scenario: Any, name: str | None = None, options: Mapping[str, Any] | None = None
) -> tuple[int, float, str]:
    """Peak bytes (one chunk of runs), seconds (one rollout) and a phrase of a controller's
    decisions (:func:`_controller_cost`)."""
    memory, seconds, _, phrase = _controller_cost(scenario, name, options)
    return memory, seconds, phrase


def budget_seconds(
    scenario: Any, name: str | None = None, options: Mapping[str, Any] | None = None
) -> float:
    """Seconds of one rollout's decisions if every solve spent its whole work budget
    (:func:`solver_budget` objective evaluations per start instead of the typical
    :data:`TYPICAL_EVALUATIONS`): the bound the estimate's message names."""
    return _controller_cost(scenario, name, options)[2]


def _controller_cost(
    scenario: Any, name: str | None = None, options: Mapping[str, Any] | None = None
) -> tuple[int, float, float, str]:
    """Peak bytes (one chunk of runs), seconds (one rollout) and a phrase of a controller's
    decisions: the planning window ``W`` (its Hessian over ``K x 2W x 2W`` per start), the
    belief samples ``M``, the nodes times the drawn node sets of ``nodes = "expected"/"worst"``,
    the solves per decision (:func:`planning_solves`) and the safety rows a plan carries.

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
        peak = max((a + b for a, b in units), default=0)
        w0 = min(horizon, steps)
        k0 = max(1, min(w0, steps - 1))
        memory = rows * k0 * (4 * w0 * w0 * PLAN_ENTRY_BYTES + samples * nodes * NODE_TERM_BYTES)
        solves = planning_solves(scenario, horizon)
        # The rounds after the first solve again only the runs whose plan is off: their rows'
        # work is counted for RESOLVED_SHARE of the rows, the fixed work of each solve in full.
        row_solves = 1.0 + (solves - 1.0) * RESOLVED_SHARE
        fixed = steps * (DECISION_SECONDS + (draws - 1) * NODE_SET_SECONDS)
        per_rows = steps * rows * ROW_SOLVE_SECONDS + sum(a for a, _ in units) * PLAN_UNIT_SECONDS
        per_rows += sum(b for _, b in units) * NODE_UNIT_SECONDS
        seconds = solves * fixed + row_solves * per_rows
        planned = safety_rows(scenario) if scenario.dynamics.kind == "double_integrator" else 0
        if planned and opts.get("plan_constraints", True):
            windows = sum(min(horizon, steps - t) for t in range(steps))
            per_row = steps * PLAN_ROW_SECONDS + windows * PLAN_ROW_STEP_SECONDS
            seconds += planned * per_row * (1.0 + rows / PLAN_ROW_DOUBLING)
        seconds *= chunks
        # The solver's work budget per start (locsec.control.solver): the fit above is at the
        # default iteration limit; a larger limit allows that much more work per decision.
        budget = solver_budget(int(opts.get("max_iter", DEFAULT_MAX_ITER)))
        worst = seconds * budget / TYPICAL_EVALUATIONS
        seconds *= max(1.0, budget / solver_budget(DEFAULT_MAX_ITER))
        phrase = (
            f"{name}: window {min(horizon, steps)} x {steps} decisions, {samples} belief "
            f"samples, {nodes} nodes, {peak:.2g} units per decision, at most {budget} "
            f"objective evaluations per start and solve (up to {duration_text(worst)} per "
            "rollout if every solve spends them)"
        )
        return memory, seconds, max(worst, seconds), phrase
    if name == "taylor" and draws > 1:
        memory = chunk * nodes * NODE_TERM_BYTES
        # Each node set is one call per chunk and step (a fixed cost and one per node), vectorised
        # over the chunk's runs (a cost per run and node).
        per_set = TAYLOR_SET_SECONDS + len(scenario.network.nodes) * TAYLOR_SET_NODE_SECONDS
        seconds = chunks * steps * draws * per_set + runs * steps * nodes * TAYLOR_NODE_SECONDS
        nodes_phrase = f"taylor: {draws} node sets x {len(scenario.network.nodes)} nodes"
        return memory, seconds, seconds, nodes_phrase
    return 0, 0.0, 0.0, ""


def estimate_study(
    scenario: Any,
    rollouts: int,
    controlled: Sequence[tuple[str, Mapping[str, Any]]] = (),
    what: str = "this run",
    processes: int = 1,
) -> Estimate:
    """Memory and time of ``rollouts`` rollouts of the scenario, ``controlled`` of them by the
    controllers named (with their options): :func:`estimate_rollouts` plus each controller's
    decisions (:func:`controller_cost`) and the safety filter (:func:`safety_cost`), the
    largest chunk of each counted once per worker; the process's one-off costs
    (:func:`one_off_seconds`) once, whatever the rollouts. ``processes``: rollouts made side
    by side in that many processes (:class:`locsec.studies.workers.RolloutPool`), each with its
    own interpreter and working memory, the work shared among them (the time shown is the
    work's over ``processes``: the default ``compare letter`` was estimated at about 5 min of
    work and took 124 s of wall time on 2 processes, ``--runs 5`` 26 s of work and 14.7 s;
    ``benchmarks/results/compare_speed.json``); the stored results are the main process's.

    The seconds are CPU seconds of the 2-core development machine, measured with
    ``benchmarks/estimate_calibration.py``: on a machine whose cores are shared the wall time is
    longer by about the load per core.
    """
    from locsec.sim.rollout import default_chunk_runs

    runs, steps = int(scenario.monte_carlo.runs), int(scenario.steps)
    particles = int(scenario.adversary.particles)
    base = estimate_rollouts(
        rollouts, runs, steps, particles, len(scenario.network.nodes), what=what
    )
    chunk = min(runs, default_chunk_runs(runs, particles))
    chunks = max(1, math.ceil(runs / max(1, chunk)))
    workers = max(1, min(chunks, os.cpu_count() or 1))
    extra_bytes, seconds, phrases = 0, 0.0, []
    for name, options in controlled:
        b, s, phrase = controller_cost(scenario, name, options)
        extra_bytes = max(extra_bytes, b)
        seconds += s
        if phrase and phrase not in phrases:
            phrases.append(phrase)
    search, _ = safety_cost(scenario, chunk)
    # Every rollout (the nominal and random ones too) filters every step of every run.
    seconds += int(rollouts) * steps * safety_cost(scenario, runs, chunks)[1]
    seconds += int(rollouts) * look_ahead_seconds(scenario, chunks)
    if search:
        m = safety_rows(scenario)
        worst = int(rollouts) * steps * least_violation_seconds(scenario, runs)
        phrases.append(
            f"safety: {m} rows, {least_violation_candidates(m):.3g} least-violation "
            f"candidates, up to {duration_text(worst)} more where every run's rows contradict"
        )
    kernel = filter_kernel(scenario)
    memory = base.memory + workers * max(extra_bytes, search)
    if kernel != "numba":  # the interpreter without numba, llvmlite and scipy.linalg
        memory = max(memory - COMPILED_BYTES, base.memory - BASE_BYTES)
    else:
        seconds += one_off_seconds(scenario)
    if kernel == "numpy":
        extra_nodes = max(0, len(scenario.network.nodes) - CALIBRATED_NODES)
        seconds += base.particle_steps * NUMPY_PARTICLE_SECONDS
        seconds += (
            base.particle_steps * extra_nodes * (NUMPY_FILTER_NODE_SECONDS - FILTER_NODE_SECONDS)
        )
    label = what if not phrases else f"{what} ({'; '.join(phrases)})"
    seconds += int(rollouts) * ROLLOUT_SECONDS
    stored = stored_bytes(rollouts, runs, steps, len(scenario.network.nodes))
    memory += (max(1, processes) - 1) * (memory - stored)
    return Estimate(
        memory, base.particle_steps, label, base.step_seconds + seconds, max(1, int(processes))
    )
