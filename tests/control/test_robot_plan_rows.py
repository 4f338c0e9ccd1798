"""A wheeled robot's horizon plan carries the keep-out and speed rows (issue 21, item 3).

The rows of every planned step are those of the double integrator's plan
(:mod:`locsec.control.constrained`) on the robot's linearised closed loop, which the trust
region (:mod:`locsec.control.sequential`) re-linearises about each plan. Checked here on the
true nonlinear closed loop: the HO-CBF condition of every planned position written out from
the signed distance, the speed state against the limit, and the speed rows' gradients against
central differences through the robot's closed loop.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from control.test_sequential import central
from locsec.config.scenario import load_scenario
from locsec.control.constrained import PLAN_TOL, PlanConstrainedObjective, with_fields
from locsec.control.prediction import closed_loop

ROBOT = Path(__file__).resolve().parents[2] / "scenarios" / "unicycle_keep_out.toml"
#: The decision step: the window of 10 reaches across the disc from here.
STEP = 7


def _approached(step):
    """4 unicycles driven by the nominal towards the disc (starts spread by 0.3 m), at
    ``step``, with the scenario and its plant."""
    scenario = load_scenario(ROBOT)
    plant = scenario.build_plant()
    rng = np.random.default_rng(5)
    x = np.asarray(scenario.start, float) + rng.normal(0.0, [0.3, 0.3, 0.05, 0.05], (4, 4))
    for t in range(step):
        x = plant.dynamics.step(x, plant.policy(t, x))
    return scenario, plant, x


@pytest.fixture(scope="module")
def approach():
    """:func:`_approached` at :data:`STEP`."""
    return _approached(STEP)


def _plan(scenario, plant, x, **options):
    ctrl = scenario.build_controller("horizon", 1.0, horizon=10, **options)
    pi = plant.policy(STEP, x)
    decision = ctrl.decide(plant, STEP, x, pi, np.random.default_rng(1))
    delta = decision.memory["previous"]
    states = closed_loop(plant, STEP, x, pi, delta)[0]  # the true (nonlinear) closed loop
    return ctrl, decision, delta, states, pi


def _hocbf_gap(safety, states, k):
    """``h(p_{k+2}) - [(2 - g1 - g2) h(p_{k+1}) - (1 - g1)(1 - g2) h(p_k)]`` of the planned
    positions, from the signed distance less the margin (>= 0: met), ``(R, K)``."""
    g1, g2 = safety.gains
    h = safety.signed_distance(states[:, : k + 2, :2])[..., 0] - safety.margin
    return h[:, 2:] - ((2 - g1 - g2) * h[:, 1:-1] - (1 - g1) * (1 - g2) * h[:, :-2])


def test_a_robot_plan_carries_the_zone_rows_and_keeps_them(approach):
    scenario, plant, x = approach
    k = 10
    # Without the rows the plans run through the disc (the nominal heads at its centre).
    *_, free_states, _ = _plan(scenario, plant, x, plan_constraints=False)
    free_gap = _hocbf_gap(plant.safety, free_states, k)
    assert (free_gap.min(axis=1) < -0.1).sum() >= 2, free_gap.min(axis=1)
    ctrl, decision, _, states, _ = _plan(scenario, plant, x)
    assert ctrl.plan_constraints
    gap = _hocbf_gap(plant.safety, states, k)
    converged = decision.converged
    assert converged.any(), converged
    # Every converged plan meets every planned step's exact condition on the true closed loop,
    # and its positions and speeds stay out of the disc and under the limit.
    assert np.all(gap[converged] >= -PLAN_TOL), gap.min(axis=1)
    assert np.all(plant.safety.signed_distance(states[converged, 2 : k + 2, :2]) > 0)
    assert np.all(np.abs(states[converged, 1:11, 3]) <= plant.safety.speed_max + PLAN_TOL)
    # The plans that did not converge still end near the conditions (the trust region's last
    # accepted plan), not inside the disc.
    assert np.all(gap >= -0.05), gap.min(axis=1)


def test_a_robot_objective_is_plan_constrained_with_speed_rows(approach):
    scenario, plant, x = approach
    ctrl = scenario.build_controller("horizon", 1.0, horizon=4)
    pi = plant.policy(STEP, x)
    obj = ctrl.build_objective(plant, STEP, x, pi, np.random.default_rng(1))
    assert isinstance(obj, PlanConstrainedObjective)
    # One zone row per planned position, and +-v of the 4 planned speeds.
    assert obj.n_zone_rows == obj.n_positions
    assert obj.linear_offset.shape == (4, 8)
    off = scenario.build_controller("horizon", 1.0, horizon=4, plan_constraints=False)
    plain = off.build_objective(plant, STEP, x, pi, np.random.default_rng(1))
    assert not isinstance(plain, PlanConstrainedObjective)


def test_the_robot_speed_rows_match_the_closed_loop(approach):
    """The speed rows at the reference are the true speeds' excess, and their gradients are
    central differences of the true closed loop's speeds in the deltas."""
    scenario, plant, x = approach
    ctrl = scenario.build_controller("horizon", 1.0, horizon=4)
    pi = plant.policy(STEP, x)
    reference = np.random.default_rng(2).uniform(-0.3, 0.3, (4, 4, 2))
    obj = ctrl.build_objective(plant, STEP, x, pi, np.random.default_rng(1), reference=reference)
    rows = np.arange(4)
    speeds = closed_loop(plant, STEP, x, pi, reference)[0][:, 1:5, 3]
    limit = plant.safety.speed_max
    values = obj._linear(reference, rows)
    np.testing.assert_allclose(values, np.hstack([speeds - limit, -speeds - limit]), atol=1e-10)
    h = 1e-6
    flat = reference.reshape(4, -1)
    for j in range(flat.shape[1]):
        e = np.zeros_like(flat)
        e[:, j] = h
        up = closed_loop(plant, STEP, x, pi, (flat + e).reshape(reference.shape))[0]
        down = closed_loop(plant, STEP, x, pi, (flat - e).reshape(reference.shape))[0]
        column = (up[:, 1:5, 3] - down[:, 1:5, 3]) / (2 * h)
        np.testing.assert_allclose(obj.linear_jacobian[:, :4, j], column, atol=1e-6)
        np.testing.assert_allclose(obj.linear_jacobian[:, 4:, j], -column, atol=1e-6)


