"""The Rao-Blackwellised particle filter: against a Kalman filter, the bootstrap filter, and
Gaussian conditioning done by a general solver."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.special import logsumexp

from locsec.adversary import (
    FilterState,
    ParticleFilter,
    RaoBlackwellisedFilter,
    RaoBlackwellisedState,
    belief_covariance,
)
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.network import Network
from locsec.sim.metrics import posterior_crb
from locsec.sim.rollout import rollout

#: A general (non-diagonal, position-velocity coupled) PSD disturbance covariance.
_L = np.array(
    [
        [0.10, 0.0, 0.0, 0.0],
        [0.03, 0.08, 0.0, 0.0],
        [0.05, -0.02, 0.12, 0.0],
        [0.0, 0.04, 0.02, 0.1],
    ]
)
GENERAL_Q = _L @ _L.T
UNUSED_NET = Network([[0.0, 0.0]])  # the linear-Gaussian tests weigh through reweight


def _kalman_linear_case(pf, dyn, runs, steps, r_var, rng, same_truth=False, data_seed=7):
    """Run ``pf`` and an exact Kalman filter on y_t = p_t + N(0, r_var I).

    Yields the filter's estimate and covariance and the Kalman mean and covariance after each
    measurement. With ``same_truth`` every run sees one truth and one measurement sequence (the
    runs are then independent replications of the particle filter).
    """
    data = np.random.default_rng(data_seed)
    lead = 1 if same_truth else runs
    truth = np.broadcast_to(
        pf.prior_mean + pf.prior_std * data.standard_normal((lead, 4)), (runs, 4)
    )
    m = np.tile(pf.prior_mean, (runs, 1))
    p = np.tile(np.diag(pf.prior_std**2), (runs, 1, 1))
    h = np.hstack([np.eye(2), np.zeros((2, 2))])
    a, b = dyn.a, dyn.b
    state = pf.init(rng, runs)
    for t in range(steps):
        u = np.tile([0.1 * t, -0.2], (runs, 1))
        noise = np.broadcast_to(data.standard_normal((lead, 4)), (runs, 4))
        truth = dyn.step(truth, u, noise)
        y = truth[:, :2] + np.sqrt(r_var) * np.broadcast_to(
            data.standard_normal((lead, 2)), (runs, 2)
        )
        m = m @ a.T + u @ b.T
        p = a @ p @ a.T + dyn.q
        s = h @ p @ h.T + r_var * np.eye(2)
        k = np.linalg.solve(s, h @ p).transpose(0, 2, 1)
        m = m + np.einsum("rij,rj->ri", k, y - m[:, :2])
        p = p - k @ h @ p
        state = pf.predict(state, u, rng)
        resid = y[:, None, :] - state.particles[..., :2]
        state = pf.reweight(state, -0.5 * np.sum(resid**2, axis=-1) / r_var)
        state = pf.resample(state, rng)
        yield pf.estimate(state), pf.covariance(state), m, p


def test_linear_gaussian_case_matches_kalman_filter(rng):
    # A general Q (position-velocity coupled) and dt = 0.5; a linear position measurement fed
    # through reweight. Errors in units of the Kalman posterior sd (covariance entries in units
    # of sqrt(P_ii P_jj)), over 8 runs x 8 steps: their RMS shrinks like 1/sqrt(N) (0.045,
    # 0.025, 0.012 at N = 5e3, 2e4, 8e4; largest single error 0.17 at 2e4 over three seeds).
    dyn = DoubleIntegrator(0.5, GENERAL_Q)
    prior_mean = np.array([0.0, 0.0, 1.0, 0.5])
    prior_std = np.array([1.0, 1.0, 0.3, 0.3])
    pf = RaoBlackwellisedFilter(
        dyn, UNUSED_NET, n_particles=20000, prior_mean=prior_mean, prior_std=prior_std
    )
    mean_err, cov_err = [], []
    for est, cov, m, p in _kalman_linear_case(pf, dyn, runs=8, steps=8, r_var=0.5, rng=rng):
        sd = np.sqrt(np.diagonal(p, axis1=1, axis2=2))
        mean_err.append((est - m) / sd)
        cov_err.append((cov - p) / (sd[:, :, None] * sd[:, None, :]))
    mean_err, cov_err = np.array(mean_err), np.array(cov_err)
    assert np.sqrt(np.mean(mean_err**2)) < 0.05 and np.abs(mean_err).max() < 0.25
    assert np.sqrt(np.mean(cov_err**2)) < 0.05 and np.abs(cov_err).max() < 0.25


def test_lower_monte_carlo_error_per_particle_than_bootstrap():
    # One truth, one measurement sequence, 300 independent replications of each filter at
    # N = 300: the squared error of the estimate against the exact Kalman mean, summed over
    # steps, is well below the bootstrap's (about 0.6 of it here; Rao-Blackwellisation removes
    # the velocity's sampling error).
    dyn = DoubleIntegrator(1.0, np.diag([0.01, 0.01, 0.02, 0.02]))
    kw = {"n_particles": 300, "prior_mean": [0.0, 0.0, 1.0, 0.5], "prior_std": [1, 1, 0.3, 0.3]}
    mse = {}
    for cls in (ParticleFilter, RaoBlackwellisedFilter):
        pf = cls(dyn, UNUSED_NET, **kw)
        total = np.zeros(4)
        gen = _kalman_linear_case(
            pf, dyn, 300, 8, 0.5, np.random.default_rng(1), same_truth=True, data_seed=3
        )
        for est, _, m, p in gen:
            total += np.mean((est - m) ** 2, axis=0) / np.diagonal(p, axis1=1, axis2=2)[0]
        mse[cls] = total
    ratio = mse[RaoBlackwellisedFilter] / mse[ParticleFilter]
    assert ratio.sum() / 4 < 0.8, ratio
    assert np.all(ratio[2:] < 0.85), ratio  # the velocity, which the RBPF does not sample


def _joint_moments(dyn, q, cov):
    """(p', v') | p, v ~ N(m, cov): the joint covariance of eq. (2)'s step, as a 4x4 matrix
    ``F blockdiag(0, cov) F^T + Q`` (an independent construction from the state-space form)."""
    prior = np.zeros((4, 4))
    prior[2:, 2:] = cov
    return dyn.a @ prior @ dyn.a.T + q


def test_one_step_is_gaussian_conditioning_of_the_joint(rng):
    # From one particle (p, m, P): p' ~ N(p + dt m, C_pp), and m' an exact affine function of
    # p' whose slope and P' equal conditioning of the joint Gaussian by a general solver.
    dyn = DoubleIntegrator(0.7, GENERAL_Q)
    pf = RaoBlackwellisedFilter(dyn, UNUSED_NET, n_particles=40000)
    p0, m0 = np.array([1.0, -2.0]), np.array([0.5, 0.25])
    cov0 = np.array([[0.04, 0.01], [0.01, 0.02]])
    u = np.array([[0.3, -0.7]])
    state = RaoBlackwellisedState(
        np.tile(np.r_[p0, m0], (1, pf.n_particles, 1)),
        np.full((1, pf.n_particles), -np.log(pf.n_particles)),
        cov0[None],
    )
    out = pf.predict(state, u, rng)
    joint = _joint_moments(dyn, GENERAL_Q, cov0)
    c_pp, c_pv, c_vv = joint[:2, :2], joint[:2, 2:], joint[2:, 2:]
    gain = np.linalg.solve(c_pp, c_pv).T
    pos, vel = out.particles[0, :, :2], out.particles[0, :, 2:]
    mean_p = p0 + dyn.dt * m0
    np.testing.assert_allclose(pos.mean(0), mean_p, atol=5 * np.sqrt(c_pp.max() / pf.n_particles))
    np.testing.assert_allclose(np.cov(pos.T), c_pp, rtol=0.03, atol=1e-5)
    np.testing.assert_allclose(vel, m0 + u + (pos - mean_p) @ gain.T, atol=1e-12)
    np.testing.assert_allclose(out.velocity_covariance[0], c_vv - gain @ c_pv, atol=1e-14)
    # The law of total covariance: spread of the means plus P' is the velocity's marginal.
    total = np.cov(vel.T) + out.velocity_covariance[0]
    np.testing.assert_allclose(total, c_vv, rtol=0.03)
    np.testing.assert_array_equal(out.log_weights, state.log_weights)


def test_zero_noise_and_zero_velocity_prior_move_deterministically(rng):
    # Q = 0 and prior_std 0 on the velocity: C_pp = 0. The step is p + dt m, m + u, P = 0.
    dyn = DoubleIntegrator(1.0, 0.0)
    pf = RaoBlackwellisedFilter(dyn, UNUSED_NET, n_particles=50, prior_std=[1.0, 1.0, 0.0, 0.0])
    state = pf.init(rng, 3)
    for t in range(4):
        u = np.tile([0.2 * t, -0.1], (3, 1))
        out = pf.predict(state, u, rng)
        assert np.all(np.isfinite(out.particles)) and np.all(np.isfinite(out.velocity_covariance))
        expected = state.particles @ dyn.a.T
        expected[..., 2:] += u[:, None, :]
        np.testing.assert_allclose(out.particles, expected, atol=1e-15)
        np.testing.assert_array_equal(out.velocity_covariance, 0.0)
        state = pf.resample(pf.reweight(out, rng.standard_normal((3, 50))), rng)
    assert np.all(np.isfinite(pf.covariance(state)))


def test_noise_on_the_velocity_only(rng):
    # Q_pp = 0, zero velocity prior: step 1 has C_pp = 0 (a deterministic move, P_1 = Q_vv);
    # step 2 has C_pp = dt^2 Q_vv, gain 1/dt, and P_2 = 2 Q_vv - Q_vv = Q_vv.
    qvv = np.array([[0.02, 0.005], [0.005, 0.01]])
    q = np.zeros((4, 4))
    q[2:, 2:] = qvv
    dyn = DoubleIntegrator(0.5, q)
    pf = RaoBlackwellisedFilter(dyn, UNUSED_NET, n_particles=20000, prior_std=[1, 1, 0, 0])
    state = pf.init(rng, 2)
    one = pf.predict(state, np.zeros((2, 2)), rng)
    np.testing.assert_allclose(one.particles[..., :2], state.particles[..., :2], atol=1e-15)
    np.testing.assert_allclose(one.velocity_covariance, np.broadcast_to(qvv, (2, 2, 2)))
    two = pf.predict(one, np.zeros((2, 2)), rng)
    np.testing.assert_allclose(two.velocity_covariance, np.broadcast_to(qvv, (2, 2, 2)), atol=1e-15)
    step = two.particles[..., :2] - one.particles[..., :2]
    np.testing.assert_allclose(np.cov(step[0].T), 0.25 * qvv, rtol=0.05)
    # The conditional mean is the velocity the position step reveals: (p2 - p1) / dt.
    np.testing.assert_allclose(two.particles[..., 2:], step / 0.5, atol=1e-12)


def test_partly_singular_position_covariance(rng):
    # C_pp of rank one (noise on p_y only, exact velocity): no NaN, and the exact direction
    # moves deterministically.
    q = np.diag([0.0, 0.01, 0.0, 0.0])
    pf = RaoBlackwellisedFilter(
        DoubleIntegrator(1.0, q), UNUSED_NET, n_particles=1000, prior_std=[1, 1, 0, 0]
    )
    state = pf.init(rng, 2)
    out = pf.predict(state, np.ones((2, 2)), rng)
    assert np.all(np.isfinite(out.particles))
    np.testing.assert_allclose(
        out.particles[..., 0], state.particles[..., 0] + state.particles[..., 2], atol=1e-15
    )
    np.testing.assert_allclose(out.particles[..., 2:], state.particles[..., 2:] + 1.0, atol=1e-15)
    np.testing.assert_allclose(
        np.std(out.particles[..., 1] - state.particles[..., 1]), 0.1, rtol=0.1
    )
    np.testing.assert_array_equal(out.velocity_covariance, 0.0)


def test_unknown_input_inflates_the_velocity_noise(rng):
    dyn = DoubleIntegrator(1.0, 1e-4)
    pf = RaoBlackwellisedFilter(
        dyn, UNUSED_NET, n_particles=10, input_knowledge="none", unknown_input_std=0.3
    )
    expected = dyn.q.copy()
    expected[2:, 2:] += 0.09 * np.eye(2)
    np.testing.assert_array_equal(pf.motion_noise, expected)
    state = pf.init(rng, 1)
    cov0 = state.velocity_covariance[0]
    out = pf.predict(state, np.zeros((1, 2)), rng)
    joint = _joint_moments(dyn, expected, cov0)
    cond = joint[2:, 2:] - joint[2:, :2] @ np.linalg.solve(joint[:2, :2], joint[:2, 2:])
    np.testing.assert_allclose(out.velocity_covariance[0], cond, atol=1e-14)


def test_state_layout_estimate_and_covariance():
    # Weighted (position, velocity-mean) cloud plus the shared P in the velocity block, by hand.
    particles = np.array([[[0.0, 0.0, 1.0, 0.0], [2.0, 0.0, 0.0, 1.0], [0.0, 4.0, 0.0, -1.0]]])
    w = np.array([[0.5, 0.25, 0.25]])
    cov_v = np.array([[[0.3, 0.1], [0.1, 0.2]]])
    state = RaoBlackwellisedState(particles, np.log(w), cov_v)
    np.testing.assert_allclose(RaoBlackwellisedFilter.estimate(state), [[0.5, 1.0, 0.5, 0.0]])
    ref = np.cov(particles[0].T, aweights=w[0], bias=True)
    ref[2:, 2:] += cov_v[0]
    for fn in (RaoBlackwellisedFilter.covariance, ParticleFilter.covariance, belief_covariance):
        np.testing.assert_allclose(fn(state), ref[None], atol=1e-12)
    # A bootstrap state has no velocity covariance: the plain weighted covariance.
    plain = np.cov(particles[0].T, aweights=w[0], bias=True)
    np.testing.assert_allclose(belief_covariance(FilterState(particles, np.log(w))), plain[None])


def test_init_shapes_and_prior(rng):
    pf = RaoBlackwellisedFilter(DoubleIntegrator(), UNUSED_NET, n_particles=20000)
    center = np.array([[1.0, 2.0, 0.3, -0.1], [-1.0, 0.0, 0.0, 0.2]])
    state = pf.init(rng, 2, center)
    assert state.particles.shape == (2, 20000, 4)
    assert state.log_weights.shape == (2, 20000)
    assert state.velocity_covariance.shape == (2, 2, 2)
    np.testing.assert_allclose(logsumexp(state.log_weights, axis=1), 0.0, atol=1e-12)
    np.testing.assert_array_equal(
        state.particles[..., 2:], np.broadcast_to(center[:, None, 2:], (2, 20000, 2))
    )
    np.testing.assert_allclose(
        state.velocity_covariance, np.broadcast_to(np.diag([0.01, 0.01]), (2, 2, 2))
    )
    # The prior over the full state: mean the centre, covariance diag(prior_std^2).
    np.testing.assert_allclose(pf.estimate(state), center, atol=0.03)
    cov = pf.covariance(state)
    np.testing.assert_allclose(cov, np.broadcast_to(np.diag(pf.prior_std**2), (2, 4, 4)), atol=0.03)


def test_sample_states_has_the_same_moments(rng):
    pf = RaoBlackwellisedFilter(DoubleIntegrator(), UNUSED_NET, n_particles=40000)
    state = pf.init(rng, 2)
    state = pf.reweight(state, rng.standard_normal((2, pf.n_particles)))
    drawn = pf.sample_states(state, rng)
    np.testing.assert_array_equal(drawn.log_weights, state.log_weights)
    np.testing.assert_array_equal(drawn.particles[..., :2], state.particles[..., :2])
    want = pf.covariance(state)
    sd = np.sqrt(np.diagonal(want, axis1=1, axis2=2))
    err = np.abs(ParticleFilter.covariance(drawn) - want) / (sd[:, :, None] * sd[:, None, :])
    assert np.all(err < 0.05), err  # Monte Carlo error ~ 1 / sqrt(ESS) ~ 0.01


def _letter_steps(pf, plant, runs, seed):
    data = np.random.default_rng(123)
    x = np.tile(pf.prior_mean, (runs, 1))
    rng = np.random.default_rng(seed)
    state = pf.init(rng, runs)
    out = [state]
    for t in range(plant.steps):
        u = plant.policy(t, x)
        x = plant.dynamics.step(x, u, data.standard_normal((runs, 4)))
        state = pf.step(state, u, plant.network.sample(x[:, :2], data), rng)
        out.append(state)
    return out


def test_same_seed_identical_bits(letter, letter_plant):
    pf = _rbpf(letter, letter_plant, 300)
    a = _letter_steps(pf, letter_plant, 5, 0)
    b = _letter_steps(pf, letter_plant, 5, 0)
    for sa, sb in zip(a, b, strict=True):
        for fa, fb in zip(sa, sb, strict=True):
            np.testing.assert_array_equal(fa, fb)
    c = _letter_steps(pf, letter_plant, 5, 1)
    assert not np.array_equal(a[-1].particles, c[-1].particles)


def test_a_runs_draws_do_not_depend_on_which_other_runs_resample(rng):
    # Run 1 resamples in one batch and not in the other: run 0's result is the same, bit for bit.
    pf = RaoBlackwellisedFilter(DoubleIntegrator(), UNUSED_NET, n_particles=200)
    state = pf.init(np.random.default_rng(5), 2)
    loglik = np.zeros((2, 200))
    loglik[0] = 3 * np.random.default_rng(6).standard_normal(200)  # run 0 resamples
    skewed = loglik.copy()
    skewed[1, 0] = 50.0  # run 1 resamples only here
    outs = []
    for ll in (loglik, skewed):
        s = pf.reweight(state, ll)
        s = pf.resample(s, np.random.default_rng(9))
        outs.append(pf.predict(s, np.zeros((2, 2)), np.random.default_rng(10)))
    np.testing.assert_array_equal(outs[0].particles[0], outs[1].particles[0])
    assert not np.array_equal(outs[0].particles[1], outs[1].particles[1])


def _rbpf(letter, plant, n, **kw):
    pf = letter.build_adversary(plant, particles=n)
    fields = {f.name: getattr(pf, f.name) for f in dataclasses.fields(pf)}
    return RaoBlackwellisedFilter(**{**fields, **kw})


def test_rollout_accepts_it_and_does_not_depend_on_chunking(letter, letter_plant):
    pf = _rbpf(letter, letter_plant, 200)
    ctrl = letter.build_controller(alpha=1.0)
    start = letter.build_start()
    a = rollout(letter_plant, ctrl, pf, start, 20, 3, chunk_runs=20, workers=1)
    b = rollout(letter_plant, ctrl, pf, start, 20, 3, chunk_runs=10, workers=2)
    for name in ("states", "deltas", "estimates", "emulated", "det_j"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert np.all(np.isfinite(a.estimates))


def test_tracks_known_input_target_near_posterior_bound(letter, letter_plant, rng):
    # As the bootstrap filter's test: truth drawn from the prior, so the Bayesian bound applies.
    pf = _rbpf(letter, letter_plant, 1000)
    runs = 300
    x = pf.prior_mean + pf.prior_std * rng.standard_normal((runs, 4))
    state = pf.init(rng, runs)
    states, est = [x], [pf.estimate(state)]
    for t in range(letter_plant.steps):
        u = letter_plant.policy(t, x)
        x = letter_plant.dynamics.step(x, u, rng.standard_normal((runs, 4)))
        state = pf.step(state, u, letter_plant.network.sample(x[:, :2], rng), rng)
        states.append(x)
        est.append(pf.estimate(state))
    states, est = np.stack(states, 1), np.stack(est, 1)
    rmse = np.sqrt(np.mean(np.sum((est[..., :2] - states[..., :2]) ** 2, axis=-1), axis=0))
    crb = posterior_crb(states, letter_plant.network, letter_plant.dynamics, pf.prior_std)
    ratio = rmse[1:] / np.sqrt(crb[1:, 0, 0] + crb[1:, 1, 1])
    assert np.all(ratio > 0.85), ratio
    assert np.all(ratio < 1.25), ratio


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"roughening": 0.1}, "roughening"),
        ({"kernel": "fortran"}, "kernel"),
        ({"n_particles": 0}, "particles"),
        ({"prior_std": [1.0, 1.0, -0.1, 0.1]}, "prior_std"),
        ({"input_knowledge": "psychic"}, "input_knowledge"),
        ({"resampling": "stratifiedx"}, "resampling"),
        ({"ess_threshold": 1.5}, "ess_threshold"),
    ],
)
def test_bad_settings(kwargs, field):
    with pytest.raises(ValidationError) as err:
        RaoBlackwellisedFilter(DoubleIntegrator(), UNUSED_NET, **kwargs)
    assert err.value.field == field


def test_bad_prior_centre(rng):
    pf = RaoBlackwellisedFilter(DoubleIntegrator(), UNUSED_NET, n_particles=10)
    with pytest.raises(ValidationError) as err:
        pf.init(rng, 3, np.zeros((2, 4)))
    assert err.value.field == "center"
    with pytest.raises(ValidationError) as err:
        pf.init(rng, 1, [[0.0, np.nan, 0.0, 0.0]])
    assert err.value.field.startswith("center")
