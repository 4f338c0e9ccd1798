"""locsec in Stone Soup (locsec.interop.stonesoup): the models against locsec's own functions
and independent references, and a Stone Soup particle filter re-filtering a letter rollout."""

from __future__ import annotations

import datetime

import numpy as np
import pytest

pytest.importorskip("stonesoup")

from scipy.stats import multivariate_normal
from stonesoup.functions import jacobian as numerical_jacobian
from stonesoup.models.transition.linear import (
    CombinedLinearGaussianTransitionModel,
    ConstantVelocity,
)
from stonesoup.types.array import StateVector, StateVectors
from stonesoup.types.state import ParticleState, State

from locsec.adversary import ParticleFilter
from locsec.core.sensing import RSS, TDOA, Bearing, Range
from locsec.errors import ValidationError
from locsec.interop.stonesoup import (
    POSITION_MAPPING,
    VELOCITY_MAPPING,
    GeneratorSystematicResampler,
    NetworkMeasurement,
    StoneSoupAdversary,
    StoneSoupBelief,
    control_model,
    from_stonesoup,
    permutation,
    stonesoup_pcrb,
    to_stonesoup,
    transition_model,
)
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.network import Network
from locsec.sim.rollout import observe, rollout

NODES = np.array([[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]])


def random_spd(rng: np.random.Generator, n: int) -> np.ndarray:
    m = rng.standard_normal((n, n))
    return m @ m.T / n + 0.1 * np.eye(n)


# -- ordering and the motion model ---------------------------------------------------------------
def test_ordering_is_stonesoups_coordinate_order():
    x = np.array([1.0, 2.0, 3.0, 4.0])  # locsec: px, py, vx, vy
    assert to_stonesoup(x).tolist() == [1.0, 3.0, 2.0, 4.0]  # Stone Soup: px, vx, py, vy
    assert to_stonesoup(x)[list(POSITION_MAPPING)].tolist() == [1.0, 2.0]
    assert to_stonesoup(x)[list(VELOCITY_MAPPING)].tolist() == [3.0, 4.0]
    batch = np.random.default_rng(0).standard_normal((5, 7, 4))
    np.testing.assert_array_equal(from_stonesoup(to_stonesoup(batch)), batch)
    np.testing.assert_array_equal(batch @ permutation().T, to_stonesoup(batch))


@pytest.mark.parametrize("dt", [1.0, 0.3])
def test_transition_matrix_is_stonesoups_constant_velocity(dt):
    # Independent reference: Stone Soup's own CV model per coordinate has F = [[1, dt], [0, 1]].
    cv = CombinedLinearGaussianTransitionModel([ConstantVelocity(1.0), ConstantVelocity(1.0)])
    ref = cv.matrix(time_interval=datetime.timedelta(seconds=dt))
    model = transition_model(DoubleIntegrator(dt=dt))
    np.testing.assert_array_equal(model.matrix(), ref)


def test_transition_and_control_equal_double_integrator_step(rng):
    q = random_spd(rng, 4)  # a full Q: a wrong reordering cannot hide behind a multiple of I
    dyn = DoubleIntegrator(dt=0.7, q=q)
    trans, ctrl = transition_model(dyn), control_model(dyn)
    x = rng.standard_normal((6, 4))
    u = rng.standard_normal((6, 2))
    for k in range(6):
        state = State(StateVector(to_stonesoup(x[k])))
        got = trans.function(state, noise=False) + ctrl.function(State(StateVector(u[k])))
        np.testing.assert_allclose(
            from_stonesoup(np.asarray(got).ravel()), dyn.step(x[k], u[k]), rtol=0, atol=1e-14
        )
    # Q after reordering back is locsec's Q, entry by entry.
    p = permutation()
    np.testing.assert_allclose(p.T @ trans.covar() @ p, q, rtol=0, atol=1e-15)
    # The noisy step: a sample covariance of Stone Soup's noise, reordered, is Q.
    noise = trans.rvs(num_samples=40000, random_state=np.random.default_rng(1))
    sample = from_stonesoup(np.asarray(noise).T)
    np.testing.assert_allclose(np.cov(sample.T), q, atol=0.03 * np.abs(q).max())


