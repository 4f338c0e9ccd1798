"""The adversary's information over time: the posterior (Bayesian) information recursion.

The letter's secrecy metric is the instantaneous position FIM ``J(p_t)`` of the range
measurements (1). What the adversary's filter can know at step ``t`` also depends on every earlier
measurement, carried forward by the dynamics (2) ``x_{t+1} = F x_t + B u_t + w_t``,
``w_t ~ N(0, Q)``, and on its prior ``x_0 ~ N(m_0, P_0)``. For additive Gaussian noise the
Bayesian information matrix of the filtering problem obeys (Tichavsky, Muravchik & Nehorai, 1998,
"Posterior Cramer-Rao bounds for discrete-time nonlinear filtering", IEEE Trans. Signal Process.
46(5), pp. 1386-1396: the recursion for additive Gaussian noise, here with a linear transition)

.. math:: J_0 = P_0^{-1}, \\qquad
          J_{t+1} = (Q + F J_t^{-1} F^T)^{-1} + \\mathrm{blockdiag}(J(p_{t+1}), 0),

and ``J_t^{-1}`` bounds the mean-square error matrix of any estimator of ``x_t`` from
``r_1 .. r_t`` (the posterior Cramer-Rao bound, PCRB); ``sqrt(trace([J_t^{-1}]_pp))`` bounds the
position RMSE. The input ``u_t`` is known to the adversary here (the filter's default,
``input_knowledge="applied"``), so it shifts the path but carries no information. No measurement is
taken at ``t = 0`` (as in :func:`locsec.sim.rollout.rollout`: the estimate at ``t = 0`` is the prior
mean).

``J(p)`` is the position FIM of the range likelihood the filter uses: eq. (1) with information
``1 / sigma_j**2`` per node (``network.sigma``), whatever ``network.rii`` (the secrecy metric's
intensities, which a scenario may override) says.

Numerical form
--------------
The recursion runs in covariance form, ``P_t = J_t^{-1}``: predict ``P^- = F P F^T + Q``, then
add the measurement information through a symmetric square root ``L`` of ``J(p)`` (closed form
for 2x2) as a Kalman update with the pseudo-measurement ``L [I 0] x`` of unit noise, in Joseph
form with a 2x2 Cholesky solve:

.. math:: M = I + L P^-_{pp} L, \\quad K = P^-_{:,p} L M^{-1}, \\quad
          P = (I - K H) P^- (I - K H)^T + K K^T, \\quad H = [L\\ 0].

This equals ``((P^-)^{-1} + blockdiag(J(p), 0))^{-1}`` whenever ``P^-`` is invertible, and never
inverts ``Q``, ``P^-`` or ``J(p)``: a singular ``Q`` (``Q = 0``, or noise on the velocity only),
a single node (a rank-one ``J(p)``) or no information at all are exact cases, not limits. The
information matrices themselves are ``P_t^{-1}`` (a Cholesky inverse), which needs a
positive-definite prior covariance.

Gradient along a path
---------------------
:func:`position_pcrb_gradient` gives the gradient of ``phi = sum_t w_t tr([P_t]_pp)`` in the
positions ``p_1 .. p_T`` by the adjoint of the covariance form (reverse mode, one backward
sweep): with ``P_t = (Lambda_t + E M_t E^T)^{-1}``, ``Lambda_t = (P^-_t)^{-1}``, ``E = [I; 0]``
and the adjoint ``G_t = d phi / d P_t`` (``w_t E E^T`` plus what flows back from later steps),

.. math:: \\frac{\\partial \\phi}{\\partial M_t} = -[P_t G_t P_t]_{pp}, \\qquad
          G_{t-1} \\mathrel{+}= F^T A_t G_t A_t^T F, \\quad A_t = I - E M_t E^T P_t,

(``A_t = Lambda_t P_t``, so no matrix is inverted: singular ``Q`` and ``P_0`` stay exact), and
``d phi / d p_{t,e} = tr((d phi / d M_t) dM_t / dp_e)``. It is the one place where the
recursion is differentiated along a path (the mission bound of
:mod:`locsec.studies.bound` uses it).

All functions are batched over runs: positions ``(R, T+1, 2)`` give ``(R, T+1, 4, 4)``; a single
path ``(T+1, 2)`` gives ``(T+1, 4, 4)``. Runs are independent (one Python loop over time, ``T``
steps, vectorised over runs).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

import numpy as np
from numpy.linalg import LinAlgError
from numpy.typing import ArrayLike, NDArray

from locsec.checks import as_array, as_points
from locsec.core.fisher import fim_unchecked
from locsec.core.linalg import psd_root, psd_sqrt, sqrt_2x2
from locsec.errors import MISSING, ValidationError, require_finite

if TYPE_CHECKING:  # the world's objects, read here by their attributes only (core is below)
    from locsec.models.dynamics import DoubleIntegrator
    from locsec.models.network import Network

__all__ = [
    "expected_posterior_bound",
    "information_recursion",
    "mean_position_bound",
    "measurement_information",
    "position_bound",
    "position_pcrb",
    "position_pcrb_gradient",
    "posterior_bound",
    "posterior_information",
    "range_information",
    "range_information_derivative",
    "range_information_second_derivative",
]

FloatArray = NDArray[np.float64]

#: State dimension (``p_x, p_y, v_x, v_y``) and position dimension of eq. (2).
N_STATE = 4
N_POS = 2
#: Distances below this (metres) are floored in the range information and its derivative (the
#: planners keep a clearance from every node; only line-search trial points come closer).
_MIN_DISTANCE = 1e-9


# -- argument checks ---------------------------------------------------------------------------
#: What the recursion reads of a network (a :class:`locsec.models.network.Network`) and of a
#: motion model (a :class:`locsec.models.dynamics.DoubleIntegrator`): the numerical core reads the
#: world's objects by these attributes, it does not import them.
NETWORK_ATTRIBUTES = ("nodes", "sigma", "plain", "measurement_fim", "measurement_fim_derivative")
DYNAMICS_ATTRIBUTES = ("a", "q", "dt")


def _check_network(network: object) -> Network:
    if not all(hasattr(network, name) for name in NETWORK_ATTRIBUTES):
        raise ValidationError("network", type(network).__name__, "must be a locsec Network")
    return network  # type: ignore[return-value]  # checked by its attributes


def _check_dynamics(dynamics: object) -> DoubleIntegrator:
    if not all(hasattr(dynamics, name) for name in DYNAMICS_ATTRIBUTES):
        raise ValidationError(
            "dynamics", type(dynamics).__name__, "must be a locsec DoubleIntegrator"
        )
    return dynamics  # type: ignore[return-value]  # checked by its attributes


def _check_positions(positions: ArrayLike) -> tuple[FloatArray, bool]:
    """Positions as ``(R, T+1, 2)`` and whether the input was a single path ``(T+1, 2)``."""
    arr = as_points("positions", positions)
    if arr.ndim not in (2, 3) or arr.shape[-2] < 1:
        raise ValidationError(
            "positions", positions, f"must have shape (R, T+1, 2) or (T+1, 2), got {arr.shape}"
        )
    single = arr.ndim == 2
    return (arr[None] if single else arr), single


def _prior_covariance(prior_std: ArrayLike | None, prior_cov: ArrayLike | None) -> FloatArray:
    """The positive-definite prior covariance ``P_0`` from exactly one of the two arguments."""
    if (prior_std is None) == (prior_cov is None):
        raise ValidationError(
            "prior_std" if prior_std is None else "prior_cov",
            MISSING if prior_std is None else prior_cov,
            "give exactly one of prior_std and prior_cov",
        )
    if prior_std is not None:
        std = as_array("prior_std", prior_std).reshape(-1)
        if std.shape != (N_STATE,):
            raise ValidationError("prior_std", prior_std, "must have 4 entries (px, py, vx, vy)")
        bad = ~(np.isfinite(std) & (std > 0))
        if bad.any():
            i = int(np.argmax(bad))
            why = "must be a finite number" if not np.isfinite(std[i]) else "must be > 0"
            raise ValidationError(f"prior_std[{i}]", float(std[i]), why)
        return np.diag(std * std)
    return _spd("prior_cov", cast(ArrayLike, prior_cov))  # given: exactly one is (above)


def _spd(name: str, value: ArrayLike) -> FloatArray:
    """A finite, symmetric, positive-definite 4x4 matrix (checked by its Cholesky factor)."""
    cov = as_array(name, value)
    if cov.shape != (N_STATE, N_STATE):
        raise ValidationError(name, value, f"must have shape (4, 4), got {cov.shape}")
    if not np.all(np.isfinite(cov)):
        raise ValidationError(name, value, "must be finite")
    if not np.allclose(cov, cov.T, rtol=1e-10, atol=0.0):
        raise ValidationError(name, value, "must be symmetric")
    try:
        np.linalg.cholesky(cov)
    except LinAlgError:
        raise ValidationError(name, value, "must be positive definite") from None
    return 0.5 * (cov + cov.T)


def _check_transition(transition: ArrayLike) -> FloatArray:
    f = as_array("transition", transition)
    if f.shape != (N_STATE, N_STATE):
        raise ValidationError("transition", transition, f"must have shape (4, 4), got {f.shape}")
    if not np.all(np.isfinite(f)):
        raise ValidationError("transition", transition, "must be finite")
    return f


def _check_noise(noise_cov: ArrayLike) -> FloatArray:
    q = as_array("noise_cov", noise_cov)
    if q.shape != (N_STATE, N_STATE):
        raise ValidationError("noise_cov", noise_cov, f"must have shape (4, 4), got {q.shape}")
    psd_sqrt(q, "noise_cov")  # finite, symmetric, positive semidefinite (may be singular)
    return 0.5 * (q + q.T)


def _check_measurement_info(info: ArrayLike) -> tuple[FloatArray, bool]:
    """Per-step position FIMs ``(R, T, 2, 2)`` (or ``(T, 2, 2)``): finite, symmetric, PSD."""
    arr = as_array("measurement_info", info)
    if arr.ndim not in (3, 4) or arr.shape[-2:] != (N_POS, N_POS):
        raise ValidationError(
            "measurement_info", info, f"must have shape (R, T, 2, 2) or (T, 2, 2), got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValidationError("measurement_info", info, "must be finite")
    a, b, c, d = arr[..., 0, 0], arr[..., 0, 1], arr[..., 1, 0], arr[..., 1, 1]
    scale = np.maximum(np.abs(a) + np.abs(d), np.finfo(float).tiny)
    if np.any(np.abs(b - c) > 1e-10 * scale):
        raise ValidationError("measurement_info", info, "must be symmetric")
    if np.any(a < 0) or np.any(d < 0) or np.any(a * d - b * c < -1e-10 * scale * scale):
        raise ValidationError("measurement_info", info, "must be positive semidefinite")
    single = arr.ndim == 3
    return (arr[None] if single else arr), single


# -- kernels (trusted inputs) ------------------------------------------------------------------
def covariance_recursion(
    meas: FloatArray, f: FloatArray, q: FloatArray, p0: FloatArray
) -> FloatArray:
    """``P_t = J_t^{-1}`` for ``t = 0..T``, shape ``(R, T+1, 4, 4)`` (module docstring).

    ``meas`` ``(R, T, 2, 2)``: the position information of the measurements at ``t = 1..T``.
    ``f`` is eq. (2)'s ``(4, 4)`` transition, or one ``(R, T, 4, 4)`` per run and step (a
    wheeled robot linearised along its path: :func:`locsec.models.vehicles.linearised_pcrb`).
    ``p0`` may be singular (a prior std of 0), as may ``q``.

    The measurement update is done on a square root ``P = S S^T`` (a square-root information
    update): with ``G = L S_p`` (``L L^T`` the step's position information, ``S_p`` the
    position rows of ``S``) and its SVD ``G = U diag(s) V^T``,
    ``P^+ = S (I + G^T G)^{-1} S^T = (S V D)(S V D)^T`` with ``D = diag((1 + s^2)^{-1/2})``
    (1 on the null directions). It is positive semidefinite by construction and involves no
    subtraction, so it stays accurate where the information per step and the prior differ by
    more than double precision resolves (a plain Kalman or Joseph update loses definiteness
    there).
    """
    runs, steps = meas.shape[:2]
    out = np.empty((runs, steps + 1, N_STATE, N_STATE))
    p = np.broadcast_to(p0, (runs, N_STATE, N_STATE)).copy()
    out[:, 0] = p
    roots = sqrt_2x2(meas)
    for t in range(steps):
        if f.ndim == 2:
            p = f @ p @ f.T + q  # predict, eq. (2)
        else:
            p = f[:, t] @ p @ f[:, t].swapaxes(-1, -2) + q  # linearised along the path
        root = psd_root(0.5 * (p + p.swapaxes(-1, -2)))  # (R, 4, 4)
        g = roots[:, t] @ root[:, :N_POS, :]  # (R, 2, 4)
        _, sv, vt = np.linalg.svd(g, full_matrices=True)  # sv (R, 2), vt (R, 4, 4)
        scale = np.ones((runs, N_STATE))
        scale[:, :N_POS] = 1.0 / np.sqrt(1.0 + sv * sv)
        root = (root @ vt.swapaxes(-1, -2)) * scale[:, None, :]
        p = root @ root.swapaxes(-1, -2)
        out[:, t + 1] = p
    return out


def _spd_inverse(p: FloatArray, name: str) -> FloatArray:
    """Inverses of symmetric positive-definite matrices ``(..., n, n)`` via Cholesky."""
    try:
        chol = np.linalg.cholesky(p)
    except LinAlgError:
        raise ValidationError(name, MISSING, "must be positive definite at every entry") from None
    eye = np.broadcast_to(np.eye(p.shape[-1]), p.shape)
    inv_chol = np.linalg.solve(chol, eye)  # C^{-1}
    out = inv_chol.swapaxes(-1, -2) @ inv_chol  # P^{-1} = C^{-T} C^{-1}
    return 0.5 * (out + out.swapaxes(-1, -2))


def likelihood_information(positions: FloatArray, network: Network) -> FloatArray:
    """``J(p)`` of the filter's likelihood (range: information ``1 / sigma_j**2``; sensor
    models: :meth:`~locsec.models.network.Network.measurement_fim`)."""
    if not network.plain:
        return network.measurement_fim(positions)
    return fim_unchecked(
        positions, network.nodes, 1.0 / np.asarray(network.sigma, dtype=float) ** 2
    )


def range_information(p: FloatArray, nodes: FloatArray, info: FloatArray) -> FloatArray:
    """``M(p) = sum_j info_j u_j u_j^T`` for positions ``(..., 2)``: shape ``(..., 2, 2)``."""
    diff = nodes - p[..., None, :]
    dist = np.maximum(np.linalg.norm(diff, axis=-1, keepdims=True), _MIN_DISTANCE)
    u = diff / dist
    return np.einsum("...jc,...jd->...cd", u * info[:, None], u)


def _unit(p: FloatArray, nodes: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Unit vectors ``u`` to the nodes, distances ``r`` and ``a[..., j, e, c] = du_c/dp_e``."""
    diff = nodes - p[..., None, :]
    dist = np.maximum(np.linalg.norm(diff, axis=-1), _MIN_DISTANCE)  # (..., S)
    u = diff / dist[..., None]
    # a[..., j, e, c] = -(delta_ec - u_e u_c) / r_j
    a = -(np.eye(2) - u[..., :, :, None] * u[..., :, None, :]) / dist[..., None, None]
    return u, dist, a


