"""The posterior information recursion (locsec.core.information) against independent computations.

References: Tichavsky, Muravchik & Nehorai (1998), "Posterior Cramer-Rao bounds for discrete-time
nonlinear filtering", IEEE Trans. Signal Process. 46(5): the filtering bound at ``t`` is the
``x_t`` block of the inverse of the joint Bayesian information of ``x_0..x_t``, and for
linear-Gaussian models it equals the Kalman filter covariance.
"""

from __future__ import annotations

import numpy as np
import pytest

from locsec.config.scenario import letter_scenario
from locsec.core import information
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.network import Network
from locsec.sim import metrics
from locsec.sim.results import Rollout
from locsec.sim.rollout import rollout

NODES = np.array([[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]])  # Section IV of the letter
SIGMA = np.array([0.5, 1.0, 2.0])


@pytest.fixture
def network():
    # rii deliberately differs from 1/sigma^2: the bound must use the likelihood's information.
    return Network(nodes=NODES, sigma=SIGMA, rii=100.0)


def _paths(rng, runs=3, steps=6):
    return rng.uniform(-2.0, 12.0, (runs, steps + 1, 2))


def _random_spd(rng, low, high):
    basis, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    return basis @ np.diag(rng.uniform(low, high, 4)) @ basis.T


def _range_fim_by_hand(p, nodes, sigma):
    """``sum_j u_j u_j^T / sigma_j^2`` (eq. (1)), written out independently of
    locsec.core.fisher."""
    out = np.zeros((2, 2))
    for q, s in zip(nodes, sigma, strict=True):
        u = (q - p) / np.linalg.norm(q - p)
        out += np.outer(u, u) / s**2
    return out


def _dense_filtering_bounds(positions, nodes, sigma, f, q, p0):
    """Bound at each ``t``: invert the dense joint information of ``x_0..x_t``, last block."""
    q_inv = np.linalg.inv(q)
    out = []
    for t in range(positions.shape[0]):
        n = 4 * (t + 1)
        joint = np.zeros((n, n))
        joint[:4, :4] += np.linalg.inv(p0)
        for k in range(t):  # -log N(x_{k+1}; F x_k, Q): [[F'Q^-1F, -F'Q^-1], [-Q^-1F, Q^-1]]
            a, b = slice(4 * k, 4 * k + 4), slice(4 * k + 4, 4 * k + 8)
            joint[a, a] += f.T @ q_inv @ f
            joint[a, b] -= f.T @ q_inv
            joint[b, a] -= q_inv @ f
            joint[b, b] += q_inv
        for k in range(1, t + 1):  # a measurement at every step but t = 0
            joint[4 * k : 4 * k + 2, 4 * k : 4 * k + 2] += _range_fim_by_hand(
                positions[k], nodes, sigma
            )
        out.append(np.linalg.inv(joint)[-4:, -4:])
    return np.stack(out)


# (a) against the dense joint information of the whole path ----------------------------------
def test_matches_the_dense_joint_information(network, rng):
    positions = _paths(rng, runs=2, steps=6)
    q = _random_spd(rng, 0.01, 0.2)
    dyn = DoubleIntegrator(dt=0.7, q=q)
    p0 = _random_spd(rng, 0.05, 2.0)
    got = information.posterior_bound(positions, network, dyn, prior_cov=p0)
    info = information.posterior_information(positions, network, dyn, prior_cov=p0)
    for r in range(positions.shape[0]):
        ref = _dense_filtering_bounds(positions[r], NODES, SIGMA, dyn.a, q, p0)
        scale = np.abs(ref).max(axis=(-2, -1), keepdims=True)
        assert np.max(np.abs(got[r] - ref) / scale) < 1e-9
        ref_info = np.linalg.inv(ref)
        scale = np.abs(ref_info).max(axis=(-2, -1), keepdims=True)
        assert np.max(np.abs(info[r] - ref_info) / scale) < 1e-9
        bound = np.sqrt(ref[:, 0, 0] + ref[:, 1, 1])
        np.testing.assert_allclose(information.position_bound(info[r]), bound, rtol=1e-9)
        np.testing.assert_allclose(
            information.position_pcrb(positions[r], network, dyn, prior_cov=p0), bound, rtol=1e-9
        )