def test_unknown_input_inflates_velocity_noise():
    dyn = DoubleIntegrator(dt=1.0, q=1e-4)
    p = permutation()
    q = p.T @ transition_model(dyn, "none", 0.5).covar() @ p
    expected = 1e-4 * np.eye(4)
    expected[2, 2] += 0.25
    expected[3, 3] += 0.25
    np.testing.assert_allclose(q, expected, rtol=1e-15)


# -- the measurement model -----------------------------------------------------------------------
def test_range_model_equals_network(rng):
    sigma = np.array([0.5, 1.0, 2.0])
    net = Network(NODES, sigma=sigma)
    model = NetworkMeasurement(network=net)
    assert model.ndim_meas == 3 and tuple(model.mapping) == POSITION_MAPPING
    np.testing.assert_array_equal(model.covar(), np.diag(sigma**2))
    x = rng.uniform(-5, 15, (50, 4))
    particles = ParticleState(StateVectors(to_stonesoup(x).T), log_weight=np.zeros(50))
    mean = np.asarray(model.function(particles), dtype=float)
    np.testing.assert_allclose(mean.T, net.mean_measurement(x[:, :2]), rtol=1e-14)
    np.testing.assert_allclose(mean.T, np.linalg.norm(x[:, None, :2] - NODES, axis=-1))
    r = net.sample(np.array([4.0, 6.0]), rng)
    det = State(StateVector(r))
    logpdf = model.logpdf(det, particles)
    np.testing.assert_allclose(logpdf, net.log_likelihood(r, x[:, :2]), rtol=1e-13)
    # Independent reference: scipy's multivariate normal on the range residuals.
    ref = multivariate_normal.logpdf(r - mean.T, cov=np.diag(sigma**2))
    np.testing.assert_allclose(logpdf, ref, rtol=1e-12)
    single = State(StateVector(to_stonesoup(x[0])))
    assert isinstance(model.logpdf(det, single), float)
    np.testing.assert_allclose(float(model.pdf(det, single)), np.exp(ref[0]), rtol=1e-12)


def test_range_model_noise_and_jacobian(rng):
    sigma = np.array([0.5, 1.0, 2.0])
    model = NetworkMeasurement(network=Network(NODES, sigma=sigma))
    draws = np.asarray(model.rvs(num_samples=40000, random_state=np.random.default_rng(2)))
    assert draws.shape == (3, 40000)
    np.testing.assert_allclose(draws.std(axis=1), sigma, rtol=0.02)
    state = State(StateVector(to_stonesoup([1.0, 2.0, 0.3, -0.4])))
    noisy = model.function(state, noise=True, random_state=np.random.default_rng(3))
    clean = model.function(state)
    assert clean.shape == (3, 1) and not np.allclose(noisy, clean)
    # Analytic Jacobian against Stone Soup's finite differences.
    ref = numerical_jacobian(model.function, state)
    np.testing.assert_allclose(model.jacobian(state), ref, atol=1e-6)
    assert np.all(model.jacobian(state)[:, list(VELOCITY_MAPPING)] == 0)


def test_sensor_model_network(rng):
    sensors = [Range(0.8), Bearing(0.1), RSS(4.0, 2.5, -40.0, 1.0)]
    net = Network(NODES, sensors=sensors)
    model = NetworkMeasurement(network=net)
    np.testing.assert_allclose(model.covar(), np.diag([0.64, 0.01, 16.0]))
    x = rng.uniform(-5, 15, (20, 4))
    particles = ParticleState(StateVectors(to_stonesoup(x).T), log_weight=np.zeros(20))
    mean = np.asarray(model.function(particles), dtype=float).T
    np.testing.assert_allclose(mean, net.mean_measurement(x[:, :2]), rtol=1e-13)
    r = net.sample(np.array([3.0, 4.0]), rng)
    np.testing.assert_allclose(
        model.logpdf(State(StateVector(r)), particles), net.log_likelihood(r, x[:, :2]), rtol=1e-13
    )
    np.testing.assert_allclose(
        model.jacobian(State(StateVector(to_stonesoup(x[0])))),
        numerical_jacobian(model.function, State(StateVector(to_stonesoup(x[0])))),
    )


