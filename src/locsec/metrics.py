"""Statistics of rollouts: mean det J, mean trajectories, psi and chi (Fig. 3), errors, effort."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.dynamics import DoubleIntegrator
from locsec.network import Network
from locsec.simulate import Rollout

__all__ = [
    "adversary_rmse",
    "chi",
    "control_effort",
    "mean_det_j",
    "mean_trajectory",
    "posterior_crb",
    "psi",
    "sem_det_j",
    "summary",
]

FloatArray = NDArray[np.float64]


def mean_det_j(result: Rollout) -> FloatArray:
    """``E det J(p_t)`` over runs, shape ``(T+1,)`` (Fig. 2(b))."""
    return result.det_j.mean(axis=0)


def sem_det_j(result: Rollout) -> FloatArray:
    """Monte Carlo standard error of :func:`mean_det_j`, shape ``(T+1,)``."""
    n = result.runs
    if n < 2:
        return np.zeros(result.det_j.shape[1])
    return result.det_j.std(axis=0, ddof=1) / np.sqrt(n)


def mean_trajectory(result: Rollout) -> FloatArray:
    """``E p_t`` over runs, shape ``(T+1, 2)`` (Fig. 2(a))."""
    return result.states[..., :2].mean(axis=0)


def psi(nominal: Rollout, secrecy: Rollout) -> float:
    """Largest reduction of the expected FIM determinant (Fig. 3, left axis).

    ``psi = max_t (E det J(p^n_t) - E det J(p^o_t))``: positive when the secrecy policy lowers the
    adversary's information at some step. (The letter prints the difference the other way round;
    it calls psi a reduction, which is this sign.)
    """
    return float(np.max(mean_det_j(nominal) - mean_det_j(secrecy)))


def chi(nominal: Rollout, secrecy: Rollout) -> float:
    """Largest distance between the mean trajectories (Fig. 3, right axis).

    ``chi = max_t || E p^o_t - E p^n_t ||``.
    """
    gap = mean_trajectory(secrecy) - mean_trajectory(nominal)
    return float(np.max(np.linalg.norm(gap, axis=-1)))


def adversary_rmse(result: Rollout) -> FloatArray:
    """Position RMSE of the adversary's MMSE estimate per step, shape ``(T+1,)``."""
    err = result.estimates[..., :2] - result.states[..., :2]
    return np.sqrt(np.mean(np.sum(err * err, axis=-1), axis=0))


def control_effort(result: Rollout) -> float:
    """Mean over runs of ``sum_t ||delta_t||^2``."""
    return float(np.mean(np.sum(result.deltas**2, axis=(1, 2))))


def summary(result: Rollout, nominal: Rollout | None = None) -> dict[str, float]:
    """Scalar summary of a rollout (and, given the nominal rollout, psi and chi)."""
    det = mean_det_j(result)
    out = {
        "sum_det_j": float(det.sum()),
        "mean_det_j": float(det.mean()),
        "effort": control_effort(result),
        "final_rmse": float(adversary_rmse(result)[-1]),
        "mean_rmse": float(adversary_rmse(result)[1:].mean()),
        "converged_fraction": float(result.converged.mean()),
    }
    if nominal is not None:
        out["psi"] = psi(nominal, result)
        out["chi"] = chi(nominal, result)
    return out


def posterior_crb(
    states: FloatArray,
    network: Network,
    dynamics: DoubleIntegrator,
    prior_std: ArrayLike,
) -> FloatArray:
    """Posterior Cramér-Rao bound of the adversary's state estimate along true trajectories.

    For the linear-Gaussian dynamics of eq. (2) and range measurements (1), the Bayesian
    information recursion (Tichavský et al., 1998) is

    .. math:: \\mathbf{I}_{t+1} = (Q + A \\mathbf{I}_t^{-1} A^T)^{-1}
              + \\mathrm{diag}(\\mathbb{E}\\,J(p_{t+1}), 0),

    with ``J`` the position FIM of Section II-A averaged over the runs' true positions. Returns
    the bound ``I_t^{-1}`` of shape ``(T+1, 4, 4)``; ``sqrt(trace of its position block)`` bounds
    the adversary's position RMSE.

    Parameters
    ----------
    states : ndarray, shape (R, T+1, 4)
        True states of the runs (e.g. ``Rollout.states``).
    network, dynamics
        The measurement and motion models the adversary uses.
    prior_std : array_like, shape (4,)
        Standard deviations of the adversary's Gaussian prior (positive).
    """
    states = np.asarray(states, dtype=float)
    a = dynamics.a
    meas = network.fim(states[..., :2]).mean(axis=0)  # (T+1, 2, 2)
    cov = np.diag(np.asarray(prior_std, dtype=float) ** 2)
    out = np.empty((states.shape[1], 4, 4))
    out[0] = cov
    for t in range(1, states.shape[1]):
        pred = a @ cov @ a.T + dynamics.q
        info = np.linalg.inv(pred)
        info[:2, :2] += meas[t]
        cov = np.linalg.inv(info)
        out[t] = cov
    return out
