"""The Gymnasium environments: API conformance, seeding, the reward, one simulator with rollout."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402

import locsec.envs  # noqa: E402  (registers locsec/Secrecy-v0)
from conftest import LETTER_TEXT  # noqa: E402
from locsec.config.scenario import letter_scenario, parse_scenario  # noqa: E402
from locsec.control.base import ControllerSettings, Decision  # noqa: E402
from locsec.core import fisher  # noqa: E402
from locsec.envs import ControllerPolicy, SecrecyEnv, SecrecyVectorEnv  # noqa: E402
from locsec.envs.secrecy import DEFAULT_ACTION_BOUND  # noqa: E402
from locsec.errors import ValidationError  # noqa: E402
from locsec.sim.rollout import rollout  # noqa: E402

WAYPOINTS = str(Path(__file__).resolve().parents[2] / "scenarios" / "waypoints.toml")
#: Section IV of the letter: nodes, and the nominal schedule (0.5, 0.5) for t < 6, then
#: (0.9, -1.8); written out here, not read from the policy code.
LETTER_NODES = np.array([[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]])
PARTICLES = 200


class Replay:
    """A controller that returns given deltas ``(R, T, 2)``: the env's actions, for rollout."""

    name = "replay"

    def __init__(self, deltas: np.ndarray) -> None:
        self.deltas = deltas
        self.settings = ControllerSettings()

    def decide(self, plant, t, x_ce, nominal, rng, memory=None, belief=None):
        return Decision(self.deltas[:, t].copy())


def _episode(env, actions, seed):
    """Run one episode of a single env; stack what it returns."""
    obs, info = env.reset(seed=seed)
    rec = {k: [v] for k, v in obs.items()}
    rec.update({k: [v] for k, v in info.items()})
    rec["reward"], rec["nominal_used"], rec["terminated"] = [], [], []
    for t in range(actions.shape[0]):
        obs, reward, terminated, truncated, info = env.step(actions[t])
        assert truncated is False
        for k, v in obs.items():
            rec[k].append(v)
        for k in ("det_j", "adversary_error", "pcrb", "state", "estimate"):
            if k in rec:
                rec[k].append(info[k])
        rec["reward"].append(reward)
        rec["nominal_used"].append(info["nominal"])
        rec["terminated"].append(terminated)
    return {k: np.array(v) for k, v in rec.items()}


def _vector_episode(env, actions, seed):
    obs, info = env.reset(seed=seed)
    rec = {"state": [info["state"]], "adversary": [obs["adversary"]], "own": [obs["own"]]}
    rec.update({"estimate": [info["estimate"]], "det_j": [info["det_j"]], "pcrb": [info["pcrb"]]})
    rec["nominal"], rec["reward"] = [], []
    for t in range(actions.shape[1]):
        rec["nominal"].append(obs["nominal"])
        obs, reward, terminated, truncated, info = env.step(actions[:, t])
        for k in ("state", "estimate", "det_j", "pcrb"):
            rec[k].append(info[k])
        rec["adversary"].append(obs["adversary"])
        rec["own"].append(obs["own"])
        rec["reward"].append(reward)
    assert terminated.all() and not truncated.any()
    return {k: np.stack(v, axis=1) for k, v in rec.items()}


def _actions(shape, seed=1, scale=0.4):
    return np.random.default_rng(seed).uniform(-scale, scale, shape)


# -- Gymnasium's checker ------------------------------------------------------------------------
_SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.mark.parametrize(
    "scenario",
    ["letter", WAYPOINTS]
    + [
        str(_SCENARIOS / f"{n}.toml")
        for n in ("bearing", "rss", "unicycle", "uncertain_nodes", "keep_out")
    ],
    ids=["letter", "waypoints", "bearing", "rss", "unicycle", "uncertain_nodes", "keep_out"],
)
def test_check_env_passes(scenario):
    env = gymnasium.make("locsec/Secrecy-v0", scenario=scenario, n_particles=PARTICLES)
    with warnings.catch_warnings():
        # Advisory only: unbounded observation boxes, a letter action box wider than [-1, 1].
        warnings.simplefilter("ignore")
        check_env(env.unwrapped)
    assert isinstance(env.unwrapped, SecrecyEnv)


