"""The vector environment against the rollout it steps, and against ``SyncVectorEnv``.

What is measured
----------------
Both sides run the same transition (:class:`locsec.sim.step.ClosedLoop`) on the letter
scenario; the vector environment (:class:`locsec.envs.SecrecyVectorEnv`) adds its per-step
reporting (reward, ``det J``, observation and info arrays) and the Python of a ``step`` call.

(a) ``rollout``: ``B = 256`` episodes with ``N = 2000`` particles (the letter's default). One
    episode of the vector environment (``reset(seed)`` and ``T`` steps of given actions) against
    :func:`locsec.sim.rollout.rollout` of the same ``B`` runs and seed with a controller that
    replays the same actions (so neither side spends time deciding; the rollout also records
    every step and smooths the adversary's track at the end, its own cost). Both in one thread
    (``workers=1``) and in one chunk of ``B`` runs (the vector environment's default here,
    ``B N`` within its particle budget; the replaying controller needs it).
    Particle-steps per second ``= B T N / seconds``; ratio = vector over rollout (target: at
    least 0.8). The benchmark checks that both give the same final states (one computation).
(b) ``sync``: ``B = 256`` episodes with ``N = 10`` particles. Environment steps per second
    (``B T`` over the wall time of one cycle: ``T`` steps and the autoreset step that follows)
    of the vector environment against ``gymnasium.vector.SyncVectorEnv`` over ``B`` single
    environments (a Python loop over the episodes); ratio = vector over sync (target: at
    least 50).

How
---
Actions uniform in the action box, drawn beforehand, the same for both sides. One untimed
warm-up each, which also sizes a timed unit (repeated until it lasts at least
``MIN_UNIT_SECONDS``); then the two sides are timed in turn, ``repeats`` units each
(interleaved, so that they share the machine's load). Medians of the per-unit times, and the
ratio of each repeat.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Callable
from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode

from common import write_results
from locsec.control.base import ControllerSettings, Decision
from locsec.core.streams import RUN_BLOCK
from locsec.envs import SecrecyEnv, SecrecyVectorEnv
from locsec.sim.rollout import rollout

TARGET_ROLLOUT = 0.8
TARGET_SYNC = 50.0
#: A timed unit repeats its call until it lasts at least this long (a 30 ms cycle alone is noise).
MIN_UNIT_SECONDS = 0.25


class Replay:
    """A controller that returns given deltas ``(R, T, 2)``: the environment's actions."""

    name = "replay"

    def __init__(self, deltas: np.ndarray, d_max: float) -> None:
        self.deltas = deltas
        self.settings = ControllerSettings(d_max=d_max)

    def decide(self, plant: Any, t: int, *args: Any, **kwargs: Any) -> Decision:
        return Decision(self.deltas[:, t].copy())


def interleaved(sides: dict[str, Callable[[], Any]], repeats: int) -> dict[str, list[float]]:
    """Per-call seconds of each side: warm-up, then ``repeats`` timed units taken in turn."""
    per_unit: dict[str, int] = {}
    for name, fn in sides.items():
        tic = time.perf_counter()
        fn()
        per_unit[name] = max(1, math.ceil(MIN_UNIT_SECONDS / (time.perf_counter() - tic)))
    times: dict[str, list[float]] = {name: [] for name in sides}
    for _ in range(repeats):
        for name, fn in sides.items():
            tic = time.perf_counter()
            for _ in range(per_unit[name]):
                fn()
            times[name].append((time.perf_counter() - tic) / per_unit[name])
    return times


