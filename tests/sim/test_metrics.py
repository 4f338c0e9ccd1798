"""psi, chi and the other statistics on hand-made rollouts."""

from __future__ import annotations

import numpy as np
import pytest

from locsec.sim import metrics
from locsec.sim.results import Rollout


def fake(det_j, xy, deltas=None, estimates=None):
    det_j = np.asarray(det_j, float)
    runs, steps1 = det_j.shape
    states = np.zeros((runs, steps1, 4))
    states[..., :2] = xy
    deltas = np.zeros((runs, steps1 - 1, 2)) if deltas is None else deltas
    est = states.copy() if estimates is None else estimates
    return Rollout(
        states,
        np.zeros_like(deltas),
        deltas,
        est,
        det_j,
        np.ones((runs, steps1 - 1), bool),
        np.zeros((1, steps1 - 1)),
        "x",
        1.0,
    )


def test_psi_is_the_largest_reduction():
    nominal = fake([[1.0, 2.0, 3.0], [1.0, 2.0, 5.0]], 0.0)
    secrecy = fake([[1.0, 1.5, 1.0], [1.0, 2.5, 1.0]], 0.0)
    # E det J: nominal (1, 2, 4), secrecy (1, 2, 1): largest reduction 3 at t = 2.
    assert metrics.psi(nominal, secrecy) == pytest.approx(3.0)
    assert metrics.psi(secrecy, nominal) == pytest.approx(0.0)


def test_chi_is_norm_of_mean_difference():
    nominal = fake(np.ones((2, 3)), 0.0)
    xy = np.zeros((2, 3, 2))
    xy[0, 2] = [3.0, 4.0]
    xy[1, 2] = [3.0, -4.0]  # mean (3, 0): chi = 3, not the mean of the norms (5)
    assert metrics.chi(nominal, fake(np.ones((2, 3)), xy)) == pytest.approx(3.0)


def test_rmse_and_effort():
    est = np.zeros((2, 2, 4))
    est[0, 1, :2] = [3.0, 4.0]
    r = fake(np.ones((2, 2)), 0.0, deltas=np.array([[[1.0, 2.0]], [[0.0, 1.0]]]), estimates=est)
    np.testing.assert_allclose(metrics.adversary_rmse(r), [0.0, np.sqrt(12.5)])
    assert metrics.control_effort(r) == pytest.approx((5.0 + 1.0) / 2)
    s = metrics.summary(r, r)
    assert s["psi"] == 0.0 and s["chi"] == 0.0 and s["effort"] == pytest.approx(3.0)


def test_psi_is_computed_on_the_means_and_keeps_its_sign():
    # det J differences (nominal - secrecy) per run: run 0 (0, 2, 0), run 1 (0, 0, 2). Their mean
    # over runs is (0, 1, 1): psi = 1 (the max of the mean difference; the mean of the per-run
    # maxima would be 2).
    nominal = fake([[1.0, 4.0, 2.0], [1.0, 2.0, 5.0]], 0.0)
    secrecy = fake([[1.0, 2.0, 2.0], [1.0, 2.0, 3.0]], 0.0)
    assert metrics.psi(nominal, secrecy) == pytest.approx(1.0)
    # A policy that raises det J at every step has a negative psi (max of (-1, -2, -0.5)), the
    # letter's definition without any clipping; swapping the arguments flips every difference.
    worse = fake([[2.0, 5.0, 4.0], [2.0, 5.0, 4.0]], 0.0)
    better = fake([[1.0, 3.0, 3.5], [1.0, 3.0, 3.5]], 0.0)
    assert metrics.psi(better, worse) == pytest.approx(-0.5)
    assert metrics.psi(worse, better) == pytest.approx(2.0)


def test_chi_is_the_euclidean_norm():
    # Mean gaps (secrecy - nominal): t = 1: (1, 2), t = 2: (-2, -0.5). Euclidean norms sqrt(5)
    # and sqrt(4.25): chi = sqrt(5) = 2.236 (the 1-norm would give 3, the max-norm 2).
    nominal_xy = np.zeros((2, 3, 2))
    nominal_xy[:, :, 0] = [0.0, 1.0, 2.0]  # the nominal moves along x
    secrecy_xy = nominal_xy.copy()
    secrecy_xy[0, 1] += [2.0, 4.0]  # run 0 carries the whole gap at t = 1 ...
    secrecy_xy[0, 2] += [-3.0, -1.0]
    secrecy_xy[1, 2] += [-1.0, 0.0]  # ... runs share the one at t = 2
    nominal = fake(np.ones((2, 3)), nominal_xy)
    secrecy = fake(np.ones((2, 3)), secrecy_xy)
    assert metrics.chi(nominal, secrecy) == pytest.approx(np.sqrt(5.0))
    assert metrics.chi(secrecy, nominal) == pytest.approx(np.sqrt(5.0))
    np.testing.assert_allclose(
        metrics.mean_trajectory(secrecy), [[0.0, 0.0], [2.0, 2.0], [0.0, -0.5]]
    )


