"""The mission (issue 19): per-run effort against the nominal twin, arrival for every controller.

Independent computations: the noise-free closed loop simulated step by step (the terminal
prediction and its gain by finite differences), a general SOCP solver (cvxpy/Clarabel) for the
projection onto the terminal-feasible disc, and the nominal rollout itself for the twin.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from locsec.config.scenario import letter_scenario, parse_scenario
from locsec.errors import ValidationError
from locsec.models.mission import (
    Mission,
    mission_rows,
    nominal_path,
    project_terminal,
    terminal_prediction,
)
from locsec.sim import metrics
from locsec.sim.rollout import rollout


def _letter(**updates):
    return letter_scenario().with_updates(updates) if updates else letter_scenario()


def _waypoints():
    return _letter(
        **{
            "nominal": {
                "kind": "waypoints",
                "waypoints": [[10.0, 5.0], [20.0, 0.0]],
                "arrive_by": [5, 10],
            }
        }
    )


def _end(plant, t, x, pi, delta):
    """``p_T`` of the noise-free closed loop from ``x`` with ``u_t = pi + delta``, simulated."""
    u = pi + delta
    for k in range(t, plant.steps):
        if k > t:
            u = plant.policy(k, x)
        x = plant.dynamics.step(x, u)
    return x[:, :2]


@pytest.mark.parametrize("make", [_letter, _waypoints], ids=["schedule", "waypoints"])
@pytest.mark.parametrize("t", [0, 4, 8, 9])
def test_terminal_prediction_against_the_simulated_closed_loop(make, t):
    plant = make().build_plant()
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.normal(3, 2, (5, 2)), rng.normal(0, 0.5, (5, 2))], axis=1)
    pi = plant.policy(t, x)
    pred = terminal_prediction(plant, t, x, pi)
    np.testing.assert_allclose(pred.free, _end(plant, t, x, pi, 0.0), atol=1e-12)
    h = 1e-5
    for i in range(2):
        e = np.zeros((5, 2))
        e[:, i] = h
        fd = (_end(plant, t, x, pi, e) - _end(plant, t, x, pi, -e)) / (2 * h)
        np.testing.assert_allclose(pred.gain[:, :, i], fd, atol=1e-6)
    # Eq. (2) with an open-loop schedule: G_t = (T - 1 - t) dt I, and the capacity sums the rest.
    if make is _letter:
        g = plant.steps - 1 - t
        np.testing.assert_allclose(pred.gain, np.broadcast_to(g * np.eye(2), (5, 2, 2)))
        np.testing.assert_allclose(pred.capacity, sum(range(1, max(g, 0))))
        assert pred.moves.all() == (g > 0)
        assert pred.last == (g <= 1)


def _socp_projection(target, free, gain, goal, rho):
    cp = pytest.importorskip("cvxpy")
    d = cp.Variable(2)
    problem = cp.Problem(
        cp.Minimize(cp.sum_squares(d - target)), [cp.norm(free + gain @ d - goal) <= rho]
    )
    problem.solve(solver=cp.CLARABEL)
    return d.value


def test_projection_equals_a_general_socp_solver():
    rng = np.random.default_rng(7)
    runs = 40
    mission = Mission(2.0, (1.0, -1.0), 0.5)
    gain = rng.normal(0, 1, (runs, 2, 2))
    gain[: runs // 2] = 3.0 * np.eye(2)  # eq. (2)'s isotropic gain, then general ones
    plant_like = terminal_prediction(
        _letter().build_plant(), 5, np.zeros((runs, 4)), np.zeros((runs, 2))
    )
    pred = replace(
        plant_like,
        free=rng.normal(0, 10, (runs, 2)),
        gain=gain,
        capacity=rng.uniform(0, 2, runs),
        margin=np.full(runs, 0.1),
        moves=np.ones(runs, bool),
        last=False,
    )
    target = rng.normal(0, 3, (runs, 2))
    delta, missed = project_terminal(mission, pred, target)
    assert not missed.any()
    rho = 2.0 - 0.1 + 0.5 * pred.capacity
    for r in range(runs):
        ref = _socp_projection(target[r], pred.free[r], gain[r], np.array(mission.goal), rho[r])
        np.testing.assert_allclose(delta[r], ref, atol=2e-5 * (1 + np.abs(ref).max()))
    assert not pred.off(mission, delta).any()
    # Inside already: untouched, bit for bit.
    end = pred.free + np.einsum("rij,rj->ri", gain, target)
    inside = np.linalg.norm(end - mission.goal, axis=1)
    keep = inside <= rho
    np.testing.assert_array_equal(delta[keep], target[keep])


def test_mission_rows_are_an_inscribed_polygon_of_the_disc():
    plant = _letter().build_plant()
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.normal(5, 3, (50, 2)), rng.normal(0, 1, (50, 2))], axis=1)
    pi = plant.policy(3, x)
    pred = terminal_prediction(plant, 3, x, pi)
    mission = Mission(1.5, (20.0, 5.0), 0.3)
    a, b = mission_rows(mission, pred)
    # Trial changes around the disc's centre in delta space, (goal - f) / g for G = g I.
    g = pred.gain[:, 0, 0]
    rho = 1.5 - pred.margin + 0.3 * pred.capacity
    centre = (np.asarray(mission.goal) - pred.free) / g[:, None]
    for scale in (0.5, 0.99, 1.01, 2.0):
        angle = rng.uniform(0, 2 * np.pi, 50)
        trial = centre + scale * (rho / g)[:, None] * np.stack([np.cos(angle), np.sin(angle)], 1)
        in_polygon = np.all(np.einsum("rmj,rj->rm", a, trial) <= b, axis=1)
        end = pred.free + np.einsum("rij,rj->ri", pred.gain, trial)
        in_disc = np.linalg.norm(end - mission.goal, axis=1) <= rho * (1 + 1e-12)
        assert not np.any(in_polygon & ~in_disc)  # the polygon lies inside the disc
        if scale < np.cos(np.pi / 16):
            assert in_polygon.all()  # and contains the disc of radius rho cos(pi / M)
        if scale > 1:
            assert not in_disc.any() and not in_polygon.any()
    # Out of reach only beyond arrive_within itself (the margin is a reserve, not a miss).
    end = pred.free + np.einsum("rij,rj->ri", pred.gain, centre)
    np.testing.assert_allclose(end, np.broadcast_to(mission.goal, end.shape), atol=1e-9)
    assert not pred.off(mission, centre).any()


def test_the_twin_is_the_nominal_rollout_bit_for_bit():
    for scenario in (
        _letter(),
        _letter(**{"monte_carlo.self_localization_std": 0.05}),
        parse_scenario(open("scenarios/keep_out.toml").read()),
        _letter(**{"mission.arrive_within": 1.0}),
    ):
        plant = scenario.build_plant()
        adv = scenario.build_adversary(plant, particles=50)
        std = scenario.monte_carlo.self_localization_std
        nominal = rollout(plant, scenario.build_nominal(), adv, scenario.start, 20, 3, std)
        taylor = rollout(plant, scenario.build_controller(), adv, scenario.start, 20, 3, std)
        np.testing.assert_array_equal(nominal.twin, nominal.states)
        np.testing.assert_array_equal(taylor.twin, nominal.states)
        dev = metrics.deviation_per_run(taylor)
        gap = np.linalg.norm(taylor.states[..., :2] - nominal.states[..., :2], axis=-1)
        np.testing.assert_array_equal(dev, gap.max(axis=1))
        without = replace(taylor, twin=None)
        np.testing.assert_array_equal(dev, metrics.deviation_per_run(without, nominal))


def test_per_run_effort_in_the_summary():
    scenario = _letter()
    plant = scenario.build_plant()
    adv = scenario.build_adversary(plant, particles=50)
    result = rollout(plant, scenario.build_controller(alpha=4.5), adv, scenario.start, 20, 0)
    s = metrics.summary(result)
    gap = np.linalg.norm(result.states[..., :2] - result.twin[..., :2], axis=-1)
    assert s["deviation"] == pytest.approx(gap.max(axis=1).mean())
    assert s["deviation_p90"] == pytest.approx(np.percentile(gap.max(axis=1), 90))
    assert s["final_offset"] == pytest.approx(gap[:, -1].mean())
    assert s["final_offset_p90"] == pytest.approx(np.percentile(gap[:, -1], 90))
    goal = nominal_path(plant, scenario.start)[-1, :2]
    np.testing.assert_array_equal(result.goal, goal)
    assert s["goal_offset"] == pytest.approx(
        np.linalg.norm(result.states[:, -1, :2] - goal, axis=1).mean()
    )
    assert np.isnan(s["arrived"]) and result.arrive_within == np.inf  # no radius, no arrival
    # The letter's controller at 4.5 abandons the mission: the per-run deviation says so, and
    # chi (of the mean paths) is not larger than it.
    assert s["deviation"] > 20.0 and metrics.chi(result, result) == 0.0


@pytest.mark.parametrize(
    "name, alpha", [("nominal", None), ("random", None), ("taylor", 1.0), ("taylor", 4.5)]
)
def test_every_controller_arrives(name, alpha):
    """``arrive_within = 1`` at the letter's noise: at least 99 % of runs end within 1 m."""
    scenario = _letter(**{"mission.arrive_within": 1.0})
    plant = scenario.build_plant()
    adv = scenario.build_adversary(plant, particles=200)
    controller = {
        "nominal": scenario.build_nominal,
        "random": scenario.build_random,
    }.get(name, lambda: scenario.build_controller(alpha=alpha))()
    result = rollout(plant, controller, adv, scenario.start, 100, 0)
    s = metrics.summary(result)
    assert s["arrived"] >= 0.99, s
    assert s["off_mission_fraction"] == 0.0
    assert result.arrive_within == 1.0


