"""Resampling schemes: valid ancestors, unbiased offspring counts."""

from __future__ import annotations

import numpy as np
import pytest

from locsec.resampling import RESAMPLERS


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_indices_valid_and_unbiased(name, rng):
    runs, n = 400, 50
    w = rng.dirichlet(np.full(n, 0.3), size=runs)
    w[0] = 0.0
    w[0, 7] = 1.0  # one row with all weight on one particle
    idx = RESAMPLERS[name](w, rng)
    assert idx.shape == (runs, n)
    assert idx.min() >= 0 and idx.max() < n
    assert np.all(idx[0] == 7)
    counts = np.stack([np.bincount(row, minlength=n) for row in idx])
    assert np.all(counts.sum(axis=1) == n)
    # Zero-weight particles are never chosen.
    assert np.all(counts[w == 0] == 0)
    # Unbiased: E[count_i] = N w_i; averaged over many rows of independent weights.
    resid = (counts - n * w)[1:]
    assert abs(resid.mean()) < 1e-9
    assert np.abs(resid.mean(axis=0)).max() < 0.6


def test_systematic_counts_within_floor_and_ceil(rng):
    w = rng.dirichlet(np.ones(30), size=100)
    idx = RESAMPLERS["systematic"](w, rng)
    counts = np.stack([np.bincount(row, minlength=30) for row in idx])
    assert np.all(counts >= np.floor(30 * w) - 1e-9)
    assert np.all(counts <= np.ceil(30 * w) + 1e-9)


def test_residual_keeps_deterministic_copies(rng):
    w = rng.dirichlet(np.ones(20), size=100)
    idx = RESAMPLERS["residual"](w, rng)
    counts = np.stack([np.bincount(row, minlength=20) for row in idx])
    assert np.all(counts >= np.floor(20 * w))


def test_residual_exact_multiples():
    w = np.tile(np.array([0.5, 0.25, 0.25, 0.0]), (3, 1))
    idx = RESAMPLERS["residual"](w, np.random.default_rng(0))
    for row in idx:
        assert np.bincount(row, minlength=4).tolist() == [2, 1, 1, 0]
