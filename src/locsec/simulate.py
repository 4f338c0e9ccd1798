"""Closed-loop Monte Carlo rollout: agent, adversary filter and controller, all runs at once.

Timing (Section III): at step ``t`` the agent forms its own estimate ``x_hat_t`` and the
certainty-equivalent state (the emulated adversary estimate ``x~_t`` or ``x_hat_t``), takes the
nominal input ``pi_t = pi(t, x_hat_t)`` and the change ``delta_t`` from the controller, and applies
``u_t = pi_t + delta_t``. The state moves by eq. (2); the adversary predicts, measures
``r_{t+1}`` by eq. (1) and updates its particle filter. ``det J`` is recorded at the true position
for ``t = 0 .. T``.

Randomness: runs are split into blocks of ``block_runs``; each block draws from its own
generators spawned from ``SeedSequence(seed)``: disturbances, measurement noise, the filter (one
child per step), the controller, and the agent's self-localisation error. Every controller sees the
same disturbance and measurement-noise draws for the same seed (common random numbers), and the
same seed gives bit-identical results.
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

__all__ = ["Rollout", "default_block_runs", "default_workers", "rollout"]

FloatArray = NDArray[np.float64]

#: Particles x runs per block by default: bounds the filter's memory (16 MiB a state array).
PARTICLE_BUDGET = 2**19
#: At most this many runs per block, so that a 100-run study has blocks for two cores.
MAX_BLOCK_RUNS = 50


def default_block_runs(runs: int, n_particles: int) -> int:
    """Runs per block: as many as fit ``PARTICLE_BUDGET`` particles, at least 1, at most 50.

    The block layout depends only on ``runs`` and ``n_particles`` (never on the number of
    threads), so results do not depend on how many workers run the blocks.
    """
    return max(1, min(runs, MAX_BLOCK_RUNS, PARTICLE_BUDGET // max(1, n_particles)))


def default_workers(n_blocks: int) -> int:
    """Threads for the blocks: the machine's cores (NumPy releases the GIL in its kernels)."""
    return max(1, min(n_blocks, os.cpu_count() or 1))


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
    decision_seconds : ndarray, shape (n_blocks, T)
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
    block_runs: int | None = None,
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
    block_runs : int, optional
        Runs per block (default :func:`default_block_runs`); part of the random-stream layout.
    progress : callable, optional
        Called with the number of runs finished after each block.
    workers : int, optional
        Threads that run the blocks (default: the machine's cores). Results do not depend on it.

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
    block = block_runs or default_block_runs(runs, adversary.n_particles)
    n_blocks = -(-runs // block)
    block_seeds = np.random.SeedSequence(int(seed)).spawn(n_blocks)
    sizes = [min(block, runs - k * block) for k in range(n_blocks)]
    workers = workers or default_workers(n_blocks)

    def one(k: int) -> dict[str, FloatArray]:
        return _rollout_block(
            plant, controller, adversary, start, sizes[k], block_seeds[k], self_localization_std
        )

    parts: list[dict[str, FloatArray]] = [{} for _ in range(n_blocks)]
    if workers == 1:
        for k in range(n_blocks):
            parts[k] = one(k)
            if progress is not None:
                progress(sizes[k])
    else:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(one, k): k for k in range(n_blocks)}
            for future in as_completed(futures):
                k = futures[future]
                parts[k] = future.result()
                if progress is not None:
                    progress(sizes[k])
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


def _rollout_block(
    plant: Plant,
    controller: Controller,
    adversary: ParticleFilter,
    start: FloatArray,
    runs: int,
    seed: np.random.SeedSequence,
    self_std: float,
) -> dict[str, FloatArray]:
    steps = plant.steps
    net, dyn = plant.network, plant.dynamics
    dist_seed, meas_seed, filt_seed, ctrl_seed, self_seed = seed.spawn(5)
    disturbance = np.random.default_rng(dist_seed).standard_normal((runs, steps, 4))
    meas_noise = np.random.default_rng(meas_seed).standard_normal((runs, steps, net.n_nodes))
    filter_rngs = [np.random.default_rng(s) for s in filt_seed.spawn(steps + 1)]
    ctrl_rng = np.random.default_rng(ctrl_seed)
    self_err = self_std * np.random.default_rng(self_seed).standard_normal((runs, steps, 4))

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