def range_information_derivative(p: FloatArray, nodes: FloatArray, info: FloatArray) -> FloatArray:
    """``d M / d p_e`` for positions ``(..., 2)``: shape ``(..., 2[e], 2, 2)``.

    With ``u = (q - p) / r``, ``d u / d p = -(I - u u^T) / r``, so
    ``d (u u^T) / d p_e = a_e u^T + u a_e^T`` with ``a_e = -(e_e - u_e u) / r``.
    """
    u, _, a = _unit(p, nodes)
    outer = np.einsum("...jec,...jd->...jecd", a, u)
    outer = outer + np.swapaxes(outer, -1, -2)
    return np.einsum("j,...jecd->...ecd", info, outer)


def range_information_second_derivative(
    p: FloatArray, nodes: FloatArray, info: FloatArray
) -> FloatArray:
    """``d^2 M / d p_e d p_f`` for positions ``(..., 2)``: shape ``(..., 2[e], 2[f], 2, 2)``.

    ``d^2 (u u^T) / dp_e dp_f = b_ef u^T + u b_ef^T + a_e a_f^T + a_f a_e^T`` with
    ``b_ef = d a_e / d p_f = ((a_f)_e u + u_e a_f + u_f a_e) / r``.
    """
    u, dist, a = _unit(p, nodes)
    # b[..., j, e, f, c]
    b = (
        np.einsum("...jfe,...jc->...jefc", a, u)
        + np.einsum("...je,...jfc->...jefc", u, a)
        + np.einsum("...jf,...jec->...jefc", u, a)
    ) / dist[..., None, None, None]
    outer = np.einsum("...jefc,...jd->...jefcd", b, u) + np.einsum("...jec,...jfd->...jefcd", a, a)
    outer = outer + np.swapaxes(outer, -1, -2)
    return np.einsum("j,...jefcd->...efcd", info, outer)


