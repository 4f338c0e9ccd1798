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

from locsec.checks import COORD_MAX, as_array, as_nonneg_scalar, as_points, check_coordinate
from locsec.control.base import ControllerSettings, Decision
from locsec.core.fisher import (
    FLOAT_MAX,
    grad_det_fim,
    grad_det_fim_one_named,
    grad_det_fim_one_unchecked,
    grad_det_fim_unchecked,
)
from locsec.core.streams import RandomSource
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.plant import Plant

__all__ = ["TaylorController", "taylor_delta"]

FloatArray = NDArray[np.float64]

_NAMES = ("predicted_position[0]", "predicted_position[1]", "nodes", "rii")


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
        Secrecy parameter: a finite real number ``>= 0`` (not a boolean).
    d_max : float
        Box bound ``D >= 0`` (``inf``: unconstrained, as in the letter's Section IV).
    rii : float or array_like, shape (S,)

    Returns
    -------
    ndarray, shape (..., 2)
        Always finite: the gradient is finite at every position (see :mod:`locsec.core.fisher`), and
        an unconstrained step beyond the float range saturates at ``+-FLOAT_MAX``.

    Raises
    ------
    ValidationError
        A ``ValueError`` naming the argument: ``predicted_position``, ``nodes`` and ``rii`` as
        in :func:`locsec.core.fisher.fim`, ``alpha`` not finite or negative, ``d_max`` NaN or
        negative.
    """
    if not (type(alpha) is float and 0.0 <= alpha <= FLOAT_MAX):  # the usual case, inlined
        alpha = as_nonneg_scalar("alpha", alpha)
    if not (type(d_max) is float and d_max >= 0.0):  # NaN: False
        d_max = as_nonneg_scalar("d_max", d_max, allow_inf=True)
    bound = min(d_max, FLOAT_MAX)
    p = as_array("predicted_position", predicted_position)
    try:
        n_nodes = len(nodes)  # type: ignore[arg-type]  # any input: the except words it
    except TypeError:  # not a sequence: the node check below words the error
        n_nodes = 0
    if p.size == 2 and p.shape[-1:] == (2,) and n_nodes <= 64:
        # One agent: plain floats; NumPy's per-call overhead would dominate a 2-vector.
        x, y = p.ravel().tolist()
        gx, gy = grad_det_fim_one_named(x, y, nodes, rii, _NAMES)
        step = [
            min(max(-0.5 * alpha * gx, -bound), bound),
            min(max(-0.5 * alpha * gy, -bound), bound),
        ]
        return np.array(step).reshape(p.shape)
    try:
        z = grad_det_fim(p, nodes, rii)
    except ValidationError as exc:  # name the argument as this function calls it
        if exc.field == "p" or exc.field.startswith("p["):
            raise ValidationError(
                "predicted_position" + exc.field[1:], exc.value, exc.reason
            ) from None
        raise
    return _clipped_step(z, alpha, bound)


def _clipped_step(z: FloatArray, alpha: float, bound: float) -> FloatArray:
    """``clip(-alpha z / 2, -bound, bound)``, saturating at ``+-FLOAT_MAX`` (``bound`` finite)."""
    with np.errstate(over="ignore"):
        delta = (-0.5 * alpha) * z
    if bound < FLOAT_MAX or alpha > 2.0:  # alpha <= 2 cannot push |z| <= FLOAT_MAX over it
        np.clip(delta, -bound, bound, out=delta)
    return delta


def _taylor_delta(
    p: FloatArray, nodes: FloatArray, alpha: float, d_max: float, rii: float | FloatArray
) -> FloatArray:
    """:func:`taylor_delta` for the controller: network and settings were checked once.

    Only the prediction ``p`` (float array, shape ``(..., 2)``) is checked, with float
    comparisons for one agent and one array check otherwise.
    """
    bound = min(d_max, FLOAT_MAX)
    if p.size == 2 and nodes.shape[0] <= 64:
        x, y = p.ravel().tolist()
        if not (-COORD_MAX <= x <= COORD_MAX and -COORD_MAX <= y <= COORD_MAX):  # NaN: False
            check_coordinate("predicted_position[0]", x)
            check_coordinate("predicted_position[1]", y)
        gx, gy = grad_det_fim_one_unchecked(x, y, nodes, rii)
        step = [
            min(max(-0.5 * alpha * gx, -bound), bound),
            min(max(-0.5 * alpha * gy, -bound), bound),
        ]
        return np.array(step).reshape(p.shape)
    z = grad_det_fim_unchecked(as_points("predicted_position", p), nodes, rii)
    return _clipped_step(z, alpha, bound)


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
        rng: RandomSource,
        memory: Any = None,
        belief: Any = None,
    ) -> Decision:
        dt = plant.dynamics.dt
        if not isinstance(plant.dynamics, DoubleIntegrator):
            return self._decide_through_jacobian(plant, x_ce, nominal)
        if x_ce.shape[0] == 1:  # one agent: the prediction in plain floats
            px, py, vx, vy = x_ce[0].tolist()
            ux, uy = nominal[0].tolist()
            p_pred = np.array([[px + 2 * dt * vx + dt * ux, py + 2 * dt * vy + dt * uy]])
        else:
            p_pred = plant.dynamics.predict_position(x_ce, nominal, steps=2)
        s = self.settings
        net = plant.network
        mission = getattr(plant, "mission", None)
        if (plant.safety is not None and not plant.safety.is_empty) or (
            mission is not None and not mission.is_free
        ):
            # The rollout's safety and mission filters project the unclipped step onto the safe
            # set, the terminal-feasible set and the box: that is the exact solution of P2 (13)
            # under those constraints.
            z = net.grad_det_fim(p_pred)
            delta = _clipped_step(z, s.alpha * dt, min(s.d_max, FLOAT_MAX))
            return Decision(delta, target=(-0.5 * s.alpha * dt) * z)
        if not net.plain:  # sensor models: the network's gradient (the same step, P2 (13))
            z = net.grad_det_fim_unchecked(as_points("predicted_position", p_pred))
            return Decision(_clipped_step(z, s.alpha * dt, min(s.d_max, FLOAT_MAX)))
        rii = net.rii
        assert rii is not None  # a range network's rii is set (Network.plain)
        delta = _taylor_delta(p_pred, net.nodes, s.alpha * dt, s.d_max, rii)
        return Decision(delta)

    def _decide_through_jacobian(
        self, plant: Plant, x_ce: FloatArray, nominal: FloatArray
    ) -> Decision:
        """P2 (13) for any dynamics: ``delta = clip(-alpha B^T z / 2, -D, D)``.

        ``z = grad det J`` at the dynamics' own (nonlinear) prediction ``p_{t+2}`` and
        ``B = d p_{t+2} / d u_t`` (``dynamics.position_jacobian``): the linear term of the
        first-order expansion ``det J(p_pred + B delta)``. For eq. (2) ``B = dt I`` and this is
        the step above (which :meth:`decide` keeps for it, bit for bit).
        """
        dyn, net, s = plant.dynamics, plant.network, self.settings
        p_pred = dyn.predict_position(x_ce, nominal, steps=2)
        z = net.grad_det_fim(p_pred)
        jac = dyn.position_jacobian(x_ce, nominal)  # (R, 2, 2)
        g = np.einsum("rij,ri->rj", jac, z)  # B^T z
        delta = _clipped_step(g, s.alpha, min(s.d_max, FLOAT_MAX))
        if plant.safety is not None and not plant.safety.is_empty:
            # The rollout's robot safety filter takes the safe change nearest the unclipped
            # step within the box (locsec.models.robot_safety), as for eq. (2) above.
            return Decision(delta, target=(-0.5 * s.alpha) * g)
        return Decision(delta)