def test_prior_std_is_the_diagonal_prior(network, rng):
    positions = _paths(rng)
    dyn = DoubleIntegrator()
    std = np.array([1.0, 0.5, 0.1, 0.2])
    np.testing.assert_allclose(
        information.posterior_bound(positions, network, dyn, std),
        information.posterior_bound(positions, network, dyn, prior_cov=np.diag(std**2)),
        rtol=1e-15,
    )


def test_posterior_crb_averages_the_information_over_runs(network, rng):
    positions = _paths(rng, runs=4)
    states = np.concatenate([positions, np.zeros_like(positions)], axis=-1)
    dyn = DoubleIntegrator()
    std = [1.0, 1.0, 0.1, 0.1]
    mean_info = np.mean(information.measurement_information(positions[:, 1:], network), axis=0)
    ref = information.information_recursion(
        mean_info, dyn.a, dyn.q, np.diag(np.square(std)), as_covariance=True
    )
    np.testing.assert_allclose(metrics.posterior_crb(states, network, dyn, std), ref, rtol=1e-14)


# (b) against a Kalman filter on a linear-Gaussian model -------------------------------------
def test_equals_the_kalman_filter_covariance(rng):
    runs, steps = 3, 8
    f = DoubleIntegrator(dt=0.5).a
    q = _random_spd(rng, 1e-3, 0.05)
    p0 = _random_spd(rng, 0.1, 3.0)
    # Time-varying linear measurements z = C_t p + v, v ~ N(0, R_t): information C^T R^-1 C.
    c = rng.standard_normal((runs, steps, 2, 2))
    r_cov = np.stack(
        [[_random_spd(rng, 0.2, 2.0)[:2, :2] for _ in range(steps)] for _ in range(runs)]
    )
    meas_info = c.swapaxes(-1, -2) @ np.linalg.inv(r_cov) @ c
    got = information.information_recursion(meas_info, f, q, p0, as_covariance=True)
    got_info = information.information_recursion(meas_info, f, q, p0)
    for run in range(runs):
        p = p0.copy()
        kf = [p]
        for t in range(steps):
            p = f @ p @ f.T + q
            h = np.hstack([c[run, t], np.zeros((2, 2))])
            s = h @ p @ h.T + r_cov[run, t]
            k = p @ h.T @ np.linalg.inv(s)
            p = (np.eye(4) - k @ h) @ p
            kf.append(p)
        kf = np.stack(kf)
        np.testing.assert_allclose(got[run], kf, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(
            got_info[run] @ kf, np.broadcast_to(np.eye(4), kf.shape), atol=1e-9
        )


# (c) singular Q --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "q",
    [
        np.zeros((4, 4)),
        np.diag([0.0, 0.0, 1e-2, 1e-2]),  # noise on the velocity only
        np.outer([1.0, -0.5, 0.3, 0.2], [1.0, -0.5, 0.3, 0.2]) * 1e-2,  # rank one
    ],
    ids=["zero", "velocity-only", "rank-one"],
)
def test_singular_q_is_the_limit_of_regular_q(network, rng, q):
    positions = _paths(rng, runs=2, steps=10)
    std = [1.0, 1.0, 0.1, 0.1]
    exact = information.posterior_bound(positions, network, DoubleIntegrator(q=q), std)
    assert np.all(np.isfinite(exact))
    for eps in (1e-7, 1e-9):
        near = information.posterior_bound(
            positions, network, DoubleIntegrator(q=q + eps * np.eye(4)), std
        )
        assert np.max(np.abs(near - exact)) < 100 * eps
    info = information.posterior_information(positions, network, DoubleIntegrator(q=q), std)
    assert np.all(np.isfinite(info))


def test_singular_prior_in_the_rollout_kernel_is_the_limit(network, rng):
    positions = _paths(rng, runs=2)
    states = np.concatenate([positions, np.zeros_like(positions)], axis=-1)
    dyn = DoubleIntegrator(q=0.0)
    exact = information.rollout_pcrb(states, network, dyn, np.array([1.0, 1.0, 0.0, 0.0]))
    near = information.rollout_pcrb(states, network, dyn, np.array([1.0, 1.0, 1e-8, 1e-8]))
    assert np.all(np.isfinite(exact))
    np.testing.assert_allclose(exact, near, rtol=1e-6)