def _likelihood_info_derivative(positions: FloatArray, network: Network) -> FloatArray:
    """``d J(p) / d p_e`` of :func:`likelihood_information`, shape ``(..., 2[e], 2, 2)``."""
    if not network.plain:
        return network.measurement_fim_derivative(positions)
    return range_information_derivative(
        positions, network.nodes, 1.0 / np.asarray(network.sigma, dtype=float) ** 2
    )


def _bound_adjoint(
    cov: FloatArray, meas: FloatArray, dmeas: FloatArray, f: FloatArray, weights: FloatArray
) -> FloatArray:
    """Gradient of ``sum_t w_t tr([P_t]_pp)`` in the positions ``p_1 .. p_T``, ``(R, T, 2)``.

    ``cov`` ``(R, T+1, 4, 4)`` from :func:`covariance_recursion` with the measurement
    information ``meas`` ``(R, T, 2, 2)`` and its derivatives ``dmeas`` ``(R, T, 2[e], 2, 2)``;
    ``weights`` ``(R, T+1)`` (``w_0`` moves nothing). The backward sweep of the module
    docstring ("Gradient along a path").
    """
    runs, steps = meas.shape[:2]
    adjoint = np.zeros((runs, N_STATE, N_STATE))
    grad = np.empty((runs, steps, N_POS))
    diag = np.arange(N_POS)
    for t in range(steps, 0, -1):
        adjoint[:, diag, diag] += weights[:, t, None]  # + w_t E E^T
        p = cov[:, t]
        sandwich = p[:, :N_POS, :] @ adjoint @ p[:, :, :N_POS]  # [P G P]_pp
        grad[:, t - 1] = -np.einsum("rcd,recd->re", sandwich, dmeas[:, t - 1])
        a = np.broadcast_to(np.eye(N_STATE), p.shape).copy()
        a[:, :N_POS, :] -= meas[:, t - 1] @ p[:, :N_POS, :]  # A = I - E M E^T P
        adjoint = f.T @ (a @ adjoint @ a.swapaxes(-1, -2)) @ f
    return grad


