"""A Rauch-Tung-Striebel smoother on the Gaussian approximation of the adversary's filter.

The smoothing adversary (issue 10): after the mission it smooths its whole track. Its forward
filter (bootstrap or Rao-Blackwellised) gives, after the measurement of each step, a posterior
mean ``m_t`` and covariance ``P_t`` (:meth:`~locsec.adversary.ParticleFilter.estimate` and
:meth:`~locsec.adversary.ParticleFilter.covariance`); the smoother treats each posterior as
Gaussian and runs the RTS backward pass of the linear motion model, eq. (2),
``x_{t+1} = F x_t + B u_t + w_t``, ``w_t ~ N(0, Q)``:

.. math::

    P_{t+1|t} = F P_t F^T + Q, \\quad G_t = P_t F^T P_{t+1|t}^{+},

    m^s_t = m_t + G_t (m^s_{t+1} - F m_t - B u_t), \\quad
    P^s_t = P_t + G_t (P^s_{t+1} - P_{t+1|t}) G_t^T.

With an exact Kalman filter's moments this is the exact smoother of a linear-Gaussian model;
on a particle filter's moments it is the Gaussian (moment-matched) approximation of the
forward-filter backward-smoother.

It is computed in square-root form: with ``P_t = L L^T`` and the SVD
``[F L, L_Q] = U S W^T``, ``P_{t+1|t} = U S^2 U^T`` and ``G_t = L W_1 S^{-1} U^T`` (``W_1`` the
rows of ``W`` that multiply ``F L``), and ``G_t P_{t+1|t} G_t^T = L W_1 W_1^T L^T``. Only
``S^{-1}`` is needed, not ``S^{-2}``, so a near-singular ``P_{t+1|t}`` costs half the digits the
explicit inverse would. ``S^{-1}`` is a pseudo-inverse (singular values below ``1e-6`` of the
largest count as zero), so a singular prediction (``Q`` singular and a filter collapsed in some
direction, e.g. ``Q = 0`` and a zero prior std) gives no NaN: the pseudo-inverse is the exact
conditioning there, because ``F P_t`` lies in the range of ``P_{t+1|t}``.

Accuracy against batch conditioning of the whole path (an exact Kalman filter's moments in):
about 1e-14 typically and at most about ``1e-13 / sqrt(c)``, ``c`` the smallest non-zero
eigenvalue of ``P_{t+1|t}`` over its largest, so below 1e-9 while ``c >= 1e-6``; rank-deficient
``Q`` in general position can make ``c`` far smaller, and then covariances given to double
precision do not determine the answer better.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.core.linalg import psd_sqrt
from locsec.errors import ValidationError, require_finite
from locsec.models.dynamics import DoubleIntegrator, MotionModel

__all__ = ["Smoothed", "motion_noise", "rts_smooth"]

FloatArray = NDArray[np.float64]

#: Eigenvalues of a covariance below this fraction of its largest are rounding: set to zero.
_EIG_RTOL = 64 * np.finfo(float).eps
#: Singular values of ``[F L, L_Q]`` (square roots of the eigenvalues of ``P_{t+1|t}``) below
#: this fraction of the largest count as zero (eigenvalues below 1e-12 of the largest): a
#: covariance given to double precision does not resolve them.
_SVD_RTOL = 1e-6


class Smoothed(NamedTuple):
    """Smoothed moments of every run and step.

    Attributes
    ----------
    means : ndarray, shape (R, T+1, 4)
        ``E[x_t | r_{1:T}]`` under the Gaussian approximation.
    covariances : ndarray, shape (R, T+1, 4, 4)
    """

    means: FloatArray
    covariances: FloatArray


def motion_noise(
    dynamics: MotionModel, input_knowledge: str = "applied", unknown_input_std: float = 0.5
) -> FloatArray:
    """The disturbance covariance of the adversary's motion model, shape ``(4, 4)``.

    ``dynamics.q`` (eq. (2)), with ``unknown_input_std^2`` added to the velocity variances when
    the adversary does not know (all of) the input (``input_knowledge="none"``: a
    constant-velocity model; ``"nominal"``: the secrecy change is unknown), as in
    :class:`~locsec.adversary.ParticleFilter`.
    """
    q = np.array(dynamics.q, dtype=float)
    if input_knowledge in ("none", "nominal"):
        q[2:, 2:] += float(unknown_input_std) ** 2 * np.eye(2)
    return q


def _psd_factor(cov: FloatArray) -> FloatArray:
    """``L`` with ``L L^T = cov`` for symmetric PSD ``cov`` ``(..., d, d)``, by the
    eigendecomposition. Eigenvalues at rounding level (below ``_EIG_RTOL`` of the largest, or
    negative) become exact zeros: their square roots would be spurious ``sqrt(eps)`` columns."""
    eigval, eigvec = np.linalg.eigh(cov)
    top = np.maximum(eigval[..., -1:], 0.0)
    eigval = np.where(eigval > _EIG_RTOL * top, eigval, 0.0)
    return eigvec * np.sqrt(eigval)[..., None, :]


def rts_smooth(
    means: ArrayLike,
    covariances: ArrayLike,
    inputs: ArrayLike,
    dynamics: DoubleIntegrator,
    q: ArrayLike | None = None,
) -> Smoothed:
    """Rauch-Tung-Striebel smoothing of filtered moments, batched over runs (see module doc).

    Parameters
    ----------
    means : array_like, shape (R, T+1, 4)
        Filtered means ``m_t`` (``t = 0``: the prior mean; then after each measurement).
    covariances : array_like, shape (R, T+1, 4, 4)
        Filtered covariances ``P_t``, symmetric positive semidefinite.
    inputs : array_like, shape (R, T, 2)
        The inputs ``u_t`` the filter's motion model used (``filter_input``; zeros for
        ``input_knowledge="none"``).
    dynamics : DoubleIntegrator
        ``F = dynamics.a`` and ``B = dynamics.b`` of eq. (2).
    q : array_like, shape (4, 4), optional
        The motion model's disturbance covariance (default ``dynamics.q``; for an adversary
        that does not know the input, :func:`motion_noise` with ``input_knowledge="none"``).

    Returns
    -------
    Smoothed
        ``(means, covariances)`` of shapes ``(R, T+1, 4)`` and ``(R, T+1, 4, 4)``; the last
        step equals the filtered one.
    """
    m = np.asarray(means, dtype=float)
    p = np.asarray(covariances, dtype=float)
    u = np.asarray(inputs, dtype=float)
    if m.ndim != 3 or m.shape[-1] != 4:
        raise ValidationError("means", m.shape, "must have shape (R, T+1, 4)")
    runs, n_times = m.shape[:2]
    if p.shape != (runs, n_times, 4, 4):
        raise ValidationError("covariances", p.shape, f"must have shape {(runs, n_times, 4, 4)}")
    if u.shape != (runs, n_times - 1, 2):
        raise ValidationError("inputs", u.shape, f"must have shape {(runs, n_times - 1, 2)}")
    require_finite("means", m)
    require_finite("covariances", p)
    require_finite("inputs", u)
    if not np.allclose(p, np.swapaxes(p, -1, -2), rtol=1e-9, atol=1e-12):
        raise ValidationError("covariances", "asymmetric", "must be symmetric")
    eig = np.linalg.eigvalsh(p)
    negative = eig[..., 0] < -1e-9 * np.maximum(1.0, eig[..., -1])
    if np.any(negative):
        run, t = (int(i[0]) for i in np.nonzero(negative))
        raise ValidationError(
            f"covariances[{run}][{t}]", float(eig[run, t, 0]), "must be positive semidefinite"
        )
    q = dynamics.q if q is None else np.asarray(q, dtype=float)
    if q.shape != (4, 4):
        raise ValidationError("q", q, "must be a 4x4 matrix")
    psd_sqrt(q, "q")  # symmetric PSD, or a ValidationError
    f, b = dynamics.a, dynamics.b
    q_factor = np.broadcast_to(_psd_factor(q), (runs, 4, 4))
    ms = m.copy()
    ps = p.copy()
    for t in range(n_times - 2, -1, -1):  # a loop over time, batched over runs
        # The square-root form of the module doc: G = L W_1 S^-1 U^T.
        factor = _psd_factor(p[:, t])
        stacked = np.concatenate([f @ factor, q_factor], axis=2)  # (R, 4, 8)
        u_mat, sing, w_t = np.linalg.svd(stacked, full_matrices=False)
        keep = sing > _SVD_RTOL * sing[:, :1]
        inv_sing = np.where(keep, 1.0 / np.where(keep, sing, 1.0), 0.0)
        lw = factor @ np.swapaxes(w_t[:, :, :4], 1, 2) * keep[:, None, :]  # L W_1, (R, 4, 4)
        gain = (lw * inv_sing[:, None, :]) @ np.swapaxes(u_mat, 1, 2)
        pred_mean = m[:, t] @ f.T + u[:, t] @ b.T
        ms[:, t] = m[:, t] + np.einsum("rij,rj->ri", gain, ms[:, t + 1] - pred_mean)
        # P^s_t = P_t - G P_{t+1|t} G^T + G P^s_{t+1} G^T, with G P_{t+1|t} G^T = L W_1 W_1^T L^T.
        smoothed = (
            p[:, t] - lw @ np.swapaxes(lw, 1, 2) + gain @ ps[:, t + 1] @ np.swapaxes(gain, 1, 2)
        )
        ps[:, t] = 0.5 * (smoothed + np.swapaxes(smoothed, 1, 2))
    return Smoothed(ms, ps)