# (d) batching ----------------------------------------------------------------------------------
def test_each_run_equals_its_single_run_computation(network, rng):
    positions = _paths(rng, runs=5)
    dyn = DoubleIntegrator()
    std = [1.0, 0.7, 0.1, 0.3]
    batch = information.posterior_bound(positions, network, dyn, std)
    batch_info = information.posterior_information(positions, network, dyn, std)
    batch_pcrb = information.position_pcrb(positions, network, dyn, std)
    assert batch.shape == batch_info.shape == (5, 7, 4, 4)
    assert batch_pcrb.shape == information.position_bound(batch_info).shape == (5, 7)
    for r in range(5):
        np.testing.assert_allclose(
            batch[r], information.posterior_bound(positions[r], network, dyn, std), rtol=1e-13
        )
        np.testing.assert_allclose(
            batch_info[r],
            information.posterior_information(positions[r : r + 1], network, dyn, std)[0],
            rtol=1e-12,
        )
    np.testing.assert_allclose(
        information.mean_position_bound(batch_info), batch_pcrb.mean(axis=0), rtol=1e-12
    )


def test_rollout_records_the_per_run_bound(letter_plant):
    scenario = letter_scenario()
    adversary = scenario.build_adversary(letter_plant, particles=50)
    result = rollout(letter_plant, scenario.build_nominal(), adversary, scenario.build_start(), 10)
    assert result.pcrb.shape == (10, letter_plant.steps + 1)
    ref = information.position_pcrb(
        result.states[..., :2], letter_plant.network, letter_plant.dynamics, adversary.prior_std
    )
    np.testing.assert_allclose(result.pcrb, ref, rtol=1e-12)
    np.testing.assert_allclose(metrics.pcrb(result), ref.mean(axis=0), rtol=1e-12)
    s = metrics.summary(result)
    assert s["final_pcrb"] == pytest.approx(ref.mean(axis=0)[-1])
    assert s["mean_pcrb"] == pytest.approx(ref.mean(axis=0)[1:].mean())
    # No comparison with adversary_rmse here: the scenario's prior is centred on the true start,
    # so the truth is not drawn from the prior and early errors fall below the Bayesian bound.


def test_hand_built_rollouts_have_no_bound():
    z = np.zeros((2, 3, 4))
    result = Rollout(
        states=z,
        nominal=np.zeros((2, 2, 2)),
        deltas=np.zeros((2, 2, 2)),
        estimates=z,
        det_j=np.ones((2, 3)),
        converged=np.ones((2, 2), bool),
        decision_seconds=np.zeros((1, 2)),
        controller="x",
        alpha=1.0,
    )
    assert result.pcrb is None
    assert "final_pcrb" not in metrics.summary(result)
    with pytest.raises(ValidationError, match="pcrb"):
        metrics.pcrb(result)


# (e) more information, smaller bound ---------------------------------------------------------
def test_added_measurement_information_lowers_the_bound(rng):
    runs, steps = 3, 8
    dyn = DoubleIntegrator()
    p0 = np.diag([1.0, 1.0, 0.01, 0.01])
    base = rng.standard_normal((runs, steps, 2, 2))
    base = base @ base.swapaxes(-1, -2)
    extra = rng.standard_normal((runs, steps, 2, 1))
    extra = extra @ extra.swapaxes(-1, -2)  # rank one, as one more node
    less = information.information_recursion(base, dyn.a, dyn.q, p0, as_covariance=True)
    more = information.information_recursion(base + extra, dyn.a, dyn.q, p0, as_covariance=True)
    # Loewner order at every step, and a strictly smaller position bound after t = 0.
    assert np.all(np.linalg.eigvalsh(less - more) > -1e-12)
    b_less, b_more = (
        np.sqrt(less[..., 0, 0] + less[..., 1, 1]),
        np.sqrt(more[..., 0, 0] + more[..., 1, 1]),
    )
    np.testing.assert_array_equal(b_less[:, 0], b_more[:, 0])
    assert np.all(b_more[:, 1:] < b_less[:, 1:])


