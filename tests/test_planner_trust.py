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

from locsec import metrics
from locsec.control.optimal import DEFAULT_NODE_CLEARANCE
from locsec.scenario import letter_scenario, load_scenario
from locsec.simulate import rollout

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


def test_no_plan_closer_than_the_clearance(letter_plans):
    plant, _, _, decision = letter_plans
    assert decision.plan.shape == (200, HORIZON - 1, 2)  # p_2 .. p_10: the window in the mission
    distance = plant.network.ranges(decision.plan).min(axis=(1, 2))
    assert DEFAULT_NODE_CLEARANCE == 0.25  # the documented default, metres
    assert distance.min() >= DEFAULT_NODE_CLEARANCE
    # The clearance binds: unconstrained, some of these plans end on node (10, 10).
    assert np.sum(distance < DEFAULT_NODE_CLEARANCE + 1e-4) >= 1


def test_converged_decisions_meet_an_independent_kkt_measure(letter_plans):
    plant, x, schedule, decision = letter_plans
    nodes = plant.network.nodes
    deltas = decision.memory["previous"]
    assert decision.converged.mean() > 0.9
    grad = _fd_grad(lambda d: _objective(x, schedule, d, nodes), deltas)

    def clearance(d, rows=slice(None)):  # c^2 - ||p - q||^2, every planned position and node
        inputs = schedule[rows].copy()
        inputs[:, : d.shape[1]] += d
        positions = _simulate(x[rows], inputs)[:, 1 : d.shape[1] + 1]
        gaps = positions[:, :, None, :] - nodes
        return (DEFAULT_NODE_CLEARANCE**2 - np.sum(gaps**2, axis=-1)).reshape(len(d), -1)

    values = clearance(deltas)
    residuals = []
    for r in np.flatnonzero(decision.converged):
        active = np.flatnonzero(values[r] > -1e-4)
        if active.size == 0:
            residuals.append(np.abs(grad[r]).max())
            continue
        columns = []
        for j in active:
            col = _fd_grad(lambda d, j=j, r=r: clearance(d, [r])[:, j], deltas[r : r + 1])[0]
            columns.append(col)
        mu, _ = nnls(np.stack(columns, axis=1), -grad[r])
        residuals.append(np.abs(grad[r] + np.stack(columns, axis=1) @ mu).max())
    assert max(residuals) < 1e-5


def test_without_clearance_plans_at_a_node_are_not_reported_converged():
    # The old exploit: det J drops a node closer than 1e-12 m, so it jumps there. Without a
    # clearance some plans end on node (10, 10); the line search then fails and such a
    # decision must not count as converged.
    plant, _, _, decision = _letter_plans(60, 0.0)
    distance = plant.network.ranges(decision.plan).min(axis=(1, 2))
    at_node = distance < 1e-6
    assert at_node.any()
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


def test_plan_is_the_closed_loop_of_a_waypoint_policy():
    # Zero process noise, the agent's own (exact) state: applying the planned deltas through
    # the state-feedback policy, u_k = pi(x_k) + delta_k, reaches exactly the planned positions.
    scenario = load_scenario("scenarios/waypoints.toml").with_updates(
        {"dynamics.q": 0.0, "controller.certainty_equivalent": "own"}
    )
    plant = scenario.build_plant()
    ctrl = scenario.build_controller(name="horizon", alpha=2.0, horizon=6)
    start = np.tile(scenario.build_start(), (4, 1))
    start[:, :2] += np.random.default_rng(0).normal(0, 0.3, (4, 2))
    t = 1
    x = start.copy()
    x[:, :2] += x[:, 2:]
    x[:, 2:] += plant.policy(0, start)
    decision = ctrl.decide(plant, t, x, plant.policy(t, x), np.random.default_rng(1))
    deltas = decision.memory["previous"]
    state, reached = x.copy(), []
    for k in range(deltas.shape[1] + 1):
        u = plant.policy(t + k, state) + (deltas[:, k] if k < deltas.shape[1] else 0.0)
        state = plant.dynamics.step(state, u)
        reached.append(state[:, :2])
    reached = np.stack(reached, axis=1)[:, 1 : decision.plan.shape[1] + 1]
    np.testing.assert_allclose(decision.plan, reached, atol=1e-9)
    assert decision.converged.all()  # the solver's (linearised) model is this closed loop
    # The policy does react: the open-loop prediction (nominal inputs held fixed) differs.
    jac = np.stack([plant.policy.jacobian(t + k, x) for k in range(3)])
    assert np.abs(jac).max() > 0
