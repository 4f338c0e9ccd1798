"""Closed-loop Monte Carlo rollout: agent, adversary filter and controller, all runs at once.

Timing (Section III): at step ``t`` the agent forms its own estimate ``x_hat_t`` and the
certainty-equivalent state (the emulated adversary estimate ``x~_t`` or ``x_hat_t``), takes the
nominal input ``pi_t = pi(t, x_hat_t)`` and the change ``delta_t`` from the controller, and applies
``u_t = pi_t + delta_t``. The state moves by eq. (2); the adversary predicts, measures
``r_{t+1}`` by eq. (1) and updates its particle filter. ``det J`` is recorded at the true position
for ``t = 0 .. T``.

Randomness (:mod:`locsec.streams`): runs are split into fixed blocks of 10; each block draws from
its own generators spawned from ``SeedSequence(seed)``: disturbances, measurement noise, the
filter (one child per step), the controller, and the agent's self-localisation error. Every
controller sees the same disturbance and measurement-noise draws for the same seed (common random
numbers), whatever the particle count; the same seed gives bit-identical results, however the runs
are chunked for memory or spread over threads.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.adversary import ParticleFilter
from locsec.control.base import Controller, Plant
from locsec.errors import ValidationError, require_finite
from locsec.streams import RUN_BLOCK, RunStreams, block_sizes

__all__ = ["Rollout", "default_chunk_runs", "default_workers", "rollout"]

FloatArray = NDArray[np.float64]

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


@dataclass(frozen=True)
class Rollout:
    """Everything a Monte Carlo rollout records, with axes runs ``R`` and time.

    Attributes
    ----------
    states : ndarray, shape (R, T+1, 4)
        True states ``(p_x, p_y, v_x, v_y)``.
    nominal : ndarray, shape (R, T, 2)
        Nominal inputs ``pi_t``.
    deltas : ndarray, shape (R, T, 2)
        Secrecy changes ``delta_t`` (eq. (4)).
    estimates : ndarray, shape (R, T+1, 4)
        Adversary MMSE estimates after the measurement of each step (``t = 0``: prior mean).
    det_j : ndarray, shape (R, T+1)
        ``det J`` at the true position.
    converged : ndarray of bool, shape (R, T)
        False where the controller's solver hit its iteration limit.
    decision_seconds : ndarray, shape (n_chunks, T)
        Wall time of each batched control decision.
    controller : str
    alpha : float
    """

    states: FloatArray
    nominal: FloatArray
    deltas: FloatArray
    estimates: FloatArray
    det_j: FloatArray
    converged: NDArray[np.bool_]
    decision_seconds: FloatArray
    controller: str
    alpha: float

    @property
    def controls(self) -> FloatArray:
        """Applied inputs ``u_t = pi_t + delta_t``, shape ``(R, T, 2)``."""
        return self.nominal + self.deltas

    @property
    def runs(self) -> int:
        return int(self.states.shape[0])

    @property
    def steps(self) -> int:
        return int(self.deltas.shape[1])


def rollout(
    plant: Plant,
    controller: Controller,
    adversary: ParticleFilter,
    start: ArrayLike,
    runs: int = 100,
    seed: int = 0,
    self_localization_std: float = 0.0,
    chunk_runs: int | None = None,
    progress: Callable[[int], None] | None = None,
    workers: int | None = None,
) -> Rollout:
    """Run ``runs`` closed-loop Monte Carlo runs of one controller.

    Parameters
    ----------
    plant : Plant
        Network, dynamics, nominal policy and number of steps ``T``.
    controller : Controller
    adversary : ParticleFilter
        The adversary's filter; the agent's emulation of it is the same filter (footnote 3).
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
        Called with the number of runs finished after each chunk.
    workers : int, optional
        Threads that run the chunks (default: the machine's cores). Results do not depend on it.

    Returns
    -------
    Rollout
    """
    if isinstance(runs, bool) or not isinstance(runs, int | np.integer) or runs < 1:
        raise ValidationError("runs", runs, "must be a positive integer")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValidationError("seed", seed, "must be a non-negative integer")
    start = np.asarray(start, dtype=float).reshape(-1)
    if start.shape != (4,):
        raise ValidationError("start", start, "must have 4 entries (px, py, vx, vy)")
    require_finite("start", start)
    require_finite("self_localization_std", self_localization_std)
    if self_localization_std < 0:
        raise ValidationError("self_localization_std", self_localization_std, "must be >= 0")
    sizes = block_sizes(runs)
    seeds = np.random.SeedSequence(int(seed)).spawn(len(sizes))
    per_chunk = max(1, (chunk_runs or default_chunk_runs(runs, adversary.n_particles)) // RUN_BLOCK)
    chunks = [range(k, min(k + per_chunk, len(sizes))) for k in range(0, len(sizes), per_chunk)]
    workers = workers or default_workers(len(chunks))

    def one(chunk: range) -> dict[str, FloatArray]:
        return _rollout_chunk(
            plant,
            controller,
            adversary,
            start,
            [sizes[b] for b in chunk],
            [seeds[b] for b in chunk],
            self_localization_std,
        )

    parts: list[dict[str, FloatArray]] = [{} for _ in chunks]
    if workers == 1:
        for k, chunk in enumerate(chunks):
            parts[k] = one(chunk)
            if progress is not None:
                progress(sum(sizes[b] for b in chunk))
    else:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(one, chunk): k for k, chunk in enumerate(chunks)}
            for future in as_completed(futures):
                k = futures[future]
                parts[k] = future.result()
                if progress is not None:
                    progress(sum(sizes[b] for b in chunks[k]))
    fields = {
        name: np.concatenate([p[name] for p in parts])
        for name in parts[0]
        if name != "decision_seconds"
    }
    return Rollout(
        decision_seconds=np.stack([p["decision_seconds"] for p in parts]),
        controller=controller.name,
        alpha=float(controller.settings.alpha),
        **fields,
    )


def _rollout_chunk(
    plant: Plant,
    controller: Controller,
    adversary: ParticleFilter,
    start: FloatArray,
    sizes: list[int],
    seeds: list[np.random.SeedSequence],
    self_std: float,
) -> dict[str, FloatArray]:
    steps = plant.steps
    net, dyn = plant.network, plant.dynamics
    runs = sum(sizes)
    children = [s.spawn(5) for s in seeds]  # disturbance, measurement, filter, controller, self

    def streams(which: int) -> RunStreams:
        return RunStreams([np.random.default_rng(c[which]) for c in children], sizes)

    disturbance = streams(0).standard_normal((runs, steps, 4))
    meas_noise = streams(1).standard_normal((runs, steps, net.n_nodes))
    filter_seeds = [c[2].spawn(steps + 1) for c in children]
    filter_rngs = [
        RunStreams([np.random.default_rng(f[t]) for f in filter_seeds], sizes)
        for t in range(steps + 1)
    ]
    ctrl_rng = streams(3)
    self_err = self_std * streams(4).standard_normal((runs, steps, 4))

    states = np.empty((runs, steps + 1, 4))
    estimates = np.empty((runs, steps + 1, 4))
    nominal = np.empty((runs, steps, 2))
    deltas = np.empty((runs, steps, 2))
    converged = np.ones((runs, steps), dtype=bool)
    decision_seconds = np.empty(steps)

    states[:, 0] = start
    belief = adversary.init(filter_rngs[0], runs)
    estimates[:, 0] = adversary.estimate(belief)
    memory = None
    for t in range(steps):
        x = states[:, t]
        own = x + self_err[:, t]
        pi_t = plant.policy(t, own)
        x_ce = estimates[:, t] if controller.settings.certainty_equivalent == "adversary" else own
        tic = time.perf_counter()
        decision = controller.decide(plant, t, x_ce, pi_t, ctrl_rng, memory, belief)
        decision_seconds[t] = time.perf_counter() - tic
        memory = decision.memory
        if decision.converged is not None:
            converged[:, t] = decision.converged
        nominal[:, t] = pi_t
        deltas[:, t] = decision.delta
        u = pi_t + decision.delta
        states[:, t + 1] = dyn.step(x, u, disturbance[:, t])
        ranges = net.sample(states[:, t + 1, :2], noise=meas_noise[:, t])
        belief = adversary.step(belief, adversary.filter_input(u, pi_t), ranges, filter_rngs[t + 1])
        estimates[:, t + 1] = adversary.estimate(belief)
    det_j = net.det_fim(states[..., :2])
    return {
        "states": states,
        "nominal": nominal,
        "deltas": deltas,
        "estimates": estimates,
        "det_j": det_j,
        "converged": converged,
        "decision_seconds": decision_seconds,
    }
