"""The ``unsafe_state`` flag: decisions taken outside the safety filter's invariant set (issue 21,
item 2).

Independent computations: the disc's barrier ``h``, ``psi_1`` and the fixed segment's clearance
by hand (the nearest point of the segment to the centre), on random states and on the states a
rollout recorded; the scenario check (``Safety.start_problem``) at every state.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from locsec.config.scenario import load_scenario
from locsec.models.robot_safety import first_position, robot_unsafe_state
from locsec.models.safety import UNSAFE_TOL, Safety
from locsec.models.vehicles import Unicycle
from locsec.models.zones import Disc
from locsec.sim import metrics
from locsec.sim.rollout import rollout
from locsec.studies.letter import safety_warning

KEEP_OUT = Path(__file__).resolve().parents[2] / "scenarios" / "keep_out.toml"
CENTRE, RADIUS, MARGIN, G1 = np.array([5.0, 5.0]), 1.0, 0.1, 0.5


def hand_h(p):
    """The disc's barrier ``|p - c| - r - m``."""
    return np.linalg.norm(p - CENTRE, axis=-1) - RADIUS - MARGIN


def hand_segment(a, b):
    """Clearance of the segment ``a -> b`` less the margin: its nearest point to the centre."""
    d = b - a
    s = np.einsum("...i,...i->...", CENTRE - a, d) / np.maximum(
        np.einsum("...i,...i->...", d, d), 1e-300
    )
    near = a + np.clip(s, 0.0, 1.0)[..., None] * d
    return np.linalg.norm(near - CENTRE, axis=-1) - RADIUS - MARGIN


def hand_flags(states, dt, segments):
    """The flag of every recorded state ``(R, T, 4)`` (double integrator, eq. (2))."""
    p0, v0 = states[..., :2], states[..., 2:]
    p1 = p0 + dt * v0
    if segments:
        value = hand_segment(p0, p1)
    else:
        h0 = hand_h(p0)
        value = np.minimum(h0, hand_h(p1) - (1.0 - G1) * h0)
    return value < -UNSAFE_TOL, value


def random_states(rng, n):
    x = np.zeros((n, 4))
    x[:, :2] = rng.uniform(2.0, 8.0, (n, 2))
    x[:, 2:] = rng.normal(0.0, 1.5, (n, 2))
    return x


@pytest.mark.parametrize("segments", [True, False])
def test_flag_is_the_hand_computed_condition(rng, segments):
    safety = Safety(keep_out=(Disc(CENTRE, RADIUS),), margin=MARGIN, segments=segments)
    x = random_states(rng, 4000)
    flags, value = hand_flags(x, 1.0, segments)
    assert 0.1 < flags.mean() < 0.9  # both sides are exercised
    np.testing.assert_allclose(safety.safe_set_value(x, 1.0), value, atol=1e-9)
    np.testing.assert_array_equal(safety.unsafe_state(x, 1.0), flags)
    # The scenario check's conditions at t = 0 (strict there, the flag has UNSAFE_TOL).
    clear = np.abs(value) > 1e-6
    refused = np.array([safety.start_problem(s, 1.0) is not None for s in x[clear]])
    np.testing.assert_array_equal(refused, flags[clear])


def test_robot_flag_uses_the_robots_own_first_position(rng):
    safety = Safety(keep_out=(Disc(CENTRE, RADIUS),), margin=MARGIN, segments=False)
    model = Unicycle(dt=0.5)
    x = np.column_stack(
        [
            rng.uniform(2.0, 8.0, (3000, 2)),
            rng.uniform(-np.pi, np.pi, 3000),
            rng.uniform(0, 4, 3000),
        ]
    )
    p1 = x[:, :2] + 0.5 * x[:, 3:4] * np.column_stack([np.cos(x[:, 2]), np.sin(x[:, 2])])
    np.testing.assert_allclose(first_position(model, x), p1, atol=1e-12)
    # The robot's filter is the segment rule whatever safety.segments says.
    expected = hand_segment(x[:, :2], p1) < -UNSAFE_TOL
    assert 0.1 < expected.mean() < 0.9
    np.testing.assert_array_equal(robot_unsafe_state(safety, model, x), expected)


