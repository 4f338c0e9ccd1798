"""The RTS smoother: against brute-force Gaussian conditioning of the whole path."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from locsec.adversary import RaoBlackwellisedFilter, motion_noise, rts_smooth
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator


def _kalman(m0, p0, inputs, ys, dyn, h, r):
    """Exact Kalman filter: filtered means (R, T+1, 4) and covariances (R, T+1, 4, 4);
    ``t = 0`` is the prior (no measurement at the start)."""
    runs, steps = inputs.shape[:2]
    means, covs = np.empty((runs, steps + 1, 4)), np.empty((runs, steps + 1, 4, 4))
    m, p = np.broadcast_to(m0, (runs, 4)).copy(), np.broadcast_to(p0, (runs, 4, 4)).copy()
    means[:, 0], covs[:, 0] = m, p
    for t in range(steps):
        m = m @ dyn.a.T + inputs[:, t] @ dyn.b.T
        p = dyn.a @ p @ dyn.a.T + dyn.q
        s = h @ p @ h.T + r
        k = np.linalg.solve(s, h @ p).transpose(0, 2, 1)  # P H^T S^-1 (S, P symmetric)
        m = m + np.einsum("rij,rj->ri", k, ys[:, t] - m @ h.T)
        p = p - k @ h @ p
        p = 0.5 * (p + p.transpose(0, 2, 1))
        means[:, t + 1], covs[:, t + 1] = m, p
    return means, covs


def _batch_conditioning(m0, p0, inputs, ys, dyn, h, r):
    """E[x_{0:T} | y_{1:T}] and the marginal covariances by conditioning the joint Gaussian of
    the whole path (x_{0:T} linear in x_0 and w_{0:T-1}), one run at a time."""
    runs, steps = inputs.shape[:2]
    d, k = 4, h.shape[0]
    n = d * (steps + 1)
    means, covs = np.empty((runs, steps + 1, 4)), np.empty((runs, steps + 1, 4, 4))
    powers = [np.linalg.matrix_power(dyn.a, j) for j in range(steps + 1)]
    lift = np.zeros((n, n))  # x = lift @ [x_0; w_0; ...; w_{T-1}] + shift
    for t in range(steps + 1):
        lift[d * t : d * t + d, :d] = powers[t]
        for s in range(t):
            lift[d * t : d * t + d, d * (s + 1) : d * (s + 2)] = powers[t - 1 - s]
    source_cov = np.zeros((n, n))
    source_cov[:d, :d] = p0
    for s in range(steps):
        source_cov[d * (s + 1) : d * (s + 2), d * (s + 1) : d * (s + 2)] = dyn.q
    cov_x = lift @ source_cov @ lift.T
    obs = np.zeros((k * steps, n))
    for t in range(steps):
        obs[k * t : k * t + k, d * (t + 1) : d * (t + 2)] = h
    cov_y = obs @ cov_x @ obs.T + np.kron(np.eye(steps), r)
    for run in range(runs):
        mean_x = np.empty(n)
        x = np.array(m0, dtype=float)
        mean_x[:d] = x
        for t in range(steps):
            x = dyn.a @ x + dyn.b @ inputs[run, t]
            mean_x[d * (t + 1) : d * (t + 2)] = x
        gain = np.linalg.solve(cov_y, obs @ cov_x).T
        post_mean = mean_x + gain @ (ys[run].ravel() - obs @ mean_x)
        post_cov = cov_x - gain @ obs @ cov_x
        for t in range(steps + 1):
            means[run, t] = post_mean[d * t : d * t + d]
            covs[run, t] = post_cov[d * t : d * t + d, d * t : d * t + d]
    return means, covs


def _simulate(dyn, m0, p0, h, r, runs, steps, rng):
    x = m0 + rng.standard_normal((runs, 4)) @ _sqrt(p0).T
    inputs = rng.normal(0.0, 0.3, (runs, steps, 2))
    states, ys = [x], []
    for t in range(steps):
        x = dyn.step(x, inputs[:, t], rng.standard_normal((runs, 4)))
        ys.append(x @ h.T + rng.standard_normal((runs, h.shape[0])) @ _sqrt(r).T)
        states.append(x)
    return np.stack(states, 1), inputs, np.stack(ys, 1)


def _sqrt(cov):
    w, v = np.linalg.eigh(cov)
    return v * np.sqrt(np.clip(w, 0.0, None))


def _random_case(seed, kind):
    """A random linear-Gaussian model: ``regular`` (full-rank Q, any H), ``structured`` (the
    x and y axes decoupled, each with a Q block of rank 0, 1 or 2 and prior stds that may be
    zero: exactly singular predictions), or ``generic`` (Q of rank 1 or 2 and zero prior stds in
    general position, mixed by H: near-singular predictions)."""
    rng = np.random.default_rng(seed)
    dt = rng.uniform(0.2, 2.0)
    prior_std = rng.uniform(0.1, 1.0, 4)
    if kind == "regular":
        factor = rng.normal(0.0, 0.2, (4, 4)) + 0.1 * np.eye(4)
        h = rng.normal(0.0, 1.0, (2, 4))
    elif kind == "structured":
        factor = np.zeros((4, 4))
        h = np.zeros((2, 4))
        for axis in (0, 1):
            idx = [axis, axis + 2]
            rank = rng.integers(0, 3)
            factor[np.ix_(idx, idx[:rank])] = rng.normal(0.0, 0.2, (2, rank))
            prior_std[idx] *= rng.integers(0, 2, 2)
            h[axis, idx] = rng.normal(0.0, 1.0, 2)
    else:
        factor = rng.normal(0.0, 0.2, (4, 4))
        factor[:, rng.integers(1, 3) :] = 0.0
        prior_std[rng.choice(4, 2, replace=False)] = 0.0
        h = rng.normal(0.0, 1.0, (2, 4))
    if rng.random() < 0.3:
        h = np.hstack([np.eye(2), np.zeros((2, 2))])
    dyn = DoubleIntegrator(dt, factor @ factor.T)
    r_factor = rng.normal(0.0, 0.3, (2, 2)) + np.eye(2)
    return dyn, rng.normal(0.0, 1.0, 4), np.diag(prior_std**2), h, r_factor @ r_factor.T, rng


def _check_against_batch(seed, steps, kind):
    dyn, m0, p0, h, r, rng = _random_case(seed, kind)
    _, inputs, ys = _simulate(dyn, m0, p0, h, r, 3, steps, rng)
    means, covs = _kalman(m0, p0, inputs, ys, dyn, h, r)
    smoothed = rts_smooth(means, covs, inputs, dyn)
    ref_means, ref_covs = _batch_conditioning(m0, p0, inputs, ys, dyn, h, r)
    assert np.all(np.isfinite(smoothed.means)) and np.all(np.isfinite(smoothed.covariances))
    np.testing.assert_array_equal(smoothed.means[:, -1], means[:, -1])  # the filter's own
    err = max(
        np.abs(smoothed.means - ref_means).max(), np.abs(smoothed.covariances - ref_covs).max()
    )
    pred = dyn.a @ covs[:, :-1] @ dyn.a.T + dyn.q
    eig = np.linalg.eigvalsh(pred)
    return err, eig / np.maximum(eig[..., -1:], 1e-300)


@settings(max_examples=100)
@given(
    st.integers(0, 2**32 - 1),
    st.integers(1, 6),
    st.sampled_from(["regular", "structured", "generic"]),
)
def test_rts_on_exact_kalman_moments_equals_batch_conditioning(seed, steps, kind):
    # To 1e-9 while P_{t+1|t} is conditioned to 1e6 (its smallest non-zero eigenvalue at least
    # 1e-6 of its largest); beyond that the covariances given to double precision do not fix
    # the answer better, and the error grows like 1/sqrt(condition). Measured over 12000
    # cases: median 4e-15, error x sqrt(smallest eigenvalue ratio) at most 3.6e-14.
    err, rel = _check_against_batch(seed, steps, kind)
    smallest = rel[rel > 1e-12].min(initial=1.0)
    assert err < (1e-9 if smallest >= 1e-6 else 1e-12 / np.sqrt(smallest)), (err, smallest)


def test_fully_deterministic_model_smooths_to_the_filter():
    # Q = 0 and a zero prior covariance: every P_{t+1|t} is 0 (its pseudo-inverse 0), no NaN.
    dyn = DoubleIntegrator(1.0, 0.0)
    steps = 4
    inputs = np.tile([0.1, -0.2], (2, steps, 1))
    means = np.zeros((2, steps + 1, 4))
    for t in range(steps):
        means[:, t + 1] = means[:, t] @ dyn.a.T + inputs[:, t] @ dyn.b.T
    out = rts_smooth(means, np.zeros((2, steps + 1, 4, 4)), inputs, dyn)
    np.testing.assert_array_equal(out.means, means)
    np.testing.assert_array_equal(out.covariances, 0.0)


def test_smoothing_lowers_the_error_and_is_calibrated():
    # A simulated linear-Gaussian track (position measurements): the smoothed error is below
    # the filtered one at every step but the last, and matches the smoothed covariance.
    rng = np.random.default_rng(4)
    dyn = DoubleIntegrator(1.0, np.diag([0.01, 0.01, 0.02, 0.02]))
    h = np.hstack([np.eye(2), np.zeros((2, 2))])
    r, m0, p0 = 0.5 * np.eye(2), np.zeros(4), np.diag([1.0, 1.0, 0.1, 0.1])
    states, inputs, ys = _simulate(dyn, m0, p0, h, r, 4000, 8, rng)
    means, covs = _kalman(m0, p0, inputs, ys, dyn, h, r)
    smoothed = rts_smooth(means, covs, inputs, dyn)
    filt = np.mean(np.sum((means - states) ** 2, -1), 0)
    smooth = np.mean(np.sum((smoothed.means - states) ** 2, -1), 0)
    assert np.all(smooth[:-1] < 0.9 * filt[:-1]), smooth / filt
    np.testing.assert_allclose(smooth[-1], filt[-1])
    predicted = np.trace(smoothed.covariances[0], axis1=-2, axis2=-1)
    np.testing.assert_allclose(smooth, predicted, rtol=0.1)  # ~3 SE at 4000 runs


def test_smoothing_the_rbpf_lowers_the_letter_error(letter, letter_plant):
    # The smoothing adversary on the letter's nominal path: the RTS smoother on the RBPF's
    # Gaussian approximation has a lower mean position error over the path than the filter.
    adversary = letter.build_adversary(letter_plant, particles=1000)
    pf = RaoBlackwellisedFilter(
        letter_plant.dynamics,
        letter_plant.network,
        n_particles=1000,
        prior_mean=adversary.prior_mean,
    )
    rng = np.random.default_rng(2)
    runs = 200
    x = pf.prior_mean + pf.prior_std * rng.standard_normal((runs, 4))
    state = pf.init(rng, runs)
    states, means, covs, inputs = [x], [pf.estimate(state)], [pf.covariance(state)], []
    for t in range(letter_plant.steps):
        u = letter_plant.policy(t, x)
        x = letter_plant.dynamics.step(x, u, rng.standard_normal((runs, 4)))
        state = pf.step(state, u, letter_plant.network.sample(x[:, :2], rng), rng)
        states.append(x)
        means.append(pf.estimate(state))
        covs.append(pf.covariance(state))
        inputs.append(u)
    states, means, covs = np.stack(states, 1), np.stack(means, 1), np.stack(covs, 1)
    smoothed = rts_smooth(means, covs, np.stack(inputs, 1), letter_plant.dynamics)
    filt = np.sqrt(np.mean(np.sum((means[..., :2] - states[..., :2]) ** 2, -1), 0))
    smooth = np.sqrt(np.mean(np.sum((smoothed.means[..., :2] - states[..., :2]) ** 2, -1), 0))
    assert smooth[1:].mean() < 0.8 * filt[1:].mean(), (smooth, filt)


def test_motion_noise_inflates_the_velocity_for_unknown_input():
    dyn = DoubleIntegrator(1.0, np.diag([1.0, 2.0, 3.0, 4.0]) * 1e-4)
    np.testing.assert_array_equal(motion_noise(dyn, "applied"), dyn.q)
    # The nominal-input adversary does not know the secrecy change: an unknown input, as for
    # "none" (issue 19: with Q alone it could not follow any change and lost track).
    for knowledge in ("nominal", "none"):
        np.testing.assert_allclose(
            motion_noise(dyn, knowledge, 0.5), dyn.q + np.diag([0.0, 0.0, 0.25, 0.25])
        )


def test_q_argument_is_used():
    # With the inflated Q the smoother trusts the motion less: the smoothed covariance at t=0
    # lies between the filtered one and the smoothed one with the nominal Q.
    rng = np.random.default_rng(0)
    dyn = DoubleIntegrator(1.0, 1e-3)
    h = np.hstack([np.eye(2), np.zeros((2, 2))])
    m0, p0, r = np.zeros(4), np.eye(4) * 0.5, np.eye(2)
    _, inputs, ys = _simulate(dyn, m0, p0, h, r, 2, 5, rng)
    means, covs = _kalman(m0, p0, inputs, ys, dyn, h, r)
    tight = rts_smooth(means, covs, inputs, dyn).covariances[:, 0]
    loose = rts_smooth(means, covs, inputs, dyn, q=motion_noise(dyn, "none", 1.0)).covariances[:, 0]
    assert np.all(np.trace(tight, axis1=1, axis2=2) < np.trace(loose, axis1=1, axis2=2))
    assert np.all(np.trace(loose, axis1=1, axis2=2) < np.trace(covs[:, 0], axis1=1, axis2=2))


def test_no_steps_returns_the_filter_moments():
    means = np.ones((2, 1, 4))
    covs = np.broadcast_to(np.eye(4), (2, 1, 4, 4))
    out = rts_smooth(means, covs, np.zeros((2, 0, 2)), DoubleIntegrator())
    np.testing.assert_array_equal(out.means, means)
    np.testing.assert_array_equal(out.covariances, covs)


@pytest.mark.parametrize(
    ("means", "covs", "inputs", "q", "field"),
    [
        ((2, 5, 3), (2, 5, 4, 4), (2, 4, 2), None, "means"),
        ((2, 5, 4), (2, 4, 4, 4), (2, 4, 2), None, "covariances"),
        ((2, 5, 4), (2, 5, 4, 4), (2, 5, 2), None, "inputs"),
        ((2, 5, 4), (2, 5, 4, 4), (2, 4, 2), np.eye(2), "q"),
        ((2, 5, 4), (2, 5, 4, 4), (2, 4, 2), -np.eye(4), "q"),
    ],
)
def test_bad_arguments(means, covs, inputs, q, field):
    with pytest.raises(ValidationError) as err:
        rts_smooth(
            np.zeros(means),
            np.broadcast_to(np.eye(4), covs),
            np.zeros(inputs),
            DoubleIntegrator(),
            q,
        )
    assert err.value.field == field


def test_non_finite_asymmetric_and_indefinite_covariances_are_refused():
    covs = np.broadcast_to(np.eye(4), (1, 3, 4, 4)).copy()
    args = (np.zeros((1, 3, 4)), covs, np.zeros((1, 2, 2)), DoubleIntegrator())
    bad = covs.copy()
    bad[0, 1, 0, 1] = 0.5
    with pytest.raises(ValidationError) as err:
        rts_smooth(args[0], bad, *args[2:])
    assert err.value.field == "covariances"
    indefinite = covs.copy()
    indefinite[0, 2] = np.diag([1.0, 1.0, -0.5, 1.0])
    with pytest.raises(ValidationError) as err:
        rts_smooth(args[0], indefinite, *args[2:])
    assert err.value.field == "covariances[0][2]"
    nan_means = args[0].copy()
    nan_means[0, 2, 1] = np.nan
    with pytest.raises(ValidationError) as err:
        rts_smooth(nan_means, *args[1:])
    assert err.value.field.startswith("means")