def test_pcrb_is_computed_when_asked():
    assert "pcrb" not in SecrecyEnv("letter", n_particles=10).reset(seed=0)[1]
    assert "pcrb" in SecrecyEnv("letter", n_particles=10, reward="posterior").reset(seed=0)[1]
    env = SecrecyEnv("letter", n_particles=10, pcrb=True)
    env.reset(seed=0)
    assert env.step(np.zeros(2))[4]["pcrb"] > 0


def test_spaces():
    env = SecrecyEnv("letter", n_particles=PARTICLES)
    assert env.action_space.shape == (2,)
    np.testing.assert_array_equal(env.action_space.high, DEFAULT_ACTION_BOUND)  # D = inf
    assert env.observation_space["t"].n == 11
    way = SecrecyEnv(WAYPOINTS, n_particles=PARTICLES)
    np.testing.assert_array_equal(way.action_space.high, 0.5)  # the file's d_max
    assert SecrecyEnv(WAYPOINTS, n_particles=10, action_bound=0.2).action_space.high[0] == 0.2
    assert SecrecyEnv(WAYPOINTS, n_particles=10, action_bound=9.0).action_space.high[0] == 0.5
    obs, _ = way.reset(seed=0)
    assert obs in way.observation_space and obs["t"] == 0
    assert obs["covariance"].shape == (4, 4)
    np.testing.assert_allclose(obs["covariance"], obs["covariance"].T, atol=1e-12)


# -- seeding ------------------------------------------------------------------------------------
def test_same_seed_identical_episode():
    actions = _actions((10, 2))
    a = _episode(SecrecyEnv("letter", n_particles=PARTICLES), actions, seed=5)
    b = _episode(SecrecyEnv("letter", n_particles=PARTICLES), actions, seed=5)
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    c = _episode(SecrecyEnv("letter", n_particles=PARTICLES), actions, seed=6)
    assert not np.array_equal(a["state"], c["state"])
    assert a["terminated"].tolist() == [False] * 9 + [True]


def test_unseeded_resets_follow_the_seeded_one():
    env, other = (SecrecyEnv("letter", n_particles=PARTICLES) for _ in range(2))
    env.reset(seed=3)
    other.reset(seed=3)
    first = [env.reset()[0]["adversary"] for _ in range(2)]
    second = [other.reset()[0]["adversary"] for _ in range(2)]
    np.testing.assert_array_equal(first, second)
    assert not np.array_equal(first[0], first[1])


# -- one simulator: an episode is a rollout ---------------------------------------------------
BOOTSTRAP = "letter+bootstrap"


