"""Keep-out zones and the speed limit on the wheeled robots (issue 21, item 3).

Independent computations: the robot's own Euler step (``model.step``) for the condition at
every answer, a brute-force search over a dense grid of both inputs for the nearest safe
change, the segments sampled densely in noise-free closed loops, and the scenario check.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from locsec.config.scenario import load_scenario, parse_scenario
from locsec.errors import ValidationError
from locsec.models.robot_safety import robot_change_check, robot_safety_filter
from locsec.models.safety import Safety
from locsec.models.vehicles import KinematicBicycle, Unicycle
from locsec.models.zones import Disc, Polygon

PENTAGON = np.array([[0.0, 0.0], [2.0, -0.5], [3.0, 1.0], [1.5, 2.5], [-0.5, 1.5]]) + 4.0
SAFETY = Safety(keep_out=(Disc((5.0, 5.0), 1.0), Polygon(PENTAGON + 3.0)), margin=0.1)
MODELS = [Unicycle(dt=0.5), KinematicBicycle(dt=0.5, wheelbase=1.0)]
SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "unicycle_keep_out.toml"


def random_states(rng, n, safety=SAFETY):
    """States ``(p, theta, v)`` outside every zone by the margin, heading anywhere."""
    p = rng.uniform(1.0, 11.0, (4 * n, 2))
    p = p[(safety.barrier(p) >= 0.05).all(axis=1)][:n]
    theta = rng.uniform(-np.pi, np.pi, len(p))
    v = rng.uniform(0.0, 2.0, len(p))
    return np.column_stack([p, theta, v])


def speed_ok(safety, model, own, nominal, delta):
    v1 = own[:, 3] + model.dt * (nominal[:, 0] + delta[:, 0])
    return np.abs(v1) <= safety.speed_max + 1e-9


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.kind)
def test_every_answer_called_safe_meets_the_true_condition(model):
    rng = np.random.default_rng(1)
    own = random_states(rng, 400)
    nominal = rng.normal(0.0, 0.5, (len(own), 2))
    target = rng.normal(0.0, 2.0, (len(own), 2))
    safety = Safety(keep_out=SAFETY.keep_out, margin=0.1, speed_max=2.5)
    delta, infeasible, slack = robot_safety_filter(safety, model, own, nominal, target)
    value = robot_change_check(safety, model, own, nominal, delta)
    ok = ~infeasible
    assert ok.mean() > 0.9
    assert (value[ok] >= -1e-9).all()
    assert speed_ok(safety, model, own[ok], nominal[ok], delta[ok]).all()
    assert (slack[ok] == 0).all()
    # Where the target itself is safe, it is returned unchanged.
    own_value = robot_change_check(safety, model, own, nominal, target)
    free = (own_value >= 0).all(axis=1) & speed_ok(safety, model, own, nominal, target)
    free &= np.abs(model.turn_rate(own[:, 3], nominal[:, 1] + target[:, 1])) * model.dt <= np.pi
    if isinstance(model, KinematicBicycle):
        free &= np.abs(nominal[:, 1] + target[:, 1]) <= model.max_steer
    assert free.sum() > 50
    np.testing.assert_allclose(delta[free], target[free], atol=1e-12)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.kind)
def test_nearest_safe_change_against_brute_force(model):
    rng = np.random.default_rng(2)
    own = random_states(rng, 24)
    nominal = rng.normal(0.0, 0.3, (len(own), 2))
    target = rng.normal(0.0, 1.5, (len(own), 2))
    d_max = 1.0
    delta, infeasible, _ = robot_safety_filter(SAFETY, model, own, nominal, target, d_max)
    assert (np.abs(delta) <= d_max + 1e-12).all()
    # Brute force: every change of a 201 x 201 grid of the box, checked by the robot's step.
    axis = np.linspace(-d_max, d_max, 201)
    grid = np.stack(np.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)
    spacing = axis[1] - axis[0]
    for r in range(len(own)):
        rep = np.repeat(own[r : r + 1], len(grid), 0)
        nom = np.repeat(nominal[r : r + 1], len(grid), 0)
        safe = (robot_change_check(SAFETY, model, rep, nom, grid) >= 0).all(axis=1)
        if not safe.any():
            continue  # brute force finds no safe change on its grid: nothing to compare
        best = np.linalg.norm(grid[safe] - target[r], axis=1).min()
        assert not infeasible[r]
        mine = np.linalg.norm(delta[r] - target[r])
        # The filter is exact in the acceleration and searches the turn on 721 points.
        assert mine <= best + 2 * spacing, (r, mine, best)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.kind)
def test_noise_free_closed_loops_from_random_moving_starts_stay_out(model):
    """2000 moving starts the scenario check accepts; each step's target pulls straight at
    the nearest zone; 10 noise-free steps: every segment stays out by the margin."""
    rng = np.random.default_rng(3)
    safety = SAFETY
    own = random_states(rng, 2000)
    p1 = own[:, :2] + model.dt * own[:, 3:4] * np.column_stack(
        [np.cos(own[:, 2]), np.sin(own[:, 2])]
    )
    # The check's conditions with segment rows, batched (h(p_0) >= 0 and the fixed first
    # segment out by the margin); start_problem itself must agree on a subsample.
    p0 = own[:, :2]
    accepted = (safety.barrier(p0) >= 0).all(axis=1)
    accepted &= (safety.segment_distance(p0, p1) - safety.margin >= 0).all(axis=1)
    for k in range(0, len(own), 20):
        assert (safety.start_problem(own[k], model.dt, p1[k]) is None) == accepted[k]
    own = own[accepted]
    assert len(own) > 1000
    x = own.copy()
    worst = np.inf
    infeasible_steps = 0
    centre = np.array([5.0, 5.0])
    for _ in range(10):
        nominal = np.zeros((len(x), 2))
        towards = np.arctan2(*(centre - x[:, :2]).T[::-1]) - x[:, 2]
        target = np.column_stack([np.full(len(x), 1.0), 2.0 * towards / model.dt])
        delta, infeasible, _ = robot_safety_filter(safety, model, x, nominal, target)
        infeasible_steps += int(infeasible.sum())
        new = model.step(x, nominal + delta)
        s = np.linspace(0.0, 1.0, 101)
        points = x[:, None, :2] + s[None, :, None] * (new[:, None, :2] - x[:, None, :2])
        worst = min(worst, float(safety.signed_distance(points).min()))
        x = new
    assert infeasible_steps == 0
    assert worst >= safety.margin - 1e-6, worst


def test_the_shipped_unicycle_keep_out_example_runs_and_stays_out():
    scenario = load_scenario(SCENARIO)
    assert scenario.dynamics.kind == "unicycle" and scenario.safety.keep_out
    from locsec.sim.rollout import rollout

    scenario = scenario.with_updates({"adversary.particles": 200})
    plant = scenario.build_plant()
    controller = scenario.build_controller()
    adversary = scenario.build_adversary(plant)
    result = rollout(plant, controller, adversary, scenario.build_start(), runs=20, seed=0)
    assert result.segment_clearance.min() >= 0.0
    assert not result.infeasible.any()


def test_scenario_check_for_robots():
    text = SCENARIO.read_text()
    parse_scenario(text)  # accepted as shipped
    # A start whose first segment (fixed by heading and speed) enters the zone is refused.
    centre = load_scenario(SCENARIO).safety.keep_out[0].center
    start = f"start = [{centre[0] - 2.0}, {centre[1]}, 0.0, 2.0]"
    moving = "\n".join(start if line.startswith("start =") else line for line in text.splitlines())
    with pytest.raises(ValidationError, match=r"p_1 = \(") as err:
        parse_scenario(moving)
    assert "start" in str(err.value)
    # The same start heading away is accepted.
    away = moving.replace(f"{centre[1]}, 0.0, 2.0]", f"{centre[1]}, 3.14159, 2.0]")
    parse_scenario(away)
    # u_max is the double integrator's; with a robot it is refused naming the field.
    with pytest.raises(ValidationError, match=r"safety\.u_max"):
        parse_scenario(text.replace("speed_max = 1.5", "u_max = 1.0\nspeed_max = 1.5"))
