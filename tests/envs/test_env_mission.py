"""The environments with a mission: the rollout's mission filter, ``deviation`` and ``arrived``."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from locsec.config.scenario import letter_scenario
from locsec.control.base import ControllerSettings, Decision
from locsec.envs import SecrecyEnv, SecrecyVectorEnv
from locsec.sim.metrics import arrived, deviation_per_run
from locsec.sim.rollout import rollout

PARTICLES = 100
RUNS = 20
#: A goal 6 m past the letter's nominal end with a box D = 0.1: about a third of the runs reach
#: it within 1 m (mixed outcomes, so that ``arrived`` is tested both ways).
FAR = {"mission.arrive_within": 1.0, "mission.goal": [30.5, 8.7], "controller.d_max": 0.1}


class Replay:
    """A controller that returns given deltas ``(R, T, 2)``, with the box of the scenario."""

    name = "replay"

    def __init__(self, deltas: np.ndarray, d_max: float) -> None:
        self.deltas = deltas
        self.settings = ControllerSettings(d_max=d_max)

    def decide(self, plant, t, x_ce, nominal, rng, memory=None, belief=None):
        return Decision(self.deltas[:, t].copy())


def _letter_goal() -> np.ndarray:
    """The letter's nominal noise-free end point, written out (eq. (2), dt = 1, from rest at
    the origin; pi = (0.5, 0.5) for t < 6, then (0.9, -1.8)): the mission's default goal."""
    p, v = np.zeros(2), np.zeros(2)
    for t in range(10):
        p, v = p + v, v + (np.array([0.5, 0.5]) if t < 6 else np.array([0.9, -1.8]))
    return p


def _run(env, actions, seed):
    """Step the vector env through ``actions`` ``(R, T, 2)``; the info of every step."""
    _, first = env.reset(seed=seed)
    infos = [first]
    for t in range(actions.shape[1]):
        infos.append(env.step(actions[:, t])[4])
    return infos


@pytest.mark.parametrize("updates", [{"mission.arrive_within": 3.0}, FAR], ids=["near", "far"])
def test_mission_episodes_are_the_rollouts(updates):
    # was: the environment ignored the mission (only the safety filter was applied)
    scenario = letter_scenario().with_updates(updates)
    env = SecrecyVectorEnv(RUNS, scenario, n_particles=PARTICLES)
    setup = env.setup
    assert setup.plant.mission is not None
    bound = setup.action_bound
    actions = np.random.default_rng(3).uniform(-bound, bound, (RUNS, setup.steps, 2))
    infos = _run(env, actions, seed=4)
    ref = rollout(
        setup.plant,
        Replay(actions, setup.scenario.controller.d_max),
        setup.adversary,
        setup.start,
        runs=RUNS,
        seed=4,
    )
    states = np.stack([i["state"] for i in infos], axis=1)
    np.testing.assert_array_equal(states, ref.states)
    np.testing.assert_array_equal(np.stack([i["delta"] for i in infos[1:]], axis=1), ref.deltas)
    assert not np.allclose(ref.deltas, np.clip(actions, -bound, bound))  # the filter acted
    # The last step's mission report is the rollout's metrics of the same runs.
    np.testing.assert_allclose(infos[-1]["deviation"], deviation_per_run(ref), rtol=1e-12)
    assert infos[-1]["arrived"].mean() == arrived(ref)


@pytest.mark.parametrize("updates", [{"mission.arrive_within": 3.0}, FAR], ids=["near", "far"])
def test_deviation_and_arrived(updates):
    scenario = letter_scenario().with_updates(updates)
    env = SecrecyVectorEnv(RUNS, scenario, n_particles=PARTICLES)
    setup = env.setup
    mission = setup.plant.mission
    bound = setup.action_bound
    actions = np.random.default_rng(5).uniform(-bound, bound, (RUNS, setup.steps, 2))
    infos = _run(env, actions, seed=8)
    # The nominal twin, independently: the same episodes with no change (the same disturbance
    # and own-estimate errors; the adversary's filters do not act on the path), kept to the
    # mission without a box (the rollout's twin: Rollout.twin).
    unboxed = scenario.with_updates({"controller.d_max": float("inf")})
    twin = _run(SecrecyVectorEnv(RUNS, unboxed, n_particles=PARTICLES), 0 * actions, seed=8)
    path = np.stack([i["state"][:, :2] for i in infos], axis=1)
    twin_path = np.stack([i["state"][:, :2] for i in twin], axis=1)
    gap = np.linalg.norm(path - twin_path, axis=-1)
    running = np.maximum.accumulate(gap, axis=1)
    got = np.stack([i["deviation"] for i in infos], axis=1)
    np.testing.assert_allclose(got, running, rtol=1e-12, atol=1e-12)
    assert (np.diff(got, axis=1) > 0).any() and (gap[:, -1] < got[:, -1]).any()  # a real max
    np.testing.assert_array_equal(np.stack([i["deviation"] for i in twin], axis=1), 0.0)
    # arrived: ||p_T - goal|| <= arrive_within at the final step; False before it.
    goal = np.array(updates.get("mission.goal", _letter_goal()))
    np.testing.assert_allclose(mission.goal, goal, atol=1e-12)
    near = np.linalg.norm(path[:, -1] - goal, axis=-1) <= mission.arrive_within
    np.testing.assert_array_equal(infos[-1]["arrived"], near)
    assert infos[-1]["arrived"].dtype == np.bool_
    for info in infos[:-1]:
        assert not info["arrived"].any()
    if updates is FAR:
        assert near.any() and not near.all()  # both outcomes occur
    else:
        assert near.all()


def test_single_env_reports_the_mission_and_only_with_one():
    scenario = letter_scenario().with_updates(FAR)
    vec = SecrecyVectorEnv(RUNS, scenario, n_particles=PARTICLES)
    actions = np.random.default_rng(5).uniform(-0.1, 0.1, (RUNS, 10, 2))
    last = _run(vec, actions, seed=8)[-1]
    single = SecrecyEnv(scenario, n_particles=PARTICLES)
    _, info = single.reset(seed=8)
    assert info["deviation"] == 0.0 and info["arrived"] is False
    for t in range(10):
        _, _, terminated, _, info = single.step(actions[0, t])
    assert terminated
    assert info["deviation"] == last["deviation"][0]
    assert info["arrived"] is bool(last["arrived"][0])
    free = SecrecyEnv("letter", n_particles=PARTICLES).reset(seed=0)[1]
    assert "deviation" not in free and "arrived" not in free