@pytest.mark.parametrize(
    ("scenario", "std", "emulation"),
    [
        ("letter", 0.0, "independent"),
        (BOOTSTRAP, 0.0, "independent"),
        (WAYPOINTS, 0.1, "independent"),
        (WAYPOINTS, 0.1, "oracle"),
    ],
)
def test_episode_reproduces_rollout(scenario, std, emulation):
    if scenario == BOOTSTRAP:  # the bootstrap filter over (p, v) instead of the default
        scenario = letter_scenario().with_updates({"adversary.filter": "bootstrap"})
    env = SecrecyEnv(
        scenario, n_particles=PARTICLES, self_localization_std=std, emulation=emulation, pcrb=True
    )
    setup = env.setup
    actions = _actions((1, setup.steps, 2), scale=0.3)
    got = _episode(env, actions[0], seed=7)
    ref = rollout(
        setup.plant,
        Replay(actions),
        setup.adversary,
        setup.start,
        runs=1,
        seed=7,
        self_localization_std=std,
        emulation=emulation,
    )
    np.testing.assert_array_equal(got["state"], ref.states[0])
    np.testing.assert_array_equal(got["estimate"], ref.estimates[0])
    np.testing.assert_array_equal(got["adversary"], ref.emulated[0])
    np.testing.assert_array_equal(got["det_j"], ref.det_j[0])
    np.testing.assert_array_equal(got["nominal"][:-1], ref.nominal[0])
    np.testing.assert_array_equal(got["nominal_used"], ref.nominal[0])
    np.testing.assert_allclose(got["pcrb"], ref.pcrb[0], rtol=1e-12)
    error = np.linalg.norm(ref.estimates[0, :, :2] - ref.states[0, :, :2], axis=-1)
    np.testing.assert_allclose(got["adversary_error"], error, rtol=1e-14)
    # The agent's own estimate is the truth plus its error, drawn as the rollout draws it:
    # child 4 of the run's block for t < T; at T, child 5 after the emulated range noise
    # (independent) or the environment's child 8 (oracle).
    children = np.random.SeedSequence(7).spawn(1)[0].spawn(9)
    steps, nodes = setup.steps, setup.plant.network.n_nodes
    err = std * np.random.default_rng(children[4]).standard_normal((1, steps, 4))[0]
    if emulation == "independent":
        last_rng = np.random.default_rng(children[5])
        last_rng.standard_normal((1, steps, nodes))
    else:
        last_rng = np.random.default_rng(children[8])
    last = std * last_rng.standard_normal((1, 4))
    np.testing.assert_allclose(got["own"], ref.states[0] + np.vstack([err, last]), atol=1e-15)


@pytest.mark.parametrize(("chunk_runs", "workers"), [(None, 1), (10, 1), (None, 2)])
def test_vector_env_is_one_batched_rollout(chunk_runs, workers):
    # 23 episodes: three random-stream blocks, the last one partial; in one chunk, in chunks
    # of one block, in two chunks stepped by two threads.
    env = SecrecyVectorEnv(
        23,
        WAYPOINTS,
        n_particles=PARTICLES,
        self_localization_std=0.05,
        chunk_runs=chunk_runs,
        workers=workers,
        pcrb=True,
    )
    setup = env.setup
    actions = _actions((23, setup.steps, 2), seed=2, scale=0.3)
    got = _vector_episode(env, actions, seed=11)
    ref = rollout(
        setup.plant,
        Replay(actions),
        setup.adversary,
        setup.start,
        runs=23,
        seed=11,
        self_localization_std=0.05,
    )
    np.testing.assert_array_equal(got["state"], ref.states)
    np.testing.assert_array_equal(got["estimate"], ref.estimates)
    np.testing.assert_array_equal(got["adversary"], ref.emulated)
    np.testing.assert_array_equal(got["det_j"], ref.det_j)
    np.testing.assert_array_equal(got["nominal"], ref.nominal)
    np.testing.assert_allclose(got["pcrb"], ref.pcrb, rtol=1e-12)
    # The emulated belief (for belief controllers) is the same whatever the chunks.
    whole = SecrecyVectorEnv(23, WAYPOINTS, n_particles=PARTICLES, self_localization_std=0.05)
    whole.reset(seed=11)
    for t in range(setup.steps):
        whole.step(actions[:, t])
    for mine, ref_field in zip(env.emulated_belief, whole.emulated_belief, strict=True):
        np.testing.assert_array_equal(mine, ref_field)
    # Its first episode is the single environment's episode of the same seed.
    single = _episode(
        SecrecyEnv(WAYPOINTS, n_particles=PARTICLES, self_localization_std=0.05, pcrb=True),
        actions[0],
        seed=11,
    )
    np.testing.assert_array_equal(single["state"], got["state"][0])
    np.testing.assert_array_equal(single["reward"], got["reward"][0])