def position_rmse(p: FloatArray) -> FloatArray:
    return np.sqrt(np.clip(p[..., 0, 0] + p[..., 1, 1], 0.0, None))


def rollout_pcrb(
    states: FloatArray, network: Network, dynamics: DoubleIntegrator, prior_std: FloatArray
) -> FloatArray:
    """Per-run position PCRB ``(R, T+1)`` along true states ``(R, T+1, 4)`` (trusted inputs).

    A prior std of 0 (allowed by the particle filter) is used as it is: the covariance form needs
    no inverse of ``P_0``, so the bound is the exact one of a prior that knows that component.
    """
    std = np.asarray(prior_std, dtype=float)
    meas = likelihood_information(states[:, 1:, :N_POS], network)
    p = covariance_recursion(meas, dynamics.a, dynamics.q, np.diag(std * std))
    return position_rmse(p)


# -- public functions --------------------------------------------------------------------------
def measurement_information(positions: ArrayLike, network: Network) -> FloatArray:
    """Position FIM of one step's range measurements, eq. (1), with ``lambda_j = 1/sigma_j^2``.

    Parameters
    ----------
    positions : array_like, shape (..., 2)
        Agent positions.
    network : Network
        The nodes and their range noise ``sigma_j`` (``network.rii`` is not used: this is the
        information of the likelihood the adversary's filter uses).

    Returns
    -------
    ndarray, shape (..., 2, 2)
    """
    network = _check_network(network)
    return likelihood_information(as_points("positions", positions), network)


