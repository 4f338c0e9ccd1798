"""Memory and time estimates of whole studies, before anything is computed.

They are checked against the memory limit of :mod:`locsec.memory`; the bounds of the inputs
themselves are in :mod:`locsec.checks`.
"""

from __future__ import annotations

import math
import os

from locsec.memory import BASE_BYTES, PARTICLE_BYTES, Estimate

__all__ = [
    "GENERATOR_BYTES",
    "RUN_STEP_BYTES",
    "STEP_SECONDS",
    "SWEEP_POINT_BYTES",
    "estimate_rollouts",
    "estimate_sweep_points",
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