# -- the reward against the letter's objective computed independently -------------------------
def _noise_free_letter(alpha=None):
    """The letter without disturbance: the true path is the noise-free one."""
    scenario = letter_scenario().with_updates({"dynamics.q": 0.0})
    return SecrecyEnv(scenario, n_particles=PARTICLES, alpha=alpha, action_bound=1.0)


def _hand_path(actions):
    """Positions ``p_0 .. p_T`` of eq. (2) with dt = 1 from rest at the origin, and the deltas
    as the env applies them (clipped to the box of 1)."""
    deltas = np.clip(actions, -1.0, 1.0)
    p, v = np.zeros(2), np.zeros(2)
    path = [p]
    for t, delta in enumerate(deltas):
        pi = np.array([0.5, 0.5]) if t < 6 else np.array([0.9, -1.8])
        p, v = p + v, v + pi + delta
        path.append(p)
    return np.array(path), deltas


@pytest.mark.parametrize("alpha", [None, 2.0])
def test_reward_is_the_letters_objective(alpha):
    env = _noise_free_letter(alpha)
    weight = 4.5 if alpha is None else alpha  # the letter scenario's controller.alpha
    actions = _actions((10, 2), seed=4, scale=0.8)
    actions[3] = [1.7, -0.2]  # outside the box: the reward charges the clipped change
    got = _episode(env, actions, seed=0)
    path, deltas = _hand_path(actions)
    np.testing.assert_allclose(got["state"][:, :2], path, atol=1e-12)
    det_j = fisher.det_fim(path[1:], LETTER_NODES)  # det J(p_{t+1}), sigma = 1
    expected = -(np.sum(deltas**2, axis=1) + weight * det_j)
    np.testing.assert_allclose(got["reward"], expected, rtol=1e-12)
    np.testing.assert_allclose(got["det_j"][1:], det_j, rtol=1e-12)
    # a fixed step, spelled out: t = 3, p_4
    p4 = path[4]
    assert got["reward"][3] == pytest.approx(
        -(1.0 + 0.2**2 + weight * fisher.det_fim(p4, LETTER_NODES)), rel=1e-12
    )


def test_posterior_reward_is_the_bound_change():
    scenario = letter_scenario().with_updates({"dynamics.q": 0.0})
    env = SecrecyEnv(scenario, n_particles=PARTICLES, reward="posterior", action_bound=1.0)
    actions = _actions((10, 2), seed=8, scale=0.6)
    got = _episode(env, actions, seed=0)
    path, deltas = _hand_path(actions)
    # The information form with explicit inverses: J_{t+1} = F^-T J_t F^-1 + blockdiag(M, 0)
    # (Q = 0), M = sum_j u_j u_j^T (sigma = 1); the bound is sqrt(tr [J^-1]_pp).
    f = np.eye(4)
    f[0, 2] = f[1, 3] = 1.0
    f_inv = np.linalg.inv(f)
    info = np.diag(1.0 / np.array([1.0, 1.0, 0.1, 0.1]) ** 2)
    bounds = [np.sqrt(np.trace(np.linalg.inv(info)[:2, :2]))]
    for p in path[1:]:
        u = (LETTER_NODES - p) / np.linalg.norm(LETTER_NODES - p, axis=1, keepdims=True)
        meas = np.zeros((4, 4))
        meas[:2, :2] = u.T @ u
        info = f_inv.T @ info @ f_inv + meas
        bounds.append(np.sqrt(np.trace(np.linalg.inv(info)[:2, :2])))
    bounds = np.array(bounds)
    np.testing.assert_allclose(got["pcrb"], bounds, rtol=1e-9)
    expected = -(np.sum(deltas**2, axis=1) - 4.5 * np.diff(bounds))
    np.testing.assert_allclose(got["reward"], expected, rtol=1e-9, atol=1e-12)


