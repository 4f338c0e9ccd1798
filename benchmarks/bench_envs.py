"""The batched Gymnasium vector environment against ``SyncVectorEnv`` over the single one.

What is measured
----------------
Environment steps per second (episodes x steps over wall time) of ``B = 256`` episodes of
``locsec/Secrecy-v0`` on the letter scenario, stepped

- ``vector``: by :class:`locsec.envs.SecrecyVectorEnv` (one batched rollout of ``R = B`` runs:
  one particle filter over ``(B, N, 4)`` particles for the adversary, one for the agent's
  emulation);
- ``sync``: by ``gymnasium.vector.SyncVectorEnv`` over ``B`` :class:`locsec.envs.SecrecyEnv`
  (a Python loop over the episodes, each stepping a filter of one run);

for the scenario's particle count (the default, 8000 for the letter) and smaller counts
(``n_particles``); ratio = vector over sync steps per second, both in one thread (target: at
least 50). ``vector_2_threads``: the vector environment with ``workers=2`` (its chunks stepped by
two threads), beside it, not in the ratio.

The ceiling: ``draws`` makes, on a fresh generator, the same number and shapes of random draws
as the vector environment made in one cycle (recorded from :class:`locsec.core.streams.RunStreams`:
every particle filter's process noise and resampling uniforms, the measurement noise, ...), and
nothing else. An implementation that draws those numbers with NumPy's ``Generator`` in one
thread (as the vector environment does: it is bit for bit the rollout) needs at least that
time, so ``ratio_ceiling`` = sync cycle / draws cycle bounds the ratio it can reach at that
particle count. (Not a bound for every conceivable generator: the rollout's independent PCG64
streams could be drawn interleaved in SIMD lanes; NumPy draws them one at a time.)

How
---
One cycle is a whole episode: the ``T = 10`` steps and the autoreset step that
follows (both vector environments reset on the next step, Gymnasium's default), with uniform
random actions drawn beforehand (the same for both). After one untimed warm-up cycle each
(which sets how many cycles one timed unit repeats: at least ``MIN_UNIT_SECONDS`` of them), the
three and the draws are timed in turn, ``repeats`` units each (interleaved, so that they share
the machine's load); the medians of the per-cycle times are reported, with the ratio of each
repeat. All run side by side in one process.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import Any

import gymnasium
import numpy as np

from common import write_results
from locsec.core.streams import RunStreams
from locsec.envs import SecrecyEnv, SecrecyVectorEnv

TARGET_RATIO = 50.0
#: A timed unit repeats the cycle until it lasts at least this long (a 30 ms cycle alone is noise).
MIN_UNIT_SECONDS = 0.25


def cycle(env: Any, actions: np.ndarray) -> None:
    """Step ``env`` through one episode and its autoreset step."""
    for a in actions:
        env.step(a)


def recorded_draws(env: Any, actions: np.ndarray) -> list[tuple[int, str, tuple[int, ...]]]:
    """The ``(block size, method, shape)`` of every draw ``env`` makes in one cycle."""
    calls: list[tuple[int, str, tuple[int, ...]]] = []
    original = RunStreams._fill

    def spy(self: RunStreams, method: str, size: Any) -> np.ndarray:
        shape = (size,) if isinstance(size, int | np.integer) else tuple(size)
        calls.extend((n, method, (n, *shape[1:])) for n in self.sizes)
        return original(self, method, size)

    RunStreams._fill = spy  # type: ignore[method-assign]
    try:
        cycle(env, actions)
    finally:
        RunStreams._fill = original  # type: ignore[method-assign]
    return calls


def replay(calls: list[tuple[int, str, tuple[int, ...]]], seed: int) -> None:
    """Make as many draws as ``calls`` of the same shapes, into fresh arrays, as ``RunStreams``
    does (one generator here: the cost per number is the same)."""
    gen = np.random.default_rng(seed)
    for _, method, shape in calls:
        getattr(gen, method)(out=np.empty(shape))


def measure(
    scenario: str, episodes: int, particles: int | None, repeats: int, seed: int
) -> dict[str, Any]:
    vector = SecrecyVectorEnv(episodes, scenario, n_particles=particles)
    threaded = SecrecyVectorEnv(episodes, scenario, n_particles=particles, workers=2)
    steps = vector.setup.steps
    n = vector.setup.adversary.n_particles

    def make() -> SecrecyEnv:
        return SecrecyEnv(scenario, n_particles=particles)

    sync = gymnasium.vector.SyncVectorEnv([make for _ in range(episodes)])
    bound = vector.setup.action_bound
    actions = np.random.default_rng(seed).uniform(-bound, bound, (steps + 1, episodes, 2))
    for env in (vector, threaded, sync):
        env.reset(seed=seed)
    row: dict[str, Any] = {
        "particles": n,
        "default": particles is None,
        "filter": type(vector.setup.adversary).__name__,
    }
    envs = {"vector": vector, "sync": sync, "vector_2_threads": threaded}
    times: dict[str, list[float]] = {name: [] for name in [*envs, "draws"]}
    cycles: dict[str, int] = {}
    for name, env in envs.items():  # warm-up cycle, which also sizes the timed unit
        tic = time.perf_counter()
        cycle(env, actions)
        cycles[name] = max(1, math.ceil(MIN_UNIT_SECONDS / (time.perf_counter() - tic)))
    draws = recorded_draws(vector, actions)
    row["draws_per_cycle"] = int(sum(int(np.prod(shape)) for _, _, shape in draws))
    tic = time.perf_counter()
    replay(draws, seed)
    cycles["draws"] = max(1, math.ceil(MIN_UNIT_SECONDS / (time.perf_counter() - tic)))
    row["cycles_per_timed_unit"] = cycles
    for _ in range(repeats):  # interleaved, so that all four see the same machine load
        for name, env in envs.items():
            tic = time.perf_counter()
            for _ in range(cycles[name]):
                cycle(env, actions)
            times[name].append((time.perf_counter() - tic) / cycles[name])
        tic = time.perf_counter()
        for _ in range(cycles["draws"]):
            replay(draws, seed)
        times["draws"].append((time.perf_counter() - tic) / cycles["draws"])
    for name, seconds in times.items():
        row[f"{name}_cycle_seconds"] = float(np.median(seconds))
        row[f"{name}_steps_per_second"] = episodes * steps / float(np.median(seconds))
    row["ratio"] = row["vector_steps_per_second"] / row["sync_steps_per_second"]
    row["ratio_per_repeat"] = [s / v for v, s in zip(times["vector"], times["sync"], strict=True)]
    row["meets_target"] = bool(row["ratio"] >= TARGET_RATIO)
    row["ratio_ceiling"] = row["sync_cycle_seconds"] / row["draws_cycle_seconds"]
    row["draws_share_of_vector"] = row["draws_cycle_seconds"] / row["vector_cycle_seconds"]
    row["ratio_2_threads"] = row["vector_2_threads_steps_per_second"] / row["sync_steps_per_second"]
    for env in (vector, threaded, sync):
        env.close()
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="letter")
    parser.add_argument("--episodes", type=int, default=256)
    parser.add_argument("--particles", type=int, nargs="*", default=[1000, 100, 10])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="one repeat, default and 100")
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args(argv)
    counts: list[int | None] = [None, *args.particles]
    repeats = args.repeats
    if args.quick:
        counts, repeats = [None, 100], 1
    rows = []
    for particles in counts:
        row = measure(args.scenario, args.episodes, particles, repeats, args.seed)
        rows.append(row)
        print(
            f"N = {row['particles']:>5}{' (default)' if row['default'] else '          '}: "
            f"vector {row['vector_steps_per_second']:9.0f} steps/s, "
            f"sync {row['sync_steps_per_second']:7.0f} steps/s, ratio {row['ratio']:6.1f}x "
            f"(2 threads: {row['vector_2_threads_steps_per_second']:9.0f} steps/s, "
            f"{row['ratio_2_threads']:6.1f}x); random draws alone "
            f"{row['draws_cycle_seconds']:.3f} s/cycle, ceiling {row['ratio_ceiling']:.1f}x"
        )
    out = {
        "gymnasium": gymnasium.__version__,
        "load_average_1min": os.getloadavg()[0],
        "scenario": args.scenario,
        "episodes": args.episodes,
        "repeats": repeats,
        "seed": args.seed,
        "target_ratio": TARGET_RATIO,
        "rows": rows,
    }
    if not args.no_write:
        print(write_results("envs", out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
