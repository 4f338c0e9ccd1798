"""The adversary's particle filter: against a Kalman filter and the posterior bound."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp

from locsec.adversary import FilterState, ParticleFilter, effective_sample_size
from locsec.config.scenario import letter_scenario
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.network import Network
from locsec.sim.metrics import posterior_crb


@pytest.fixture(scope="module")
def boot():
    """The letter scenario with the bootstrap filter, which this module tests."""
    return letter_scenario().with_updates({"adversary.filter": "bootstrap"})


def test_linear_gaussian_case_matches_kalman_filter(rng):
    # Measurements y = p + N(0, r I) (linear), fed through the generic reweight step.
    dyn = DoubleIntegrator(1.0, np.diag([0.01, 0.01, 0.02, 0.02]))
    net = Network([[0.0, 0.0]])  # unused by reweight
    prior_mean = np.array([0.0, 0.0, 1.0, 0.5])
    prior_std = np.array([1.0, 1.0, 0.3, 0.3])
    pf = ParticleFilter(
        dyn, net, n_particles=20000, prior_mean=prior_mean, prior_std=prior_std, roughening=0.0
    )
    runs, r_var = 8, 0.5
    state = pf.init(rng, runs)
    truth = prior_mean + prior_std * rng.standard_normal((runs, 4))
    m = np.tile(prior_mean, (runs, 1))
    p = np.tile(np.diag(prior_std**2), (runs, 1, 1))
    h = np.hstack([np.eye(2), np.zeros((2, 2))])
    a = dyn.a
    for t in range(6):
        u = np.tile([0.1 * t, -0.2], (runs, 1))
        truth = dyn.step(truth, u, rng.standard_normal((runs, 4)))
        y = truth[:, :2] + np.sqrt(r_var) * rng.standard_normal((runs, 2))
        # Kalman filter
        m = m @ a.T + u @ dyn.b.T
        p = a @ p @ a.T + dyn.q
        s = h @ p @ h.T + r_var * np.eye(2)
        k = p @ h.T @ np.linalg.inv(s)
        m = m + np.einsum("rij,rj->ri", k, y - m[:, :2])
        p = p - k @ h @ p
        # particle filter
        state = pf.predict(state, u, rng)
        resid = y[:, None, :] - state.particles[..., :2]
        state = pf.reweight(state, -0.5 * np.sum(resid**2, axis=-1) / r_var)
        state = pf.resample(state, rng)
        est = pf.estimate(state)
        sd = np.sqrt(np.diagonal(p, axis1=1, axis2=2))
        # Monte Carlo error shrinks like 1/sqrt(N) (checked at N = 5e3, 2e4, 8e4); a wrong motion
        # or measurement model is off by several posterior standard deviations instead.
        assert np.all(np.abs(est - m) < 0.4 * sd), np.abs(est - m) / sd
        np.testing.assert_allclose(pf.covariance(state), p, atol=0.25 * p.max())


def _track(pf, plant, runs, rng, input_for_filter=None):
    x = pf.prior_mean + pf.prior_std * rng.standard_normal((runs, 4))
    state = pf.init(rng, runs)
    states, estimates = [x], [pf.estimate(state)]
    for t in range(plant.steps):
        u = plant.policy(t, x)
        x = plant.dynamics.step(x, u, rng.standard_normal((runs, 4)))
        r = plant.network.sample(x[:, :2], rng)
        state = pf.step(state, u if input_for_filter is None else input_for_filter(u), r, rng)
        states.append(x)
        estimates.append(pf.estimate(state))
    return np.stack(states, 1), np.stack(estimates, 1)


def test_tracks_known_input_target_near_posterior_bound(boot, letter_plant, rng):
    # Truth drawn from the filter's own prior, so the Bayesian bound applies.
    pf = boot.build_adversary(letter_plant, particles=1000)
    states, est = _track(pf, letter_plant, 300, rng)
    rmse = np.sqrt(np.mean(np.sum((est[..., :2] - states[..., :2]) ** 2, axis=-1), axis=0))
    crb = posterior_crb(states, letter_plant.network, letter_plant.dynamics, pf.prior_std)
    bound = np.sqrt(crb[:, 0, 0] + crb[:, 1, 1])
    ratio = rmse[1:] / bound[1:]
    assert np.all(ratio > 0.85), ratio
    assert np.all(ratio < 1.25), ratio


def test_unknown_input_filter_tracks_worse_than_known(boot, letter_plant, rng):
    # A constant-velocity adversary that does not know u_t: still tracks while the agent is
    # inside the network, loses it when the agent turns away from every node (t >= 8).
    pf = boot.with_updates({"adversary.input_knowledge": "none"}).build_adversary(
        letter_plant, particles=1000
    )
    states, est = _track(pf, letter_plant, 200, rng, input_for_filter=np.zeros_like)
    err = np.sqrt(np.mean(np.sum((est[..., :2] - states[..., :2]) ** 2, axis=-1), axis=0))
    known_states, known_est = _track(
        boot.build_adversary(letter_plant, particles=1000), letter_plant, 200, rng
    )
    known = np.sqrt(np.mean(np.sum((known_est[..., :2] - known_states[..., :2]) ** 2, -1), 0))
    assert np.all(np.isfinite(err))
    assert np.all(err[1:8] < 1.6), err
    assert err[-1] > 2 * known[-1]


def test_all_weights_underflowing_recovers(boot, letter_plant, rng):
    pf = boot.build_adversary(letter_plant, particles=1000)
    state = pf.init(rng, 4)
    loglik = -1e6 - rng.random((4, pf.n_particles))  # every likelihood underflows exp()
    new = pf.reweight(state, loglik)
    assert np.all(np.isfinite(new.log_weights))
    np.testing.assert_allclose(logsumexp(new.log_weights, axis=1), 0.0, atol=1e-9)
    # The relative weights survive: the best particle gets the largest weight.
    assert np.all(np.argmax(new.log_weights, 1) == np.argmax(loglik, 1))
    # Ranges far from every particle (1e6 m away) do not produce NaN either.
    ranges = np.full((4, 3), 1e6)
    upd = pf.update(state, ranges)
    assert np.all(np.isfinite(pf.estimate(pf.resample(upd, rng))))


def test_non_finite_likelihood_keeps_previous_weights(boot, letter_plant, rng):
    pf = boot.build_adversary(letter_plant, particles=1000)
    state = pf.init(rng, 2)
    loglik = np.zeros((2, pf.n_particles))
    loglik[0] = -np.inf
    loglik[1, 0] = np.nan
    new = pf.reweight(state, loglik)
    np.testing.assert_array_equal(new.log_weights, state.log_weights)


@settings(max_examples=60)
@given(st.integers(1, 40), st.integers(1, 5), st.floats(-300, 300), st.integers(0, 2**32 - 1))
def test_weights_stay_normalised(n, runs, offset, seed):
    rng = np.random.default_rng(seed)
    dyn = DoubleIntegrator()
    pf = ParticleFilter(dyn, Network([[1.0, 2.0], [3.0, -1.0]]), n_particles=n)
    state = pf.init(rng, runs)
    for _ in range(3):
        state = pf.predict(state, np.zeros((runs, 2)), rng)
        state = pf.reweight(state, offset + 50 * rng.standard_normal((runs, n)))
        np.testing.assert_allclose(np.exp(state.log_weights).sum(axis=1), 1.0, rtol=1e-9)
        state = pf.resample(state, rng)
        np.testing.assert_allclose(np.exp(state.log_weights).sum(axis=1), 1.0, rtol=1e-9)
        assert np.all(np.isfinite(state.particles))


def test_resample_only_below_threshold(boot, letter_plant, rng):
    pf = boot.build_adversary(letter_plant, particles=1000)
    state = pf.init(rng, 2)
    log_w = state.log_weights.copy()
    log_w[1] = np.log(np.r_[np.full(pf.n_particles - 1, 1e-12), 1.0])
    log_w[1] -= logsumexp(log_w[1])
    out = pf.resample(FilterState(state.particles, log_w), rng)
    np.testing.assert_array_equal(out.particles[0], state.particles[0])  # ESS = N: kept
    assert effective_sample_size(np.exp(out.log_weights))[1] == pytest.approx(pf.n_particles)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"n_particles": 0}, "particles"),
        ({"prior_std": [1.0, 1.0, -0.1, 0.1]}, "prior_std"),
        ({"prior_mean": [0.0, np.nan, 0.0, 0.0]}, "prior_mean[1]"),
        ({"input_knowledge": "psychic"}, "input_knowledge"),
        ({"resampling": "stratifiedx"}, "resampling"),
        ({"ess_threshold": 1.5}, "ess_threshold"),
        ({"roughening": -1.0}, "roughening"),
    ],
)
def test_bad_filter_settings(kwargs, field):
    with pytest.raises(ValidationError) as err:
        ParticleFilter(DoubleIntegrator(), Network([[0.0, 1.0]]), **kwargs)
    assert err.value.field == field


def test_numba_kernel_equals_numpy_kernel(boot, letter_plant):
    import dataclasses

    pytest.importorskip("numba")  # the `fast` extra; the test extra installs it
    numpy_pf = boot.build_adversary(letter_plant, particles=500)
    numba_pf = dataclasses.replace(numpy_pf, kernel="numba")
    runs = 6
    u = np.tile([0.5, 0.5], (runs, 1))
    a = numpy_pf.init(np.random.default_rng(0), runs)
    b = numba_pf.init(np.random.default_rng(0), runs)
    truth = np.tile([1.0, 1.5], (runs, 1))
    for t in range(5):
        r = letter_plant.network.sample(truth, np.random.default_rng(t))
        a = numpy_pf.step(a, u, r, np.random.default_rng(100 + t))
        b = numba_pf.step(b, u, r, np.random.default_rng(100 + t))
        np.testing.assert_allclose(b.particles, a.particles, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b.log_weights, a.log_weights, rtol=1e-9, atol=1e-9)


def test_estimate_and_covariance_use_the_weights():
    # Three particles with weights (1/2, 1/4, 1/4): the weighted mean and covariance by hand
    # (the unweighted ones differ in every component that varies).
    particles = np.array([[[0.0, 0.0, 1.0, 0.0], [2.0, 0.0, 0.0, 1.0], [0.0, 4.0, 0.0, -1.0]]])
    w = np.array([[0.5, 0.25, 0.25]])
    state = FilterState(particles, np.log(w))
    np.testing.assert_allclose(ParticleFilter.estimate(state), [[0.5, 1.0, 0.5, 0.0]])
    ref = np.cov(particles[0].T, aweights=w[0], bias=True)
    np.testing.assert_allclose(ParticleFilter.covariance(state), ref[None], atol=1e-12)
    assert ParticleFilter.covariance(state)[0, 0, 0] == pytest.approx(0.75)  # 0.5*0.25 + ...


@pytest.mark.parametrize("knowledge", ["applied", "nominal", "none"])
def test_filter_input_follows_input_knowledge(knowledge):
    pf = ParticleFilter(DoubleIntegrator(), Network([[0.0, 1.0]]), input_knowledge=knowledge)
    applied = np.array([[0.3, -0.2], [1.0, 2.0]])
    nominal = np.array([[0.5, 0.5], [0.5, 0.5]])
    expected = {"applied": applied, "nominal": nominal, "none": np.zeros((2, 2))}[knowledge]
    np.testing.assert_array_equal(pf.filter_input(applied, nominal), expected)


@pytest.mark.parametrize("knowledge", ["applied", "none"])
def test_predict_moments_follow_eq_2(knowledge, rng):
    # All particles at one state x: after predict, mean A x + B u and covariance Q (plus the
    # unknown-input velocity noise for "none"), with a non-diagonal Q.
    q = np.array([[2.0, 0.5, 0, 0], [0.5, 1.0, 0, 0.3], [0, 0, 0.4, 0], [0, 0.3, 0, 0.5]]) * 1e-2
    dyn = DoubleIntegrator(0.5, q)
    pf = ParticleFilter(
        dyn,
        Network([[0.0, 1.0]]),
        n_particles=20000,
        input_knowledge=knowledge,
        unknown_input_std=0.2,
    )
    x = np.array([1.0, -2.0, 0.5, 0.25])
    u = np.array([[0.3, -0.7]])
    state = FilterState(np.tile(x, (1, pf.n_particles, 1)), np.full((1, pf.n_particles), 0.0))
    out = pf.predict(state, u, rng).particles[0]
    mean = np.array([1.0 + 0.5 * 0.5, -2.0 + 0.5 * 0.25, 0.5 + 0.3, 0.25 - 0.7])
    cov = q + (0.04 * np.diag([0, 0, 1.0, 1.0]) if knowledge == "none" else 0.0)
    np.testing.assert_allclose(out.mean(axis=0), mean, atol=5 * np.sqrt(cov.max() / pf.n_particles))
    np.testing.assert_allclose(np.cov(out.T), cov, atol=0.05 * cov.max())


def test_update_is_bayes_rule_with_the_range_likelihood(rng):
    # Posterior weights of an update = prior weights x eq. (1)'s Gaussian likelihood, normalised.
    nodes = np.array([[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]])
    net = Network(nodes, sigma=[0.5, 1.0, 2.0])
    pf = ParticleFilter(DoubleIntegrator(), net, n_particles=40)
    state = pf.init(rng, 3)
    prior_w = rng.dirichlet(np.ones(40), size=3)
    state = FilterState(state.particles, np.log(prior_w))
    ranges = rng.uniform(2, 12, (3, 3))
    new = pf.update(state, ranges)
    d = np.linalg.norm(state.particles[..., None, :2] - nodes, axis=-1)  # (R, N, S)
    lik = np.prod(np.exp(-0.5 * ((ranges[:, None, :] - d) / net.sigma) ** 2) / net.sigma, axis=-1)
    post = prior_w * lik
    post /= post.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(np.exp(new.log_weights), post, rtol=1e-9, atol=1e-300)
    np.testing.assert_array_equal(new.particles, state.particles)


def test_resampled_runs_get_equal_weights_and_keep_the_posterior_mean(rng):
    pf = ParticleFilter(DoubleIntegrator(), Network([[0.0, 1.0]]), n_particles=20000)
    state = pf.init(rng, 3)
    w = rng.dirichlet(np.full(pf.n_particles, 0.05), size=3)
    state = FilterState(state.particles, np.log(w))
    out = pf.resample(state, rng, force=True)
    np.testing.assert_allclose(out.log_weights, -np.log(pf.n_particles))
    # Resampling is unbiased: the posterior mean moves by Monte Carlo error only.
    sd = np.sqrt(np.diagonal(pf.covariance(state), axis1=1, axis2=2))
    err = np.abs(pf.estimate(out) - pf.estimate(state)) / sd
    assert np.all(err < 0.1), err


def test_roughening_jitter_is_k_times_range_times_n_to_minus_quarter(rng):
    # Gordon et al. (1993): after resampling each component gets N(0, (K E N^(-1/4))^2) jitter,
    # E the component's range over the resampled particles. Particles sit on 0 and 1 (range 1),
    # so the jitter is each particle's distance to the nearer of the two.
    n, k = 10000, 0.2
    pf = ParticleFilter(DoubleIntegrator(), Network([[0.0, 1.0]]), n_particles=n, roughening=k)
    base = np.zeros((2, n, 4))
    base[:, n // 2 :] = 1.0
    state = FilterState(base, np.full((2, n), -np.log(n)))
    out = pf.resample(state, rng, force=True).particles
    jitter = out - np.round(out)
    np.testing.assert_allclose(jitter.std(axis=1), k * n**-0.25, rtol=0.05)
    np.testing.assert_allclose(jitter.mean(axis=1), 0.0, atol=5 * k * n**-0.25 / np.sqrt(n))
    # Off (K = 0): resampled particles are copies.
    plain = ParticleFilter(DoubleIntegrator(), Network([[0.0, 1.0]]), n_particles=n)
    copies = plain.resample(state, rng, force=True).particles
    assert set(np.unique(copies)) <= {0.0, 1.0}