def information_recursion(
    measurement_info: ArrayLike,
    transition: ArrayLike,
    noise_cov: ArrayLike,
    prior_cov: ArrayLike,
    *,
    as_covariance: bool = False,
) -> FloatArray:
    """The Bayesian information recursion for given per-step position information.

    ``J_0 = P_0^{-1}``, ``J_{t+1} = (Q + F J_t^{-1} F^T)^{-1} + blockdiag(J_{t+1}^z, 0)``
    (Tichavsky, Muravchik & Nehorai, 1998), computed in the singular-``Q``-safe covariance form
    of the module docstring.

    Parameters
    ----------
    measurement_info : array_like, shape (R, T, 2, 2) or (T, 2, 2)
        Symmetric PSD position information ``J^z`` of the measurements at ``t = 1..T``.
    transition : array_like, shape (4, 4)
        State matrix ``F`` (eq. (2): ``[[I, dt I], [0, I]]``).
    noise_cov : array_like, shape (4, 4)
        Disturbance covariance ``Q``: symmetric PSD, possibly singular (e.g. 0).
    prior_cov : array_like, shape (4, 4)
        Prior covariance ``P_0``: symmetric positive definite.
    as_covariance : bool
        Return the bounds ``J_t^{-1}`` instead of the information matrices ``J_t``.

    Returns
    -------
    ndarray, shape (R, T+1, 4, 4) or (T+1, 4, 4)
        ``J_t`` (or ``J_t^{-1}``) for ``t = 0..T``.
    """
    meas, single = _check_measurement_info(measurement_info)
    f = _check_transition(transition)
    q = _check_noise(noise_cov)
    p0 = _spd("prior_cov", prior_cov)
    if not isinstance(as_covariance, bool):
        raise ValidationError("as_covariance", as_covariance, "must be true or false")
    out = covariance_recursion(meas, f, q, p0)
    if not as_covariance:
        out = _spd_inverse(out, "the bound")
    return out[0] if single else out


