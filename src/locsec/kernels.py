"""Optional compiled kernel for the particle filter (``pip install 'locsec[fast]'``: numba).

:func:`predict_and_weigh` fuses the motion model of eq. (2) and the range log-likelihood of
eq. (1) into one pass over the particles, instead of some thirty NumPy passes; the process noise
still comes from the caller's NumPy generator, so the random numbers are the same as with the
NumPy kernel. Results agree with the NumPy kernel to rounding (tested), not bit for bit, so the
kernel is a setting (``ParticleFilter(kernel="numba")``), never chosen silently.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from locsec.errors import LocsecError

__all__ = ["available", "predict_and_weigh"]

try:  # numba is an optional extra
    import numba
except ImportError:  # pragma: no cover - exercised where numba is missing
    numba = None

_compiled = None


def available() -> bool:
    """Whether numba is installed."""
    return numba is not None


def _build():
    @numba.njit(cache=True, nogil=True)
    def kernel(x, noise, factor, dt, u, qx, qy, ranges, inv_sigma, const, loglik):
        runs, n, _ = x.shape
        s = qx.shape[0]
        for i in range(runs):
            ux = u[i, 0]
            uy = u[i, 1]
            for k in range(n):
                z0 = noise[i, k, 0]
                z1 = noise[i, k, 1]
                z2 = noise[i, k, 2]
                z3 = noise[i, k, 3]
                w0 = factor[0, 0] * z0 + factor[0, 1] * z1 + factor[0, 2] * z2 + factor[0, 3] * z3
                w1 = factor[1, 0] * z0 + factor[1, 1] * z1 + factor[1, 2] * z2 + factor[1, 3] * z3
                w2 = factor[2, 0] * z0 + factor[2, 1] * z1 + factor[2, 2] * z2 + factor[2, 3] * z3
                w3 = factor[3, 0] * z0 + factor[3, 1] * z1 + factor[3, 2] * z2 + factor[3, 3] * z3
                px = x[i, k, 0] + dt * x[i, k, 2] + w0
                py = x[i, k, 1] + dt * x[i, k, 3] + w1
                noise[i, k, 0] = px
                noise[i, k, 1] = py
                noise[i, k, 2] = x[i, k, 2] + ux + w2
                noise[i, k, 3] = x[i, k, 3] + uy + w3
                acc = 0.0
                for j in range(s):
                    dx = px - qx[j]
                    dy = py - qy[j]
                    e = (ranges[i, j] - np.sqrt(dx * dx + dy * dy)) * inv_sigma[j]
                    acc += e * e
                loglik[i, k] = const - 0.5 * acc

    return kernel


def predict_and_weigh(
    particles: NDArray[np.float64],
    noise: NDArray[np.float64],
    noise_factor: NDArray[np.float64],
    dt: float,
    u: NDArray[np.float64],
    nodes: NDArray[np.float64],
    sigma: NDArray[np.float64],
    ranges: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Predicted particles (written into ``noise``) and their range log-likelihoods ``(R, N)``.

    Parameters
    ----------
    particles : ndarray, shape (R, N, 4)
    noise : ndarray, shape (R, N, 4)
        Standard-normal draws; overwritten with the predicted particles.
    noise_factor : ndarray, shape (4, 4)
        ``L`` with ``L L^T = Q``.
    dt : float
    u : ndarray, shape (R, 2)
        The input the motion model uses.
    nodes, sigma : the network (a range network: ``sigma`` None, a network of sensor models,
        raises :class:`~locsec.errors.ValidationError`).
    ranges : ndarray, shape (R, S)
        This step's measurements.
    """
    global _compiled
    if sigma is None:  # a network of sensor models (locsec.sensing): no range sigma
        from locsec.errors import ValidationError

        raise ValidationError(
            "adversary.kernel",
            "numba",
            "the numba kernel covers range-only networks; use kernel = 'numpy' for sensor models",
        )
    if numba is None:
        raise LocsecError("kernel = 'numba' needs numba: pip install 'locsec[fast]'")
    if _compiled is None:
        _compiled = _build()
    const = float(-np.log(sigma).sum() - 0.5 * len(sigma) * np.log(2.0 * np.pi))
    loglik = np.empty(particles.shape[:2])
    _compiled(
        np.ascontiguousarray(particles),
        noise,
        np.ascontiguousarray(noise_factor),
        float(dt),
        np.ascontiguousarray(u, dtype=float),
        np.ascontiguousarray(nodes[:, 0]),
        np.ascontiguousarray(nodes[:, 1]),
        np.ascontiguousarray(ranges, dtype=float),
        1.0 / np.asarray(sigma, dtype=float),
        const,
        loglik,
    )
    return noise, loglik
