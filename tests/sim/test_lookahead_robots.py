"""The robots' look-ahead (issue 21, item 3): a wheeled robot kept savable under the box D.

Independent computations: the escape rules re-simulated one state at a time with the robot's own
Euler step and each segment's distance to the disc computed from the segment's nearest point to
the centre (not the zones' code); noise-free closed loops of the filter from random moving starts
near the zone, their segments measured the same way; and, for the choice, every candidate tried
one by one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from locsec.config.scenario import load_scenario
from locsec.control.base import Decision
from locsec.models import robot_savable
from locsec.models.robot_savable import certified_states, robot_look_ahead
from locsec.sim.step import filtered_change

ROBOT = Path(__file__).resolve().parents[2] / "scenarios" / "unicycle_keep_out.toml"
CENTRE, RADIUS = np.array([12.4, 2.4]), 1.0


def robot(kind="bicycle", **updates):
    scenario = load_scenario(ROBOT).with_updates({"dynamics.kind": kind, **updates})
    plant = scenario.build_plant()
    return plant, scenario.controller.d_max


def disc_segment_distance(a, b):
    """The segment a -> b's distance to the disc (signed: negative inside), per row."""
    ab = b - a
    length2 = np.einsum("ri,ri->r", ab, ab)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(length2 > 0, np.einsum("ri,ri->r", CENTRE - a, ab) / length2, 0.0)
    nearest = a + np.clip(s, 0.0, 1.0)[:, None] * ab
    return np.linalg.norm(nearest - CENTRE, axis=1) - RADIUS


def starts_near_the_zone(seed, n, box=((-6.0, -3.0), (-1.5, 3.0)), spread=0.6, speeds=(0.2, 1.4)):
    """Random moving states in front of the disc (offsets from its centre in ``box``), heading
    at it within +-``spread`` rad, at ``speeds`` m/s (default 0.2 - 1.4)."""
    rng = np.random.default_rng(seed)
    p = CENTRE + rng.uniform(*box, (n, 2))
    gap = CENTRE - p
    heading = np.arctan2(gap[:, 1], gap[:, 0]) + rng.uniform(-spread, spread, n)
    return np.column_stack([p, heading, rng.uniform(*speeds, n)])


def by_hand(plant, d_max, x, t):
    """The certificate one state at a time: each escape rule simulated step by step."""
    safety, model = plant.safety, plant.dynamics
    dt = model.dt
    for turn in ("low", "high", "straight"):
        state, ok = x.copy(), True
        for s in range(t, plant.steps):
            pi = plant.policy(s, state[None])[0]
            a_lo = max(-d_max, (-safety.speed_max - state[3]) / dt - pi[0])
            a_hi = min(d_max, (safety.speed_max - state[3]) / dt - pi[0])
            if a_lo > a_hi:
                ok = False
                break
            accel = min(max(-state[3] / dt - pi[0], a_lo), a_hi)
            lo, hi = -d_max, d_max
            if hasattr(model, "max_steer"):
                lo, hi = max(lo, -model.max_steer - pi[1]), min(hi, model.max_steer - pi[1])
                hi = max(hi, lo)
            steer = {"low": lo, "high": hi, "straight": min(max(-pi[1], lo), hi)}[turn]
            state = model.step(state, pi + np.array([accel, steer]))
            p2 = state[:2] + dt * state[3] * np.array([np.cos(state[2]), np.sin(state[2])])
            clear = disc_segment_distance(state[None, :2], p2[None])[0]
            if clear < safety.margin - 1e-8 or abs(state[3]) > safety.speed_max:
                ok = False
                break
        if ok:
            return True
    return False


@pytest.mark.parametrize("kind", ["bicycle", "unicycle"])
def test_the_certificate_is_the_escape_rules_simulated_by_hand(kind):
    plant, d_max = robot(kind)
    x = starts_near_the_zone(1, 150)
    for t in (4, 12):
        got = certified_states(plant.safety, plant.dynamics, x, plant.policy, t, plant.steps, d_max)
        want = np.array([by_hand(plant, d_max, xi, t) for xi in x])
        np.testing.assert_array_equal(got, want)
        assert 10 < got.sum() < len(x)  # both kinds of state are in the sample


