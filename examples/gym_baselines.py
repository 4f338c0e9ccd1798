"""locsec's controllers as baseline policies on the Gymnasium environment, against random ones.

Each policy plays the same 100 episodes of ``locsec/Secrecy-v0`` on the letter scenario (one
batched vector environment, seed 0: every policy sees the same disturbance and noise draws) and
is scored by its mean return (the reward is the letter's objective,
``-(||delta||^2 + alpha det J(p_{t+1}))`` with the scenario's ``alpha = 4.5``), the mean of
``det J`` over the mission's positions ``p_1 .. p_T``, and the adversary's mean position error.

- ``uniform random``: actions drawn uniformly from the action box (``action_space.sample()``);
- ``letter random``: the letter's random policy, ``N(-0.5, 0.25)`` and ``N(0, 0.01)`` changes;
- ``nominal``: no change (``delta = 0``);
- ``taylor``: the letter's controller, P2 (13);
- ``horizon``: the receding-horizon controller (5 steps).

Run: ``python examples/gym_baselines.py`` (needs ``pip install 'locsec[gym]'``; about 5 s).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import gymnasium
import numpy as np

import locsec.envs  # noqa: F401  (registers locsec/Secrecy-v0)
from locsec.envs import ControllerPolicy, SecrecyVectorEnv

EPISODES = 100
PARTICLES = 1000
SEED = 0


def evaluate(env: SecrecyVectorEnv, policy: Callable[[Any], np.ndarray]) -> dict[str, float]:
    """One batch of episodes: mean return, mean det J and adversary error over t = 1..T."""
    obs, _ = env.reset(seed=SEED)
    total = np.zeros(env.num_envs)
    det_j, error = [], []
    terminated = np.zeros(env.num_envs, bool)
    while not terminated.all():
        obs, reward, terminated, _, info = env.step(policy(obs))
        total += reward
        det_j.append(info["det_j"])
        error.append(info["adversary_error"])
    return {
        "return": float(total.mean()),
        "return_se": float(total.std(ddof=1) / np.sqrt(env.num_envs)),
        "det_j": float(np.mean(det_j)),
        "error": float(np.mean(error)),
    }


def main() -> None:
    # One episode through gymnasium.make, the way an RL library would see it.
    single = gymnasium.make("locsec/Secrecy-v0", scenario="letter", n_particles=PARTICLES)
    taylor = ControllerPolicy(single, "taylor")
    obs, _ = single.reset(seed=SEED)
    episode_return, done = 0.0, False
    while not done:
        obs, reward, done, _, info = single.step(taylor(obs))
        episode_return += reward
    print("observation keys:", sorted(obs), "| action space:", single.action_space)
    print(f"one taylor episode: return {episode_return:.3f}, final det J {info['det_j']:.3f}")

    env = SecrecyVectorEnv(EPISODES, "letter", n_particles=PARTICLES)
    env.action_space.seed(SEED)
    policies: dict[str, Callable[[Any], np.ndarray]] = {
        "uniform random": lambda obs: env.action_space.sample(),
        "letter random": ControllerPolicy(env, "random"),
        "nominal": ControllerPolicy(env, "nominal"),
        "taylor": ControllerPolicy(env, "taylor"),
        "horizon": ControllerPolicy(env, "horizon"),
    }
    print(
        f"\n{EPISODES} episodes of the letter scenario, {PARTICLES} particles, "
        f"alpha = {env.setup.alpha}, actions in [-{env.setup.action_bound}, "
        f"{env.setup.action_bound}]^2\n"
    )
    print(f"{'policy':>15} {'mean return':>18} {'mean det J':>11} {'adv. error (m)':>15} {'s':>6}")
    for name, policy in policies.items():
        tic = time.perf_counter()
        row = evaluate(env, policy)
        seconds = time.perf_counter() - tic
        print(
            f"{name:>15} {row['return']:9.3f} +- {row['return_se']:5.3f} "
            f"{row['det_j']:11.3f} {row['error']:15.3f} {seconds:6.2f}"
        )


if __name__ == "__main__":
    main()