def posterior_bound(
    positions: ArrayLike,
    network: Network,
    dynamics: DoubleIntegrator,
    prior_std: ArrayLike | None = None,
    *,
    prior_cov: ArrayLike | None = None,
) -> FloatArray:
    """Posterior Cramer-Rao bound ``J_t^{-1}`` of the adversary's state along each path.

    The recursion of the module docstring for the dynamics (2) (``F = dynamics.a``,
    ``Q = dynamics.q``) and the range measurements (1) at the given positions, for ``t = 1..T``.

    Parameters
    ----------
    positions : array_like, shape (R, T+1, 2) or (T+1, 2)
        True positions of each run (``Rollout.states[..., :2]``).
    network : Network
        Nodes and range noise ``sigma_j`` of the adversary's likelihood.
    dynamics : DoubleIntegrator
        The motion model, eq. (2).
    prior_std : array_like, shape (4,), optional
        Standard deviations of a diagonal Gaussian prior, each > 0.
    prior_cov : array_like, shape (4, 4), optional
        Or a full positive-definite prior covariance (give exactly one of the two).

    Returns
    -------
    ndarray, shape (R, T+1, 4, 4) or (T+1, 4, 4)
    """
    pos, single, network, dynamics, p0 = _path_inputs(
        positions, network, dynamics, prior_std, prior_cov
    )
    out = covariance_recursion(
        likelihood_information(pos[:, 1:], network), dynamics.a, dynamics.q, p0
    )
    return out[0] if single else out