def test_rmse_counts_position_only_and_averages_squares():
    # Two runs: position errors (3, 4) and (0, 0) at t = 1 plus a large velocity error, which the
    # position RMSE must ignore: sqrt((25 + 0) / 2); the mean error norm would be 2.5.
    states = np.zeros((2, 2, 4))
    states[:, 1] = [1.0, 1.0, 0.5, 0.5]
    est = states.copy()
    est[0, 1] += [3.0, 4.0, 10.0, -10.0]
    est[1, 1, 2:] += [7.0, 7.0]
    r = fake(np.ones((2, 2)), states[..., :2], estimates=est)
    np.testing.assert_allclose(metrics.adversary_rmse(r), [0.0, np.sqrt(12.5)])


def test_sem_and_mean_det_j():
    r = fake([[1.0, 2.0], [3.0, 6.0], [2.0, 4.0]], 0.0)
    np.testing.assert_allclose(metrics.mean_det_j(r), [2.0, 4.0])
    # Sample std (ddof = 1) over sqrt(runs): (1, 2) / sqrt(3).
    np.testing.assert_allclose(metrics.sem_det_j(r), np.array([1.0, 2.0]) / np.sqrt(3.0))
    # One run says nothing of the spread: NaN, never a reassuring 0.
    assert np.all(np.isnan(metrics.sem_det_j(fake([[1.0, 2.0]], 0.0))))


def test_summary_values():
    det = np.array([[1.0, 2.0, 3.0], [3.0, 2.0, 1.0]])
    est = np.zeros((2, 3, 4))
    est[0, 1, :2] = [3.0, 4.0]  # RMSE (0, sqrt(12.5), 1)
    est[:, 2, 0] = 1.0
    deltas = np.array([[[1.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [1.0, 1.0]]])
    r = fake(det, 0.0, deltas=deltas, estimates=est)
    s = metrics.summary(r)
    assert s["sum_det_j"] == pytest.approx(6.0)
    assert s["mean_det_j"] == pytest.approx(2.0)
    assert s["effort"] == pytest.approx((1.0 + 2.0) / 2)
    assert s["final_rmse"] == pytest.approx(1.0)
    assert s["mean_rmse"] == pytest.approx((np.sqrt(12.5) + 1.0) / 2)
    assert s["converged_fraction"] == pytest.approx(1.0)
    assert "psi" not in s


def _crb_by_hand(positions, nodes, q, prior_std):
    """Tichavsky et al. (1998) recursion, one step at a time with explicit matrices."""
    a = np.array([[1.0, 0, 1, 0], [0, 1, 0, 1], [0, 0, 1, 0], [0, 0, 0, 1]])
    info = np.diag(1.0 / np.asarray(prior_std) ** 2)
    out = [np.linalg.inv(info)]
    for t in range(1, positions.shape[1]):
        j = np.zeros((2, 2))
        for p in positions[:, t]:  # E J over the runs' positions
            for node in nodes:
                u = (node - p) / np.linalg.norm(node - p)
                j += np.outer(u, u) / positions.shape[0]
        d11 = a.T @ np.linalg.inv(q) @ a + info
        d12 = -a.T @ np.linalg.inv(q)
        info = np.linalg.inv(q) + np.pad(j, (0, 2)) - d12.T @ np.linalg.inv(d11) @ d12
        out.append(np.linalg.inv(info))
    return np.stack(out)


def test_posterior_crb_against_the_information_recursion(letter_plant, rng):
    states = np.zeros((3, 5, 4))
    states[..., :2] = rng.uniform(-2, 12, (3, 5, 2))
    prior_std = np.array([1.0, 0.5, 0.1, 0.2])
    got = metrics.posterior_crb(states, letter_plant.network, letter_plant.dynamics, prior_std)
    ref = _crb_by_hand(states[..., :2], letter_plant.network.nodes, 1e-4 * np.eye(4), prior_std)
    np.testing.assert_allclose(got, ref, rtol=1e-7, atol=1e-12)
