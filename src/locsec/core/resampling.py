"""Batched resampling schemes for the particle filter, in a small registry.

Each scheme takes normalised weights of shape ``(R, N)`` (one row per Monte Carlo run) and a
``numpy.random.Generator``, and returns ancestor indices of shape ``(R, N)``. All rows are handled
at once (one ``searchsorted`` over the row-offset cumulative weights, or an O(N) count for the
systematic scheme): no per-run Python loop. :data:`SCHEMES` splits each scheme into the uniforms
it draws and the deterministic map from uniforms to ancestors, so that the filter can draw for
every run and do the work only for the runs that resample.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from locsec.core.streams import RandomSource

__all__ = [
    "RESAMPLERS",
    "SCHEMES",
    "multinomial",
    "residual",
    "systematic",
    "systematic_points",
]

IntArray = NDArray[np.intp]


def _inverse_cdf(weights: NDArray[np.float64], uniforms: NDArray[np.float64]) -> IntArray:
    """Indices ``i`` with ``cum[i-1] <= u < cum[i]`` row by row, for ``u`` in ``[0, 1)``."""
    runs, n = weights.shape
    cum = np.cumsum(weights, axis=1)
    cum /= cum[:, -1:]  # the last entry is exactly 1, whatever the rounding
    offsets = np.arange(runs, dtype=float)[:, None]
    cum += offsets
    flat = np.searchsorted(cum.ravel(), (uniforms + offsets).ravel(), side="right")
    idx = flat.reshape(uniforms.shape)
    idx -= (np.arange(runs) * n)[:, None]
    return np.minimum(idx, n - 1, out=idx)


def systematic(weights: NDArray[np.float64], rng: RandomSource) -> IntArray:
    """Systematic resampling: one uniform ``u`` per run, points ``(u + k) / N``, ``k < N``."""
    return _systematic_from(weights, rng.random((weights.shape[0], 1)))


def _systematic_from(weights: NDArray[np.float64], uniforms: NDArray[np.float64]) -> IntArray:
    """Particle ``i`` gets ``ceil(N c_i - u) - ceil(N c_{i-1} - u)`` copies (``c`` the cumulative
    weights), the number of points in ``[c_{i-1}, c_i)``: computed in O(N) with ``repeat``
    instead of a search, with the same result as the inverse-CDF form.
    """
    runs, n = weights.shape
    cum = np.cumsum(weights, axis=1)
    cum *= n / cum[:, -1:]
    cum -= uniforms
    np.ceil(cum, out=cum)
    cum[:, -1] = n  # the last boundary is exactly N points, whatever the rounding
    np.maximum(cum, 0.0, out=cum)
    copies = np.diff(cum, axis=1, prepend=0.0).astype(np.intp)
    flat = np.repeat(np.arange(runs * n), copies.ravel())
    return flat.reshape(runs, n) - (np.arange(runs) * n)[:, None]


def systematic_points(weights: NDArray[np.float64], m: int, rng: RandomSource) -> IntArray:
    """``m`` systematic draws per run (points ``(u + k) / m``), indices of shape ``(R, m)``."""
    uniforms = (rng.random((weights.shape[0], 1)) + np.arange(m)) / m
    return _inverse_cdf(weights, uniforms)


def multinomial(weights: NDArray[np.float64], rng: RandomSource) -> IntArray:
    """Multinomial resampling: ``N`` IID draws from the weighted particles."""
    return _inverse_cdf(weights, rng.random(weights.shape))


def residual(weights: NDArray[np.float64], rng: RandomSource) -> IntArray:
    """Residual resampling: ``floor(N w_i)`` copies of each particle, the rest multinomial."""
    return _residual_from(weights, rng.random(weights.shape))


def _residual_from(weights: NDArray[np.float64], uniforms: NDArray[np.float64]) -> IntArray:
    runs, n = weights.shape
    copies = np.floor(n * weights).astype(np.intp)
    kept = copies.sum(axis=1)
    rest = n * weights - copies
    rest_total = rest.sum(axis=1, keepdims=True)
    # A row whose weights are all exact multiples of 1/N has nothing left to draw.
    rest = np.where(rest_total > 0, rest / np.where(rest_total > 0, rest_total, 1.0), 1.0 / n)
    drawn = _inverse_cdf(rest, uniforms)
    cols = np.arange(n)
    out = np.empty((runs, n), dtype=np.intp)
    deterministic = np.repeat(np.tile(cols, runs), copies.ravel())
    out[cols < kept[:, None]] = deterministic
    out[cols >= kept[:, None]] = drawn[cols < (n - kept)[:, None]]
    return out


RESAMPLERS: dict[str, Callable[[NDArray[np.float64], np.random.Generator], IntArray]] = {
    "systematic": systematic,
    "multinomial": multinomial,
    "residual": residual,
}


class Scheme(NamedTuple):
    """A resampling scheme as (uniforms per run, map from weights and uniforms to ancestors)."""

    uniforms_per_run: Callable[[int], int]
    ancestors: Callable[[NDArray[np.float64], NDArray[np.float64]], IntArray]


SCHEMES: dict[str, Scheme] = {
    "systematic": Scheme(lambda n: 1, _systematic_from),
    "multinomial": Scheme(lambda n: n, _inverse_cdf),
    "residual": Scheme(lambda n: n, _residual_from),
}