def _path_inputs(
    positions: ArrayLike,
    network: Network,
    dynamics: DoubleIntegrator,
    prior_std: ArrayLike | None,
    prior_cov: ArrayLike | None,
) -> tuple[FloatArray, bool, Network, DoubleIntegrator, FloatArray]:
    """The checked arguments of the path functions (positions as ``(R, T+1, 2)``)."""
    pos, single = _check_positions(positions)
    return (
        pos,
        single,
        _check_network(network),
        _check_dynamics(dynamics),
        _prior_covariance(prior_std, prior_cov),
    )


def expected_posterior_bound(
    positions: ArrayLike,
    network: Network,
    dynamics: DoubleIntegrator,
    prior_std: ArrayLike | None = None,
    *,
    prior_cov: ArrayLike | None = None,
) -> FloatArray:
    """The PCRB of Tichavsky et al. (1998) proper: measurement information averaged over runs.

    The Bayesian bound over the distribution of paths uses ``E J(p_t)``; this estimates it by
    the mean of ``J(p_t)`` over the runs (the paths are samples of that distribution) and runs
    one recursion. Arguments as in :func:`posterior_bound`.

    Returns
    -------
    ndarray, shape (T+1, 4, 4)
        ``J_t^{-1}`` for ``t = 0..T``.
    """
    pos, _, network, dynamics, p0 = _path_inputs(positions, network, dynamics, prior_std, prior_cov)
    meas = likelihood_information(pos[:, 1:], network).mean(axis=0)[None]
    return covariance_recursion(meas, dynamics.a, dynamics.q, p0)[0]


def posterior_information(
    positions: ArrayLike,
    network: Network,
    dynamics: DoubleIntegrator,
    prior_std: ArrayLike | None = None,
    *,
    prior_cov: ArrayLike | None = None,
) -> FloatArray:
    """Bayesian information matrices ``J_t`` along each path (Tichavsky et al., 1998).

    ``J_0 = P_0^{-1}``, ``J_{t+1} = (Q + F J_t^{-1} F^T)^{-1} + blockdiag(J(p_{t+1}), 0)``
    for the dynamics (2) and the range measurements (1); arguments as in
    :func:`posterior_bound`, whose result this inverts (Cholesky).

    Returns
    -------
    ndarray, shape (R, T+1, 4, 4) or (T+1, 4, 4)
    """
    return _spd_inverse(
        posterior_bound(positions, network, dynamics, prior_std, prior_cov=prior_cov),
        "the bound",
    )