def closed_loop(plant, d_max, x, target, look_ahead=True):
    """Noise-free runs of the robot filter from the states ``x`` at t = 0: each run's closest
    approach to the disc on its segments (by hand), and the decisions replaced."""
    safety, model = plant.safety, plant.dynamics
    closest = disc_segment_distance(x[:, :2], x[:, :2] + model.dt * x[:, 3:4] * np.column_stack(
        [np.cos(x[:, 2]), np.sin(x[:, 2])]))  # fmt: skip
    replaced = 0
    for t in range(plant.steps):
        pi = plant.policy(t, x)
        delta, _, _, ahead = filtered_change(
            safety, x, pi, model, d_max, Decision(target(x, pi)), look_ahead=look_ahead,
            horizon=(plant.policy, t, plant.steps),
        )  # fmt: skip
        replaced += int(ahead.sum())
        x = model.step(x, pi + delta)
        p2 = x[:, :2] + model.dt * x[:, 3:4] * np.column_stack([np.cos(x[:, 2]), np.sin(x[:, 2])])
        if t + 1 < plant.steps:  # the segment p_{t+1} -> p_{t+2} of a recorded state
            closest = np.minimum(closest, disc_segment_distance(x[:, :2], p2))
    return closest, replaced


def nominal(x, pi):
    return np.zeros_like(pi)


def pulling(x, pi):
    """Speed up and turn at the zone's centre, as far as the box lets it."""
    gap = CENTRE - x[:, :2]
    off = np.angle(np.exp(1j * (np.arctan2(gap[:, 1], gap[:, 0]) - x[:, 2])))
    return np.column_stack([np.full(len(x), 0.5), 0.5 * np.sign(off)])


@pytest.mark.parametrize(("target", "lost"), [(nominal, 20), (pulling, 2)])
def test_every_certified_start_is_kept_out_where_the_one_step_filter_loses_some(target, lost):
    plant, d_max = robot("bicycle")
    x = starts_near_the_zone(2, 600)
    ok = certified_states(plant.safety, plant.dynamics, x, plant.policy, 0, plant.steps, d_max)
    first = disc_segment_distance(x[:, :2], plant.dynamics.step(x, plant.policy(0, x))[:, :2])
    x = x[ok & (first >= plant.safety.margin)]
    assert len(x) > 200
    with_it, replaced = closed_loop(plant, d_max, x, target)
    without, _ = closed_loop(plant, d_max, x, target, look_ahead=False)
    assert with_it.min() >= plant.safety.margin - 1e-8, with_it.min()
    # (seen: 33 of 580 lost to the nominal, 2 to the pulling target, without the look-ahead)
    assert (without < 0).sum() >= lost and replaced >= lost, ((without < 0).sum(), replaced)


def test_the_unicycle_keeps_every_certified_start_out():
    plant, d_max = robot("unicycle")
    x = starts_near_the_zone(3, 400)
    ok = certified_states(plant.safety, plant.dynamics, x, plant.policy, 0, plant.steps, d_max)
    closest, _ = closed_loop(plant, d_max, x[ok], pulling)
    assert ok.sum() > 200 and closest.min() >= plant.safety.margin - 1e-8


def test_a_certified_answer_is_kept_bit_for_bit_and_else_the_nearest_certified_candidate():
    plant, d_max = robot("bicycle")
    safety, model, policy, steps = plant.safety, plant.dynamics, plant.policy, plant.steps
    x = starts_near_the_zone(4, 900)
    t = 6
    pi = policy(t, x)
    want = np.where(np.arange(len(x))[:, None] % 2, pulling(x, pi), 0.0)
    delta = filtered_change(safety, x, pi, model, d_max, Decision(want))[0]  # one step
    out, replaced = robot_look_ahead(safety, model, x, pi, delta, d_max, policy, t, steps)
    kept = ~replaced
    assert replaced.sum() >= 5 and kept.sum() >= 5
    np.testing.assert_array_equal(out[kept], delta[kept])  # bit for bit
    x1 = model.step(x, pi + delta)
    answer_ok = robot_savable._clear(safety, model, x1)
    answer_ok[answer_ok] = certified_states(
        safety, model, x1[answer_ok], policy, t + 1, steps, d_max
    )
    assert answer_ok[kept].sum() >= 5 and not answer_ok[replaced].any()
    lower, upper, _ = safety.input_box(pi, d_max)
    cands = robot_savable._candidates(safety, model, x, pi, delta, lower, upper, 33)
    for r in np.flatnonzero(~answer_ok):
        best, found = np.inf, None
        for c in cands[r]:  # one by one: within the box, clear, certified
            if (c < lower[r] - 1e-12).any() or (c > upper[r] + 1e-12).any():
                continue
            nxt = model.step(x[r : r + 1], pi[r : r + 1] + c)
            if not robot_savable._clear(safety, model, nxt)[0]:
                continue
            if not certified_states(safety, model, nxt, policy, t + 1, steps, d_max)[0]:
                continue
            if np.linalg.norm(c - delta[r]) < best:
                best, found = np.linalg.norm(c - delta[r]), c
        if replaced[r]:  # the nearest certified candidate, within the box
            assert found is not None
            np.testing.assert_array_equal(out[r], found)
        else:  # lost: no candidate is certified, the answer is kept
            assert found is None


