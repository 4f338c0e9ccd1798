"""Agent dynamics, eq. (2)."""

from __future__ import annotations

import numpy as np
import pytest

from locsec.core.linalg import psd_sqrt
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator


def test_step_equals_matrix_form(rng):
    dyn = DoubleIntegrator(dt=0.7, q=np.diag([1.0, 2.0, 3.0, 4.0]) * 1e-2)
    x = rng.normal(size=(6, 4))
    u = rng.normal(size=(6, 2))
    z = rng.normal(size=(6, 4))
    expected = x @ dyn.a.T + u @ dyn.b.T + z @ dyn.noise_factor.T
    np.testing.assert_allclose(dyn.step(x, u, z), expected, atol=1e-14)
    assert dyn.a.tolist() == [[1, 0, 0.7, 0], [0, 1, 0, 0.7], [0, 0, 1, 0], [0, 0, 0, 1]]


def test_noise_has_covariance_q(rng):
    q = np.array([[2.0, 0.5, 0, 0], [0.5, 1.0, 0, 0], [0, 0, 1e-4, 0], [0, 0, 0, 0.0]])
    dyn = DoubleIntegrator(1.0, q)
    z = rng.standard_normal((200000, 4))
    w = dyn.step(np.zeros((1, 4)), np.zeros((1, 2)), z)
    np.testing.assert_allclose(np.cov(w.T), q, atol=0.02)


def test_predict_position_is_two_noise_free_steps(rng):
    dyn = DoubleIntegrator(dt=0.5)
    x = rng.normal(size=(5, 4))
    u = rng.normal(size=(5, 2))
    two = dyn.step(dyn.step(x, u), np.zeros_like(u))
    np.testing.assert_allclose(dyn.predict_position(x, u), two[:, :2], atol=1e-14)
    # dt = 1: the letter's p + 2 v + pi (Section III).
    one = DoubleIntegrator(1.0)
    np.testing.assert_allclose(one.predict_position(x, u), x[:, :2] + 2 * x[:, 2:] + u)


def test_q_forms():
    assert np.allclose(DoubleIntegrator(1.0, 2.0).q, 2 * np.eye(4))
    assert np.allclose(DoubleIntegrator(1.0, [1, 2, 3, 4]).q, np.diag([1, 2, 3, 4]))


@pytest.mark.parametrize(
    ("dt", "q", "field"),
    [
        (0.0, 1e-4, "dt"),
        (-1.0, 1e-4, "dt"),
        (np.nan, 1e-4, "dt"),
        (1.0, -1e-4, "q"),
        (1.0, [1.0, 1.0, -1.0, 1.0], "q"),
        (1.0, np.ones((3, 3)), "q"),
        (1.0, np.array([[1.0, 2.0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), "q"),
        (1.0, np.full((4, 4), np.nan), "q[0][0]"),
    ],
)
def test_bad_dynamics(dt, q, field):
    with pytest.raises(ValidationError) as err:
        DoubleIntegrator(dt, q)
    assert err.value.field == field


def test_psd_sqrt_accepts_singular():
    cov = np.diag([0.0, 0.0, 1.0, 4.0])
    root = psd_sqrt(cov)
    np.testing.assert_allclose(root @ root.T, cov, atol=1e-14)
