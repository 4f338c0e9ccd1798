"""The optimising planners on the letter scenario: node clearance, honest convergence, plans.

Every check here is independent of the solver's own bookkeeping: plans are re-simulated with a
plain loop of eq. (2), det J is summed from the per-node unit vectors with ``numpy.linalg.det``,
gradients are central finite differences, and the KKT multipliers come from a non-negative least
squares fit (scipy) over the constraints that are active at the returned point.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import nnls

from locsec.config.scenario import letter_scenario, load_scenario
from locsec.control.optimal import DEFAULT_NODE_CLEARANCE
from locsec.sim import metrics
from locsec.sim.rollout import rollout

ALPHA, HORIZON = 5.0, 10


def _det_j(points: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """det of ``sum_j u_j u_j^T`` (unit rii), straight from the definition, for ``(..., 2)``."""
    diff = nodes - points[..., None, :]
    u = diff / np.linalg.norm(diff, axis=-1, keepdims=True)
    return np.linalg.det(np.einsum("...jc,...jd->...cd", u, u))


def _simulate(x0, inputs, dt=1.0):
    """Positions ``p_1 .. p_L`` of eq. (2) under the inputs ``(R, L, 2)``, by a plain loop."""
    p, v = x0[:, :2].copy(), x0[:, 2:].copy()
    out = []
    for k in range(inputs.shape[1]):
        p = p + dt * v
        v = v + inputs[:, k]
        out.append(p)
    return np.stack(out, axis=1)


def _letter_plans(runs, node_clearance, seed=1):
    scenario = letter_scenario()
    plant = scenario.build_plant()
    rng = np.random.default_rng(seed)
    x = np.zeros((runs, 4))
    x[:, :2] += 0.01 * rng.standard_normal((runs, 2))  # the start plus 1 cm of noise
    nominal = plant.policy(0, x)
    ctrl = scenario.build_controller(
        name="horizon", alpha=ALPHA, horizon=HORIZON, node_clearance=node_clearance
    )
    decision = ctrl.decide(plant, 0, x, nominal, rng)
    schedule = np.stack([plant.policy(k, x) for k in range(plant.steps)], axis=1)
    return plant, x, schedule, decision


def _objective(x, schedule, deltas, nodes):
    """P1 over the window (the letter's schedule is open loop): f(delta) per run."""
    inputs = schedule.copy()
    inputs[:, : deltas.shape[1]] += deltas
    positions = _simulate(x, inputs)[:, 1 : deltas.shape[1] + 1]  # p_2 .. p_{W+1}
    return np.sum(deltas**2, axis=(1, 2)) + ALPHA * _det_j(positions, nodes).sum(axis=1)


def _fd_grad(fun, deltas, h=1e-6):
    flat = deltas.reshape(deltas.shape[0], -1)
    grad = np.empty_like(flat)
    for i in range(flat.shape[1]):
        e = np.zeros_like(flat)
        e[:, i] = h
        grad[:, i] = fun((flat + e).reshape(deltas.shape)) - fun((flat - e).reshape(deltas.shape))
        grad[:, i] /= 2 * h
    return grad


@pytest.fixture(scope="module")
def letter_plans():
    return _letter_plans(200, DEFAULT_NODE_CLEARANCE)


def _near_node_plans(node_clearance, runs=200, seed=3):
    """One-step plans (t = 3) from predicted positions within 0.4 m of node (10, 10), at rest:
    the unconstrained optimum of some of them is the jump of det J at the node."""
    scenario = letter_scenario()
    plant = scenario.build_plant()
    rng = np.random.default_rng(seed)
    x = np.zeros((runs, 4))
    x[:, :2] = np.array([10.0, 10.0]) + rng.uniform(-0.4, 0.4, (runs, 2))
    ctrl = scenario.build_controller(
        name="horizon", alpha=ALPHA, horizon=1, node_clearance=node_clearance
    )
    return plant, x, ctrl.decide(plant, 3, x, np.zeros((runs, 2)), rng)


@pytest.fixture(scope="module")
def near_node_plans():
    return _near_node_plans(DEFAULT_NODE_CLEARANCE)


def test_no_plan_closer_than_the_clearance(letter_plans, near_node_plans):
    assert DEFAULT_NODE_CLEARANCE == 0.25  # the documented default, metres
    plant, _, _, decision = letter_plans
    assert decision.plan.shape == (200, HORIZON - 1, 2)  # p_2 .. p_10: the window in the mission
    assert plant.network.ranges(decision.plan).min() >= DEFAULT_NODE_CLEARANCE
    plant, _, decision = near_node_plans
    assert decision.plan.shape == (200, 1, 2)
    distance = plant.network.ranges(decision.plan).min(axis=(1, 2))
    assert distance.min() >= DEFAULT_NODE_CLEARANCE
    # The clearance binds there: unconstrained, some of these plans end on node (10, 10).
    assert np.sum(distance < DEFAULT_NODE_CLEARANCE + 1e-4) >= 5


def test_converged_multi_step_plans_are_stationary(letter_plans):
    # H = 10 from the start: no clearance is active; the gradient of the objective, by central
    # differences of an independent simulation and det J, vanishes at every converged plan.
    plant, x, schedule, decision = letter_plans
    nodes = plant.network.nodes
    deltas = decision.memory["previous"]
    assert decision.converged.mean() > 0.9
    active = plant.network.ranges(decision.plan).min(axis=(1, 2)) < DEFAULT_NODE_CLEARANCE + 1e-3
    grad = _fd_grad(lambda d: _objective(x, schedule, d, nodes), deltas)
    ok = decision.converged & ~active
    assert ok.sum() > 150
    assert np.abs(grad[ok]).max() < 1e-5


def test_converged_one_step_plans_meet_an_independent_kkt_measure(near_node_plans):
    # P1 with the clearance: f = |d|^2 + alpha det J(p + d), c_j = c^2 - |p + d - q_j|^2 <= 0.
    plant, x, decision = near_node_plans
    nodes = plant.network.nodes
    p_pred = x[:, :2]  # at rest, no nominal input: p + 2 dt v + dt u = p
    delta = decision.memory["previous"][:, 0]
    assert decision.converged.mean() > 0.9

    def f(d):
        return np.sum(d * d, axis=-1) + ALPHA * _det_j(p_pred + d, nodes)

    h = 1e-6
    grad = np.stack([(f(delta + h * e) - f(delta - h * e)) / (2 * h) for e in np.eye(2)], axis=-1)
    residuals, n_active = [], 0
    for r in np.flatnonzero(decision.converged):
        gaps = p_pred[r] + delta[r] - nodes
        active = np.flatnonzero(np.linalg.norm(gaps, axis=1) < DEFAULT_NODE_CLEARANCE + 1e-4)
        if active.size == 0:
            residuals.append(np.abs(grad[r]).max())
            continue
        n_active += 1
        columns = -2.0 * gaps[active].T  # d c_j / d delta
        mu, _ = nnls(columns, -grad[r])
        residuals.append(np.abs(grad[r] + columns @ mu).max())
    assert n_active >= 5
    assert max(residuals) < 1e-5


def test_without_clearance_plans_at_a_node_are_not_reported_converged():
    # The old exploit: det J drops a node closer than 1e-12 of the layout's scale, so it jumps
    # there. Without a clearance some plans end on node (10, 10); the line search then fails
    # and such a decision must not count as converged.
    plant, _, decision = _near_node_plans(0.0)
    distance = plant.network.ranges(decision.plan).min(axis=(1, 2))
    at_node = distance < 1e-6
    assert at_node.sum() >= 3
    assert not decision.converged[at_node].any()
    assert decision.stuck[at_node].all()


@pytest.mark.parametrize(
    ("name", "options"),
    [("horizon", {"horizon": 5}), ("exact", {}), ("expected", {"belief": "unscented"})],
)
def test_closed_loop_rollout_keeps_clearance_and_counts_failures(letter, name, options):
    plant = letter.build_plant()
    ctrl = letter.build_controller(name=name, alpha=ALPHA, **options)
    adversary = letter.build_adversary(plant, particles=300)
    result = rollout(plant, ctrl, adversary, letter.build_start(), 20, 3)
    finite = np.isfinite(result.plan_clearance)
    assert finite[:, :-1].all()  # every step but the last moves a planned position
    assert result.plan_clearance[finite].min() >= DEFAULT_NODE_CLEARANCE
    assert result.stuck.shape == result.converged.shape
    assert not (result.stuck & result.converged).any()
    summary = metrics.summary(result)
    assert summary["min_plan_clearance"] == result.plan_clearance[finite].min()
    assert summary["stuck_fraction"] == result.stuck.mean()


def _waypoint_closed_loop(plant, t, x, deltas, steps):
    """Positions p_{t+1} .. p_{t+steps} of u_k = pi(x_k) + delta_k, by a plain loop of eq. (2)
    and the policy itself (independent of the planner's linearisation)."""
    state, reached = x.copy(), []
    for k in range(steps):
        u = plant.policy(t + k, state) + (deltas[:, k] if k < deltas.shape[1] else 0.0)
        p, v = state[:, :2], state[:, 2:]
        state = np.concatenate([p + plant.dynamics.dt * v, v + u], axis=1)
        reached.append(state[:, :2])
    return np.stack(reached, axis=1)


def test_plan_is_the_closed_loop_of_a_waypoint_policy():
    # Zero process noise, the agent's own (exact) state: applying the planned deltas through
    # the state-feedback policy, u_k = pi(x_k) + delta_k, reaches exactly the planned positions,
    # and the plan is optimal for that closed loop (not only for the planner's model of it).
    scenario = load_scenario("scenarios/waypoints.toml").with_updates(
        {
            "dynamics.q": 0.0,
            "controller.certainty_equivalent": "own",
            "controller.d_max": 1.0,
            "nominal.u_max": 10.0,  # unsaturated: the closed loop is affine in the deltas
        }
    )
    plant = scenario.build_plant()
    alpha, horizon, runs = 2.0, 6, 6
    ctrl = scenario.build_controller(name="horizon", alpha=alpha, horizon=horizon)
    start = np.tile(scenario.build_start(), (runs, 1))
    start[:, :2] += np.random.default_rng(0).normal(0, 0.3, (runs, 2))
    t = 1
    x = start.copy()
    x[:, :2] += x[:, 2:]
    x[:, 2:] += plant.policy(0, start)
    decision = ctrl.decide(plant, t, x, plant.policy(t, x), np.random.default_rng(1))
    deltas = decision.memory["previous"]
    k = decision.plan.shape[1]
    reached = _waypoint_closed_loop(plant, t, x, deltas, k + 1)[:, 1:]
    np.testing.assert_allclose(decision.plan, reached, atol=1e-9)
    converged = decision.converged
    assert converged.sum() >= runs - 1
    nodes, rii = plant.network.nodes, plant.network.rii

    def objective(d):
        positions = _waypoint_closed_loop(plant, t, x, d, k + 1)[:, 1:]
        diff = nodes - positions[..., None, :]
        u = diff / np.linalg.norm(diff, axis=-1, keepdims=True)
        det = np.linalg.det(np.einsum("j,...jc,...jd->...cd", rii, u, u))
        return np.sum(d * d, axis=(1, 2)) + alpha * det.sum(axis=1)

    grad = _fd_grad(objective, deltas)
    d_max = scenario.controller.d_max  # the box of the scenario: projected-gradient measure
    flat = deltas.reshape(runs, -1)
    measure = np.abs(np.clip(flat - grad, -d_max, d_max) - flat).max(axis=1)
    clear = plant.network.ranges(decision.plan).min(axis=(1, 2)) > DEFAULT_NODE_CLEARANCE + 1e-3
    ok = converged & clear
    assert ok.sum() >= runs - 2
    assert measure[ok].max() < 1e-5
    # The policy does react to the deltas (so the open-loop prediction would be wrong).
    jac = np.stack([plant.policy.jacobian(t + i, x) for i in range(3)])
    assert np.abs(jac).max() > 0


def test_optimising_controllers_do_not_depend_on_chunking(letter):
    # Every run is solved on its own (augmented-Lagrangian rounds and re-linearisations stop
    # per run), so grouping runs differently changes nothing, bit for bit.
    plant = letter.build_plant()
    adversary = letter.build_adversary(plant, particles=200)
    ctrl = letter.build_controller(name="horizon", alpha=ALPHA, horizon=10)
    a, b = (
        rollout(plant, ctrl, adversary, letter.build_start(), 40, 0, chunk_runs=c) for c in (10, 40)
    )
    for name in ("states", "deltas", "converged", "plan_clearance"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_newton_reaches_the_first_order_optimum_at_the_letter_start():
    # At the start, alpha = 5, H = 10, a raw Newton step jumped into a worse basin (objective
    # 26.3 where SPG and IPOPT reach 10.9); the trust-radius starts reach SPG's value or better.
    scenario = letter_scenario()
    plant = scenario.build_plant()
    runs = 6
    rng = np.random.default_rng(1)
    x = np.zeros((runs, 4))
    x[:, :2] += 0.01 * rng.standard_normal((runs, 2))
    nominal = plant.policy(0, x)
    values = {}
    for solver in ("newton", "spg"):
        ctrl = scenario.build_controller(
            name="horizon", alpha=ALPHA, horizon=HORIZON, solver=solver, max_iter=400
        )
        objective = ctrl.build_objective(plant, 0, x, nominal, np.random.default_rng(2))
        starts = ctrl._starts(objective, None, runs, objective.n_deltas)
        values[solver] = ctrl.solve(objective, starts)[1]
    assert np.all(values["newton"] <= values["spg"] + 1e-3), values
    assert np.all(values["newton"] < 12.0), values
