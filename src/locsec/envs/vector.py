"""Many episodes at once: a Gymnasium ``VectorEnv`` that is one batched rollout.

``SecrecyVectorEnv(num_envs=B)`` steps ``B`` episodes of :class:`~locsec.envs.secrecy.SecrecyEnv`
as one batch of ``R = B`` runs: one particle filter over ``(B, N, 4)`` particles for the
adversary and one for the agent's emulation, one call of the dynamics, the measurement model and
``det J`` per step; no per-episode Python loop (the random streams loop over blocks of 10 runs,
as :func:`locsec.sim.rollout.rollout` does). A batch seeded with ``reset(seed=s)`` and driven by
actions ``(B, T, 2)`` is bit for bit ``rollout(..., runs=B, seed=s)`` with those deltas.

``gymnasium.make_vec("locsec/Secrecy-v0", num_envs=B, vectorization_mode="vector_entry_point")``
builds it (after ``import locsec.envs``).

Chunks and threads
------------------
As in the rollout, the batch is split into chunks of whole blocks of at most
:data:`locsec.sim.rollout.PARTICLE_BUDGET` particles (``B N`` up to 2^19: one chunk; the filter's
arrays of a larger batch fall out of cache: one step of 256 x 8000 bootstrap particles took 1.45
times as long in one chunk as in four of 64 runs), stepped one after
the other, or by ``workers`` threads (NumPy releases the GIL in its kernels; ``workers=2`` splits
the batch into at least two chunks). Chunking only groups blocks: results do not depend on it.

Autoreset
---------
Every episode lasts the scenario's ``T`` steps, so the ``B`` episodes end together and restart
together. ``autoreset_mode`` (``metadata["autoreset_mode"]``):

- ``AutoresetMode.NEXT_STEP`` (default, Gymnasium's): the step after the one that returned
  ``terminated`` resets every episode and ignores its actions; it returns the first
  observations, rewards 0 and ``terminated = truncated = False``;
- ``AutoresetMode.DISABLED``: stepping a finished batch raises ``ResetNeeded``; call ``reset()``
  (``options={"reset_mask": m}`` is accepted only with every entry of ``m`` True, since the
  episodes of one batch share their random-stream blocks).

A new batch after an autoreset, or after ``reset()`` without a seed, takes its seed from the
vector environment's ``np_random`` (seeded by the last ``reset(seed=...)``). Seeds are one
integer per batch (a list of per-episode seeds is refused: the episodes are one rollout).

``info`` has the single environment's keys as arrays with leading axis ``B``, each with its
Gymnasium mask ``_key`` (all True).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from locsec.adversary import FilterState
from locsec.config.scenario import Scenario
from locsec.core.streams import RUN_BLOCK, RunStreams, block_sizes
from locsec.envs.secrecy import (
    SEED_HIGH,
    Episodes,
    Reward,
    action_space,
    check_actions,
    check_memory,
    check_reset_options,
    check_seed,
    make_setup,
    observation_space,
)
from locsec.errors import ValidationError
from locsec.sim.rollout import PARTICLE_BUDGET

__all__ = ["SecrecyVectorEnv"]

FloatArray = NDArray[np.float64]
_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED)


class SecrecyVectorEnv(VectorEnv):
    """``B`` episodes of ``locsec/Secrecy-v0`` as one batched rollout (module docstring).

    Parameters
    ----------
    num_envs : int
        Episodes ``B`` stepped together.
    scenario : str, path or Scenario
    reward, alpha, n_particles, action_bound, emulation, self_localization_std, pcrb
        As in :func:`locsec.envs.secrecy.make_setup`.
    autoreset_mode : AutoresetMode or str
        ``NEXT_STEP`` (default) or ``DISABLED``.
    workers : int
        Threads stepping the chunks (default 1; results do not depend on it).
    chunk_runs : int, optional
        Episodes per chunk (rounded down to whole blocks of 10; default: the most whose
        particles fit in ``PARTICLE_BUDGET``). Results do not depend on it.
    render_mode : None
    """

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | Path | Scenario = "letter",
        *,
        reward: Reward = "det_j",
        alpha: float | None = None,
        n_particles: int | None = None,
        action_bound: float | None = None,
        emulation: str | None = None,
        self_localization_std: float | None = None,
        pcrb: bool | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        workers: int = 1,
        chunk_runs: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        for name, value in (
            ("num_envs", num_envs),
            ("workers", workers),
            ("chunk_runs", chunk_runs),
        ):
            if value is None and name == "chunk_runs":
                continue
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValidationError(name, value, "must be a positive integer")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            mode = None
        if mode not in _MODES:
            raise ValidationError(
                "autoreset_mode", autoreset_mode, "must be AutoresetMode.NEXT_STEP or DISABLED"
            )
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
        check_memory(self.setup, int(num_envs))
        self.plant = self.setup.plant
        self.num_envs = int(num_envs)
        self.metadata = {"autoreset_mode": mode, "render_modes": []}
        self.render_mode = None
        self.single_observation_space = observation_space(self.setup)
        self.single_action_space = action_space(self.setup)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._sizes = block_sizes(self.num_envs)
        self._groups = _chunk_blocks(
            self._sizes, self.setup.adversary.n_particles, int(workers), chunk_runs
        )
        self._offsets = np.cumsum([0] + [sum(self._sizes[b] for b in g) for g in self._groups])
        self._pool = ThreadPoolExecutor(int(workers)) if workers > 1 else None
        self._chunks: list[Episodes] | None = None
        self._autoreset = False

    # -- the agent-side state a controller may use ----------------------------------------------
    @property
    def emulated_belief(self) -> FilterState:
        """The agent's emulated filter state of every episode (particles ``(B, N, 4)``).

        The filter's own state type (e.g. the Rao-Blackwellised filter's), every field
        batched over the episodes.
        """
        chunks = self._require_batch()
        states = [c.emu_belief for c in chunks]
        if len(states) == 1:
            return states[0]
        return type(states[0])(*(np.concatenate(field) for field in zip(*states, strict=True)))

    @property
    def controller_rng(self) -> RunStreams:
        """The rollout's controller stream of this batch (for randomised baselines)."""
        chunks = self._require_batch()
        gens = [g for c in chunks for g in c.controller_rng.generators]
        return RunStreams(gens, self._sizes)

    def _require_batch(self) -> list[Episodes]:
        if self._chunks is None:
            raise gymnasium.error.ResetNeeded("call reset() before using the environment")
        return self._chunks

    # -- the VectorEnv API -----------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        if seed is not None:
            seed = check_seed(seed)  # one integer: a list of seeds is refused here
        mask = check_reset_options(options, ("reset_mask",)).get("reset_mask")
        if mask is not None and not np.all(np.asarray(mask, dtype=bool)):
            raise ValidationError(
                "options.reset_mask", mask, "must be all True (the episodes reset together)"
            )
        super().reset(seed=seed)
        return self._new_batch(seed)

    def _new_batch(self, seed: int | None) -> tuple[dict[str, Any], dict[str, Any]]:
        batch_seed = seed if seed is not None else int(self.np_random.integers(SEED_HIGH))
        seeds = np.random.SeedSequence(batch_seed).spawn(len(self._sizes))

        def build(group: list[int]) -> Episodes:
            return Episodes(self.setup, [self._sizes[b] for b in group], [seeds[b] for b in group])

        self._chunks = self._map(build, self._groups)
        self._autoreset = False
        return self._observation(), self._info([c.info() for c in self._chunks])

    def step(
        self, actions: FloatArray
    ) -> tuple[dict[str, Any], FloatArray, NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        chunks = self._require_batch()
        falses = np.zeros(self.num_envs, dtype=np.bool_)
        done = chunks[0].done
        if done:
            if not self._autoreset:
                raise gymnasium.error.ResetNeeded("the episodes are over: call reset()")
            obs, info = self._new_batch(None)
            return obs, np.zeros(self.num_envs), falses, falses.copy(), info
        delta = check_actions(actions, self.num_envs, self.setup.action_bound, "actions")
        off = self._offsets
        results = self._map(
            lambda k: chunks[k].step(delta[off[k] : off[k + 1]]), range(len(chunks))
        )
        reward = _cat([r for r, _ in results])
        done = chunks[0].done
        terminated = np.full(self.num_envs, done, dtype=np.bool_)
        self._autoreset = done and self.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        return self._observation(), reward, terminated, falses, self._info([i for _, i in results])

    def close_extras(self, **kwargs: Any) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    # -- chunks --------------------------------------------------------------------------------
    def _map(self, fn: Any, items: Any) -> list[Any]:
        """``[fn(x) for x in items]``, by the worker threads when there are several."""
        if self._pool is None or len(items) == 1:
            return [fn(x) for x in items]
        return list(self._pool.map(fn, items))

    def _observation(self) -> dict[str, Any]:
        parts = [c.observation() for c in self._require_batch()]
        return {key: _cat([p[key] for p in parts]) for key in parts[0]}

    def _info(self, parts: list[dict[str, FloatArray]]) -> dict[str, Any]:
        out: dict[str, Any] = {key: _cat([p[key] for p in parts]) for key in parts[0]}
        for key in parts[0]:  # Gymnasium's mask: every episode has every key
            out["_" + key] = np.ones(self.num_envs, dtype=np.bool_)
        return out


def _cat(arrays: list[Any]) -> Any:
    """Concatenate along the episodes (no copy for one chunk)."""
    return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)


def _chunk_blocks(
    sizes: list[int], n_particles: int, workers: int, chunk_runs: int | None
) -> list[list[int]]:
    """Groups of consecutive block indices: whole blocks of at most ``chunk_runs`` episodes
    (default: the most within ``PARTICLE_BUDGET`` particles), at least ``workers`` groups."""
    if chunk_runs is None:
        chunk_runs = PARTICLE_BUDGET // max(1, n_particles)
    per = max(1, chunk_runs // RUN_BLOCK)
    if workers > 1:
        per = min(per, max(1, -(-len(sizes) // workers)))
    return [list(range(k, min(k + per, len(sizes)))) for k in range(0, len(sizes), per)]
