"""The safety filter's look-ahead (issue 21: every start the check accepts is saved).

Independent computations: the noise-free closed loop of the filter from 2000 random moving
starts that the scenario check accepts, its segments and samples measured by the zones' own
distances; the per-state search of 0.5-dev (one start at a time, every level whole) against the
batched :func:`locsec.models.savable.savable_states`; and, for the look-ahead's choice, every
candidate input (the lattice and the braking input) tried one by one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from locsec.config.scenario import load_scenario
from locsec.control.base import Decision
from locsec.models import savable
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.safety import Safety
from locsec.models.zones import Polygon
from locsec.sim.step import filtered_change, safety_filter

KEEP_OUT = Path(__file__).resolve().parents[2] / "scenarios" / "keep_out.toml"
CENTRE = np.array([5.0, 5.0])


def limited(u_max, u_norm="inf", speed_max=5.0):
    scenario = load_scenario(KEEP_OUT).with_updates(
        {"safety.u_max": u_max, "safety.u_norm": u_norm, "safety.speed_max": speed_max}
    )
    plant = scenario.build_plant()
    return plant.safety, plant.dynamics


def aimed(seed, n, spread=0.5):
    """Random moving starts in [0, 10]^2 heading at the zone's centre (within ``spread`` rad),
    at up to 5 m/s: the hard cases of uniformly drawn starts, where braking comes late."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 10, (n, 2))
    gap = CENTRE - p
    angle = np.arctan2(gap[:, 1], gap[:, 0]) + rng.uniform(-spread, spread, n)
    speed = rng.uniform(0, 5, n)
    return np.hstack([p, speed[:, None] * np.stack([np.cos(angle), np.sin(angle)], 1)])


def pulled(x):
    """A target pulling at the zone's centre at 3 per coordinate (the nominal is 0)."""
    gap = CENTRE - x[:, :2]
    return 3.0 * gap / np.linalg.norm(gap, axis=1, keepdims=True)


def closed_loop(safety, dyn, x, steps=20, look_ahead=True):
    """Noise-free runs through the filter: the closest approach of every run on its segments
    and at its samples, and the decisions the look-ahead replaced."""
    segment, sample = np.full(len(x), np.inf), np.full(len(x), np.inf)
    replaced = 0
    for _ in range(steps):
        pi = np.zeros((len(x), 2))
        delta, _, _, ahead = filtered_change(
            safety, x, pi, dyn, np.inf, Decision(pulled(x)), look_ahead=look_ahead
        )
        replaced += int(ahead.sum())
        x_next = dyn.step(x, pi + delta)
        segment = np.minimum(segment, safety.segment_distance(x[:, :2], x_next[:, :2]).min(1))
        sample = np.minimum(sample, safety.signed_distance(x_next[:, :2]).min(1))
        x = x_next
    return segment, sample, replaced


def uniform(seed, n):
    """Random moving starts in [0, 10]^2 at up to 5 m/s in any direction (the study's)."""
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(0, 10, (3 * n, 2)), rng.uniform(-5, 5, (3 * n, 2))])
    return x[np.linalg.norm(x[:, 2:], axis=1) <= 5.0][:n]


@pytest.mark.parametrize(
    ("u_max", "u_norm"),
    [(1.0, "inf"), (2.0, "inf"), pytest.param(1.5, "2", marks=pytest.mark.slow)],
)
def test_every_accepted_start_is_kept_out_by_the_filter(u_max, u_norm):
    # 2000 random starts the check accepts, 20 noise-free steps of a target pulling at the zone.
    safety, dyn = limited(u_max, u_norm)
    starts = aimed(5, 3500)
    accepted = np.array([safety.start_problem(x, dyn.dt) is None for x in starts])
    assert accepted.sum() >= 2000
    x = starts[accepted][:2000]
    segment, sample, replaced = closed_loop(safety, dyn, x)
    assert segment.min() >= safety.margin - 1e-9, segment.min()
    assert sample.min() >= safety.margin - 1e-9
    assert replaced > 0
    # The contrast: the one-step filter loses some of these very starts.
    segment, _, _ = closed_loop(safety, dyn, x, look_ahead=False)
    assert np.sum(segment < 0) >= 1