def test_another_node_or_less_noise_lowers_the_bound(network, rng):
    positions = _paths(rng)
    dyn = DoubleIntegrator()
    std = [1.0, 1.0, 0.1, 0.1]
    plain = information.position_pcrb(positions, network, dyn, std)
    more_nodes = Network(nodes=np.vstack([NODES, [[0.0, 8.0]]]), sigma=np.append(SIGMA, 1.0))
    quieter = Network(nodes=NODES, sigma=SIGMA / 2)
    assert np.all(information.position_pcrb(positions, more_nodes, dyn, std)[:, 1:] < plain[:, 1:])
    assert np.all(information.position_pcrb(positions, quieter, dyn, std)[:, 1:] < plain[:, 1:])


# (f) bad arguments -------------------------------------------------------------------------------
STD = [1.0, 1.0, 0.1, 0.1]


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"positions": np.full((3, 2), np.nan)}, "positions"),
        ({"positions": np.zeros((3, 3))}, "positions"),
        ({"positions": np.zeros((2, 2, 3, 2))}, "positions"),
        ({"prior_std": [1.0, 0.0, 0.1, 0.1]}, "prior_std"),
        ({"prior_std": [1.0, 1.0, -0.1, 0.1]}, "prior_std"),
        ({"prior_std": [1.0, 1.0, 0.1]}, "prior_std"),
        ({"prior_std": [1.0, np.inf, 0.1, 0.1]}, "prior_std"),
        ({"prior_std": [True, 1.0, 0.1, 0.1]}, "prior_std"),
        ({"prior_std": None}, "prior_std"),
        ({"prior_cov": np.eye(4)}, "prior"),  # both given
        ({"prior_std": None, "prior_cov": np.diag([1.0, 1.0, 0.0, 1.0])}, "prior_cov"),
        ({"prior_std": None, "prior_cov": np.triu(np.ones((4, 4)))}, "prior_cov"),
        ({"network": NODES}, "network"),
        ({"dynamics": np.eye(4)}, "dynamics"),
    ],
)
def test_bad_arguments_are_named(network, kwargs, name):
    args = {
        "positions": np.zeros((3, 2)),
        "network": network,
        "dynamics": DoubleIntegrator(),
        "prior_std": STD,
    }
    args.update(kwargs)
    for fn in (
        information.posterior_bound,
        information.posterior_information,
        information.position_pcrb,
        information.expected_posterior_bound,
    ):
        with pytest.raises(ValidationError, match=name):
            fn(**args)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"measurement_info": np.zeros((3, 2, 3))}, "measurement_info"),
        ({"measurement_info": -np.ones((3, 2, 2))}, "measurement_info"),
        ({"measurement_info": np.array([[[1.0, 0.5], [0.0, 1.0]]])}, "measurement_info"),
        ({"measurement_info": np.array([[[1.0, 2.0], [2.0, 1.0]]])}, "measurement_info"),
        ({"transition": np.eye(3)}, "transition"),
        ({"transition": np.full((4, 4), np.nan)}, "transition"),
        ({"noise_cov": -np.eye(4)}, "noise_cov"),
        ({"noise_cov": np.eye(2)}, "noise_cov"),
        ({"prior_cov": np.zeros((4, 4))}, "prior_cov"),
        ({"as_covariance": 1}, "as_covariance"),
    ],
)
def test_bad_recursion_arguments_are_named(kwargs, name):
    args = {
        "measurement_info": np.ones((3, 2, 2)),
        "transition": np.eye(4),
        "noise_cov": np.zeros((4, 4)),
        "prior_cov": np.eye(4),
    }
    args.update(kwargs)
    with pytest.raises(ValidationError, match=name):
        information.information_recursion(**args)


@pytest.mark.parametrize(
    "info", [np.zeros((3, 4)), np.zeros((2, 4, 4)), np.full((4, 4), np.nan), "x"]
)
def test_bad_information_is_named(info):
    with pytest.raises(ValidationError, match="info"):
        information.position_bound(info)


def test_mean_needs_a_runs_axis():
    with pytest.raises(ValidationError, match="info"):
        information.mean_position_bound(np.eye(4))
    with pytest.raises(ValidationError, match="network"):
        information.measurement_information(np.zeros(2), "nodes")
