"""Linear algebra of small symmetric matrices, batched: the one PSD factor and 2x2 roots.

- :func:`psd_sqrt`: a checked factor ``L L^T = cov`` of one symmetric positive semidefinite
  matrix (a covariance from a user: ``Q``, a noise matrix), refusing what is not PSD;
- :func:`psd_root`: the same factor for batches of trusted matrices ``(..., n, n)`` (filter and
  bound covariances), rounding's negative eigenvalues clipped to 0;
- :func:`sqrt_2x2`: the symmetric square root of PSD 2x2 matrices in closed form.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.errors import ValidationError, require_finite

__all__ = ["psd_root", "psd_sqrt", "sqrt_2x2"]

FloatArray = NDArray[np.float64]
#: Position dimension of eq. (2).
N_POS = 2


def psd_sqrt(cov: ArrayLike, name: str = "Q") -> NDArray[np.float64]:
    """A matrix ``L`` with ``L @ L.T == cov`` for a symmetric positive semidefinite ``cov``.

    Uses the eigendecomposition so that singular covariances (e.g. noise on the velocity only)
    are accepted; raises :class:`~locsec.errors.ValidationError` if ``cov`` is not PSD.
    """
    cov = np.asarray(cov, dtype=float)
    require_finite(name, cov)
    if not np.allclose(cov, cov.T, rtol=1e-10, atol=1e-14):
        raise ValidationError(name, cov, "must be symmetric")
    if np.any(np.diag(cov) < 0):
        i = int(np.argmax(np.diag(cov) < 0))
        raise ValidationError(name, cov, f"has a negative variance at [{i}][{i}]")
    eigval, eigvec = np.linalg.eigh(cov)
    scale = max(1.0, float(np.abs(eigval).max()))
    if eigval.min() < -1e-12 * scale:
        raise ValidationError(
            name, cov, f"must be positive semidefinite (smallest eigenvalue {eigval.min():.3g})"
        )
    return eigvec * np.sqrt(np.clip(eigval, 0.0, None))


def sqrt_2x2(m: FloatArray) -> FloatArray:
    """Symmetric square roots of symmetric PSD 2x2 matrices ``(..., 2, 2)``, in closed form.

    ``sqrt(M) = (M + s I) / t`` with ``s = sqrt(det M)``, ``t = sqrt(tr M + 2 s)`` (zero where
    ``M = 0``); exact for rank-one ``M`` (one node) too.
    """
    det = np.clip(m[..., 0, 0] * m[..., 1, 1] - m[..., 0, 1] * m[..., 1, 0], 0.0, None)
    s = np.sqrt(det)
    t = np.sqrt(np.clip(m[..., 0, 0] + m[..., 1, 1] + 2.0 * s, 0.0, None))
    out = m + s[..., None, None] * np.eye(N_POS)
    inv_t = np.divide(1.0, t, out=np.zeros_like(t), where=t > 0.0)
    return out * inv_t[..., None, None]


def psd_root(p: FloatArray) -> FloatArray:
    """``S`` with ``S S^T = p`` for symmetric PSD ``p`` ``(..., n, n)`` (eigenvalues that
    rounding made negative are clipped to 0)."""
    w, v = np.linalg.eigh(p)
    return v * np.sqrt(np.clip(w, 0.0, None))[..., None, :]