# -- the vector environment's API --------------------------------------------------------------
def test_vector_spaces_and_autoreset():
    env = SecrecyVectorEnv(12, "letter", n_particles=50)
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    env.action_space.seed(0)
    obs, info = env.reset(seed=1)
    assert obs in env.observation_space
    assert info["_det_j"].all() and info["det_j"].shape == (12,)
    for _ in range(10):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs in env.observation_space and reward.shape == (12,)
    assert terminated.all() and not truncated.any() and (obs["t"] == 10).all()
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert (obs["t"] == 0).all() and not terminated.any()
    np.testing.assert_array_equal(reward, 0.0)
    # The batch after the autoreset is determined by the first seed.
    other = SecrecyVectorEnv(12, "letter", n_particles=50)
    other.reset(seed=1)
    for _ in range(11):
        again = other.step(np.zeros((12, 2)))[0]
    np.testing.assert_array_equal(again["adversary"], obs["adversary"])
    fresh = SecrecyVectorEnv(12, "letter", n_particles=50).reset(seed=2)[0]
    assert not np.array_equal(fresh["adversary"], obs["adversary"])
    # ... and differs for another first seed (the new seed is drawn from np_random).
    third = SecrecyVectorEnv(12, "letter", n_particles=50)
    third.reset(seed=5)
    for _ in range(11):
        later = third.step(np.zeros((12, 2)))[0]
    assert not np.array_equal(later["adversary"], obs["adversary"])


def test_vector_autoreset_disabled():
    env = SecrecyVectorEnv(3, "letter", n_particles=20, autoreset_mode=AutoresetMode.DISABLED)
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros((3, 2)))
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros((3, 2)))
    with pytest.raises(ValidationError, match="reset_mask"):
        env.reset(options={"reset_mask": np.array([True, False, True])})
    obs, _ = env.reset(options={"reset_mask": np.ones(3, bool)})
    assert (obs["t"] == 0).all()


def test_make_vec_uses_the_batched_env():
    env = gymnasium.make_vec(
        "locsec/Secrecy-v0", num_envs=4, vectorization_mode="vector_entry_point", n_particles=20
    )
    assert isinstance(env.unwrapped, SecrecyVectorEnv) and env.num_envs == 4
    obs, _ = env.reset(seed=0)
    assert obs["own"].shape == (4, 4)


# -- baselines: controllers as policies ----------------------------------------------------------
@pytest.mark.parametrize(
    ("name", "chunk_runs"), [("taylor", None), ("horizon", None), ("random", 10)]
)
def test_controller_policy_reproduces_rollout(name, chunk_runs):
    env = SecrecyVectorEnv(
        20, "letter", n_particles=PARTICLES, action_bound=50.0, chunk_runs=chunk_runs
    )
    policy = ControllerPolicy(env, name, **({"horizon": 3} if name == "horizon" else {}))
    obs, info = env.reset(seed=3)
    states = [info["state"]]
    for _ in range(10):
        obs, _, _, _, info = env.step(policy(obs))
        states.append(info["state"])
    setup = env.setup
    ref = rollout(setup.plant, policy.controller, setup.adversary, setup.start, runs=20, seed=3)
    np.testing.assert_array_equal(np.stack(states, axis=1), ref.states)
    # The single environment with the same policy gives the rollout's first run.
    single = SecrecyEnv("letter", n_particles=PARTICLES, action_bound=50.0)
    one = ControllerPolicy(single, policy.controller)
    obs, info = single.reset(seed=3)
    for _ in range(10):
        obs, _, _, _, info = single.step(one(obs))
    ref1 = rollout(setup.plant, one.controller, setup.adversary, setup.start, runs=1, seed=3)
    np.testing.assert_array_equal(info["state"], ref1.states[0, -1])


