"""The letter's controller P2 (13): closed form against a general QP solver."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from conftest import LETTER_NODES
from locsec.control import ControllerSettings, TaylorController, taylor_delta
from locsec.control.baselines import NominalController, RandomController
from locsec.core.fisher import det_fim, grad_det_fim
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.network import Network
from locsec.models.plant import Plant
from locsec.models.policies import Schedule


def qp_solution(z, alpha, d_max):
    """P2 (13) solved by a general QP solver: min ||d||^2 + alpha z.d, |d_i| <= D."""
    delta = cp.Variable(2)
    constraints = [] if np.isinf(d_max) else [cp.abs(delta) <= d_max]
    cp.Problem(cp.Minimize(cp.sum_squares(delta) + alpha * z @ delta), constraints).solve(
        solver=cp.CLARABEL
    )
    return delta.value


@pytest.mark.parametrize("d_max", [np.inf, 0.05, 0.3, 2.0])
def test_closed_form_equals_qp_solver(d_max, rng):
    for _ in range(25):
        nodes = rng.uniform(-10, 10, (rng.integers(2, 8), 2))
        p = rng.uniform(-12, 12, 2)
        alpha = rng.uniform(0, 10)
        ours = taylor_delta(p, nodes, alpha, d_max)
        ref = qp_solution(grad_det_fim(p, nodes), alpha, d_max)
        np.testing.assert_allclose(ours, ref, atol=1e-6)


def test_batched_equals_one_at_a_time(rng):
    p = rng.uniform(-3, 12, (7, 2))
    batched = taylor_delta(p, LETTER_NODES, 4.5, 0.4)
    single = np.stack([taylor_delta(q, LETTER_NODES, 4.5, 0.4) for q in p])
    np.testing.assert_array_equal(batched, single)


def test_controller_uses_letter_prediction(letter_plant, rng):
    x = rng.normal(size=(5, 4))
    pi = rng.normal(size=(5, 2))
    decision = TaylorController(ControllerSettings(alpha=2.0)).decide(letter_plant, 0, x, pi, rng)
    p_pred = x[:, :2] + 2 * x[:, 2:] + pi  # p~_{t-1} + 2 v~_{t-1} + pi_{t-1}, dt = 1
    np.testing.assert_allclose(decision.delta, -grad_det_fim(p_pred, LETTER_NODES))


def test_extreme_alpha_stays_finite():
    # Right next to a node the gradient grows like 1/distance; D = inf and alpha = 1e6.
    p = LETTER_NODES[0] + 1e-9
    delta = taylor_delta(p, LETTER_NODES, 1e6)
    assert np.all(np.isfinite(delta))
    assert np.all(np.isfinite(taylor_delta(LETTER_NODES[0], LETTER_NODES, 1e6)))


@settings(max_examples=300)
@given(
    arrays(np.float64, (2,), elements=st.floats(-1e6, 1e6)),
    st.floats(0, 1e6),
    st.one_of(st.just(np.inf), st.floats(0, 100)),
)
def test_delta_finite_and_inside_box(p, alpha, d_max):
    delta = taylor_delta(p, LETTER_NODES, alpha, d_max)
    assert np.all(np.isfinite(delta))
    assert np.all(np.abs(delta) <= d_max)


def test_baselines(letter_plant, rng):
    pi = np.zeros((20000, 2))
    nominal = NominalController().decide(letter_plant, 0, np.zeros((20000, 4)), pi, rng)
    assert np.all(nominal.delta == 0)
    rnd = RandomController().decide(letter_plant, 0, np.zeros((20000, 4)), pi, rng).delta
    np.testing.assert_allclose(rnd.mean(axis=0), [-0.5, 0.0], atol=0.02)
    np.testing.assert_allclose(rnd.var(axis=0), [0.25, 0.01], rtol=0.05)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"alpha": -1.0}, "alpha"),
        ({"alpha": np.nan}, "alpha"),
        ({"d_max": -0.1}, "d_max"),
        ({"d_max": np.nan}, "d_max"),
        ({"certainty_equivalent": "oracle"}, "certainty_equivalent"),
    ],
)
def test_bad_settings(kwargs, field):
    with pytest.raises(ValidationError) as err:
        ControllerSettings(**kwargs)
    assert err.value.field == field


def test_plant_type():
    assert Plant.__dataclass_params__.frozen


def test_one_agent_path_equals_batched(letter_plant, rng):
    x = rng.normal(size=(4, 4))
    pi = rng.normal(size=(4, 2))
    ctrl = TaylorController(ControllerSettings(alpha=2.0, d_max=0.3))
    batched = ctrl.decide(letter_plant, 0, x, pi, rng).delta
    for r in range(4):
        one = ctrl.decide(letter_plant, 0, x[r : r + 1], pi[r : r + 1], rng).delta
        np.testing.assert_allclose(one, batched[r : r + 1], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("runs", [1, 6])  # the one-agent float path and the batched path
def test_controller_with_per_node_rii_and_dt(runs, rng):
    # dt = 0.5 and per-node noise (RIIs 4, 1, 0.25): the step is clip(-alpha dt z / 2, -D, D)
    # with z = grad det J(p + 2 dt v + dt pi) under the network's RIIs (not unit ones), and the
    # linear term alpha dt z . delta of P2 (delta moves p_{t+2} by dt delta).
    plant = Plant(
        Network(LETTER_NODES, sigma=[0.5, 1.0, 2.0]),
        DoubleIntegrator(dt=0.5),
        Schedule((0,), [(0.5, 0.5)]),
        10,
    )
    x = np.empty((runs, 4))
    x[:, :2] = rng.uniform(0, 10, (runs, 2))
    x[:, 2:] = rng.uniform(-1, 1, (runs, 2))
    pi = rng.uniform(-1, 1, (runs, 2))
    alpha, d_max = 1.0, 0.5
    got = TaylorController(ControllerSettings(alpha=alpha, d_max=d_max)).decide(
        plant, 0, x, pi, rng
    )
    p_pred = x[:, :2] + 2 * 0.5 * x[:, 2:] + 0.5 * pi
    z = grad_det_fim(p_pred, LETTER_NODES, [4.0, 1.0, 0.25])
    np.testing.assert_allclose(got.delta, np.clip(-0.5 * alpha * 0.5 * z, -d_max, d_max))
    assert np.any(np.abs(got.delta) < d_max)  # not every component at the bound
    # The same numbers from P2 (13) by the general QP solver, one run at a time.
    for r in range(runs):
        np.testing.assert_allclose(got.delta[r], qp_solution(0.5 * z[r], alpha, d_max), atol=1e-6)


def test_step_lowers_det_j_to_first_order(rng):
    # -z is a descent direction of det J: a small Taylor step lowers det J(p_pred + delta) by
    # about alpha |z|^2 / 2 (a wrong sign or a rotated step would not).
    p = rng.uniform(-2, 12, (200, 2))
    z = grad_det_fim(p, LETTER_NODES)
    near = np.linalg.norm(p[:, None] - LETTER_NODES, axis=-1).min(axis=1)
    keep = (np.linalg.norm(z, axis=1) > 1e-2) & (near > 1.0)
    p, z = p[keep], z[keep]
    alpha = 1e-3
    delta = taylor_delta(p, LETTER_NODES, alpha)
    drop = det_fim(p, LETTER_NODES) - det_fim(p + delta, LETTER_NODES)
    np.testing.assert_allclose(drop, 0.5 * alpha * np.sum(z * z, axis=1), rtol=0.02)