def test_a_lost_state_keeps_the_one_step_answer():
    plant, d_max = robot("bicycle")
    safety, model = plant.safety, plant.dynamics
    # at 1.4 m/s, 0.3 m before the disc's margin, heading at its centre: nothing saves it
    x = np.array([[CENTRE[0] - RADIUS - 0.4 - 1.4, CENTRE[1], 0.0, 1.4]])
    pi = plant.policy(10, x)
    delta = filtered_change(safety, x, pi, model, d_max, Decision(np.zeros_like(pi)))[0]
    out, replaced = robot_look_ahead(safety, model, x, pi, delta, d_max, plant.policy, 10, 20)
    assert not replaced.any()
    np.testing.assert_array_equal(out, delta)


def test_without_a_horizon_or_zones_nothing_is_replaced():
    plant, d_max = robot("bicycle")
    x = starts_near_the_zone(5, 100)
    pi = plant.policy(6, x)
    got = filtered_change(plant.safety, x, pi, plant.dynamics, d_max, Decision(pulling(x, pi)))
    assert not got[3].any()
    free, _ = robot("bicycle", **{"safety.keep_out": []})
    out, replaced = robot_look_ahead(
        free.safety, free.dynamics, x, pi, got[0], d_max, free.policy, 6, free.steps
    )
    assert not replaced.any()
    np.testing.assert_array_equal(out, got[0])


@pytest.mark.parametrize("kind", ["bicycle", "unicycle"])
def test_from_every_certified_state_some_candidate_is_certified(kind):
    # The invariance: the escape rule that certifies x_t is a candidate whose next state it
    # certifies, so a certified state never keeps a lost answer (here: full speed at the zone).
    plant, d_max = robot(kind)
    safety, model, policy, steps = plant.safety, plant.dynamics, plant.policy, plant.steps
    x = starts_near_the_zone(6, 400)
    t = 8
    ok = certified_states(safety, model, x, policy, t, steps, d_max)
    x = x[ok]
    pi = policy(t, x)
    _, upper, _ = safety.input_box(pi, d_max)
    bad = np.column_stack([upper[:, 0], pulling(x, pi)[:, 1]])  # in the box, at the zone
    out, replaced = robot_look_ahead(safety, model, x, pi, bad, d_max, policy, t, steps)
    x1 = model.step(x, pi + bad)
    bad_ok = robot_savable._clear(safety, model, x1)
    bad_ok[bad_ok] = certified_states(safety, model, x1[bad_ok], policy, t + 1, steps, d_max)
    assert len(x) > 100 and (~bad_ok).sum() > 20
    assert replaced[~bad_ok].all()
    nxt = model.step(x, pi + out)
    assert robot_savable._clear(safety, model, nxt).all()
    assert certified_states(safety, model, nxt, policy, t + 1, steps, d_max).all()


@pytest.mark.slow
def test_the_bicycle_example_at_alpha_1_stays_out_noise_free(monkeypatch):
    # docs/results/robots.json's failing row, noise-free (Q = 0; the adversary's measurements
    # still vary the runs): 32 of 1000 runs entered with the one-step filter, none with the
    # look-ahead (measured on 1000 runs; here 200).
    from locsec.sim import step
    from locsec.studies.letter import scenario_roller

    scenario = load_scenario(ROBOT).with_updates(
        {"dynamics.kind": "bicycle", "dynamics.q": [0.0] * 4, "monte_carlo.runs": 200}
    )

    def entries():
        result = scenario_roller(scenario)(scenario.build_controller("taylor", 1.0))
        path = result.states[..., :2]
        seg = disc_segment_distance(path[:, :-1].reshape(-1, 2), path[:, 1:].reshape(-1, 2))
        return int((seg.reshape(len(path), -1).min(axis=1) < 0).sum()), result

    with_it, result = entries()
    assert with_it == 0 and result.looked_ahead.any()
    monkeypatch.setattr(step, "robot_look_ahead", lambda s, m, x, p, d, *a: (d, d[:, 0] != d[:, 0]))
    without, _ = entries()
    assert without >= 1, without