def test_models_reject_bad_input():
    with pytest.raises(ValidationError, match="sensors\\[0\\]"):
        NetworkMeasurement(network=Network(NODES, sensors=[TDOA(1.0, 0)] * 3))
    with pytest.raises(ValidationError, match="sensors\\[1\\]"):
        NetworkMeasurement(network=Network(NODES, sensors=[Range(1.0), Range(1.0, 2.0), Range(1)]))
    with pytest.raises(ValidationError, match="noise_covar"):
        NetworkMeasurement(network=Network(NODES), noise_covar=np.eye(3))
    with pytest.raises(ValidationError, match="mapping"):
        NetworkMeasurement(network=Network(NODES), mapping=(0, 4))
    with pytest.raises(ValidationError, match="network"):
        NetworkMeasurement(network=NODES)
    with pytest.raises(ValidationError, match="measurement"):
        model = NetworkMeasurement(network=Network(NODES))
        model.logpdf(State(StateVector([1.0, 2.0])), State(StateVector([0.0, 0, 0, 0])))
    with pytest.raises(ValidationError, match="dynamics"):
        transition_model(NODES)


def test_systematic_resampler_counts(rng):
    # Systematic resampling copies particle i floor(N w_i) or ceil(N w_i) times.
    n = 500
    log_w = np.log(rng.dirichlet(np.full(n, 0.3)))
    state = ParticleState(StateVectors(rng.standard_normal((4, n))), log_weight=log_w)
    out = GeneratorSystematicResampler(rng=np.random.default_rng(4)).resample(state)
    counts = np.zeros(n)
    for column in np.asarray(out.state_vector).T:
        counts[np.flatnonzero(np.all(np.asarray(state.state_vector).T == column, axis=1))] += 1
    expected = n * np.exp(log_w)
    assert counts.sum() == n
    assert np.all(counts >= np.floor(expected) - 1e-9) and np.all(counts <= np.ceil(expected))
    np.testing.assert_allclose(np.exp(out.log_weight), 1.0 / n)