def test_uncertain_nodes_episodes_are_the_rollouts():
    scenario = str(Path(__file__).resolve().parents[2] / "scenarios" / "uncertain_nodes.toml")
    env = SecrecyVectorEnv(10, scenario, n_particles=PARTICLES, action_bound=50.0)
    policy = ControllerPolicy(env, "taylor")
    obs, info = env.reset(seed=5)
    states, estimates, det_j = [info["state"]], [info["estimate"]], [info["det_j"]]
    for _ in range(env.setup.steps):
        obs, _, _, _, info = env.step(policy(obs))
        states.append(info["state"])
        estimates.append(info["estimate"])
        det_j.append(info["det_j"])
    setup = env.setup
    assert setup.plant.node_uncertainty is not None
    ref = rollout(setup.plant, policy.controller, setup.adversary, setup.start, runs=10, seed=5)
    np.testing.assert_array_equal(np.stack(states, axis=1), ref.states)
    np.testing.assert_array_equal(np.stack(estimates, axis=1), ref.estimates)
    np.testing.assert_allclose(np.stack(det_j, axis=1), ref.det_j, rtol=1e-12)


def test_controller_policy_starts_each_episode_afresh():
    # The horizon controller keeps its warm start and its terminal goal (fixed at an
    # episode's first decision) in its memory: a new episode must not inherit them.
    env = SecrecyEnv("letter", n_particles=PARTICLES, action_bound=50.0)

    def episode(policy, seed):
        obs, _ = env.reset(seed=seed)
        actions = []
        for _ in range(10):
            actions.append(policy(obs))
            obs, *_ = env.step(actions[-1])
        return np.array(actions)

    options = {"horizon": 2, "terminal_radius": 1.0}
    used = ControllerPolicy(env, "horizon", **options)
    episode(used, seed=9)
    np.testing.assert_array_equal(
        episode(used, seed=4), episode(ControllerPolicy(env, "horizon", **options), seed=4)
    )


def test_controller_policy_uses_the_emulated_estimate():
    env = SecrecyEnv("letter", n_particles=PARTICLES, action_bound=50.0)
    policy = ControllerPolicy(env, "taylor")
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(policy(obs))
    obs, *_ = env.step(policy(obs))
    moved = dict(obs, adversary=obs["adversary"] + np.array([0.5, -0.5, 0.0, 0.0]))
    assert not np.allclose(policy(moved), policy(obs))
    moved_own = dict(obs, own=obs["own"] + 0.5)
    np.testing.assert_array_equal(policy(moved_own), policy(obs))
    # at the end of an episode the policy returns a zero action (ignored by an autoreset)
    assert np.array_equal(policy(dict(obs, t=10)), np.zeros(2))


# -- bad input ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"reward": "entropy"}, "reward"),
        ({"alpha": "1.0"}, "alpha"),
        ({"alpha": -1.0}, "alpha"),
        ({"n_particles": 0}, "n_particles"),
        ({"n_particles": True}, "n_particles"),
        ({"action_bound": 0.0}, "action_bound"),
        ({"action_bound": float("inf")}, "action_bound"),
        ({"emulation": "psychic"}, "emulation"),
        ({"self_localization_std": -0.1}, "self_localization_std"),
        ({"scenario": 3}, "scenario"),
        ({"render_mode": "human"}, "render_mode"),
        ({"pcrb": 1}, "pcrb"),
        ({"pcrb": False, "reward": "posterior"}, "pcrb"),
    ],
)
def test_bad_settings_name_the_field(kwargs, field):
    with pytest.raises(ValidationError) as err:
        SecrecyEnv(**{"n_particles": 10, **kwargs})
    assert err.value.field == field