def test_with_fields_sets_the_plan_rows_own_fields_and_the_base(approach):
    """The trust region replaces the base's curvature and multipliers and the plan rows'
    multipliers through one call."""
    scenario, plant, x = approach
    ctrl = scenario.build_controller("horizon", 1.0, horizon=3)
    pi = plant.policy(STEP, x)
    obj = ctrl.build_objective(plant, STEP, x, pi, np.random.default_rng(1))
    n = obj.n_deltas * 2
    mu = np.full((4, obj.n_plan_constraints), 0.5)
    curvature = np.broadcast_to(np.eye(n), (4, n, n)).copy()
    moved = with_fields(obj, multipliers=mu, curvature=curvature, curvature_point=np.zeros((4, n)))
    assert moved.multipliers is mu and moved.base.curvature is curvature
    assert obj.base.curvature is None and obj.multipliers is not mu  # a copy: obj unchanged
    plain = obj.base
    assert with_fields(plain) is plain
    assert with_fields(plain, curvature=curvature).curvature is curvature
    assert dataclasses.is_dataclass(moved)


def test_the_independent_check_reads_a_robot_speed_state(approach):
    """:func:`plan_violation` on a robot: ``|v| - speed_max`` of the speed state (not the norm
    of heading and speed), and the zone condition of the planned positions."""
    from locsec.control.constrained import plan_violation

    _, plant, _ = approach
    far = np.zeros((1, 6, 4))
    far[0, :, 0] = np.arange(6.0)  # along the x axis, far from the disc at (12.4, 2.4)
    far[0, :, 2] = 3.0  # a heading that is not a speed
    far[0, :, 3] = 1.2
    delta = np.zeros((1, 4, 2))
    nominal = np.zeros((1, 2))
    assert plan_violation(plant.safety, plant, 0, nominal, far, delta, 4)[0] == 0.0
    far[0, 3, 3] = -1.9  # backwards, 0.4 m/s over the 1.5 m/s limit
    got = plan_violation(plant.safety, plant, 0, nominal, far, delta, 4)[0]
    assert got == pytest.approx(0.4)