@pytest.mark.parametrize("u_max", [1.0, 2.0])
def test_every_accepted_start_of_any_heading_is_kept_out(u_max):
    # The same on starts of any heading (few of them need the look-ahead).
    safety, dyn = limited(u_max)
    starts = uniform(12, 2300)
    x = starts[[safety.start_problem(s, dyn.dt) is None for s in starts]][:2000]
    assert len(x) == 2000
    segment, sample, _ = closed_loop(safety, dyn, x)
    assert segment.min() >= safety.margin - 1e-9 and sample.min() >= safety.margin - 1e-9


def old_can_be_kept_out(safety, x0, dt, depth=savable.SAVE_DEPTH, grid=savable.SAVE_GRID):
    """0.5-dev's per-start search: every level whole, then braking (no cheap test)."""
    clear = savable._clear
    p, v = np.asarray(x0[:2], float)[None], np.asarray(x0[2:], float)[None]
    p1 = p + dt * v
    if not clear(safety, p, p1)[0]:
        return False
    p = p1
    if savable._brakes_out(safety, p.copy(), v.copy(), dt)[0]:
        return True
    lattice = savable._admissible(safety, grid)
    for _ in range(depth):
        v_next = (v[:, None, :] + lattice[None]).reshape(-1, 2)
        p_now = np.repeat(p, len(lattice), axis=0)
        p_next = p_now + dt * v_next
        keep = savable._speed_ok(safety, v_next)
        keep[keep] = clear(safety, p_now[keep], p_next[keep])
        p, v = p_next[keep], v_next[keep]
        if len(p) == 0:
            return False
        if savable._brakes_out(safety, p.copy(), v.copy(), dt).any():
            return True
    return False


def near_states(seed, n):
    """States close to the zone and fast: many of them cannot be saved under tight limits."""
    rng = np.random.default_rng(seed)
    angle = rng.uniform(0, 2 * np.pi, n)
    radius = rng.uniform(1.2, 6.0, n)
    p = CENTRE + radius[:, None] * np.stack([np.cos(angle), np.sin(angle)], 1)
    v = rng.uniform(-4, 4, (n, 2))
    return np.hstack([p, v])


@pytest.mark.parametrize(("u_max", "u_norm"), [(1.0, "inf"), (1.5, "2")])
def test_the_batched_search_is_the_per_start_search(monkeypatch, u_max, u_norm):
    safety, dyn = limited(u_max, u_norm)
    x = near_states(6, 300)
    monkeypatch.setattr(savable, "MAX_NODES", 1000)  # many batches, owners dropped across them
    batched = savable.savable_states(safety, x, dyn.dt)
    one_by_one = np.array([old_can_be_kept_out(safety, s, dyn.dt) for s in x])
    np.testing.assert_array_equal(batched, one_by_one)
    assert 20 <= batched.sum() <= len(x) - 20, batched.sum()  # both answers occur


def test_the_second_lattice_step_of_the_batched_search():
    # At u_max 0.5 some aimed states are saved only by two lattice steps before braking: there
    # the batched search agrees with the per-start one, and one step fewer refuses them.
    safety, dyn = limited(0.5)
    x = aimed(6, 3000, 0.3)
    two, one = (savable.savable_states(safety, x, dyn.dt, k) for k in (2, 1))
    assert not (one & ~two).any()
    deep = x[two & ~one]
    assert len(deep) >= 5, len(deep)
    assert all(old_can_be_kept_out(safety, s, dyn.dt) for s in deep)
    assert not any(old_can_be_kept_out(safety, s, dyn.dt, depth=1) for s in deep)


def test_the_cheap_braking_test_is_sound():
    safety, dyn = limited(1.0)
    x = near_states(7, 4000)
    p, v = x[:, :2], x[:, 2:]
    cheap = savable._reach_clear(safety, p, v, dyn.dt)
    full = savable._brakes_out(safety, p.copy(), v.copy(), dyn.dt)
    assert not (cheap & ~full).any()
    assert cheap.sum() > 0.4 * full.sum()  # and it spares many of the braking loops


def candidates(safety, x, pi):
    """Every first input the look-ahead may take, as changes: braking, then the lattice."""
    v = x[2:]
    brake = savable._brake(safety, v[None])[0] - v
    return np.vstack([brake, savable._admissible(safety, savable.SAVE_GRID)]) - pi


def admissible(safety, x, u):
    """The input limit and the speed polygon on v + u (the filter's rows), to rounding."""
    if safety.u_norm == "inf":
        ok = np.abs(u).max(axis=1) <= safety.u_max + 1e-9
    else:
        bound = safety.u_max * safety.polygon_factor
        ok = (u @ safety.polygon_normals().T <= bound + 1e-9).all(axis=1)
    speed = (x[:, 2:] + u) @ safety.polygon_normals().T
    return ok & (speed <= safety.speed_max * safety.polygon_factor + 1e-9).all(axis=1)


