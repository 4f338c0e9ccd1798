"""Safety constraints carried along the optimising controllers' plans (issue 12, item 2).

The keep-out HO-CBF condition of every planned step, the speed and the input limit enter the
horizon / exact / expected problems by an augmented Lagrangian (locsec.control.constrained);
checked here against the exact barrier conditions, finite differences and a general NLP solver
(scipy SLSQP, run by run, with the same objective and the same nonlinear constraints).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize

from locsec.config.scenario import load_scenario
from locsec.control.constrained import (
    PLAN_PENALTY,
    PLAN_TOL,
    PlanConstrainedObjective,
    plan_violation,
)
from locsec.control.objective import WindowObjective
from locsec.core.qp import solve_qp
from locsec.errors import ValidationError
from locsec.models.safety import Safety
from locsec.models.zones import Disc, Polygon

KEEP_OUT = Path(__file__).resolve().parents[2] / "scenarios" / "keep_out.toml"


@pytest.fixture(scope="module")
def keep_out():
    scenario = load_scenario(KEEP_OUT).with_updates({"adversary.particles": 200})
    return scenario, scenario.build_plant()


def _approach(plant, runs: int, steps: int = 3, seed: int = 0) -> np.ndarray:
    """States at ``steps`` along the nominal path towards the disc, starts spread by 0.3 m."""
    x = np.zeros((runs, 4))
    x[:, :2] += np.random.default_rng(seed).normal(0.0, 0.3, (runs, 2))
    for t in range(steps):
        x = plant.dynamics.step(x, plant.policy(t, x))
    return x


def _decide(scenario, plant, x, t, alpha=4.5, **options):
    ctrl = scenario.build_controller(name=options.pop("name", "horizon"), alpha=alpha, **options)
    pi = plant.policy(t, x)
    decision = ctrl.decide(plant, t, x, pi, np.random.default_rng(1))
    plan = decision.memory["previous"]
    states = ctrl._closed_loop(plant, t, x, pi, plan)[0]
    return ctrl, decision, plan, states, pi


# -- the rows of every planned step (locsec.models.safety)
# --------------------------------------------
@pytest.mark.parametrize(
    "zone", [Disc((5.0, 5.0), 1.0), Polygon(np.array([[4, 4], [6, 4.5], [5.5, 6], [4, 5.5]]))]
)
def test_plan_rows_are_the_exact_hocbf_condition_and_its_derivatives(zone, rng):
    safety = Safety(keep_out=(zone,), speed_max=5.0, u_max=3.0, gains=(0.3, 0.6))
    pos = rng.uniform(2.0, 8.0, (4, 6, 2))
    vel, inp = rng.normal(0, 3, (4, 4, 2)), rng.normal(0, 3, (4, 4, 2))
    rows = safety.plan_constraints(pos, vel, inp)
    h = safety.barrier(pos)[..., 0]
    # (2 - g1 - g2) h_{k+1} - (1 - g1)(1 - g2) h_k - h_{k+2}, written out.
    want = 1.1 * h[:, 1:-1] - 0.7 * 0.4 * h[:, :-2] - h[:, 2:]
    np.testing.assert_allclose(rows.zone[..., 0], want, atol=1e-12)
    # Derivatives in each of the three positions by central differences: moving p_m moves
    # the rows k = m - j of steps whose condition involves it (j = 0, 1, 2).
    eps = 1e-6
    for m in range(6):
        for c in range(2):
            step = np.zeros_like(pos)
            step[:, m, c] = eps
            up = safety.plan_constraints(pos + step, vel, inp)
            down = safety.plan_constraints(pos - step, vel, inp)
            fd = (up.zone - down.zone)[..., 0] / (2 * eps)  # (R, K)
            fd2 = (up.zone_grad - down.zone_grad)[..., 0, :, :] / (2 * eps)  # (R, K, 3, 2)
            for k in range(4):
                j = m - k
                want = rows.zone_grad[:, k, 0, j, c] if 0 <= j <= 2 else 0.0
                np.testing.assert_allclose(fd[:, k], want, atol=1e-6)
                if 0 <= j <= 2:
                    hess = rows.zone_hess[:, k, 0, j, :, c]
                    np.testing.assert_allclose(fd2[:, k, j], hess, atol=1e-5)
    # Speed polygon and input box, as the one-step rows of Safety.constraints.
    assert np.allclose(
        rows.speed.max(-1),
        np.max(vel @ safety.polygon_normals().T, -1) - 5.0 * safety.polygon_factor,
    )
    assert np.allclose(rows.inputs.max(-1), np.abs(inp).max(-1) - 3.0)


def test_plan_rows_validate_their_arguments():
    safety = Safety(keep_out=(Disc((0.0, 0.0), 1.0),))
    with pytest.raises(ValidationError, match="positions"):
        safety.plan_constraints(np.zeros((2, 1, 2)), np.zeros((2, 1, 2)), np.zeros((2, 1, 2)))
    with pytest.raises(ValidationError, match="inputs"):
        safety.plan_constraints(np.zeros((2, 3, 2)), np.zeros((2, 1, 2)), np.zeros((2, 2, 2)))


# -- the augmented-Lagrangian objective --------------------------------------------------------
def test_gradient_and_hessian_match_finite_differences(keep_out, rng):
    scenario, plant = keep_out
    x = _approach(plant, 3)
    ctrl = scenario.build_controller(name="horizon", alpha=4.5)
    obj = ctrl.build_objective(plant, 3, x, plant.policy(3, x), rng)
    assert isinstance(obj, PlanConstrainedObjective)
    obj.multipliers[:] = rng.uniform(0.0, 1.0, obj.multipliers.shape)
    obj.penalty = np.array([3.0, 10.0, 30.0])
    rows = np.arange(3)
    d = rng.normal(0.0, 0.8, (3, 10))  # far enough to make zone, speed and input rows active
    assert (obj.plan_constraint_values(d.reshape(3, 5, 2), rows) > 0).any()
    _, g = obj(d, rows)
    hess = obj.hessian(d, rows)
    eps = 1e-6
    for i in range(10):
        e = np.zeros(10)
        e[i] = eps
        (fp, gp), (fm, gm) = obj(d + e, rows), obj(d - e, rows)
        np.testing.assert_allclose(g[:, i], (fp - fm) / (2 * eps), rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(hess[:, :, i], (gp - gm) / (2 * eps), rtol=1e-5, atol=1e-4)


# -- the plans ---------------------------------------------------------------------------------
def _inputs(plant, t, pi, states, plan):
    """The planned total inputs ``u_t .. u_{t+W-1}`` of the closed loop."""
    nominal = [pi] + [plant.policy(t + k, states[:, k]) for k in range(1, plan.shape[1])]
    return np.stack(nominal, axis=1) + plan


@pytest.mark.parametrize(
    ("alpha", "t", "horizon", "u_max", "broken_by"),
    [
        (4.5, 3, 5, 3.0, "speed"),  # the nominal accelerates beyond 5 m/s
        (1.0, 2, 5, 3.0, "zone"),  # planned positions inside the disc
        (1.0, 3, 1, 3.0, "zone"),  # the one planned position (H = 1) inside the disc
        (4.5, 2, 5, 1.7, "input"),  # the nominal's -1.8 after t = 6
    ],
)
def test_constrained_horizon_plan_keeps_every_planned_step_safe(
    keep_out, alpha, t, horizon, u_max, broken_by
):
    scenario, plant = keep_out
    plant = dataclasses.replace(plant, safety=dataclasses.replace(plant.safety, u_max=u_max))
    x = _approach(plant, 6, steps=t)
    opts = {"alpha": alpha, "horizon": horizon}
    *_, free_plan, free_states, pi = _decide(scenario, plant, x, t, plan_constraints=False, **opts)
    k = min(horizon, plant.steps - t - 1)
    # Without the plan constraints the plan breaks them (in the way the case is built for).
    broken = plan_violation(plant.safety, plant, t, pi, free_states, free_plan, k)
    assert np.mean(broken > 0.1) >= 0.5, broken
    if broken_by == "zone":
        inside = plant.safety.signed_distance(free_states[:, 2 : k + 2, :2])[..., 0] < 0
        assert inside.any(axis=1).sum() >= 3, inside
    if broken_by == "input":
        excess = np.abs(_inputs(plant, t, pi, free_states, free_plan)).max(axis=(1, 2))
        assert np.all(excess > u_max + 0.1), excess
    ctrl, kept, plan, states, _ = _decide(scenario, plant, x, t, **opts)
    assert kept.converged.all()
    # Every planned position's exact barrier condition, written out independently.
    h = plant.safety.barrier(states[:, : k + 2, :2])[..., 0]
    need = 1.0 * h[:, 1:-1] - 0.25 * h[:, :-2]  # (2 - g1 - g2) h1 - (1 - g1)(1 - g2) h0
    assert np.all(h[:, 2:] >= need - PLAN_TOL), (h[:, 2:] - need).min()
    assert np.all(plant.safety.signed_distance(kept.plan) > 0)
    assert np.all(np.linalg.norm(states[:, 1 : horizon + 1, 2:], axis=-1) <= 5.0 + PLAN_TOL)
    assert np.all(np.abs(_inputs(plant, t, pi, states, plan)) <= u_max + PLAN_TOL)
    np.testing.assert_allclose(kept.plan, states[:, 2 : k + 2, :2])
    # The first step stays feasible for the rollout's exact safety filter (from the same state),
    # and the filtered change meets the exact HO-CBF condition of the step.
    cons = plant.safety.constraints(x, pi, plant.dynamics, ctrl.settings.d_max)
    result = solve_qp(kept.delta, cons.A, cons.b, cons.lower, cons.upper)
    assert not result.infeasible.any() and not cons.conflict.any()
    p1 = x[:, :2] + x[:, 2:]
    p2 = p1 + x[:, 2:] + pi + result.delta
    h0, h1, h2 = (plant.safety.barrier(p)[:, 0] for p in (x[:, :2], p1, p2))
    assert np.all(h2 >= 1.0 * h1 - 0.25 * h0 - 1e-9)


def test_multiplier_update_and_complementarity(keep_out, rng):
    # mu <- max(0, mu + rho c) for every planned-step row; complementarity max |max(c, -mu/rho)|.
    scenario, plant = keep_out
    x = _approach(plant, 3)
    ctrl = scenario.build_controller(name="horizon", alpha=4.5)
    obj = ctrl.build_objective(plant, 3, x, plant.policy(3, x), rng)
    obj.penalty = np.array([2.0, 10.0, 50.0])
    mu = rng.uniform(0.0, 1.0, obj.multipliers.shape)
    obj.multipliers = mu.copy()
    d = rng.normal(0.0, 0.8, (3, 5, 2))
    c = obj.plan_constraint_values(d, np.arange(3))
    rho = PLAN_PENALTY * np.array([2.0, 10.0, 50.0])[:, None]
    comp = np.abs(np.maximum(c, -mu / rho)).max(axis=1)
    assert np.all(obj.complementarity(d) >= comp)
    violation = obj.update_multipliers(d)
    np.testing.assert_allclose(obj.multipliers, np.maximum(0.0, mu + rho * c))
    assert np.all(violation >= np.maximum(c.max(axis=1), 0.0))
    np.testing.assert_allclose(obj.violation(d), violation)


def test_the_independent_check_flags_a_plan_solved_without_the_rows(keep_out):
    # IPOPT plans without the planned-step rows: the exact check on its plan is what marks it.
    pytest.importorskip("casadi")
    scenario, plant = keep_out
    x = _approach(plant, 2)
    _, decision, plan, states, pi = _decide(scenario, plant, x, 3, solver="ipopt")
    broken = plan_violation(plant.safety, plant, 3, pi, states, plan, 5)
    assert np.all(broken > 0.1) and not decision.converged.any()


def _slsqp(obj, plant, safety, t, x, pi, starts):
    """Each run's best SLSQP solution from the given starts, with the same objective and the
    exact nonlinear constraints, the closed loop rolled with the dynamics (not the gains)."""
    runs, window = starts.shape[1:3]
    normals = safety.polygon_normals()
    out = np.empty(runs)
    for r in range(runs):
        row = np.array([r])

        def roll(flat, r=r):
            d = flat.reshape(window, 2)
            s, us = [x[r : r + 1]], []
            for k in range(plant.steps - t):
                u = (pi[r : r + 1] if k == 0 else plant.policy(t + k, s[-1])) + (
                    d[k] if k < window else 0.0
                )
                us.append(u[0])
                s.append(plant.dynamics.step(s[-1], u))
            return np.concatenate(s), np.array(us)

        def cons(flat):
            s, us = roll(flat)
            h = safety.barrier(s[: obj.n_positions + 2, :2])
            zone = h[2:] - safety.hocbf_bound(h[:-2], h[1:-1])
            speed = safety.speed_max * safety.polygon_factor - s[1 : window + 1, 2:] @ normals.T
            inputs = safety.u_max - np.abs(us[:window])
            gaps = s[2 : obj.n_positions + 2, None, :2] - plant.network.nodes
            clear = np.linalg.norm(gaps, axis=-1) - obj.base.clearance
            return np.concatenate([zone.ravel(), speed.ravel(), inputs.ravel(), clear.ravel()])

        def fun(flat, row=row):
            return float(obj.value(flat.reshape(1, window, 2), row)[0])

        best = np.inf
        for start in starts[:, r]:
            res = minimize(
                fun,
                start.ravel(),
                method="SLSQP",
                constraints=[{"type": "ineq", "fun": cons}],
                options={"maxiter": 500, "ftol": 1e-12},
            )
            # SLSQP often ends on "positive directional derivative" at a KKT point: take any
            # feasible end point.
            if cons(res.x).min() >= -1e-6:
                best = min(best, res.fun)
        out[r] = best
    return out


def test_constrained_plan_matches_a_general_nlp_solver(keep_out):
    scenario, plant = keep_out
    t = 3
    x = _approach(plant, 4, seed=2)
    ctrl, kept, plan, _, pi = _decide(scenario, plant, x, t)
    assert kept.converged.all()
    obj = ctrl.build_objective(plant, t, x, pi, np.random.default_rng(1))
    ours = obj.value(plan, np.arange(4))
    # From our plan the NLP finds no better point nearby (a KKT point of the same problem) ...
    local = _slsqp(obj, plant, plant.safety, t, x, pi, plan[None])
    np.testing.assert_allclose(ours, local, rtol=1e-6)
    # ... and from other starts (zero, the mirrored plan, the unconstrained plan) none better.
    free = _decide(scenario, plant, x, t, plan_constraints=False)[2]
    starts = np.stack([np.zeros_like(plan), -plan, free])
    reference = _slsqp(obj, plant, plant.safety, t, x, pi, starts)
    assert np.all(np.isfinite(reference))
    assert np.all(ours <= reference + 1e-5 * (1 + np.abs(reference))), (ours, reference)


def _stalled(plant, u_max):
    """Heading for the disc's centre at 1 m/s, one step from its edge: with ``u_max = 0.05``
    no input can meet the first step's HO-CBF condition."""
    safety = Safety(keep_out=(Disc((5.0, 5.0), 1.0),), u_max=u_max)
    return dataclasses.replace(plant, safety=safety), np.array([[3.0, 5.0, 1.0, 0.0]] * 2)