def against_rollout(scenario: str, episodes: int, particles: int, repeats: int, seed: int) -> dict:
    """(a): one episode of the vector environment against the rollout of the same runs."""
    env = SecrecyVectorEnv(
        episodes, scenario, n_particles=particles, autoreset_mode=AutoresetMode.DISABLED
    )
    setup = env.setup
    steps, bound = setup.steps, setup.action_bound
    actions = np.random.default_rng(seed).uniform(-bound, bound, (episodes, steps, 2))
    replay = Replay(actions, setup.scenario.controller.d_max)

    def vector() -> np.ndarray:
        info = env.reset(seed=seed)[1]
        for t in range(steps):
            info = env.step(actions[:, t])[4]
        return info["state"]

    def reference() -> np.ndarray:
        return rollout(
            setup.plant,
            replay,
            setup.adversary,
            setup.start,
            episodes,
            seed,
            chunk_runs=-(-episodes // RUN_BLOCK) * RUN_BLOCK,  # whole blocks: one chunk
            workers=1,
        ).states[:, -1]

    same = bool(np.array_equal(vector(), reference()))
    if not same:
        raise AssertionError("the vector environment and the rollout differ")
    times = interleaved({"vector": vector, "rollout": reference}, repeats)
    work = episodes * steps * setup.adversary.n_particles
    row: dict[str, Any] = {
        "episodes": episodes,
        "particles": setup.adversary.n_particles,
        "filter": type(setup.adversary).__name__,
        "same_final_states": same,
    }
    for name, seconds in times.items():
        row[f"{name}_seconds"] = float(np.median(seconds))
        row[f"{name}_particle_steps_per_second"] = work / float(np.median(seconds))
    row["ratio"] = row["rollout_seconds"] / row["vector_seconds"]
    row["ratio_per_repeat"] = [
        r / v for v, r in zip(times["vector"], times["rollout"], strict=True)
    ]
    row["target"] = TARGET_ROLLOUT
    row["meets_target"] = bool(row["ratio"] >= TARGET_ROLLOUT)
    env.close()
    return row


def against_sync(scenario: str, episodes: int, particles: int, repeats: int, seed: int) -> dict:
    """(b): the vector environment against ``SyncVectorEnv`` over the single environment."""
    vector = SecrecyVectorEnv(episodes, scenario, n_particles=particles)
    sync = gymnasium.vector.SyncVectorEnv(
        [lambda: SecrecyEnv(scenario, n_particles=particles) for _ in range(episodes)]
    )
    steps, bound = vector.setup.steps, vector.setup.action_bound
    actions = np.random.default_rng(seed).uniform(-bound, bound, (steps + 1, episodes, 2))
    for env in (vector, sync):
        env.reset(seed=seed)

    def cycle(env: Any) -> Callable[[], None]:
        def run() -> None:
            for a in actions:  # T steps and the autoreset step
                env.step(a)

        return run

    times = interleaved({"vector": cycle(vector), "sync": cycle(sync)}, repeats)
    row: dict[str, Any] = {
        "episodes": episodes,
        "particles": vector.setup.adversary.n_particles,
        "filter": type(vector.setup.adversary).__name__,
    }
    for name, seconds in times.items():
        row[f"{name}_cycle_seconds"] = float(np.median(seconds))
        row[f"{name}_steps_per_second"] = episodes * steps / float(np.median(seconds))
    row["ratio"] = row["sync_cycle_seconds"] / row["vector_cycle_seconds"]
    row["ratio_per_repeat"] = [s / v for v, s in zip(times["vector"], times["sync"], strict=True)]
    row["target"] = TARGET_SYNC
    row["meets_target"] = bool(row["ratio"] >= TARGET_SYNC)
    for env in (vector, sync):
        env.close()
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="letter")
    parser.add_argument("--episodes", type=int, default=256)
    parser.add_argument("--rollout-particles", type=int, default=2000)
    parser.add_argument("--sync-particles", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="one repeat, 32 episodes")
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args(argv)
    episodes, repeats = (32, 1) if args.quick else (args.episodes, args.repeats)
    load = os.getloadavg()[0]
    a = against_rollout(args.scenario, episodes, args.rollout_particles, repeats, args.seed)
    print(
        f"(a) B = {a['episodes']}, N = {a['particles']}: vector "
        f"{a['vector_particle_steps_per_second']:.3g} particle-steps/s, rollout "
        f"{a['rollout_particle_steps_per_second']:.3g}, ratio {a['ratio']:.2f} "
        f"(target {TARGET_ROLLOUT})"
    )
    b = against_sync(args.scenario, episodes, args.sync_particles, repeats, args.seed)
    print(
        f"(b) B = {b['episodes']}, N = {b['particles']}: vector "
        f"{b['vector_steps_per_second']:.0f} steps/s, sync {b['sync_steps_per_second']:.0f}, "
        f"ratio {b['ratio']:.1f} (target {TARGET_SYNC:g})"
    )
    out = {
        "gymnasium": gymnasium.__version__,
        "load_average_1min": load,
        "scenario": args.scenario,
        "repeats": repeats,
        "seed": args.seed,
        "rollout": a,
        "sync": b,
    }
    if not args.no_write:
        print(write_results("vector_env", out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