@pytest.mark.parametrize(("u_max", "u_norm", "d_max"), [(1.0, "inf", np.inf), (1.5, "2", np.inf)])
def test_the_look_ahead_keeps_a_savable_answer_and_else_takes_the_nearest_saving_input(
    u_max, u_norm, d_max
):
    safety, dyn = limited(u_max, u_norm)
    x = aimed(8, 2000, 0.3)
    x = x[savable.savable_states(safety, x, dyn.dt)]  # states the filter can still save
    rng = np.random.default_rng(9)
    pi = rng.uniform(-0.3, 0.3, (len(x), 2))
    decision = Decision(pulled(x))
    one_step = safety_filter(safety, x, pi, dyn, d_max, decision, look_ahead=False)[0]
    delta, _, _, replaced = filtered_change(safety, x, pi, dyn, d_max, decision)
    p1 = x[:, :2] + dyn.dt * x[:, 2:]
    next_of = np.hstack([p1, x[:, 2:] + (pi + one_step)])
    kept = savable.savable_states(safety, next_of, dyn.dt) & admissible(safety, x, pi + one_step)
    # The one-step answer wherever it is admissible and its next state savable, bit for bit.
    np.testing.assert_array_equal(replaced, ~kept)
    np.testing.assert_array_equal(delta[kept], one_step[kept])
    assert 5 <= replaced.sum() <= len(x) - 5, replaced.sum()
    # Replaced: admissible, its next state savable, and the nearest such first input.
    runs = np.flatnonzero(replaced)
    u = pi[runs] + delta[runs]
    assert admissible(safety, x[runs], u).all()
    after = np.hstack([p1[runs], x[runs, 2:] + u])
    assert savable.savable_states(safety, after, dyn.dt).all()
    for r in runs[:12]:  # every candidate one by one: the nearest that saves was taken
        changes = candidates(safety, x[r], pi[r])
        u_all = pi[r] + changes
        ok = np.array(
            [
                admissible(safety, x[r][None], uc[None])[0]
                and savable.can_be_kept_out(safety, np.r_[p1[r], x[r, 2:] + uc], dyn.dt, 1)
                for uc in u_all
            ]
        )
        distance = np.linalg.norm(u_all - (pi[r] + one_step[r]), axis=1)
        assert ok.any()
        chosen = np.linalg.norm(u[runs == r][0] - (pi[r] + one_step[r]))
        assert abs(chosen - distance[ok].min()) <= 1e-12


def test_the_letters_box_is_kept_where_a_saving_input_lies_in_it():
    safety, dyn = limited(1.0)
    x = aimed(10, 3000, 0.3)
    x = x[savable.savable_states(safety, x, dyn.dt)]
    pi = np.zeros((len(x), 2))
    d_max = 0.75
    delta, _, _, replaced = filtered_change(safety, x, pi, dyn, d_max, Decision(pulled(x)))
    inside = np.abs(delta).max(axis=1) <= d_max + 1e-12
    p1 = x[:, :2] + dyn.dt * x[:, 2:]
    for r in np.flatnonzero(replaced & ~inside):  # outside D only if nothing within D saves
        changes = candidates(safety, x[r], pi[r])
        boxed = changes[np.abs(changes).max(axis=1) <= d_max + 1e-12]
        assert not any(
            savable.can_be_kept_out(safety, np.r_[p1[r], x[r, 2:] + c], dyn.dt, 1) for c in boxed
        )
    assert (replaced & inside).sum() >= 3 and replaced.sum() > (replaced & inside).sum()


def test_an_unsavable_state_keeps_the_one_step_answer():
    # Head-on at 3 m/s, 3.5 m from the disc's edge, input 1 per coordinate: the fixed segment
    # to (5, 3.5) is clear, but no input sequence saves the agent after it; the look-ahead has
    # nothing to offer and leaves the one-step answer.
    safety, dyn = limited(1.0)
    x = np.array([[5.0, 0.5, 0.0, 3.0]])
    assert savable._clear(safety, x[:, :2], x[:, :2] + x[:, 2:])[0]
    assert not savable.savable_states(safety, x, dyn.dt)[0]
    pi = np.zeros((1, 2))
    one_step = safety_filter(safety, x, pi, dyn, np.inf, Decision(pulled(x)), look_ahead=False)
    delta, _, _, replaced = filtered_change(safety, x, pi, dyn, np.inf, Decision(pulled(x)))
    assert not replaced[0] and np.array_equal(delta, one_step[0])


