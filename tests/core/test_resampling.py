"""Resampling schemes: valid ancestors, unbiased offspring counts for fixed uneven weights."""

from __future__ import annotations

import numpy as np
import pytest

from locsec.core.resampling import RESAMPLERS, SCHEMES

#: Fixed, uneven weights: N w_i is far from an integer for most i (so that biased rounding shows),
#: one weight is zero, one is an exact multiple of 1/N (N w_i = 2).
FIXED = np.array([0.3, 0.02, 0.17, 0.0, 0.083, 0.25, 0.12, 0.057])
FIXED_N = FIXED.size


def _counts(idx, n):
    """Offspring counts ``(R, n)`` of ancestor indices ``(R, n)``, batched (no per-row loop)."""
    rows = np.repeat(np.arange(idx.shape[0]), idx.shape[1])
    return np.bincount(rows * n + idx.ravel(), minlength=idx.shape[0] * n).reshape(-1, n)


def _draw(name, entry, weights, rng):
    if entry == "registry":
        return RESAMPLERS[name](weights, rng)
    scheme = SCHEMES[name]  # what the particle filter calls
    uniforms = rng.random((weights.shape[0], scheme.uniforms_per_run(weights.shape[1])))
    return scheme.ancestors(weights, uniforms)


def test_registry_and_filter_schemes_are_the_same_set():
    assert set(RESAMPLERS) == set(SCHEMES) == {"systematic", "multinomial", "residual"}


@pytest.mark.parametrize("entry", ["registry", "scheme"])
@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_offspring_counts_unbiased_for_fixed_uneven_weights(name, entry, rng):
    # E[offspring_i] = N w_i for every i, for the same fixed weights repeated in every row (one
    # batched call). z-test of the mean count over R repeats: its standard error is at most
    # sqrt(N w_i (1 - w_i) / R) (multinomial; the other schemes have less variance). A scheme
    # biased by the weights (w**1.3 renormalised moves these means by 0.05-0.3) or a
    # deterministic rounding (u fixed) is off by tens of standard errors.
    assert FIXED.sum() == pytest.approx(1.0)
    repeats = 20000
    w = np.tile(FIXED, (repeats, 1))
    idx = _draw(name, entry, w, rng)
    assert idx.shape == (repeats, FIXED_N)
    assert idx.min() >= 0 and idx.max() < FIXED_N
    counts = _counts(idx, FIXED_N)
    assert np.all(counts.sum(axis=1) == FIXED_N)
    assert np.all(counts[:, 3] == 0)  # the zero weight
    expected = FIXED_N * FIXED
    bound_se = np.sqrt(FIXED_N * FIXED * (1 - FIXED) / repeats)
    z = np.abs(counts.mean(axis=0) - expected) / np.maximum(bound_se, 1e-12)
    assert np.all(z < 4.5), (z, counts.mean(axis=0), expected)
    # The offspring count of every particle varies as the scheme promises.
    var = counts.var(axis=0)
    if name == "multinomial":
        np.testing.assert_allclose(var, FIXED_N * FIXED * (1 - FIXED), rtol=0.06, atol=1e-12)
    else:
        # Systematic and residual: at least floor(N w_i) copies (residual keeps them exactly).
        assert np.all(counts >= np.floor(expected + 1e-12))
        assert np.all(var <= FIXED_N * FIXED * (1 - FIXED) * 1.06 + 1e-12)
    if name == "systematic":
        # ... and at most ceil(N w_i): the count is floor or ceil, so var = f (1 - f), f = frac.
        frac = expected - np.floor(expected + 1e-12)
        assert np.all(counts <= np.ceil(expected - 1e-12))
        np.testing.assert_allclose(var, frac * (1 - frac), atol=0.01)


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_indices_valid_on_random_weights(name, rng):
    runs, n = 400, 50
    w = rng.dirichlet(np.full(n, 0.3), size=runs)
    w[:, 5] = 0.0
    w /= w.sum(axis=1, keepdims=True)
    w[0] = 0.0
    w[0, 7] = 1.0  # one row with all weight on one particle
    idx = RESAMPLERS[name](w, rng)
    assert idx.shape == (runs, n)
    assert idx.min() >= 0 and idx.max() < n
    assert np.all(idx[0] == 7)
    counts = _counts(idx, n)
    assert np.all(counts.sum(axis=1) == n)
    assert np.all(counts[w == 0] == 0)  # zero-weight particles are never chosen


def test_systematic_counts_within_floor_and_ceil(rng):
    w = rng.dirichlet(np.ones(30), size=100)
    idx = RESAMPLERS["systematic"](w, rng)
    counts = _counts(idx, 30)
    assert np.all(counts >= np.floor(30 * w) - 1e-9)
    assert np.all(counts <= np.ceil(30 * w) + 1e-9)


def test_residual_keeps_deterministic_copies(rng):
    w = rng.dirichlet(np.ones(20), size=100)
    idx = RESAMPLERS["residual"](w, rng)
    counts = _counts(idx, 20)
    assert np.all(counts >= np.floor(20 * w))


def test_residual_exact_multiples():
    w = np.tile(np.array([0.5, 0.25, 0.25, 0.0]), (3, 1))
    idx = RESAMPLERS["residual"](w, np.random.default_rng(0))
    for row in idx:
        assert np.bincount(row, minlength=4).tolist() == [2, 1, 1, 0]
