"""psi, chi and the other statistics on hand-made rollouts."""

from __future__ import annotations

import numpy as np
import pytest

from locsec import metrics
from locsec.simulate import Rollout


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