@pytest.fixture(scope="module")
def keep_out():
    return load_scenario(KEEP_OUT).with_updates({"adversary.particles": 100})


def _roll(scenario, runs, seed=3, controller=None):
    plant = scenario.build_plant()
    ctrl = scenario.build_nominal() if controller is None else controller
    result = rollout(
        plant, ctrl, scenario.build_adversary(plant), scenario.build_start(), runs=runs, seed=seed
    )
    return plant, result


@pytest.mark.parametrize("segments", [True, False])
def test_large_disturbance_flags_exactly_where_the_condition_fails(keep_out, segments):
    # Q = 0.1 I: 0.32 m per coordinate and step, three times the margin.
    scenario = keep_out.with_updates({"dynamics.q": 0.1, "safety.segments": segments})
    # The secrecy controller (its path is not the nominal twin's: the flag is the true state's).
    plant, result = _roll(scenario, 200, controller=scenario.build_controller(alpha=1.0))
    flags, _ = hand_flags(result.states[:, :-1], plant.dynamics.dt, segments)
    assert flags.sum() >= 3
    np.testing.assert_array_equal(result.unsafe_state, flags)
    s = metrics.summary(result)
    assert s["unsafe_state_fraction"] == pytest.approx(flags.mean())
    warning = safety_warning({"nominal": result})
    assert warning is not None and f"{flags.mean():.1%} taken in an unsafe state" in warning


@pytest.mark.parametrize("segments", [True, False])
def test_noise_free_runs_from_accepted_starts_never_flag(keep_out, rng, segments):
    # Moving starts the scenario check accepts, no disturbance: never outside the set.
    scenario = keep_out.with_updates(
        {
            "dynamics.q": 0.0,
            "safety.segments": segments,
            "safety.speed_max": float("inf"),
            "safety.u_max": float("inf"),
        }
    )
    safety = scenario.build_plant().safety
    taken = 0
    for start in rng.uniform([1.0, 1.0, -1.5, -1.5], [9.0, 9.0, 1.5, 1.5], (200, 4)):
        if safety.start_problem(start, 1.0) is not None:
            continue
        case = scenario.with_updates({"start": [float(v) for v in start]})
        _, result = _roll(case, 1, controller=case.build_controller(alpha=4.5))
        assert not result.unsafe_state.any(), start
        assert not result.infeasible.any(), start
        taken += 1
        if taken == 12:
            break
    assert taken == 12


def test_flag_reaches_the_dataset_and_the_environment(keep_out):
    pytest.importorskip("xarray")
    from locsec.envs import SecrecyEnv
    from locsec.sim.results import rollout_from_xarray

    scenario = keep_out.with_updates({"dynamics.q": 1.0})
    _, result = _roll(scenario, 40)
    assert result.unsafe_state.any()
    ds = result.to_xarray()
    assert ds["unsafe_state"].dtype == bool and "description" in ds["unsafe_state"].attrs
    back = rollout_from_xarray(ds)
    np.testing.assert_array_equal(back.unsafe_state, result.unsafe_state)
    # An episode is the rollout's run (seed s: run 0 of seed s), the action 0 the nominal's.
    hits = 0
    for seed in range(8):
        _, run = _roll(scenario, 1, seed=seed)
        env = SecrecyEnv(scenario, n_particles=100)
        env.reset(seed=seed)
        seen = []
        for _ in range(scenario.steps):
            info = env.step(np.zeros(2))[4]
            assert isinstance(info["unsafe_state"], bool)
            seen.append(info["unsafe_state"])
        np.testing.assert_array_equal(seen, run.unsafe_state[0])
        hits += int(run.unsafe_state.any())
    assert hits >= 1
