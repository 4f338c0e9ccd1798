"""The posterior controller's per-run deviation budget (``deviation_max``, issue 19)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from locsec.config.scenario import letter_scenario
from locsec.control.prediction import closed_loop
from locsec.errors import ValidationError


def _problem(deviation=3.0, t=1, runs=3, alpha=50.0, seed=4):
    """A window problem of the letter with a deviation budget, the terminal requirement and a
    non-zero offset from the twin (as after earlier changes)."""
    scenario = letter_scenario()
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=300)
    rng = np.random.default_rng(seed)
    belief = adversary.init(rng, runs)
    x = np.tile(scenario.build_start(), (runs, 1)) + rng.normal(0, 0.3, (runs, 4)) * [
        1,
        1,
        0.1,
        0.1,
    ]
    ctrl = scenario.build_controller(
        name="horizon",
        alpha=alpha,
        horizon=10,
        objective="posterior",
        deviation_max=deviation,
        terminal_radius=1.0,
    )
    offset = rng.normal(0, 1, (runs, 4)) * [0.3, 0.3, 0.03, 0.03]  # inside the budget
    # The goal: the no-change plan's end moved 2 m, so that arriving costs something.
    window = np.zeros((runs, plant.steps - t, 2))
    goal = closed_loop(plant, t, x, plant.policy(t, x), window)[0][:, -1, :2] + [2.0, 0.0]
    objective = ctrl.build_objective(
        plant, t, x, plant.policy(t, x), rng, belief, goal, twin_offset=offset
    )
    return plant, ctrl, x, offset, objective, rng


def test_twin_positions_are_the_no_change_plan_less_the_offset():
    # Independent of the controller's algebra: the twin's predicted positions are the closed
    # loop of eq. (2) run from x - e with no change (the letter's nominal is a time schedule).
    plant, _, x, offset, objective, _ = _problem()
    twin = x - offset
    expected = []
    for k in range(objective.n_positions + 1):
        twin = plant.dynamics.step(twin, plant.policy(1 + k, twin))
        expected.append(twin[:, :2])
    np.testing.assert_allclose(objective.twin_positions, np.stack(expected[1:], axis=1), atol=1e-12)


def test_budget_terms_gradient_and_hessian_against_finite_differences():
    _, _, _, _, objective, rng = _problem(deviation=2.0)
    runs, w = 3, objective.n_deltas
    rows = np.arange(runs)
    delta = rng.normal(0, 0.6, (runs, w, 2))
    # Some constraints active and some multipliers on: every branch of the hinge.
    objective.deviation_multipliers = rng.uniform(0, 3, objective.deviation_multipliers.shape)
    assert (objective.deviation_constraints(delta, rows) > 0).any()
    assert (objective.deviation_constraints(delta, rows) < 0).any()
    flat = delta.reshape(runs, -1)
    value, grad = objective(flat, rows)
    hess = objective.hessian(flat, rows)
    h = 1e-6
    fd_grad, fd_hess = np.zeros_like(flat), np.zeros_like(hess)
    for i in range(flat.shape[1]):
        e = np.zeros_like(flat)
        e[:, i] = h
        fd_grad[:, i] = (objective(flat + e, rows)[0] - objective(flat - e, rows)[0]) / (2 * h)
        fd_hess[:, i] = (objective(flat + e, rows)[1] - objective(flat - e, rows)[1]) / (2 * h)
    np.testing.assert_allclose(grad, fd_grad, rtol=1e-6, atol=1e-5 * np.abs(grad).max())
    np.testing.assert_allclose(hess, fd_hess, rtol=0, atol=1e-5 * np.abs(fd_hess).max())
    assert np.isfinite(value).all()


def test_solved_plan_matches_slsqp_with_the_explicit_constraints():
    # The batched Newton augmented Lagrangian against SciPy's SLSQP on the same objective with
    # the budget and terminal constraints written out (no penalty terms), run by run.
    _, ctrl, _, _, objective, _ = _problem(deviation=3.0, alpha=400.0)
    runs, w = 3, objective.n_deltas
    rows = np.arange(runs)
    zero = np.zeros((runs, w, 2))
    delta, _, converged, _ = ctrl.solve(objective, zero[None])
    assert converged.all()
    dev = np.linalg.norm(objective.deviations(delta, rows), axis=-1)
    assert dev.max() <= 3.0 + 1e-6
    assert dev.max() > 3.0 - 1e-3  # the budget binds at this alpha
    ours = objective.value(delta, rows)
    for r in range(runs):
        one = np.array([r])

        def f(v, one=one):
            return float(objective.value(v.reshape(1, w, 2), one)[0])

        def budget(v, one=one):
            return -objective.deviation_constraints(v.reshape(1, w, 2), one)[0]

        def arrive(v, one=one):
            return -objective.constraint_values(v.reshape(1, w, 2), one)[1]

        cons = [{"type": "ineq", "fun": budget}, {"type": "ineq", "fun": arrive}]
        res = minimize(f, delta[r].ravel(), method="SLSQP", constraints=cons)
        assert res.success
        assert budget(res.x).min() >= -1e-6 and arrive(res.x).min() >= -1e-6
        # A KKT point of the constrained problem: SLSQP started there stays (the problem is not
        # convex, so other starts can reach other local optima: the controller's first decision
        # solves from several).
        assert ours[r] <= res.fun + 1e-7 * abs(res.fun)
        np.testing.assert_allclose(res.x, delta[r].ravel(), atol=1e-4)


def test_rollout_keeps_every_run_within_the_budget_of_its_twin():
    # The whole loop: the offset carried from decision to decision makes the per-run deviation
    # measured against the nominal twin (same random numbers) at most the budget, and a large
    # alpha spends it.
    from locsec.sim import metrics
    from locsec.studies.letter import scenario_roller

    scenario = letter_scenario().with_updates(
        {"monte_carlo": {"runs": 4}, "mission": {"arrive_within": 1.0}}
    )
    roll = scenario_roller(scenario)
    twin = roll(scenario.build_controller("nominal"))
    ctrl = scenario.build_controller(
        "horizon", 5000.0, horizon=10, objective="posterior", deviation_max=8.0
    )
    result = roll(ctrl)
    deviation = metrics.deviation_per_run(result, twin)
    assert deviation.max() <= 8.0 + 1e-6
    assert deviation.min() >= 8.0 - 1e-3
    assert metrics.arrived(result) == 1.0


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"deviation_max": 0.0}, "must be > 0"),
        ({"deviation_max": -1.0}, "must be > 0"),
        ({"deviation_max": float("nan")}, "must be > 0"),
        ({"deviation_max": 5.0, "objective": "det_j"}, "posterior"),
        ({"deviation_max": 5.0, "solver": "ipopt"}, "ipopt"),
    ],
)
def test_bad_budgets_are_refused_naming_the_field(options, match):
    scenario = letter_scenario()
    options = {"objective": "posterior", **options}
    with pytest.raises(ValidationError, match=match) as err:
        scenario.build_controller("horizon", 1.0, horizon=4, **options)
    assert err.value.field.endswith("deviation_max")


def test_carried_offset_is_the_state_difference_from_the_twin():
    # The offset in the controller's memory against the true states of the run and of its
    # nominal twin driven by the same disturbances (eq. (2), the letter's open-loop nominal).
    scenario = letter_scenario()
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=200)
    rng = np.random.default_rng(3)
    runs = 2
    ctrl = scenario.build_controller(
        "horizon", 2000.0, horizon=10, objective="posterior", deviation_max=4.0
    )
    x = np.tile(scenario.build_start(), (runs, 1))
    twin = x.copy()
    belief = adversary.init(rng, runs)
    memory = None
    for t in range(3):
        x_ce = adversary.estimate(belief)
        nominal = plant.policy(t, x_ce)
        decision = ctrl.decide(plant, t, x_ce, nominal, rng, memory, belief)
        memory = decision.memory
        noise = rng.standard_normal((runs, 4))
        u = nominal + decision.delta
        x = plant.dynamics.step(x, u, noise)
        twin = plant.dynamics.step(twin, nominal, noise)
        np.testing.assert_allclose(memory["twin_offset"], x - twin, atol=1e-10)
        ranges = plant.network.sample(x[:, :2], rng)
        belief = adversary.step(belief, adversary.filter_input(u, nominal), ranges, rng)
    assert np.abs(x - twin).max() > 0.5  # the changes moved the run