#: Decision steps of the KKT check, and the converged runs (of 4) and the converged plans
#: with an active zone row each must show. At step 4, judged on the violation alone (without
#: the multipliers' term of the merit), 2 of the 4 runs converged; at step 8 two plans run
#: along the disc's row.
KKT_STEPS = {4: (3, 0), 8: (2, 1)}


@pytest.fixture(scope="module", params=sorted(KKT_STEPS))
def planned(request):
    """The horizon decision (H = 10, alpha 1, the zone rows) of 4 unicycles at a step of the
    nominal's approach, its true objective and the true closed loop."""
    step = request.param
    scenario, plant, x = _approached(step)
    ctrl = scenario.build_controller("horizon", 1.0, horizon=10)
    pi = plant.policy(step, x)
    decision = ctrl.decide(plant, step, x, pi, np.random.default_rng(1))

    def true_value(delta):
        model = ctrl.build_objective(plant, step, x, pi, np.random.default_rng(1), reference=delta)
        return model.value(delta, np.arange(delta.shape[0]))

    def states(delta):
        return closed_loop(plant, step, x, pi, delta)[0]

    return step, plant, ctrl, decision, true_value, states


def test_a_converged_robot_plan_with_zone_rows_is_a_kkt_point(planned):
    """Every converged plan: the true objective's gradient (central differences through the
    robot's closed loop) is balanced on the free deltas by nonnegative multipliers of its active
    constraints, the zone and speed rows of the plan and the nodes' clearance (NNLS), and points
    out of the box where a delta is at it (:data:`KKT_STEPS`)."""
    from scipy.optimize import nnls

    step, plant, ctrl, decision, true_value, states = planned
    delta, converged = decision.memory["previous"], decision.converged
    least_converged, least_on_a_zone = KKT_STEPS[step]
    assert converged.sum() >= least_converged, converged
    k = delta.shape[1]
    d_max = ctrl.settings.d_max
    nodes = np.asarray(plant.network.nodes)
    clearance = ctrl.node_clearance

    def rows(d):
        """Every constraint as ``c >= 0`` (met), ``(R, C)``: zone rows, speed rows (+-v),
        then node gaps."""
        s = states(d)
        zone = _hocbf_gap(plant.safety, s, k)
        speed = s[:, 1 : k + 1, 3]
        limit = plant.safety.speed_max
        gaps = np.linalg.norm(s[:, 2 : k + 2, None, :2] - nodes, axis=-1) ** 2 - clearance**2
        parts = [zone, limit - speed, limit + speed, gaps.reshape(d.shape[0], -1)]
        return np.concatenate(parts, axis=1)

    grad = central(true_value, delta)
    jac = central(rows, delta)  # (R, C, 2W)
    values = rows(delta)
    flat = delta.reshape(delta.shape[0], -1)
    assert np.all(values[converged] >= -PLAN_TOL)
    on_a_zone = 0
    for r in np.flatnonzero(converged):
        free = np.abs(flat[r]) < d_max - 1e-9
        active = values[r] < 1e-5
        on_a_zone += int(active[:k].any())
        a = jac[r][active]  # grad c_i, c_i >= 0: grad f = sum mu_i grad c_i
        if a.shape[0]:
            mult, _ = nnls(a[:, free].T, grad[r, free])
            residual = grad[r] - mult @ a
        else:
            residual = grad[r]
        assert np.abs(residual[free]).max(initial=0.0) < 1e-5, (r, residual[free])
        # at the box: the descent direction points out of it
        assert np.all(residual[~free] * np.sign(flat[r, ~free]) <= 1e-6)
    assert on_a_zone >= least_on_a_zone
