"""What the optimal controllers (:mod:`locsec.control.optimal`) predict at a decision.

- :func:`closed_loop`: the closed loop ``u_k = pi(x_k) + delta_k`` of eq. (2) (or a wheeled
  robot's dynamics) from the certainty-equivalent state to the mission's end, with its
  sensitivities to the planned deltas and to the initial state, linearised along the path;
- :func:`belief_samples`: the adversary's belief as samples (the emulated filter's particles,
  or the unscented transform of its mean and covariance), re-centred on that state;
- :func:`belief_information`: the belief's information ``J_t`` (its inverse covariance), where
  the posterior objective's recursion starts.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from locsec.adversary import FilterState, ParticleFilter
from locsec.core.resampling import systematic_points
from locsec.core.streams import RandomSource
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator, JacobianModel
from locsec.models.plant import Plant
from locsec.models.policies import policy_jacobian

__all__ = ["belief_information", "belief_samples", "closed_loop"]

FloatArray = NDArray[np.float64]

#: Unscented transform in 4-D with kappa = 1/2: 9 sigma points of equal weight 1/9.
_UT_KAPPA = 0.5


def closed_loop(
    plant: Plant,
    t: int,
    x_ce: FloatArray,
    nominal: FloatArray,
    deltas: FloatArray,
    controller: str = "exact",
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The closed loop ``u_k = pi(x_k) + delta_k`` predicted from ``x_ce`` to the mission end.

    ``u_t = nominal + delta_t`` (the nominal input of this step is given); later inputs are
    the policy's reaction to the predicted state. Returns the states ``(R, L+1, 4)``, their
    sensitivities ``d x_{t+k} / d delta_{t+i}`` ``(R, L+1, W, 4, 2)`` and the transitions
    ``d x_{t+k} / d x_t`` ``(R, L+1, 4, 4)``, linearised along this path (exact for an
    open-loop or affine policy).
    """
    dyn = plant.dynamics  # eq. (2), or a wheeled robot with its Jacobians
    runs = x_ce.shape[0]
    if not isinstance(dyn, DoubleIntegrator | JacobianModel):
        raise ValidationError(
            "dynamics",
            type(dyn).__name__,
            f"the {controller!r} controller needs the dynamics' state and input Jacobians",
        )
    steps_left, window = plant.steps - t, deltas.shape[1]
    states = np.empty((runs, steps_left + 1, 4))
    sens = np.zeros((runs, steps_left + 1, window, 4, 2))
    trans = np.empty((runs, steps_left + 1, 4, 4))
    states[:, 0] = x_ce
    trans[:, 0] = np.eye(4)
    for k in range(steps_left):
        x_k = states[:, k]
        pi = nominal if k == 0 else plant.policy(t + k, x_k)
        u = pi + deltas[:, k] if k < window else pi
        if isinstance(dyn, DoubleIntegrator):  # eq. (2): a and b are constant
            a, b = np.broadcast_to(dyn.a, (runs, 4, 4)), dyn.b
        else:  # a wheeled robot (footnote 2): linearised along this path
            a, b = dyn.state_jacobian(x_k, u), dyn.input_jacobian(x_k, u)
        # The policy reacts to the predicted state from the next step on.
        phi = a if k == 0 else a + b @ policy_jacobian(plant.policy, t + k, x_k)
        states[:, k + 1] = dyn.step(x_k, u)
        sens[:, k + 1] = np.einsum("rab,rwbc->rwac", phi, sens[:, k])
        if k < window:
            sens[:, k + 1, k] += b
        trans[:, k + 1] = phi @ trans[:, k]
    return states, sens, trans


def belief_samples(
    kind: str,
    count: int,
    x_ce: FloatArray,
    belief: FilterState | None,
    rng: RandomSource,
) -> tuple[FloatArray, FloatArray]:
    """Belief samples ``(R, M, 4)`` and their weights ``(R, M)``."""
    runs = x_ce.shape[0]
    if kind == "point":
        return x_ce[:, None, :], np.ones((runs, 1))
    if belief is None:
        raise ValidationError("belief", kind, "needs the emulated filter's particles")
    weights = np.exp(belief.log_weights)
    mean = np.matmul(weights[:, None, :], belief.particles)[:, 0]
    if kind == "particles":
        if weights.shape[1] <= count:
            samples, sample_w = belief.particles, weights
        else:
            idx = systematic_points(weights, count, rng)
            samples = np.take_along_axis(belief.particles, idx[..., None], axis=1)
            sample_w = np.full(idx.shape, 1.0 / count)
        return samples + (x_ce - mean)[:, None, :], sample_w
    cov = ParticleFilter.covariance(belief)  # with an RBPF's shared velocity covariance
    eigval, eigvec = np.linalg.eigh(cov)
    root = eigvec * np.sqrt(np.clip(eigval, 0.0, None) * (4 + _UT_KAPPA))[:, None, :]
    offsets = np.concatenate(
        [np.zeros((runs, 1, 4)), root.transpose(0, 2, 1), -root.transpose(0, 2, 1)], axis=1
    )
    return x_ce[:, None, :] + offsets, np.full((runs, 9), 1.0 / 9.0)


def belief_information(belief: FilterState | None) -> FloatArray:
    """The agent's belief of the adversary's information ``J_t``: the inverse covariance of the
    emulated filter's weighted particles ``(R, 4, 4)`` (regularised where they collapse; a
    Rao-Blackwellised belief adds its velocity covariance, see ``ParticleFilter.covariance``)."""
    if belief is None:
        raise ValidationError(
            "objective", "posterior", "needs the emulated filter's particles (a belief)"
        )
    cov = ParticleFilter.covariance(belief)
    floor = 1e-12 * np.maximum(1.0, np.trace(cov, axis1=1, axis2=2))
    cov = cov + floor[:, None, None] * np.eye(4)
    return np.linalg.inv(cov)