def position_bound(info: ArrayLike) -> FloatArray:
    """Position RMSE bound ``sqrt(trace([J^{-1}]_pp))`` of information matrices.

    Parameters
    ----------
    info : array_like, shape (..., 4, 4)
        Symmetric positive-definite information matrices (e.g. :func:`posterior_information`).

    Returns
    -------
    ndarray, shape (...)
        Per run and step for ``(R, T+1, 4, 4)`` input.
    """
    arr = as_array("info", info)
    if arr.ndim < 2 or arr.shape[-2:] != (N_STATE, N_STATE):
        raise ValidationError("info", info, f"must have shape (..., 4, 4), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValidationError("info", info, "must be finite")
    return position_rmse(_spd_inverse(arr, "info"))


def mean_position_bound(info: ArrayLike) -> FloatArray:
    """Mean over runs (axis 0) of :func:`position_bound`: ``(R, T+1, 4, 4)`` -> ``(T+1,)``.

    The mean of per-run bounds is below their root mean square, itself below the adversary's
    position RMSE over runs whenever each run's bound holds.
    """
    bound = position_bound(info)
    if bound.ndim < 1:
        raise ValidationError("info", info, "must have a runs axis: shape (R, ..., 4, 4)")
    return bound.mean(axis=0)


def position_pcrb(
    positions: ArrayLike,
    network: Network,
    dynamics: DoubleIntegrator,
    prior_std: ArrayLike | None = None,
    *,
    prior_cov: ArrayLike | None = None,
) -> FloatArray:
    """Per-run position PCRB ``sqrt(trace([J_t^{-1}]_pp))``, shape ``(R, T+1)`` (or ``(T+1,)``).

    Equal to ``position_bound(posterior_information(...))`` but read from the covariance form
    directly (no round trip through ``J_t``); arguments as in :func:`posterior_bound`.
    """
    return position_rmse(
        posterior_bound(positions, network, dynamics, prior_std, prior_cov=prior_cov)
    )


def position_pcrb_gradient(
    positions: ArrayLike,
    network: Network,
    dynamics: DoubleIntegrator,
    weights: ArrayLike,
    prior_std: ArrayLike | None = None,
    *,
    prior_cov: ArrayLike | None = None,
    squared: bool = False,
) -> tuple[FloatArray, FloatArray]:
    """The position PCRB along each path and the gradient of its weighted sum in the positions.

    ``phi = sum_t w_t b_t`` with ``b_t = sqrt(tr([J_t^{-1}]_pp))`` (:func:`position_pcrb`, in
    metres), or ``sum_t w_t b_t^2`` with ``squared=True`` (m^2); the gradient by the adjoint of
    the module docstring ("Gradient along a path"), one forward and one backward sweep whatever
    the weights.

    Parameters
    ----------
    positions : array_like, shape (R, T+1, 2) or (T+1, 2)
        The paths (as in :func:`posterior_bound`).
    network, dynamics, prior_std, prior_cov
        As in :func:`posterior_bound`.
    weights : array_like, shape (R, T+1) or (T+1,)
        Finite weights ``w_t``.
    squared : bool
        Weigh the traces ``b_t^2`` instead of the bounds ``b_t``.

    Returns
    -------
    values : ndarray, shape (R, T+1) or (T+1,)
        ``b_t`` (or ``b_t^2`` with ``squared``) for ``t = 0..T``.
    gradient : ndarray, shape (R, T+1, 2) or (T+1, 2)
        ``d phi / d p_t`` (row ``t = 0`` is 0: no measurement is taken there). Where a bound is 0
        (a prior std of 0 and no measurement yet) its derivative is infinite: give it weight 0.
    """
    pos, single, network, dynamics, p0 = _path_inputs(
        positions, network, dynamics, prior_std, prior_cov
    )
    if not isinstance(squared, bool):
        raise ValidationError("squared", squared, "must be true or false")
    w = as_array("weights", weights)
    w = w[None] if single and w.ndim == 1 else w
    if w.shape != pos.shape[:2]:
        raise ValidationError("weights", weights, f"must have shape {pos.shape[:2]}, got {w.shape}")
    require_finite("weights", w)
    meas = likelihood_information(pos[:, 1:], network)
    cov = covariance_recursion(meas, dynamics.a, dynamics.q, p0)
    traces = np.clip(cov[..., 0, 0] + cov[..., 1, 1], 0.0, None)
    if squared:
        values, trace_weights = traces, w
    else:  # d b / d s = 1 / (2 b)
        values = np.sqrt(traces)
        trace_weights = np.divide(
            0.5 * w, values, out=np.zeros_like(w), where=(w != 0.0) | (values > 0.0)
        )
    grad = np.zeros(pos.shape)
    grad[:, 1:] = _bound_adjoint(
        cov, meas, _likelihood_info_derivative(pos[:, 1:], network), dynamics.a, trace_weights
    )
    return (values[0], grad[0]) if single else (values, grad)