def test_systematic_resampler_is_unbiased():
    # E[copies of i] = N w_i exactly: the offset must be uniform on [0, 1/N).
    n = 5
    w = np.array([0.05, 0.3, 0.15, 0.4, 0.1])
    state = ParticleState(StateVectors(np.arange(4.0 * n).reshape(4, n)), log_weight=np.log(w))
    gen = np.random.default_rng(5)
    counts = np.zeros(n)
    reps = 4000
    for _ in range(reps):
        out = GeneratorSystematicResampler(rng=gen).resample(state)
        counts += np.bincount(np.asarray(out.state_vector[0], dtype=int) // 1, minlength=n)
    np.testing.assert_allclose(counts / reps, n * w, atol=0.03)


def test_bearing_measurements_are_wrapped():
    net = Network(NODES, sensors=[Bearing(0.1), Range(1.0), Range(1.0)])
    model = NetworkMeasurement(network=net)
    state = State(StateVector(to_stonesoup([0.0, 3.0 + 1e-3, 0.0, 0.0])))  # bearing ~ pi
    out = np.asarray(model.function(state, noise=np.array([[0.5], [0.0], [0.0]])))
    assert -np.pi <= out[0, 0] < np.pi
    np.testing.assert_allclose(out[0, 0], np.pi + 0.5 - 2 * np.pi, atol=1e-3)


# -- the adversary -------------------------------------------------------------------------------
def test_adversary_settings_are_checked(letter, letter_plant):
    pf = letter.build_adversary(letter_plant, particles=100)
    ss = StoneSoupAdversary.from_filter(pf)
    assert ss.n_particles == 100 and ss.input_knowledge == pf.input_knowledge
    np.testing.assert_array_equal(ss.prior_std, pf.prior_std)
    with pytest.raises(ValidationError, match="n_particles"):
        StoneSoupAdversary(letter_plant.dynamics, letter_plant.network, n_particles=0)
    with pytest.raises(ValidationError, match="ess_threshold"):
        StoneSoupAdversary(letter_plant.dynamics, letter_plant.network, ess_threshold=1.5)
    rough = ParticleFilter(letter_plant.dynamics, letter_plant.network, 10, roughening=0.1)
    with pytest.raises(ValidationError, match="roughening"):
        StoneSoupAdversary.from_filter(rough)
    with pytest.raises(ValidationError, match="rng"):
        ss.step(ss.init(np.random.default_rng(0), 2), np.zeros((2, 2)), np.ones((2, 3)), None)


def test_step_applies_the_known_input():
    # No noise, one particle: predict is exactly eq. (2) with the input, in locsec's order.
    dyn = DoubleIntegrator(dt=1.0, q=0.0)
    ss = StoneSoupAdversary(dyn, Network(NODES), n_particles=1, prior_std=np.zeros(4))
    belief = ss.init(np.random.default_rng(0), 2, center=np.array([[1.0, 2, 0.5, -0.5]] * 2))
    u = np.array([[0.3, 0.1], [-1.0, 2.0]])
    after = ss.step(belief, u, np.ones((2, 3)), np.random.default_rng(1))
    np.testing.assert_allclose(ss.estimate(after), dyn.step(ss.estimate(belief), u), atol=1e-15)
    assert ss.covariance(after).shape == (2, 4, 4)


def test_estimate_and_covariance_are_weighted(rng):
    sv = rng.standard_normal((4, 30))  # Stone Soup order
    w = rng.dirichlet(np.ones(30))
    belief = StoneSoupBelief((ParticleState(StateVectors(sv), log_weight=np.log(w)),))
    mean = sv @ w
    cov = (sv - mean[:, None]) * w @ (sv - mean[:, None]).T
    np.testing.assert_allclose(StoneSoupAdversary.estimate(belief)[0], from_stonesoup(mean))
    p = permutation()
    np.testing.assert_allclose(StoneSoupAdversary.covariance(belief)[0], p.T @ cov @ p)


@pytest.mark.parametrize("threshold", [0.5, 0.0])
def test_step_resamples_when_the_ess_is_low(threshold):
    # A sharp measurement (sigma 0.05) of a wide prior leaves a tiny ESS: resampled to equal
    # weights at ess_threshold 0.5, kept at 0 (never resample).
    net = Network(NODES, sigma=0.05)
    ss = StoneSoupAdversary(
        DoubleIntegrator(), net, n_particles=500, prior_mean=np.zeros(4), ess_threshold=threshold
    )
    belief = ss.init(np.random.default_rng(6), 1)
    ranges = net.ranges(np.zeros(2))[None]
    after = ss.step(belief, np.zeros((1, 2)), ranges, np.random.default_rng(7))
    log_w = np.asarray(after.states[0].log_weight)
    assert np.allclose(log_w, -np.log(500)) == (threshold > 0)


@pytest.fixture(scope="module")
def letter_runs(letter, letter_plant):
    """40 runs of the letter's scenario under the nominal schedule, filtered by locsec's
    bootstrap filter (the scenario's prior, 2000 particles), and the rollout's own RBPF."""
    base = letter.build_adversary(letter_plant, particles=2000)
    pf = ParticleFilter(
        letter_plant.dynamics,
        letter_plant.network,
        n_particles=2000,
        prior_mean=base.prior_mean,
        prior_std=base.prior_std,
        prior_center=base.prior_center,
        input_knowledge=base.input_knowledge,
        ess_threshold=base.ess_threshold,
    )
    result = rollout(letter_plant, letter.build_nominal(), pf, letter.build_start(), 40, seed=0)
    ss = StoneSoupAdversary.from_filter(pf)
    return (
        result,
        observe(result, letter_plant, ss, seed=0),
        observe(result, letter_plant, base, 0),
        ss,
    )


def _squared_errors(result):
    return np.sum((result.estimates[..., :2] - result.states[..., :2]) ** 2, axis=-1)


def paired_rmse_difference(a, b):
    """RMSE(a) - RMSE(b) at the final step and averaged over t = 1..T, each with the standard
    error of the paired difference over runs (delta method: per run ``(e_a^2 - e_b^2) /
    (2 RMSE)``, RMSE the mean of both)."""
    ea, eb = _squared_errors(a), _squared_errors(b)
    ra, rb = np.sqrt(ea.mean(axis=0)), np.sqrt(eb.mean(axis=0))
    scale = 2 * (ra + rb) / 2
    per_run = (ea - eb) / scale
    n = ea.shape[0]
    final = (ra[-1] - rb[-1], per_run[:, -1].std(ddof=1) / np.sqrt(n))
    mean_run = per_run[:, 1:].mean(axis=1)
    mean = (ra[1:].mean() - rb[1:].mean(), mean_run.std(ddof=1) / np.sqrt(n))
    return final, mean


def test_stonesoup_filter_matches_locsec_bootstrap(letter_runs):
    result, stonesoup, _, _ = letter_runs
    assert stonesoup.adversary == result.adversary == "applied"
    np.testing.assert_array_equal(stonesoup.states, result.states)
    # Same prior clouds: the estimates at t = 0 agree to rounding.
    np.testing.assert_allclose(stonesoup.estimates[:, 0], result.estimates[:, 0], atol=1e-12)
    np.testing.assert_allclose(stonesoup.covariances[:, 0], result.covariances[:, 0], atol=1e-12)
    (d_final, se_final), (d_mean, se_mean) = paired_rmse_difference(stonesoup, result)
    assert abs(d_final) <= 3 * se_final, (d_final, se_final)
    assert abs(d_mean) <= 3 * se_mean, (d_mean, se_mean)
    assert 0 < se_final < 0.05 and 0 < se_mean < 0.02  # the paired test is tight
    assert np.all(np.isfinite(stonesoup.smoothed))


def test_stonesoup_filter_matches_scenario_adversary(letter_runs):
    _, stonesoup, rbpf, _ = letter_runs
    (d_final, se_final), (d_mean, se_mean) = paired_rmse_difference(stonesoup, rbpf)
    assert abs(d_final) <= 3 * se_final, (d_final, se_final)
    assert abs(d_mean) <= 3 * se_mean, (d_mean, se_mean)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
def test_stonesoup_filter_matches_under_the_secrecy_controller(letter, letter_plant, seed):
    # 100 runs under the scenario's secrecy controller (taylor), 2000 particles.
    base = letter.build_adversary(letter_plant, particles=2000)
    pf = ParticleFilter(
        letter_plant.dynamics,
        letter_plant.network,
        n_particles=2000,
        prior_mean=base.prior_mean,
        prior_std=base.prior_std,
        prior_center=base.prior_center,
    )
    controller = letter.build_controller()
    result = rollout(letter_plant, controller, pf, letter.build_start(), 100, seed=seed)
    stonesoup = observe(result, letter_plant, StoneSoupAdversary.from_filter(pf), seed)
    for b in (result, observe(result, letter_plant, base, seed)):
        (d_final, se_final), (d_mean, se_mean) = paired_rmse_difference(stonesoup, b)
        assert abs(d_final) <= 3 * se_final, (d_final, se_final)
        assert abs(d_mean) <= 3 * se_mean, (d_mean, se_mean)


def test_observe_with_stonesoup_is_deterministic(letter_plant, letter_runs):
    result, stonesoup, _, ss = letter_runs
    again = observe(result, letter_plant, ss, seed=0, smooth=False)
    np.testing.assert_array_equal(again.estimates, stonesoup.estimates)


def test_stonesoup_adversary_in_the_closed_loop(letter, letter_plant):
    # As the rollout's own adversary: observe() with the same filter and seed gives back the
    # rollout's estimates bit for bit (the same streams).
    ss = StoneSoupAdversary.from_filter(letter.build_adversary(letter_plant, particles=200))
    result = rollout(letter_plant, letter.build_controller(), ss, letter.build_start(), 10, 4)
    again = observe(result, letter_plant, ss, seed=4, smooth=False)
    np.testing.assert_array_equal(again.estimates, result.estimates)
    assert np.all(np.isfinite(result.estimates))


# -- the bound -----------------------------------------------------------------------------------
def test_stonesoup_pcrb_equals_rollout_pcrb(letter_runs, letter, letter_plant):
    result = letter_runs[0]
    prior_std = letter.build_adversary(letter_plant, particles=10).prior_std
    got = stonesoup_pcrb(result.states[:8], letter_plant.network, letter_plant.dynamics, prior_std)
    np.testing.assert_allclose(got, result.pcrb[:8], rtol=1e-10)
    with pytest.raises(ValidationError, match="prior_std"):
        stonesoup_pcrb(result.states[:1], letter_plant.network, letter_plant.dynamics, np.zeros(4))
