"""Wheeled robots (locsec.models.vehicles): closed forms, the two-step Jacobian, the Taylor step
through it, the scenario kind and the adversary's motion model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from locsec.adversary import FilterState, ParticleFilter, RaoBlackwellisedFilter
from locsec.config.scenario import load_scenario
from locsec.control import ControllerSettings, TaylorController
from locsec.control.taylor import taylor_delta
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.network import Network
from locsec.models.plant import Plant
from locsec.models.policies import Schedule
from locsec.models.vehicles import (
    HeadingTracker,
    KinematicBicycle,
    Unicycle,
    from_cartesian,
    linearised_pcrb,
    to_cartesian,
)
from locsec.sim.rollout import rollout

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "unicycle.toml"
NODES = np.array([[5.0, 4.0], [8.0, -3.0], [12.0, 5.0], [16.0, -2.0], [20.0, 3.0]])
ROBOTS = [Unicycle(dt=0.7), KinematicBicycle(dt=0.7, wheelbase=1.3, max_steer=1.2)]


def _states_inputs(rng, n=20):
    x = np.column_stack(
        [rng.uniform(-5, 5, (n, 2)), rng.uniform(-np.pi, np.pi, n), rng.uniform(0.3, 2.0, n)]
    )
    u = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-0.8, 0.8, n)])
    return x, u


# -- closed forms of the step ------------------------------------------------------------------
def test_unicycle_straight_line_at_constant_speed():
    robot = Unicycle(dt=0.5)
    x = np.array([1.0, -2.0, 0.4, 1.5])
    for k in range(1, 30):
        x = robot.step(x, [0.0, 0.0])
        expected = np.array([1.0, -2.0]) + k * 0.5 * 1.5 * np.array([np.cos(0.4), np.sin(0.4)])
        np.testing.assert_allclose(x[:2], expected, atol=1e-12)
        np.testing.assert_allclose(x[2:], [0.4, 1.5], atol=1e-15)


def test_unicycle_constant_turn_rate_is_a_circle():
    # Euler steps of length s = dt v turning by phi = dt omega are the vertices of a regular
    # polygon inscribed in the circle of radius s / (2 sin(phi / 2)).
    dt, v, omega, theta0 = 0.4, 1.3, 0.35, 0.2
    robot = Unicycle(dt=dt)
    x0 = np.array([2.0, 1.0, theta0, v])
    radius = dt * v / (2 * np.sin(dt * omega / 2))
    shift = theta0 - dt * omega / 2
    centre = x0[:2] - radius * np.array([np.sin(shift), -np.cos(shift)])
    x = x0
    for k in range(1, 60):
        x = robot.step(x, [0.0, omega])
        np.testing.assert_allclose(np.linalg.norm(x[:2] - centre), radius, rtol=1e-12)
        np.testing.assert_allclose(x[2], theta0 + k * dt * omega, rtol=1e-13)
    # and the radius tends to the continuous one, v / omega
    assert abs(radius - v / omega) < 0.01 * v / omega


def test_bicycle_is_a_unicycle_with_omega_v_tan_delta_over_l(rng):
    bike = KinematicBicycle(dt=0.3, wheelbase=2.0, max_steer=1.0)
    uni = Unicycle(dt=0.3)
    x, u = _states_inputs(rng)
    omega = x[:, 3] * np.tan(u[:, 1]) / 2.0
    np.testing.assert_allclose(
        bike.step(x, u), uni.step(x, np.column_stack([u[:, 0], omega])), rtol=1e-14
    )


def test_step_adds_the_disturbance_through_its_factor(rng):
    q = np.array([[1e-2, 2e-3, 0, 0], [2e-3, 2e-2, 0, 0], [0, 0, 3e-3, 0], [0, 0, 0, 4e-2]])
    robot = Unicycle(dt=1.0, q=q)
    factor = robot.noise_factor
    np.testing.assert_allclose(factor @ factor.T, q, atol=1e-15)
    x, u = _states_inputs(rng, 5)
    z = rng.standard_normal((5, 4))
    np.testing.assert_allclose(robot.step(x, u, z) - robot.step(x, u), z @ factor.T, atol=1e-14)


def test_cartesian_round_trip(rng):
    x, _ = _states_inputs(rng)
    np.testing.assert_allclose(from_cartesian(to_cartesian(x)), x, atol=1e-13)
    np.testing.assert_allclose(
        to_cartesian(x)[:, 2:], x[:, 3:] * np.column_stack([np.cos(x[:, 2]), np.sin(x[:, 2])])
    )


# -- the two-step prediction and its Jacobian ----------------------------------------------------
@pytest.mark.parametrize("robot", ROBOTS, ids=["unicycle", "bicycle"])
def test_position_jacobian_matches_finite_differences(robot, rng):
    x, u = _states_inputs(rng)
    jac = robot.position_jacobian(x, u)
    h = 1e-6
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        fd = (robot.predict_position(x, u + e) - robot.predict_position(x, u - e)) / (2 * h)
        np.testing.assert_allclose(jac[:, :, i], fd, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("robot", ROBOTS, ids=["unicycle", "bicycle"])
def test_linearised_prediction_is_second_order_in_delta(robot, rng):
    x, u = _states_inputs(rng)
    jac = robot.position_jacobian(x, u)
    direction = rng.standard_normal((len(x), 2))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    ratios = []
    for h in (1e-1, 5e-2, 2.5e-2, 1.25e-2, 6.25e-3):
        d = h * direction
        linear = robot.predict_position(x, u) + np.einsum("rij,rj->ri", jac, d)
        err = np.linalg.norm(robot.predict_position(x, u + d) - linear, axis=1)
        ratios.append(err / h**2)
    ratios = np.array(ratios)
    assert np.all(ratios < 10.0)  # error / ||delta||^2 bounded as delta -> 0
    # and it is a genuine second-order term: the ratio settles (halving h changes it little)
    np.testing.assert_allclose(ratios[-1], ratios[-2], rtol=0.05, atol=1e-9)
    assert np.all(ratios[-1] > 1e-4)


def test_double_integrator_position_jacobian_is_dt_identity(rng):
    dyn = DoubleIntegrator(dt=0.6)
    x = rng.standard_normal((3, 5, 4))
    u = rng.standard_normal((5, 2))
    jac = dyn.position_jacobian(x, u)
    assert jac.shape == (3, 5, 2, 2)
    np.testing.assert_array_equal(jac, np.broadcast_to(0.6 * np.eye(2), (3, 5, 2, 2)))
    h = 1e-3
    e = np.array([h, 0.0])
    fd = (dyn.predict_position(x, u + e) - dyn.predict_position(x, u - e)) / (2 * h)
    np.testing.assert_allclose(fd, jac[..., 0], atol=1e-10)


def test_predict_position_is_the_noise_free_step(rng):
    robot = ROBOTS[1]
    x, u = _states_inputs(rng)
    two = robot.step(robot.step(x, u), np.zeros(2))
    np.testing.assert_array_equal(robot.predict_position(x, u, steps=2), two[:, :2])
    # after the first step the input is zero (constant speed and heading)
    three = robot.step(two, np.zeros(2))
    np.testing.assert_array_equal(robot.predict_position(x, u, steps=3), three[:, :2])
    with pytest.raises(ValidationError, match="steps"):
        robot.predict_position(x, u, steps=0)


def test_bicycle_saturated_steering_has_no_lateral_effect():
    bike = KinematicBicycle(dt=1.0, wheelbase=1.0, max_steer=0.5)
    jac = bike.position_jacobian([0.0, 0.0, 0.0, 1.0], [0.0, 0.7])
    np.testing.assert_array_equal(jac[:, 1], 0.0)
    with pytest.raises(ValidationError, match="max_steer"):
        KinematicBicycle(max_steer=2.0)
    with pytest.raises(ValidationError, match="wheelbase"):
        KinematicBicycle(wheelbase=0.0)


@pytest.mark.parametrize("robot", ROBOTS, ids=["unicycle", "bicycle"])
def test_state_jacobian_matches_finite_differences(robot, rng):
    x, u = _states_inputs(rng)
    jac = robot.state_jacobian(x, u)
    h = 1e-6
    for i in range(4):
        e = np.zeros(4)
        e[i] = h
        fd = (robot.step(x + e, u) - robot.step(x - e, u)) / (2 * h)
        np.testing.assert_allclose(jac[:, :, i], fd, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("robot", ROBOTS, ids=["unicycle", "bicycle"])
def test_linearised_pcrb_equals_the_information_form(robot, rng):
    # Independent: J_{t+1} = (Q + F J_t^{-1} F^T)^{-1} + blockdiag(J(p_{t+1}), 0) with explicit
    # inverses (Tichavsky et al. 1998), F the step's Jacobian along the path.
    from dataclasses import replace

    from locsec.core.information import measurement_information

    robot = replace(robot, q=np.diag([1e-2, 2e-2, 1e-3, 5e-3]))
    net = Network(NODES)
    x0, _ = _states_inputs(rng, 3)
    u = rng.uniform(-0.3, 0.3, (3, 6, 2))
    states = [x0]
    for t in range(6):
        states.append(robot.step(states[-1], u[:, t]))
    states = np.stack(states, axis=1)
    std = np.array([1.0, 0.5, 0.2, 0.3])
    ours = linearised_pcrb(states, u, net, robot, std)
    info = np.broadcast_to(np.diag(1 / std**2), (3, 4, 4)).copy()
    expected = [np.sqrt(np.trace(np.linalg.inv(info)[:, :2, :2], axis1=1, axis2=2))]
    for t in range(6):
        f = robot.state_jacobian(states[:, t], u[:, t])
        prior = np.linalg.inv(robot.q + f @ np.linalg.inv(info) @ f.swapaxes(1, 2))
        info = prior.copy()
        info[:, :2, :2] += measurement_information(states[:, t + 1, :2], net)
        cov = np.linalg.inv(info)
        expected.append(np.sqrt(cov[:, 0, 0] + cov[:, 1, 1]))
    np.testing.assert_allclose(ours, np.stack(expected, axis=1), rtol=1e-9)


# -- the Taylor step through the Jacobian ------------------------------------------------------
def _plant(dyn, policy=None):
    policy = policy or Schedule((0,), np.array([[0.1, 0.05]]))
    return Plant(Network(NODES), dyn, policy, 10)


@pytest.mark.parametrize("robot", ROBOTS, ids=["unicycle", "bicycle"])
@pytest.mark.parametrize("d_max", [np.inf, 0.05])
def test_taylor_step_is_clip_of_the_gradient_through_the_prediction(robot, d_max, rng):
    # Independent: the gradient of det J(predict_position(x, u + delta)) at delta = 0 by
    # central differences (the chain rule the controller uses is B^T grad det J).
    net = Network(NODES)
    x, u = _states_inputs(rng, 6)
    x[:, :2] += [10.0, 0.0]
    alpha = 3.0
    ctrl = TaylorController(ControllerSettings(alpha=alpha, d_max=d_max))
    delta = ctrl.decide(_plant(robot), 0, x, u, rng).delta
    h = 1e-6
    grad = np.empty((len(x), 2))
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        up = net.det_fim(robot.predict_position(x, u + e))
        down = net.det_fim(robot.predict_position(x, u - e))
        grad[:, i] = (up - down) / (2 * h)
    np.testing.assert_allclose(
        delta, np.clip(-alpha * grad / 2, -d_max, d_max), rtol=1e-5, atol=1e-9
    )


def test_taylor_for_the_double_integrator_is_unchanged(rng):
    dyn = DoubleIntegrator(dt=0.8)
    x = rng.uniform(-3, 12, (7, 4))
    u = rng.uniform(-1, 1, (7, 2))
    ctrl = TaylorController(ControllerSettings(alpha=2.5, d_max=0.4))
    delta = ctrl.decide(_plant(dyn), 0, x, u, rng).delta
    p_pred = x[:, :2] + 2 * 0.8 * x[:, 2:] + 0.8 * u
    np.testing.assert_array_equal(delta, taylor_delta(p_pred, NODES, 2.5 * 0.8, 0.4))
    # and the general path through B = dt I agrees to rounding
    general = ctrl._decide_through_jacobian(_plant(dyn), x, u).delta
    np.testing.assert_allclose(general, delta, rtol=1e-12, atol=1e-15)


# -- the heading tracker -----------------------------------------------------------------------
def test_heading_tracker_steers_towards_the_waypoint():
    kw = {"speed": 1.0, "heading_gain": 0.5, "speed_gain": 0.4, "u_max": 0.3, "turn_max": 10.0}
    tracker = HeadingTracker(np.array([[10.0, 3.0]]), (20,), **kw)
    u = tracker(0, np.array([[0.0, 0.0, 0.0, 0.5], [0.0, 0.0, 3.0, 2.0]]))
    bearing = np.arctan2(3.0, 10.0)
    np.testing.assert_allclose(u, [[0.4 * 0.5, 0.5 * bearing], [-0.3, 0.5 * (bearing - 3.0)]])
    # across the +-pi cut: the short way round (bearing 2.85 from heading -3.0: turn right)
    behind = HeadingTracker(np.array([[-10.0, 3.0]]), (20,), **kw)
    u = behind(0, np.array([[0.0, 0.0, -3.0, 1.0]]))
    error = np.arctan2(3.0, -10.0) + 3.0 - 2 * np.pi
    assert -np.pi <= error < 0
    np.testing.assert_allclose(u[0], [0.0, 0.5 * error])


# -- the scenario ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def unicycle_runs():
    s = load_scenario(SCENARIO)
    plant = s.build_plant()
    adv = s.build_adversary(plant)
    start = s.build_start()

    def run(name, alpha=None, adversary=adv, runs=50):
        ctrl = s.build_controller(name, alpha=alpha)
        return rollout(plant, ctrl, adversary, start, runs=runs, seed=0, workers=1)

    return s, plant, run


def test_taylor_lowers_det_j_on_the_unicycle_scenario(unicycle_runs):
    _, plant, run = unicycle_runs
    assert isinstance(plant.dynamics, Unicycle)
    nominal = run("nominal").det_j.sum(axis=1)
    taylor = run("taylor", alpha=2.0).det_j.sum(axis=1)
    # measured: 110.82 -> 107.40, paired difference -3.42 +- 0.23 (50 runs, seed 0)
    assert taylor.mean() < nominal.mean() - 2.0


def test_rollout_with_both_adversary_motion_models(unicycle_runs):
    s, plant, run = unicycle_runs
    true_model = run("taylor", runs=10)
    assert true_model.smoothed is None  # the RTS smoother is linear
    assert np.all(np.isfinite(true_model.pcrb)) and np.all(true_model.pcrb > 0)
    bound = linearised_pcrb(
        true_model.states, true_model.controls, plant.network, plant.dynamics, [1, 1, 0.1, 0.1]
    )
    np.testing.assert_array_equal(true_model.pcrb, bound)  # along the applied inputs
    mis = s.with_updates(
        {
            "adversary.motion": "double_integrator",
            "adversary.input_knowledge": "none",
            "adversary.filter": "rbpf",
        }
    )
    adv = mis.build_adversary(plant)
    assert isinstance(adv.dynamics, DoubleIntegrator)
    np.testing.assert_allclose(adv.prior_mean, to_cartesian(s.build_start()))
    mismatched = run("taylor", adversary=adv, runs=10)
    for r in (true_model, mismatched):
        for name in ("states", "estimates", "det_j", "deltas", "covariances"):
            assert np.all(np.isfinite(getattr(r, name))), name
    assert mismatched.smoothed is not None and np.all(np.isfinite(mismatched.smoothed))
    # the same disturbance draws: the nominal paths of both agree up to the control changes
    assert true_model.states.shape == mismatched.states.shape == (10, 21, 4)


def test_bootstrap_filter_moves_particles_by_the_vehicle_step(rng):
    robot = Unicycle(dt=1.0, q=0.0)
    pf = ParticleFilter(robot, Network(NODES), n_particles=5)
    x, u = _states_inputs(rng, 15)
    state = FilterState(x.reshape(3, 5, 4), np.full((3, 5), -np.log(5)))
    moved = pf.predict(state, u[:3], rng).particles
    np.testing.assert_allclose(moved, robot.step(x.reshape(3, 5, 4), u[:3, None, :]))


# -- what is not supported, and how it says so -------------------------------------------------
def test_rbpf_needs_the_double_integrator():
    with pytest.raises(ValidationError, match="filter") as info:
        RaoBlackwellisedFilter(Unicycle(), Network(NODES), n_particles=10)
    assert info.value.field == "filter"


@pytest.mark.parametrize(
    ("updates", "field"),
    [
        ({"adversary.filter": "rbpf"}, "adversary.filter"),
        ({"adversary.motion": "double_integrator"}, "adversary.input_knowledge"),
        (
            {"controller.name": "horizon", "controller.options": {"objective": "posterior"}},
            "controller.options.objective",
        ),
        (
            {"controller.name": "exact", "controller.options": {"speed_max": 3.0}},
            "controller.options.speed_max",
        ),
        (
            {
                "controller.name": "expected",
                "adversary.motion": "double_integrator",
                "adversary.input_knowledge": "none",
            },
            "controller.name",
        ),
        ({"nominal.kind": "waypoints"}, "nominal.kind"),
        ({"dynamics.wheelbase": 2.0}, "dynamics.wheelbase"),
        ({"dynamics.kind": "double_integrator"}, "nominal.kind"),
        ({"adversary.kernel": "numba"}, "adversary.kernel"),
        ({"safety.u_max": 2.0}, "safety.u_max"),  # speed_max and keep-out zones hold for robots
    ],
)
def test_unsupported_settings_name_the_field(updates, field):
    s = load_scenario(SCENARIO)
    with pytest.raises(ValidationError) as info:
        s.with_updates(updates)
    assert any(p.field == field for p in info.value.problems), str(info.value)


def test_bicycle_scenario_runs():
    s = load_scenario(SCENARIO).with_updates(
        {"dynamics.kind": "bicycle", "dynamics.wheelbase": 1.5}
    )
    plant = s.build_plant()
    assert isinstance(plant.dynamics, KinematicBicycle)
    r = rollout(
        plant,
        s.build_controller(),
        s.build_adversary(plant),
        s.build_start(),
        runs=10,
        seed=1,
        workers=1,
    )
    assert np.all(np.isfinite(r.det_j)) and np.any(r.deltas != 0)
    # the bicycle's transition Jacobian depends on the steering: the bound follows the applied one
    bound = linearised_pcrb(r.states, r.controls, plant.network, plant.dynamics, [1, 1, 0.1, 0.1])
    np.testing.assert_array_equal(r.pcrb, bound)


class _Recorder:
    """A controller that changes nothing and records the certainty-equivalent states it sees."""

    name = "recorder"

    def __init__(self) -> None:
        self.settings = ControllerSettings(alpha=0.0)
        self.seen: list[np.ndarray] = []

    def decide(self, plant, t, x_ce, nominal, rng, memory=None, belief=None):
        from locsec.control.base import Decision

        self.seen.append(np.array(x_ce))
        return Decision(np.zeros_like(nominal))


def test_a_double_integrator_estimate_reaches_the_agent_as_a_vehicle_state():
    s = load_scenario(SCENARIO).with_updates(
        {"adversary.motion": "double_integrator", "adversary.input_knowledge": "none"}
    )
    plant = s.build_plant()
    spy = _Recorder()
    r = rollout(
        plant,
        spy,
        s.build_adversary(plant),
        s.build_start(),
        runs=10,
        seed=2,
        workers=1,
        emulation="oracle",
    )
    for t, x_ce in enumerate(spy.seen):
        np.testing.assert_allclose(x_ce, from_cartesian(r.estimates[:, t]), rtol=1e-13)


# -- the planners on a robot: the closed loop linearised along its path ----------------------------
@pytest.mark.parametrize("robot", ROBOTS, ids=["unicycle", "bicycle"])
def test_planner_closed_loop_sensitivities_match_finite_differences(robot, rng):
    from locsec.control.registry import make_controller
    from locsec.models.vehicles import HeadingTracker

    policy = HeadingTracker(np.array([[6.0, 2.0], [14.0, -1.0]]), (6, 12), speed=1.2)
    plant = Plant(Network(NODES), robot, policy, 12)
    controller = make_controller("horizon", ControllerSettings(alpha=1.0), horizon=4)
    x0 = np.array([[0.0, 0.5, 0.2, 1.0], [1.0, -0.5, -0.3, 0.8]])
    nominal = policy(0, x0)
    deltas = rng.uniform(-0.3, 0.3, (2, 4, 2))
    _, sens, trans = controller._closed_loop(plant, 0, x0, nominal, deltas)
    # independent: the nonlinear closed loop stepped by the robot, by central differences
    h = 1e-6
    for i in range(4):
        for c in range(2):
            e = np.zeros_like(deltas)
            e[:, i, c] = h
            up = controller._closed_loop(plant, 0, x0, nominal, deltas + e)[0]
            down = controller._closed_loop(plant, 0, x0, nominal, deltas - e)[0]
            np.testing.assert_allclose(sens[:, :, i, :, c], (up - down) / (2 * h), atol=1e-6)
    for j in range(4):
        e = np.zeros_like(x0)
        e[:, j] = h
        # the first input is given (not the policy's reaction to x_t)
        up = controller._closed_loop(plant, 0, x0 + e, nominal, deltas)[0]
        down = controller._closed_loop(plant, 0, x0 - e, nominal, deltas)[0]
        np.testing.assert_allclose(trans[:, :, :, j], (up - down) / (2 * h), atol=1e-6)


@pytest.mark.parametrize("name", ["exact", "horizon"])
def test_planners_lower_det_j_on_the_unicycle_scenario(unicycle_runs, name):
    s, plant, _ = unicycle_runs
    from locsec.control.registry import make_controller

    adv, start = s.build_adversary(plant), s.build_start()
    nominal = rollout(plant, s.build_nominal(), adv, start, runs=20, seed=0)
    settings = s.build_controller("taylor", alpha=2.0).settings
    ctrl = make_controller(name, settings, **({"horizon": 5} if name == "horizon" else {}))
    result = rollout(plant, ctrl, adv, start, runs=20, seed=0)
    diff = result.det_j.sum(axis=1) - nominal.det_j.sum(axis=1)
    # measured (50 runs): exact -4.4 +- 0.23, horizon (H = 5) -8.9 +- 0.17 on about 110.8
    assert diff.mean() < -5 * diff.std(ddof=1) / np.sqrt(diff.size)
    assert result.converged.mean() > 0.9
    assert np.all(np.isfinite(result.deltas))
