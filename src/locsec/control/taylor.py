"""The letter's secrecy controller: problem P2 (13), the first-order (Taylor) one-step step.

P2 minimises ``||delta||^2 + alpha z . delta`` over the box ``|delta_x|, |delta_y| <= D`` with
``z = grad det J(p_pred)`` (eqs. (11)-(12)). The problem is separable with identity Hessian, so its
exact solution is ``delta = clip(-alpha z / 2, -D, D)``; no QP solver is needed on the hot path
(the tests check the closed form against one).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.control.base import ControllerSettings, Decision, Plant
from locsec.fisher import grad_det_fim, grad_det_fim_one

__all__ = ["TaylorController", "taylor_delta"]

FloatArray = NDArray[np.float64]


def taylor_delta(
    predicted_position: ArrayLike,
    nodes: ArrayLike,
    alpha: float,
    d_max: float = np.inf,
    rii: ArrayLike = 1.0,
) -> FloatArray:
    """Solution of P2 (13): ``clip(-alpha * grad det J(p_pred) / 2, -D, D)``.

    Parameters
    ----------
    predicted_position : array_like, shape (..., 2)
        Certainty-equivalent prediction ``p~_{t-1} + 2 v~_{t-1} + pi_{t-1}``.
    nodes : array_like, shape (S, 2)
    alpha : float
        Secrecy parameter (``>= 0``).
    d_max : float
        Box bound ``D`` (``inf``: unconstrained, as in the letter's Section IV).
    rii : float or array_like, shape (S,)

    Returns
    -------
    ndarray, shape (..., 2)
        Always finite: the gradient is finite at every position (see :mod:`locsec.fisher`).
    """
    p = np.asarray(predicted_position, dtype=float)
    if p.size == 2 and len(nodes) <= 64:
        # One agent: plain floats; NumPy's per-call overhead would dominate a 2-vector.
        x, y = p.ravel().tolist()
        gx, gy = grad_det_fim_one(x, y, np.asarray(nodes, dtype=float), rii)
        step = [min(max(-0.5 * alpha * g, -d_max), d_max) for g in (gx, gy)]
        return np.array(step).reshape(p.shape)
    z = grad_det_fim(p, nodes, rii)
    delta = -0.5 * alpha * z
    if d_max != np.inf:
        np.clip(delta, -d_max, d_max, out=delta)
    return delta


@dataclass(frozen=True)
class TaylorController:
    """P2 (13) as a controller: the letter's certainty-equivalent Taylor step.

    The prediction is ``p_pred = p + 2 dt v + dt pi`` from the certainty-equivalent state; since
    ``delta`` moves ``p_{t+2}`` by ``dt * delta`` the linear term is ``alpha dt z . delta``
    (identical to the letter's for dt = 1).
    """

    settings: ControllerSettings = field(default_factory=ControllerSettings)
    name: str = "taylor"

    def decide(
        self,
        plant: Plant,
        t: int,
        x_ce: FloatArray,
        nominal: FloatArray,
        rng: np.random.Generator,
        memory: Any = None,
        belief: Any = None,
    ) -> Decision:
        dt = plant.dynamics.dt
        if x_ce.shape[0] == 1:  # one agent: the prediction in plain floats
            px, py, vx, vy = x_ce[0].tolist()
            ux, uy = nominal[0].tolist()
            p_pred = np.array([[px + 2 * dt * vx + dt * ux, py + 2 * dt * vy + dt * uy]])
        else:
            p_pred = plant.dynamics.predict_position(x_ce, nominal, steps=2)
        s = self.settings
        delta = taylor_delta(p_pred, plant.network.nodes, s.alpha * dt, s.d_max, plant.network.rii)
        return Decision(delta)