def test_noise_free_any_target_stays_terminal_feasible():
    """By induction, a step inside the terminal-feasible set leaves the next one reachable:
    with no disturbance, arbitrary (large, random) changes are kept within reach to the end."""
    scenario = _letter(**{"mission.arrive_within": 0.5, "dynamics.q": 0.0})
    plant = scenario.build_plant()
    rng = np.random.default_rng(0)
    x = np.broadcast_to(np.array(scenario.start), (30, 4)).copy()
    for t in range(plant.steps):
        pi = plant.policy(t, x)
        pred = terminal_prediction(plant, t, x, pi)
        delta, missed = project_terminal(plant.mission, pred, rng.normal(0, 5, (30, 2)))
        assert not missed.any() and not pred.off(plant.mission, delta).any()
        x = plant.dynamics.step(x, pi + delta)
    assert np.all(np.linalg.norm(x[:, :2] - plant.mission.goal, axis=1) <= 0.5 + 1e-9)


def test_scenario_mission_table():
    text = open("scenarios/letter.toml").read() + "\n[mission]\narrive_within = 2.0\n"
    scenario = parse_scenario(text)
    mission = scenario.build_plant().mission
    assert mission.arrive_within == 2.0
    np.testing.assert_allclose(mission.goal, (24.9, 8.7))  # the nominal's noise-free end
    assert mission.correction_max == pytest.approx(np.hypot(0.9, 1.8))
    assert letter_scenario().build_plant().mission is None  # the letter: no requirement
    with pytest.raises(ValidationError, match=r"mission\.goal.*no effect"):
        parse_scenario(open("scenarios/letter.toml").read() + "\n[mission]\ngoal = [1, 2]\n")
    with pytest.raises(ValidationError, match=r"mission\.arrive_within"):
        parse_scenario(text.replace("arrive_within = 2.0", "arrive_within = -1"))
    horizon = text.replace('name = "taylor"', 'name = "horizon"\noptions = {terminal_radius = 1}')
    with pytest.raises(ValidationError, match=r"terminal_radius.*conflicts"):
        parse_scenario(horizon)
