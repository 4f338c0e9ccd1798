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

How
---
One timed unit is a whole episode cycle: the ``T = 10`` steps and the autoreset step that
follows (both vector environments reset on the next step, Gymnasium's default), with uniform
random actions drawn beforehand (the same for both). After one untimed warm-up cycle each, the
three are timed in turn, ``repeats`` times (interleaved, so that they share the machine's load);
the medians are reported, with the ratio of each repeat. All run side by side in one process.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

import gymnasium
import numpy as np

from common import write_results
from locsec.envs import SecrecyEnv, SecrecyVectorEnv

TARGET_RATIO = 50.0


def cycle(env: Any, actions: np.ndarray) -> None:
    """Step ``env`` through one episode and its autoreset step."""
    for a in actions:
        env.step(a)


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
    times: dict[str, list[float]] = {name: [] for name in envs}
    for env in envs.values():  # warm-up cycle
        cycle(env, actions)
    for _ in range(repeats):  # interleaved, so that all three see the same machine load
        for name, env in envs.items():
            tic = time.perf_counter()
            cycle(env, actions)
            times[name].append(time.perf_counter() - tic)
    for name, seconds in times.items():
        row[f"{name}_cycle_seconds"] = float(np.median(seconds))
        row[f"{name}_steps_per_second"] = episodes * steps / float(np.median(seconds))
    row["ratio"] = row["vector_steps_per_second"] / row["sync_steps_per_second"]
    row["ratio_per_repeat"] = [s / v for v, s in zip(times["vector"], times["sync"], strict=True)]
    row["meets_target"] = bool(row["ratio"] >= TARGET_RATIO)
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
            f"{row['ratio_2_threads']:6.1f}x)"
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