@pytest.mark.parametrize(("u_max", "feasible"), [(0.05, False), (3.0, True)])
def test_converged_is_false_when_the_plan_breaks_its_constraints(keep_out, u_max, feasible):
    scenario, plant = keep_out
    plant, x = _stalled(plant, u_max)
    _, decision, plan, states, pi = _decide(scenario, plant, x, 3, horizon=3)
    broken = plan_violation(plant.safety, plant, 3, pi, states, plan, decision.plan.shape[1])
    if feasible:
        assert decision.converged.all() and np.all(broken <= PLAN_TOL)
    else:
        assert np.all(broken > 0.1) and not decision.converged.any()


def test_exact_and_expected_controllers_carry_the_constraints(keep_out):
    scenario, plant = keep_out
    x = _approach(plant, 4, steps=4)
    t = 4
    pi = plant.policy(t, x)
    adversary = scenario.build_adversary(plant, particles=64)
    belief = adversary.init(np.random.default_rng(3), 4, x)
    for name in ("exact", "expected"):
        for on in (True, False):
            ctrl = scenario.build_controller(name=name, alpha=4.5, plan_constraints=on)
            obj = ctrl.build_objective(plant, t, x, pi, np.random.default_rng(1), belief)
            assert isinstance(obj, PlanConstrainedObjective) == on
            decision = ctrl.decide(plant, t, x, pi, np.random.default_rng(1), None, belief)
            states = ctrl._closed_loop(plant, t, x, pi, decision.memory["previous"])[0]
            broken = plan_violation(
                plant.safety, plant, t, pi, states, decision.memory["previous"], 1
            )
            if on:
                assert decision.converged.all() and np.all(broken <= PLAN_TOL), (name, broken)


def test_plan_constraints_option(keep_out, letter, letter_plant):
    scenario, _ = keep_out
    with pytest.raises(ValidationError, match="plan_constraints"):
        scenario.build_controller(name="horizon", plan_constraints="yes")
    off = scenario.with_updates(
        {"controller.name": "horizon", "controller.options": {"plan_constraints": False}}
    )
    assert off.build_controller(name="horizon").plan_constraints is False
    assert scenario.build_controller(name="horizon").plan_constraints is True
    # Without safety constraints the option changes nothing: the plain window objective.
    ctrl = letter.build_controller(name="horizon")
    x = np.zeros((2, 4))
    obj = ctrl.build_objective(
        letter_plant, 0, x, letter_plant.policy(0, x), np.random.default_rng(0)
    )
    assert type(obj) is WindowObjective
