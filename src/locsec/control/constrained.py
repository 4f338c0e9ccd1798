r"""Safety constraints carried along the optimising controllers' plans.

Without this module the keep-out zones, speed and input limits of :mod:`locsec.models.safety` act
only on the change a controller applies, through the rollout's exact safety filter
(:func:`locsec.sim.rollout.rollout`): a horizon plan may run through a zone, and only its first
step is corrected. :class:`PlanConstrainedObjective` adds every planned step's constraints to
the windowed problem of :mod:`locsec.control.objective` (or :mod:`locsec.control.posterior`),
so that the horizon, exact and expected controllers plan around the zones.

The constraints of planned step ``k`` (``delta_{t+k}``, ``k = 0 .. W-1``)
--------------------------------------------------------------------------
- *Keep-out*: the exact discrete-time HO-CBF condition :eq:`hocbf` of :mod:`locsec.models.safety`
  at the planned positions,

  .. math:: c_{k,z}(\delta) = (2 - g_1 - g_2)\, h_z(p_{t+k+1})
            - (1 - g_1)(1 - g_2)\, h_z(p_{t+k}) - h_z(p_{t+k+2}) \le 0,

  for every planned position ``p_{t+k+2}`` of the window (``k < K``). ``p_t`` and ``p_{t+1}``
  are fixed; the later positions are the window objective's linearised closed-loop
  prediction ``p = p^free + G delta`` (exact for an open-loop schedule). The barrier is the
  signed distance less the margin, so ``c`` is *nonlinear* in the deltas, and not convex (a
  zone's ``-h`` is concave, the term in ``h(p_{t+k+1})`` convex).
- *Speed*: the inscribed-polygon rows ``n_i . v_{t+k+1} <= speed_max cos(pi / sides)`` (a wheeled
  robot's: ``+-v_{t+k+1} <= speed_max`` of its speed state, :func:`constrain_plan`).
- *Input*: ``|u_{t+k, c}| <= u_max`` (``u_norm = "inf"``) or the inscribed polygon
  (``"2"``), with ``u_{t+k} = pi(x_{t+k}) + delta_{t+k}``.

The velocities and inputs are affine in the deltas for the double integrator (the velocity sums
the inputs), linearised through the policy's reaction for a state-feedback nominal; a robot's
positions and speeds are linearised along the plan, and :mod:`locsec.control.sequential`
builds the rows again about each round's plan.

How they are solved: an augmented Lagrangian
--------------------------------------------
The solver (:mod:`locsec.control.solver`) is a batched projected Newton over a box, one
problem per run and start; there is no general NLP per run on the hot path. The controller
already runs an augmented-Lagrangian outer loop around it for its own constraints (a speed
bound, a terminal requirement, node clearance; :meth:`OptimalController.solve`), so every
planned step's rows join that loop as further inequality constraints ``c <= 0``, with the
Powell-Hestenes-Rockafellar term

.. math:: \frac{\rho}{2} \sum \left[\max(0, c + \mu/\rho)^2 - (\mu/\rho)^2\right],
          \qquad \mu \leftarrow \max(0, \mu + \rho c),

its exact gradient and Hessian
``rho [1(c + mu/rho > 0) grad c grad c^T + max(0, c + mu/rho) hess c]`` (the barrier's
curvature enters exactly; the projected Newton takes the Hessian's absolute eigenvalues, so
the indefinite terms are harmless). Why an augmented Lagrangian rather than sequential
linearisation of the rows about each iterate: the rows' curvature (a disc of 1 m seen from
2 m) changes the active point by much more than a trust region of a few steps would allow
for a linearisation, the penalty keeps the batched solver and its per-row independence
unchanged, and the multipliers make the constraints hold to ``1e-6`` without an unbounded
penalty. The outer loop stops a row when its violation and complementarity are below
``1e-6`` (the controller's ``_FEASIBLE``); a row that does not get there is not converged.

What is guaranteed
------------------
The first step still goes through the rollout's exact safety filter, so the applied change
is exactly safe (its rows are built from the agent's own state estimate); the plan beyond
is safe to the tolerance for the state the controller plans from (``x_ce``: the emulated
adversary's estimate by default, so the plan is only as safe as that estimate is close).
:func:`plan_violation` is the independent check: it evaluates every planned step's exact
conditions (the barrier condition with :meth:`Safety.barrier`, the exact speed and input
norms) on the returned closed-loop plan, and the controller reports ``converged=False``
where it exceeds :data:`PLAN_TOL`. (The polygon rows imply the exact norm bounds.)
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from locsec.control.objective import WindowObjective, given
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.policies import policy_jacobian
from locsec.models.safety import Safety

__all__ = [
    "PLAN_TOL",
    "PlanConstrainedObjective",
    "constrain_plan",
    "plan_violation",
    "with_fields",
]

FloatArray = NDArray[np.float64]

#: Largest violation of a planned step's exact constraint (metres of barrier, m/s) for which a
#: plan counts as safe (:func:`plan_violation`); above it the controller is not converged.
PLAN_TOL = 1e-5
#: The planned-step rows' augmented-Lagrangian penalty relative to the window objective's own
#: (which starts at 10): a stiffer start needs fewer multiplier rounds where a row is active,
#: and the projected Newton step (exact Hessian) is not hurt by the stiffness.
PLAN_PENALTY = 10.0


def _flat_gain(gain: FloatArray) -> FloatArray:
    """Gains ``(r, L, W, 2, 2)`` as matrices ``(r, L, 2, 2W)`` acting on flat deltas."""
    r, n, w = gain.shape[:3]
    return gain.transpose(0, 1, 3, 2, 4).reshape(r, n, 2, 2 * w)


@dataclass
class PlanConstrainedObjective:
    """A window objective with every planned step's safety constraints (module docstring).

    It offers the window objective's interface (value, gradient, Hessian, the
    augmented-Lagrangian updates, ``take`` and ``tile``), so that
    :meth:`locsec.control.optimal.OptimalController.solve` solves it unchanged; anything else
    is read from ``base``. Built by :func:`constrain_plan`.

    Parameters
    ----------
    base : WindowObjective
        The secrecy problem (with its own constraints, if any).
    safety : Safety
        The zones and limits.
    fixed : ndarray, shape (R, 2, 2)
        ``p_t`` and ``p_{t+1}``, which no delta of the window moves.
    linear_offset : ndarray, shape (R, M)
        The speed and input rows of every planned step at ``delta = 0`` (speed rows of
        ``v_{t+1} .. v_{t+W}``, then input rows of ``u_t .. u_{t+W-1}``).
    linear_jacobian : ndarray, shape (R, M, 2W)
        Their gradients in the flat deltas (constant: the rows are affine in the deltas; a
        robot's are its linearisation's, built again about each plan).
    multipliers : ndarray, shape (R, C), optional
        One multiplier per constraint (the ``K Z`` zone rows, then the ``M`` linear rows);
        default zero.
    """

    base: WindowObjective
    safety: Safety
    fixed: FloatArray
    linear_offset: FloatArray
    linear_jacobian: FloatArray
    multipliers: FloatArray | None = None

    #: Fields with one entry per run (besides ``base``'s).
    PER_RUN: ClassVar[tuple[str, ...]] = (
        "fixed",
        "linear_offset",
        "linear_jacobian",
        "multipliers",
    )

    def __post_init__(self) -> None:
        if self.multipliers is None:
            self.multipliers = np.zeros((self.fixed.shape[0], self.n_plan_constraints))

    def __getattr__(self, name: str) -> Any:
        # Only called for attributes this class lacks: the base problem's (gain, n_deltas...).
        if name == "base" or name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.base, name)

    # -- sizes -----------------------------------------------------------------------------
    @property
    def n_zone_rows(self) -> int:
        """``K Z``: one row per planned position and zone."""
        return int(self.base.n_positions * len(self.safety.keep_out))

    @property
    def n_plan_constraints(self) -> int:
        """Number ``C`` of planned-step constraints: ``K Z + M``."""
        return self.n_zone_rows + int(self.linear_offset.shape[1])

    @property
    def has_constraints(self) -> bool:
        return bool(self.base.has_constraints or self.n_plan_constraints > 0)

    @property
    def penalty(self) -> float | FloatArray:
        return self.base.penalty

    @penalty.setter
    def penalty(self, value: FloatArray) -> None:
        self.base.penalty = value

    def _rho(self, rows: NDArray[np.intp]) -> FloatArray:
        """The plan rows' penalty ``(r, 1)``: the base's times :data:`PLAN_PENALTY`."""
        return PLAN_PENALTY * self.base._rho(rows)[:, None]

    # -- the constraints -------------------------------------------------------------------
    def _zones(self, delta: FloatArray, rows: NDArray[np.intp]) -> tuple[Any, FloatArray]:
        """The safety module's zone conditions of every planned step and the flat position
        gains ``(r, K + 2, 2, 2W)`` (zero for the two fixed positions)."""
        r = delta.shape[0]
        plan = self.base.plan_positions(delta, rows)
        positions = np.concatenate([self.fixed[rows], plan], axis=1)
        none = np.zeros((r, 0, 2))
        cons = self.safety._plan_constraints(positions, none, none)
        gain = _flat_gain(self.base.gain[rows])  # (r, K, 2, 2W)
        pos_gain = np.concatenate([np.zeros((r, 2, *gain.shape[2:])), gain], axis=1)
        return cons, pos_gain

    def _linear(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        flat = delta.reshape(delta.shape[0], -1, 1)
        return self.linear_offset[rows] + np.matmul(self.linear_jacobian[rows], flat)[..., 0]

    def plan_constraint_values(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """Every planned-step constraint ``(r, C)`` (``<= 0``: met): zones, then the rest."""
        zone = self._zones(delta, rows)[0].zone.reshape(delta.shape[0], -1)
        return np.concatenate([zone, self._linear(delta, rows)], axis=1)

    # -- the solver's interface ------------------------------------------------------------
    def _terms(
        self, flat: FloatArray, rows: NDArray[np.intp], hessian: bool
    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """The augmented-Lagrangian value, gradient and (optionally) Hessian of the plan rows.

        Only the rows with a term (some ``c + mu / rho > 0``) need the constraints' derivatives.
        """
        r, n = flat.shape
        delta = flat.reshape(r, -1, 2)
        cons, pos_gain = self._zones(delta, rows)
        c = np.concatenate([cons.zone.reshape(r, -1), self._linear(delta, rows)], axis=1)
        rho = self._rho(rows)
        mu = given(self.multipliers)[rows]  # set by __post_init__
        hinge = np.maximum(0.0, c + mu / rho)
        value = 0.5 * rho[:, 0] * np.sum(hinge**2 - (mu / rho) ** 2, axis=1)
        grad = np.zeros((r, n))
        hess = np.zeros((r, n, n)) if hessian else None
        sel = np.flatnonzero((hinge > 0).any(axis=1))
        if sel.size == 0:
            return value, grad, hess
        k, n_zone = pos_gain.shape[1] - 2, self.n_zone_rows
        gain = pos_gain[sel]
        # A zone row of step k: the sum over the three positions p_{t+k+j}, j = 0, 1, 2.
        zone_grad = cons.zone_grad[sel]
        zone_jac: Any = sum(np.matmul(zone_grad[..., j, :], gain[:, j : j + k]) for j in range(3))
        jac = np.concatenate(
            [zone_jac.reshape(sel.size, n_zone, n), self.linear_jacobian[rows[sel]]], axis=1
        )
        weight = rho[sel] * hinge[sel]
        grad[sel] = np.matmul(weight[:, None, :], jac)[:, 0]
        if hess is None:
            return value, grad, hess
        on = rho[sel] * (hinge[sel] > 0)
        part = np.matmul(jac.transpose(0, 2, 1), on[..., None] * jac)
        if n_zone:
            zw = weight[:, :n_zone].reshape(sel.size, k, -1)  # (s, K, Z)
            zone_hess = cons.zone_hess[sel]
            for j in range(3):
                curv = np.sum(zw[..., None, None] * zone_hess[..., j, :, :], axis=2)
                g = gain[:, j : j + k]  # (s, K, 2, n)
                part += np.matmul(g.transpose(0, 1, 3, 2), np.matmul(curv, g)).sum(axis=1)
        hess[sel] = part
        return value, grad, hess

    def __call__(self, flat: FloatArray, rows: NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
        """Objective (augmented Lagrangian) and gradient for flat deltas ``(r, 2W)``."""
        value, grad = self.base(flat, rows)
        extra, extra_grad, _ = self._terms(flat, rows, hessian=False)
        return value + extra, grad + given(extra_grad)

    def hessian(self, flat: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """Hessian ``(r, 2W, 2W)`` of :meth:`__call__`."""
        return self.base.hessian(flat, rows) + given(self._terms(flat, rows, hessian=True)[2])

    def value(self, delta: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """The objective without constraint terms (the base problem's), ``(r,)``."""
        return self.base.value(delta, rows)

    def violation(self, delta: FloatArray) -> FloatArray:
        """Largest violation per row of every constraint (the base's and the plan's)."""
        rows = np.arange(delta.shape[0])
        own = self.plan_constraint_values(delta, rows).max(axis=1, initial=0.0)
        return np.maximum(self.base.violation(delta), own)

    def complementarity(
        self, delta: FloatArray, rows: NDArray[np.intp] | None = None
    ) -> FloatArray:
        """The complementarity measure ``max |max(c, -mu/rho)|`` over every constraint."""
        rows = np.arange(delta.shape[0]) if rows is None else np.asarray(rows)
        c = self.plan_constraint_values(delta, rows)
        rho = self._rho(rows)
        own = np.abs(np.maximum(c, -given(self.multipliers)[rows] / rho)).max(axis=1, initial=0.0)
        return np.maximum(self.base.complementarity(delta, rows), own)

    def update_multipliers(self, delta: FloatArray) -> FloatArray:
        """One multiplier update of the base's and the plan's constraints; the violation."""
        base_violation = self.base.update_multipliers(delta)
        rows = np.arange(delta.shape[0])
        c = self.plan_constraint_values(delta, rows)
        self.multipliers = np.maximum(0.0, given(self.multipliers) + self._rho(rows) * c)
        return np.maximum(base_violation, c.max(axis=1, initial=0.0))

    def with_fields(self, **fields: Any) -> PlanConstrainedObjective:
        """A copy with ``fields`` set: this problem's own (``multipliers``, ``fixed``...) here,
        the rest (the base's multipliers, its curvature) on ``base``, as
        :func:`dataclasses.replace` would on a plain window objective."""
        own = {k: v for k, v in fields.items() if k in self.PER_RUN}
        rest = {k: v for k, v in fields.items() if k not in own}
        return replace(self, base=with_fields(self.base, **rest), **own)

    def take(self, runs: NDArray[np.intp]) -> PlanConstrainedObjective:
        """The problem of the given runs only."""
        fields = {k: getattr(self, k)[runs] for k in self.PER_RUN}
        return replace(self, base=self.base.take(runs), **fields)

    def tile(self, copies: int) -> PlanConstrainedObjective:
        """The same problem repeated ``copies`` times along the run axis."""
        fields: dict[str, Any] = {
            k: np.concatenate([getattr(self, k)] * copies) for k in self.PER_RUN
        }
        return replace(self, base=self.base.tile(copies), **fields)


def with_fields(model: Any, **fields: Any) -> Any:
    """``model`` with ``fields`` set: :meth:`PlanConstrainedObjective.with_fields`, or
    :func:`dataclasses.replace` of a window objective (no fields: ``model`` itself)."""
    if not fields:
        return model
    if isinstance(model, PlanConstrainedObjective):
        return model.with_fields(**fields)
    return replace(model, **fields)


def _closed_loop_inputs(
    plant: Any, t: int, nominal: FloatArray, states: FloatArray, delta: FloatArray
) -> FloatArray:
    """Inputs ``u_t .. u_{t+W-1}`` ``(R, W, 2)`` of the closed loop through ``states``."""
    window = delta.shape[1]
    pis = [nominal] + [plant.policy(t + k, states[:, k]) for k in range(1, window)]
    return np.stack(pis, axis=1) + delta


def constrain_plan(
    objective: WindowObjective,
    plant: Any,
    t: int,
    nominal: FloatArray,
    states: FloatArray,
    sens: FloatArray,
    reference: FloatArray,
) -> PlanConstrainedObjective:
    """Add every planned step's safety constraints (``plant.safety``) to ``objective``.

    Parameters
    ----------
    objective : WindowObjective
        The window problem built from the closed loop below.
    plant : Plant
        With ``safety`` (a :class:`~locsec.models.safety.Safety`).
    t : int
        The step.
    nominal : ndarray, shape (R, 2)
        ``pi_t``.
    states, sens : ndarray
        The closed loop ``(R, L+1, 4)`` through the ``reference`` deltas ``(R, W, 2)`` and its
        sensitivities ``d x_{t+k} / d delta_{t+i}`` ``(R, L+1, W, 4, 2)``
        (``OptimalController._closed_loop``).
    reference : ndarray, shape (R, W, 2)

    Returns
    -------
    PlanConstrainedObjective
    """
    safety = plant.safety
    if not isinstance(safety, Safety):
        raise ValidationError("safety", safety, "must be a locsec.models.safety.Safety")
    runs, window = reference.shape[:2]
    if not isinstance(plant.dynamics, DoubleIntegrator):
        return _robot_plan(objective, safety, states, sens, reference)
    # Velocities v_{t+1} .. v_{t+W}, linearised like the window's positions.
    vgain = sens[:, 1 : window + 1, :, 2:, :]
    vfree = states[:, 1 : window + 1, 2:] - np.einsum("rkicd,rid->rkc", vgain, reference)
    # Inputs u_{t+k} = pi(x_{t+k}) + delta_{t+k}: d u / d delta_i = K_k (d x_k / d delta_i) + I.
    ugain = np.zeros((runs, window, window, 2, 2))
    for k in range(1, window):
        jac = policy_jacobian(plant.policy, t + k, states[:, k])  # (R, 2, 4)
        ugain[:, k] = np.einsum("rcx,rixd->ricd", jac, sens[:, k])
    ugain[:, np.arange(window), np.arange(window)] += np.eye(2)
    inputs = _closed_loop_inputs(plant, t, nominal, states, reference)
    ufree = inputs - np.einsum("rkicd,rid->rkc", ugain, reference)
    # The speed and input rows are affine in the deltas: their values at delta = 0 and their
    # (constant) gradients, once.
    rows = safety._plan_constraints(states[:, :2, :2], vfree, ufree)
    offset = np.concatenate([rows.speed.reshape(runs, -1), rows.inputs.reshape(runs, -1)], 1)
    jacobian = np.concatenate(
        [
            np.matmul(normals, _flat_gain(gain)).reshape(runs, -1, 2 * window)
            for normals, gain in ((rows.speed_normals, vgain), (rows.input_normals, ugain))
        ],
        axis=1,
    )
    return PlanConstrainedObjective(objective, safety, states[:, :2, :2].copy(), offset, jacobian)


def _robot_plan(
    objective: WindowObjective,
    safety: Safety,
    states: FloatArray,
    sens: FloatArray,
    reference: FloatArray,
) -> PlanConstrainedObjective:
    """:func:`constrain_plan` for a wheeled robot (state ``x, y, heading, speed``): the zone
    rows of the planned positions as for eq. (2) (the window objective's linearised closed loop,
    which :mod:`locsec.control.sequential` re-linearises about each plan), and the speed rows
    ``+-v_{t+k+1} <= speed_max`` of the speed state, linearised alike (``safety.u_max`` is the
    double integrator's and is refused with a robot)."""
    runs, window = reference.shape[:2]
    offset = np.zeros((runs, 0))
    jacobian = np.zeros((runs, 0, 2 * window))
    if np.isfinite(safety.speed_max):
        vgain = sens[:, 1 : window + 1, :, 3, :]  # (R, W, W, 2): d v_{t+k+1} / d delta_{t+i}
        vfree = states[:, 1 : window + 1, 3] - np.einsum("rkid,rid->rk", vgain, reference)
        flat = vgain.reshape(runs, window, 2 * window)
        offset = np.concatenate([vfree - safety.speed_max, -vfree - safety.speed_max], axis=1)
        jacobian = np.concatenate([flat, -flat], axis=1)
    fixed = states[:, :2, :2].copy()
    return PlanConstrainedObjective(objective, safety, fixed, offset, jacobian)


def plan_violation(
    safety: Safety,
    plant: Any,
    t: int,
    nominal: FloatArray,
    states: FloatArray,
    delta: FloatArray,
    n_positions: int,
) -> FloatArray:
    """The largest violation per run of a plan's exact constraints (the independent check).

    Evaluates, on the closed-loop plan (not the solver's linearisation nor its rows), the
    HO-CBF condition :eq:`hocbf` of every planned step with :meth:`Safety.barrier` (metres),
    the exact speed ``||v_{t+k+1}|| - speed_max`` and input excess
    (:meth:`Safety.speed_excess`, :meth:`Safety.input_excess`, m/s).

    Parameters
    ----------
    safety : Safety
    plant : Plant
    t : int
    nominal : ndarray, shape (R, 2)
    states : ndarray, shape (R, L+1, 4)
        The closed loop ``x_t .. x_T`` through ``delta``.
    delta : ndarray, shape (R, W, 2)
        The planned deltas.
    n_positions : int
        ``K``: the planned positions ``p_{t+2} .. p_{t+K+1}`` checked against the zones.

    Returns
    -------
    ndarray, shape (R,)
        0 where every planned step's constraints hold.
    """
    window = delta.shape[1]
    out = np.zeros(states.shape[0])
    if safety.keep_out and n_positions > 0:
        h = safety.barrier(states[:, : n_positions + 2, :2])  # (R, K+2, Z)
        need = safety.hocbf_bound(h[:, :-2], h[:, 1:-1])
        out = np.maximum(out, (need - h[:, 2:]).max(axis=(1, 2)))
    if np.isfinite(safety.speed_max):
        if isinstance(plant.dynamics, DoubleIntegrator):
            excess = safety.speed_excess(states[:, 1 : window + 1, 2:])
        else:  # a robot's speed state
            excess = np.abs(states[:, 1 : window + 1, 3]) - safety.speed_max
        out = np.maximum(out, excess.max(axis=1))
    if np.isfinite(safety.u_max):
        inputs = _closed_loop_inputs(plant, t, nominal, states, delta)
        out = np.maximum(out, safety.input_excess(inputs).max(axis=1))
    return np.maximum(out, 0.0)