def test_bad_actions_and_order():
    env = SecrecyEnv("letter", n_particles=10)
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(2))
    env.reset(seed=0)
    with pytest.raises(ValidationError, match="action"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValidationError, match="shape"):
        env.step(np.zeros(3))
    with pytest.raises(ValidationError, match="seed"):
        env.reset(seed=-1)
    for _ in range(10):
        env.step(np.zeros(2))
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(2))
    vec = SecrecyVectorEnv(2, "letter", n_particles=10)
    with pytest.raises(ValidationError, match="seed"):
        vec.reset(seed=[1, 2])
    vec.reset(seed=0)
    with pytest.raises(ValidationError, match="actions"):
        vec.step(np.zeros(2))
    with pytest.raises(ValidationError, match="num_envs"):
        SecrecyVectorEnv(0, "letter", n_particles=10)
    assert locsec.envs.ENV_ID in gymnasium.registry


# -- the safety filter ------------------------------------------------------------------------
KEEP_OUT = str(_SCENARIOS / "keep_out.toml")


@pytest.mark.parametrize("scale", [0.0, 0.4])
def test_keep_out_episodes_are_the_rollouts_with_the_safety_filter(scale):
    # was: the environment ignored [safety] and drove through the zone (attack 2, case F)
    env = SecrecyVectorEnv(6, KEEP_OUT, n_particles=PARTICLES)
    setup = env.setup
    assert setup.plant.safety is not None and not setup.plant.safety.is_empty
    actions = _actions((6, setup.steps, 2), seed=7, scale=scale)
    env.reset(seed=7)
    states, applied, flags = [], [], []
    for t in range(setup.steps):
        info = env.step(actions[:, t])[4]
        states.append(info["state"])
        applied.append(info["delta"])
        flags.append(info["infeasible"])
    ref = rollout(setup.plant, Replay(actions), setup.adversary, setup.start, runs=6, seed=7)
    np.testing.assert_array_equal(np.stack(states, axis=1), ref.states[:, 1:])
    np.testing.assert_array_equal(np.stack(applied, axis=1), ref.deltas)
    np.testing.assert_array_equal(np.stack(flags, axis=1), ref.infeasible)
    clearance = setup.plant.safety.signed_distance(ref.states[..., :2]).min()
    assert clearance > 0  # nobody entered the zone
    single = SecrecyEnv(KEEP_OUT, n_particles=PARTICLES)
    got = _episode(single, np.zeros((setup.steps, 2)), seed=3)
    zero = rollout(
        setup.plant, Replay(np.zeros((1, setup.steps, 2))), setup.adversary, setup.start, 1, 3
    )
    np.testing.assert_array_equal(got["state"], zero.states[0])


def test_an_alpha_for_nominal_is_kept_for_the_gymnasium_reward():
    """The "no effect" rules must not refuse ``controller.alpha`` for the nominal controller: the
    environment's reward reads it."""
    pytest.importorskip("gymnasium")
    from locsec.envs.secrecy import make_setup

    scenario = parse_scenario(LETTER_TEXT + '[controller]\nname = "nominal"\nalpha = 4.5\n')
    assert make_setup(scenario, n_particles=20).alpha == 4.5


def test_environments_refuse_a_batch_beyond_memory_and_unknown_reset_options():
    """A batch beyond memory was once a MemoryError on reset, and unknown reset options were
    ignored."""
    pytest.importorskip("gymnasium")
    from locsec.envs import SecrecyEnv, SecrecyVectorEnv
    from locsec.errors import LocsecError

    with pytest.raises(LocsecError, match="memory limit"):
        SecrecyVectorEnv(10**9, "letter", n_particles=20)  # was: MemoryError on reset
    with pytest.raises(LocsecError, match="memory limit"):
        SecrecyEnv("letter", n_particles=10**9)
    with pytest.raises(ValidationError) as err:  # was: ignored
        SecrecyEnv("letter", n_particles=20).reset(seed=0, options={"start": [9.0, 9.0, 0, 0]})
    assert err.value.field == "options.start"
    vec = SecrecyVectorEnv(2, "letter", n_particles=20)
    with pytest.raises(ValidationError) as err:
        vec.reset(seed=0, options={"frobnicate": 1})
    assert err.value.field == "options.frobnicate"
    vec.reset(seed=0, options={"reset_mask": [True, True]})