def test_without_an_input_limit_nothing_is_replaced():
    safety, dyn = limited(np.inf)
    x = near_states(11, 300)
    pi = np.zeros((len(x), 2))
    delta, _, _, replaced = filtered_change(safety, x, pi, dyn, np.inf, Decision(pulled(x)))
    assert not replaced.any()
    np.testing.assert_array_equal(
        delta, safety_filter(safety, x, pi, dyn, np.inf, Decision(pulled(x)), look_ahead=False)[0]
    )


def test_a_state_only_braking_saves_gets_the_braking_input():
    # Head-on along +x at twice the braking reach r = 1.5 cos(pi / 8) towards a long wall at
    # x = 5 (margin 0.1), 2-norm limit 1.5: braking (to r, then 0) stops 0.05 m short of the
    # margin; no lattice input decelerates by r along x (the polygon's face), so no other
    # first input saves it. The one-step filter's rows cannot hold: its least-violation change
    # breaks the input limit. The look-ahead takes the braking input, within the limit.
    wall = Polygon(np.array([[5.0, -100.0], [6.0, -100.0], [6.0, 100.0], [5.0, 100.0]]))
    safety = Safety(keep_out=(wall,), u_max=1.5, u_norm="2", speed_max=5.0)
    dyn = DoubleIntegrator(dt=1.0)
    r = 1.5 * np.cos(np.pi / 8)
    x = np.array([[4.9 - 3.0 * r - 0.05, 0.0, 2.0 * r, 0.0]])
    p1 = x[:, :2] + x[:, 2:]
    lattice = savable._admissible(safety, savable.SAVE_GRID)
    after = np.hstack([np.repeat(p1, len(lattice), 0), x[:, 2:] + lattice])
    assert not savable.savable_states(safety, after, dyn.dt, 1).any()
    assert savable.savable_states(safety, x, dyn.dt, depth=0)[0]
    pi, push = np.zeros((1, 2)), Decision(np.array([[3.0, 0.0]]))
    one_step, infeasible, _ = safety_filter(safety, x, pi, dyn, np.inf, push, look_ahead=False)
    assert infeasible[0] and not admissible(safety, x, one_step)[0]
    delta, _, _, replaced = filtered_change(safety, x, pi, dyn, np.inf, push)
    assert replaced[0]
    np.testing.assert_allclose(delta[0], [-r, 0.0], rtol=1e-12)
    for _ in range(10):  # and it stays clear, every input within the limit
        delta = filtered_change(safety, x, pi, dyn, np.inf, push)[0]
        assert admissible(safety, x, delta).all()
        x_next = dyn.step(x, delta)
        assert safety.segment_distance(x[:, :2], x_next[:, :2]).min() >= safety.margin
        x = x_next


def test_the_closed_loop_applies_the_look_ahead_and_reports_it():
    # The transition every driver takes (ClosedLoop.advance: rollouts and environments), from an
    # accepted start that the one-step filter loses to a target pulling at the zone.
    from locsec.core.streams import block_sizes
    from locsec.sim.step import ClosedLoop

    scenario = load_scenario(KEEP_OUT).with_updates(
        {"safety.u_max": 1.0, "dynamics.q": 0.0, "adversary.particles": 200}
    )
    plant = scenario.build_plant()
    safety, dyn = plant.safety, plant.dynamics
    starts = aimed(5, 400)
    starts = starts[[safety.start_problem(x, dyn.dt) is None for x in starts]]
    lost = closed_loop(safety, dyn, starts, steps=10, look_ahead=False)[0] < 0
    start = starts[np.argmax(lost)]
    assert lost.any()
    sizes = block_sizes(1)
    seeds = np.random.SeedSequence(0).spawn(len(sizes))
    loop = ClosedLoop(plant, scenario.build_adversary(plant), start, sizes, seeds, 0.0, False)
    looked, closest = 0, np.inf
    while not loop.done:
        own, pi = loop.head()
        before = loop.state[:, :2]
        step = loop.advance(Decision(pulled(own) - pi), np.inf)
        looked += int(step.looked_ahead.sum())
        closest = min(closest, safety.segment_distance(before, loop.state[:, :2]).min())
    assert looked >= 1 and closest >= safety.margin - 1e-9, (looked, closest)
