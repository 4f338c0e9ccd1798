"""The scenario check under input limits: it refuses exactly the starts no admissible input
saves (issue 21, item 2).

Independent computations: a brute-force search over inputs (every sequence of three inputs on
a 7 x 7 grid of the admissible set, the box, or for a 2-norm limit the disc inscribed in the
filter's polygon, with the exact speed limit, then braking at the limit: per coordinate in the
box), and noise-free closed loops of the safety filter with a
target pulling at the zone, the segments checked by the zones' own segment distance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from locsec.config.scenario import load_scenario, parse_scenario
from locsec.control.base import Decision
from locsec.errors import ValidationError
from locsec.sim.step import safety_filter

KEEP_OUT = Path(__file__).resolve().parents[2] / "scenarios" / "keep_out.toml"
CENTRE = np.array([5.0, 5.0])


def _clear(safety, a, b):
    return safety.segment_distance(a, b).min(axis=-1) >= safety.margin


def brute_force_saves(safety, x0, dt, depth=3, grid=7):
    """Whether some sequence of ``depth`` grid inputs, then braking, keeps every segment out."""
    line = np.linspace(-safety.u_max, safety.u_max, grid)
    inputs = np.stack(np.meshgrid(line, line), axis=-1).reshape(-1, 2)
    reach = safety.u_max
    if safety.u_norm == "2":  # the filter applies the inscribed polygon: its incircle here
        reach = safety.u_max * np.cos(np.pi / safety.sides)
        inputs = np.linspace(-reach, reach, grid)
        inputs = np.stack(np.meshgrid(inputs, inputs), axis=-1).reshape(-1, 2)
        inputs = inputs[np.linalg.norm(inputs, axis=1) <= reach + 1e-12]
    p, v = x0[None, :2], x0[None, 2:]
    p1 = p + dt * v
    if not _clear(safety, p, p1)[0]:
        return False
    p = p1
    for _ in range(depth):
        v2 = (v[:, None] + inputs[None]).reshape(-1, 2)
        p_rep = np.repeat(p, len(inputs), axis=0)
        p2 = p_rep + dt * v2
        keep = (np.linalg.norm(v2, axis=1) <= safety.speed_max) & _clear(safety, p_rep, p2)
        p, v = p2[keep], v2[keep]
        if len(p) == 0:
            return False
    while len(p):  # brake per coordinate at the limit until stopped
        if safety.u_norm == "inf":
            v2 = v - np.clip(v, -safety.u_max, safety.u_max)
        else:
            speed = np.linalg.norm(v, axis=1, keepdims=True)
            v2 = v * (1.0 - np.minimum(1.0, reach / np.maximum(speed, 1e-300)))
        p2 = p + dt * v2
        keep = _clear(safety, p, p2)
        stopped = keep & (np.abs(v2).max(axis=1) == 0)
        if stopped.any():
            return True
        p, v = p2[keep], v2[keep]
    return False


def random_starts(seed, n=2000):
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(0, 10, (3 * n, 2)), rng.uniform(-5, 5, (3 * n, 2))])
    return x[np.linalg.norm(x[:, 2:], axis=1) <= 5.0][:n]


def limited(u_max, u_norm="inf", speed_max=5.0):
    scenario = load_scenario(KEEP_OUT).with_updates(
        {"safety.u_max": u_max, "safety.u_norm": u_norm, "safety.speed_max": speed_max}
    )
    plant = scenario.build_plant()
    return plant.safety, plant.dynamics


@pytest.mark.parametrize(("u_max", "u_norm"), [(1.0, "inf"), (2.0, "inf"), (1.5, "2")])
def test_every_start_refused_for_the_limit_is_one_no_input_saves(u_max, u_norm):
    safety, dyn = limited(u_max, u_norm)
    starts = random_starts(1)
    problems = [safety.start_problem(x, dyn.dt) for x in starts]
    by_limit = [
        x for x, p in zip(starts, problems, strict=True) if p and "cannot be kept out" in p[1]
    ]
    assert len(by_limit) >= 3, len(by_limit)
    assert not any(brute_force_saves(safety, x, dyn.dt) for x in by_limit)
    # Without the limit every one of them is accepted (stop at p_1): the refusal is the limit's.
    free, _ = limited(float("inf"))
    assert all(free.start_problem(x, dyn.dt) is None for x in by_limit)


@pytest.mark.parametrize("speed_max", [5.0, 2.0])
def test_accepted_starts_are_saved_by_the_search(speed_max):
    # Every start the check accepts has a saving sequence the brute force confirms (a sample:
    # the fastest towards the zone); at 2 m/s the speed limit binds the escapes.
    safety, dyn = limited(1.0, speed_max=speed_max)
    starts = random_starts(2, 6000)
    # Starts within the speed limit (its inscribed polygon, as the filter's rows).
    starts = starts[np.linalg.norm(starts[:, 2:], axis=1) <= speed_max * np.cos(np.pi / 8)][:2000]
    accepted = np.array([safety.start_problem(x, dyn.dt) is None for x in starts])
    towards = np.einsum("ri,ri->r", starts[:, 2:], CENTRE - starts[:, :2])
    hardest = starts[accepted][np.argsort(-towards[accepted])[:40]]
    assert all(brute_force_saves(safety, x, dyn.dt) for x in hardest)


def test_every_accepted_start_is_saved_in_noise_free_runs():
    # The scenario's own limits (u_max 3 per coordinate, 5 m/s), 2000 random moving starts, the
    # filter projecting a target that pulls at the zone's centre, 20 noise-free steps.
    safety, dyn = limited(3.0)
    starts = random_starts(3)
    accepted = np.array([safety.start_problem(x, dyn.dt) is None for x in starts])
    x = starts[accepted]
    assert len(x) > 1500
    worst = np.full(len(x), np.inf)
    flagged = np.zeros(len(x), bool)
    for _ in range(20):
        pi = np.zeros((len(x), 2))
        gap = CENTRE - x[:, :2]
        target = 3.0 * gap / np.linalg.norm(gap, axis=1, keepdims=True)
        delta, infeasible, _ = safety_filter(safety, x, pi, dyn, np.inf, Decision(target))
        flagged |= infeasible
        x_next = dyn.step(x, pi + delta)
        worst = np.minimum(worst, safety.segment_distance(x[:, :2], x_next[:, :2]).min(axis=1))
        x = x_next
    assert not flagged.any()
    assert worst.min() >= safety.margin - 1e-9


@pytest.mark.parametrize(("y0", "saved"), [(0.89, True), (0.91, False)])
def test_braking_alone_head_on(y0, saved):
    # Head-on at 2 m/s towards the disc (centre (5, 5), radius 1, margin 0.1), input 1 per
    # coordinate, no search: p_1 = y0 + 2, braking to 1 then 0 stops at y0 + 3, clear of the
    # margin (y <= 3.9) iff y0 <= 0.9.
    from locsec.models.savable import can_be_kept_out

    safety, dyn = limited(1.0)
    assert can_be_kept_out(safety, np.array([5.0, y0, 0.0, 2.0]), dyn.dt, depth=0) is saved


def test_the_speed_limit_binds_the_search():
    # A start (found by a random search) that only an escape above 2 m/s would save: refused
    # at 2 m/s, and the brute force (exact speed limit) finds no escape either.
    safety, dyn = limited(1.0, speed_max=2.0)
    x = np.array([6.52, 7.578, -0.995, -1.357])
    assert safety.start_problem(x, dyn.dt) is not None
    assert not brute_force_saves(safety, x, dyn.dt)
    fast, _ = limited(1.0, speed_max=5.0)
    assert fast.start_problem(x, dyn.dt) is None and brute_force_saves(fast, x, dyn.dt)


def test_the_refusal_names_the_start_and_the_limit():
    text = KEEP_OUT.read_text().replace(
        "start = [0.0, 0.0, 0.0, 0.0]", "start = [5.0, 0.0, 0.0, 3.0]"
    )
    text = text.replace("u_max = 3.0 ", "u_max = 1.0 ")
    with pytest.raises(ValidationError) as info:
        parse_scenario(text)
    message = str(info.value)
    assert info.value.field == "start" and "safety.u_max = 1" in message, message
    assert "p_1 = p_0 + dt v_0 = (5, 3)" in message
    # The same start with the scenario's own limit (3) brakes in time.
    parse_scenario(KEEP_OUT.read_text().replace("[0.0, 0.0, 0.0, 0.0]", "[5.0, 0.0, 0.0, 3.0]"))


def test_a_start_not_shown_to_stop_within_the_braking_steps_is_not_called_savable():
    # Review: runs still moving after MAX_BRAKING_STEPS kept ok = True, unproved. At 1e-5 m/s^2
    # from 4 m/s the agent needs 4e5 steps to stop, far beyond the 1e4 steps braked.
    from locsec.models import savable

    safety, _ = limited(1e-5)
    p, v = np.array([[-100.0, -100.0]]), np.array([[-4.0, 0.0]])  # moving away from the zone
    assert not savable._brakes_out(safety, p.copy(), v.copy(), 0.1)[0]
    p, v = np.array([[-100.0, -100.0]]), np.array([[-4e-4, 0.0]])  # stops in 40 steps: proved
    assert savable._brakes_out(safety, p.copy(), v.copy(), 0.1)[0]
