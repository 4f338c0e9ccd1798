"""Secrecy controllers that solve the secrecy problem instead of its Taylor surrogate.

- ``exact``: the one-step problem P1 (5) without the Taylor approximation,
  ``min ||delta||^2 + alpha det J(p_pred + dt delta)`` over the box ``|delta_i| <= D``.
- ``horizon``: receding horizon over ``H`` steps: the deltas ``delta_t .. delta_{t+H-1}`` minimise
  ``sum ||delta||^2 + alpha sum_k det J(p_{t+k})`` over the positions they move along the predicted
  trajectory of eq. (2); the first is applied and the rest warm-start the next step. Optional speed
  bound and terminal requirement (reach the nominal end point within a radius at the mission's
  end), by an augmented Lagrangian.
- ``expected``: either of the above with ``E det J`` over the adversary's belief (the emulated
  filter's particles, or the unscented transform of its mean and covariance) instead of certainty
  equivalence.

All are one class, :class:`OptimalController`, solved for all runs at once by the batched
projected Newton (or SPG) solver of :mod:`locsec.control.solver` from several starts (the shifted
previous solution, the origin, and the Taylor step, the minimiser of the linearised objective,
scaled by 1, 1/2 and 2), keeping each run's best feasible point.

With the posterior objective (:mod:`locsec.control.posterior`) a decision after the first is
warm-started: from the previous decision's shifted plan alone (solved once, without a trust
radius) and its augmented-Lagrangian multipliers, with a stiffer initial penalty
(:data:`POSTERIOR_PENALTY`); the first decision keeps the multi-start, with the Taylor starts'
predicted end pulled back to within :data:`~locsec.control.multistart.START_PULL` terminal radii
of the goal (:mod:`locsec.control.multistart`; the prediction: :mod:`locsec.control.prediction`).

Arrival from the agent's own state: given ``own`` (the agent's own state estimate; the rollout
passes it, :attr:`OptimalController.uses_own_state`), the terminal requirement and its default
goal are predicted from ``own`` through the same linearised closed loop (for eq. (2) the
prediction is affine in the initial state: ``p_T(own) = p_T(x_ce) + [Phi_T]_p (own - x_ce)``),
with the planned radius less :data:`ARRIVAL_SIGMAS` standard deviations of the disturbance no
later decision can correct; the secrecy terms keep the certainty-equivalent state and the
emulated belief.

A secrecy target (``final_bound``, ``mean_bound``, ``bound_ratio``; posterior objective only)
replaces ``alpha``: the plan is the least-effort one whose predicted position bound reaches the
target, an inequality constraint of the augmented Lagrangian (:mod:`locsec.control.posterior`).

A deviation budget (``deviation_max = d``; posterior objective only) keeps every planned position
within ``d`` of the nominal twin's, the per-run deviation the open-loop bound
(:mod:`locsec.studies.bound`) limits: the controller carries the offset ``e_t = x_t - x^twin_t``
of its state from the twin's in its memory (``e_0 = 0``; ``e_{t+1} = d x_{t+1}/d x_t e_t +
d x_{t+1}/d delta_t delta_t`` along the predicted closed loop: exact for eq. (2) with an
open-loop nominal, where the twin's noise cancels), and the twin's planned positions are the
no-change plan's less ``[d x_{t+k}/d x_t]_p e_t``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, Literal, cast

import numpy as np
from numpy.typing import NDArray

from locsec.adversary import FilterState
from locsec.control.base import ControllerSettings, Decision
from locsec.control.constrained import PLAN_TOL, constrain_plan, plan_violation
from locsec.control.multistart import (
    FEASIBLE,
    plan_starts,
    saved_multipliers,
    solve_from_starts,
    warm_multipliers,
)
from locsec.control.objective import WindowObjective
from locsec.control.posterior import PosteriorObjective, held_prices
from locsec.control.prediction import belief_information, belief_samples, closed_loop
from locsec.control.sequential import refine_plan, relinearise
from locsec.core.streams import RandomSource
from locsec.errors import ValidationError, require_finite
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.plant import Plant
from locsec.models.vehicles import Unicycle

__all__ = ["DEFAULT_NODE_CLEARANCE", "Belief", "OptimalController"]

FloatArray = NDArray[np.float64]
Belief = Literal["point", "particles", "unscented"]
Objective = Literal["det_j", "posterior"]
Target = Literal["final", "mean"]

#: Added to the clearance the optimiser enforces, so that a plan met to ``FEASIBLE`` is still
#: at least ``node_clearance`` from every node.
_CLEARANCE_SLACK = 2e-6
#: Re-linearisations of a state-feedback policy's closed loop at most.
_RELINEARISE = 4
#: The same for a wheeled robot (:mod:`locsec.models.vehicles`), whose prediction is nonlinear.
_RELINEARISE_ROBOT = 12
#: Trust-region rounds for a wheeled robot at most (:mod:`locsec.control.sequential`).
_REFINE_ROBOT = 40
#: Default clearance from every node of a planned position, metres.
DEFAULT_NODE_CLEARANCE = 0.25
#: The posterior objective's initial augmented-Lagrangian penalty (det J's: the objective's
#: default 10). With its exact Hessian the stiffer start costs the Newton solver little and
#: meets the terminal requirement in 3-4 multiplier rounds instead of 8-10.
POSTERIOR_PENALTY = 100.0
#: With ``own`` given, the terminal radius is planned less this many standard deviations of the
#: disturbance after the last decision that moves ``p_T`` (see :meth:`terminal_margin`).
ARRIVAL_SIGMAS = 3.0


@dataclass(frozen=True)
class OptimalController:
    """Exact one-step, receding-horizon and belief-averaged secrecy control (see module doc).

    Parameters
    ----------
    settings : ControllerSettings
        ``alpha``, the box ``D`` and the certainty-equivalent source.
    horizon : int
        Planning window ``H`` (1: the one-step problem P1).
    belief : {"point", "particles", "unscented"}
        Certainty equivalence, or ``E det J`` over the emulated filter's belief (re-centred on the
        certainty-equivalent state).
    samples : int
        Particles drawn (systematic resampling) from the belief for ``belief="particles"``; with
        no more particles than this, all are used with their weights.
    speed_max : float
        Bound on every predicted speed ``||v||`` (``inf``: none).
    terminal_radius : float
        Require the predicted final position within this distance of ``terminal_goal``
        (``inf``: no requirement). Predicted from the agent's own state when ``decide`` is
        given it (``own``), then planned with the radius less :meth:`terminal_margin`; from
        the certainty-equivalent state otherwise.
    terminal_goal : (float, float), optional
        Default: the nominal policy's noise-free end point from the state at the first decision
        (the agent's own state when given).
    node_clearance : float
        No planned position closer than this to any node, metres (a constraint of the
        optimisation; 0: none). Keeps the planner off the jump of ``det J`` at a node.
    max_iter, tol : int, float
        Solver limits (per augmented-Lagrangian round).
    max_rounds : int
        Augmented-Lagrangian rounds at most (with constraints).
    objective : {"det_j", "posterior"}
        The secrecy term: the letter's ``alpha sum_k det J(p_{t+k})`` (default), or minus
        ``alpha`` times the adversary's predicted position bound ``tr([J^{-1}]_pp)`` (m^2) from
        the Bayesian information recursion (:mod:`locsec.control.posterior`), starting from
        the emulated filter's covariance.
    target : {"final", "mean"}
        For ``objective="posterior"``: the bound of the last position the window moves (the
        mission's final position once the window reaches it), or the mean over the window.
        Also which bound ``bound_ratio`` sets.
    final_bound : float
        For ``objective="posterior"``: a secrecy target instead of ``alpha`` (which is then
        unused): the plan is the least-effort one (``min sum ||delta||^2``) whose predicted
        position bound ``sqrt(tr([J^{-1}]_pp))`` (metres, RMSE units) at the last position
        the window moves (the mission's final position once the window reaches it) is at
        least this; a constraint of the augmented Lagrangian. Where it is out of reach, or
        dearer than ``locsec.control.posterior.TARGET_PRICE_MAX`` effort per metre of bound,
        the plan raises the bound as far as that price pays for (best effort) and the decision
        is not converged (``memory["target_met"]`` False). 0: no target.
    mean_bound : float
        The same for the mean of the bounds over the positions the window moves. 0: none.
    bound_ratio : float
        A target relative to the nominal: ``k`` times the no-change plan's own predicted bound
        (the same recursion along the nominal path, predicted at the first decision for the
        whole mission), of the bound ``target`` names, at the window's positions. Not with
        ``final_bound`` or ``mean_bound``. 0: none.
    price_hold : float
        With a secrecy target: hold each run's later decisions to at most ``price_hold`` times
        the price (effort per metre of bound, the target's multiplier) its first decision
        that paid for the target set (a decision that met it at no cost sets no price); a
        later decision that the target would cost more is best effort at that price, as an
        ``alpha`` plan is. Such a decision counts as converged, and ``memory["target_met"]``
        is False. Meant for windows that reach the mission's end (``horizon >= T - 1``): a
        shorter window's first price is that of the bound at its own last position. Not with
        ``solver = "ipopt"``. Without it (0, the default), each decision reaches
        the target again at whatever price, up to ``TARGET_PRICE_MAX``: in closed loop the
        last decisions, short of the target with few steps left, pay 10-40 times the first
        price (measured on the letter), which makes the target dearer in effort than the
        ``alpha`` whose plans reach the same bound. 1: the first price held.
    deviation_max : float
        For ``objective="posterior"``: a per-run deviation budget, metres: every planned
        position within this distance of the nominal twin's (the run of the nominal policy on
        the same random numbers; predicted from the offset this controller's changes made, see
        the module docstring), a constraint of the augmented Lagrangian, as the open-loop bound
        (``locsec bound``) limits it. With a large ``alpha`` the plan then spends the budget on
        the bound as the open-loop optimum does (``inf``: none). Not with ``solver = "ipopt"``.
    solver : {"newton", "spg", "ipopt"}
        Batched projected Newton with the analytic Hessian (default), the first-order spectral
        projected gradient, or CasADi/IPOPT run by run (the slow reference; ``locsec[nlp]``).
    plan_constraints : bool
        With a ``[safety]`` table (``Plant.safety``): carry its keep-out, speed and input
        constraints along every planned step (:mod:`locsec.control.constrained`; not with
        ``solver = "ipopt"``), and report a plan that breaks them by more than 1e-5 as not
        converged. False: plan without them (the rollout's safety filter still makes the
        applied step safe). No effect without safety constraints.
    """

    settings: ControllerSettings = field(default_factory=ControllerSettings)
    horizon: int = 1
    belief: Belief = "point"
    samples: int = 64
    speed_max: float = np.inf
    terminal_radius: float = np.inf
    terminal_goal: tuple[float, float] | None = None
    node_clearance: float = DEFAULT_NODE_CLEARANCE
    objective: Objective = "det_j"
    target: Target = "final"
    final_bound: float = 0.0
    mean_bound: float = 0.0
    bound_ratio: float = 0.0
    price_hold: float = 0.0
    deviation_max: float = np.inf
    max_iter: int = 100
    tol: float = 1e-7
    max_rounds: int = 12
    solver: Literal["newton", "spg", "ipopt"] = "newton"
    plan_constraints: bool = True
    name: str = "exact"

    #: :func:`locsec.sim.rollout.rollout` passes the agent's own state estimate (``own=``).
    uses_own_state: ClassVar[bool] = True

    def __post_init__(self) -> None:
        for key in ("horizon", "samples", "max_iter", "max_rounds"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValidationError(key, value, "must be a positive integer")
        if not isinstance(self.plan_constraints, bool | np.bool_):
            raise ValidationError(
                "plan_constraints", self.plan_constraints, "must be true or false"
            )
        if self.solver not in ("newton", "spg", "ipopt"):
            raise ValidationError("solver", self.solver, "must be 'newton', 'spg' or 'ipopt'")
        if self.objective not in ("det_j", "posterior"):
            raise ValidationError("objective", self.objective, "must be 'det_j' or 'posterior'")
        if self.target not in ("final", "mean"):
            raise ValidationError("target", self.target, "must be 'final' or 'mean'")
        if self.belief not in ("point", "particles", "unscented"):
            raise ValidationError(
                "belief", self.belief, "must be 'point', 'particles' or 'unscented'"
            )
        for key in ("speed_max", "terminal_radius", "tol", "node_clearance"):
            value = float(getattr(self, key))
            if np.isnan(value) or value < 0:
                raise ValidationError(key, value, "must be >= 0 (inf for none)")
        deviation = self.deviation_max
        if isinstance(deviation, bool) or np.isnan(deviation) or deviation <= 0:
            raise ValidationError("deviation_max", deviation, "must be > 0 (inf for none)")
        object.__setattr__(self, "deviation_max", float(deviation))
        if np.isfinite(self.deviation_max) and self.objective != "posterior":
            raise ValidationError("deviation_max", deviation, "is for objective = 'posterior' only")
        if np.isfinite(self.deviation_max) and self.solver == "ipopt":
            raise ValidationError("deviation_max", deviation, "is not with solver = 'ipopt'")
        if not np.isfinite(self.node_clearance):
            raise ValidationError("node_clearance", self.node_clearance, "must be finite")
        for key in ("final_bound", "mean_bound", "bound_ratio"):
            value = getattr(self, key)
            if isinstance(value, bool) or not np.isfinite(value) or value < 0:
                raise ValidationError(key, value, "must be a finite number >= 0 (0: no target)")
            object.__setattr__(self, key, float(value))
            if value > 0 and self.objective != "posterior":
                raise ValidationError(key, value, "is for objective = 'posterior' only")
        hold = self.price_hold
        if (
            isinstance(hold, bool)
            or not isinstance(hold, int | float | np.integer | np.floating)
            or not np.isfinite(hold)
            or (hold != 0 and hold < 1)
        ):
            raise ValidationError("price_hold", hold, "must be 0 (no hold) or a number >= 1")
        object.__setattr__(self, "price_hold", float(hold))
        if hold > 0 and not self.has_target:
            raise ValidationError(
                "price_hold", hold, "needs a secrecy target (final_bound, mean_bound, bound_ratio)"
            )
        if hold > 0 and self.solver == "ipopt":
            raise ValidationError("price_hold", hold, "is not with solver = 'ipopt'")
        if self.bound_ratio > 0 and (self.final_bound > 0 or self.mean_bound > 0):
            raise ValidationError(
                "bound_ratio", self.bound_ratio, "give either bound_ratio or final/mean_bound"
            )
        if self.terminal_goal is not None:
            goal = tuple(float(v) for v in self.terminal_goal)
            if len(goal) != 2:
                raise ValidationError("terminal_goal", self.terminal_goal, "must be [x, y]")
            require_finite("terminal_goal", goal)
            object.__setattr__(self, "terminal_goal", goal)

    @property
    def has_target(self) -> bool:
        """Whether a secrecy target replaces ``alpha`` (``final_bound``, ``mean_bound``,
        ``bound_ratio``)."""
        return self.final_bound > 0 or self.mean_bound > 0 or self.bound_ratio > 0

    # -- the problem at step t ----------------------------------------------------------------
    def _closed_loop(
        self, plant: Plant, t: int, x_ce: FloatArray, nominal: FloatArray, deltas: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """:func:`locsec.control.prediction.closed_loop` for this controller."""
        return closed_loop(plant, t, x_ce, nominal, deltas, self.name)

    def _samples(
        self, x_ce: FloatArray, belief: FilterState | None, rng: RandomSource
    ) -> tuple[FloatArray, FloatArray]:
        """:func:`locsec.control.prediction.belief_samples` of this controller's belief."""
        return belief_samples(self.belief, self.samples, x_ce, belief, rng)

    def build_objective(
        self,
        plant: Plant,
        t: int,
        x_ce: FloatArray,
        nominal: FloatArray,
        rng: RandomSource,
        belief: FilterState | None = None,
        goal: FloatArray | None = None,
        reference: FloatArray | None = None,
        samples: tuple[FloatArray, FloatArray] | None = None,
        own: FloatArray | None = None,
        bound_reference: FloatArray | None = None,
        twin_offset: FloatArray | None = None,
        target_price: FloatArray | None = None,
    ) -> Any:
        """The windowed problem of step ``t`` for every run (see :mod:`.objective`): a
        :class:`WindowObjective`, a :class:`PosteriorObjective`, or either inside a
        :class:`~locsec.control.constrained.PlanConstrainedObjective` (the safety constraints).

        The closed-loop prediction is linearised along the path of the ``reference`` deltas
        ``(R, W, 2)`` (default: zero, the nominal prediction). ``samples`` (the belief samples
        and weights) are drawn from ``belief`` when not given. ``own`` ``(R, 4)``: predict the
        terminal requirement from the agent's own state (see :meth:`decide`).
        ``bound_reference`` ``(R, T+1)``: the nominal's predicted bounds (metres) by step, which
        ``bound_ratio`` multiplies (:meth:`bound_reference`). ``twin_offset`` ``(R, 4)``: the
        offset of the state from the nominal twin's, for ``deviation_max`` (default zero).
        ``target_price`` ``(R, G)``: the targets' price caps (``price_hold``; default
        ``TARGET_PRICE_MAX``).
        """
        runs = x_ce.shape[0]
        if not isinstance(plant.dynamics, DoubleIntegrator):
            # A wheeled robot's state is (x, y, heading, speed): no velocity rows, and the
            # posterior recursion is written for eq. (2).
            if self.objective == "posterior":
                raise ValidationError(
                    "objective", "posterior", "is for the double integrator (eq. (2)) only"
                )
            if np.isfinite(self.speed_max):
                raise ValidationError(
                    "speed_max", self.speed_max, "is for the double integrator (eq. (2)) only"
                )
        steps_left = plant.steps - t
        window = min(self.horizon, steps_left)
        n_cost = min(window, steps_left - 1)  # positions p_{t+2} .. p_{t+n_cost+1}
        ref = np.zeros((runs, window, 2)) if reference is None else reference
        states, sens, trans = self._closed_loop(plant, t, x_ce, nominal, ref)
        points, weights = self._samples(x_ce, belief, rng) if samples is None else samples
        cost = slice(2, n_cost + 2)
        gain = sens[:, cost, :, :2, :]  # (R, K, W, 2, 2)
        plan_free = states[:, cost, :2] - np.einsum("rkicd,rid->rkc", gain, ref)
        # A sample's deviation from x_ce moves through the same closed loop.
        offsets = np.einsum("rkcd,rmd->rmkc", trans[:, cost, :2, :], points - x_ce[:, None, :])
        common = {
            "network": plant.network,
            "plan_free": plan_free,
            "clearance": self.node_clearance + _CLEARANCE_SLACK if self.node_clearance > 0 else 0.0,
        }
        # (rii as Any: objective.py and posterior.py are checked without strict Optional)
        args = (
            plan_free[:, None] + offsets,
            weights,
            gain,
            plant.network.nodes,
            cast(Any, plant.network.rii),
            0.0 if self.has_target else float(self.settings.alpha),  # a target: least effort
        )
        objective: WindowObjective
        if self.objective == "posterior":
            assert isinstance(plant.dynamics, DoubleIntegrator)  # a robot's is refused above
            n_pos = plan_free.shape[1]
            target = np.zeros(n_pos)
            if n_pos:
                target[:] = 1.0 / n_pos if self.target == "mean" else 0.0
                target[-1] = 1.0 if self.target == "final" else target[-1]
            # (Any as above)
            meas_info: Any = (
                None
                if plant.network.sigma is None
                else 1.0 / np.asarray(plant.network.sigma, dtype=float) ** 2
            )
            objective = PosteriorObjective(
                *args,
                **common,
                info0=belief_information(belief),
                first_position=states[:, 1, :2],
                transition=plant.dynamics.a,
                process_noise=np.asarray(plant.dynamics.q, dtype=float),
                meas_info=meas_info,
                target_weights=target,
            )
            if self.has_target and n_pos:
                objective.bound_weights, objective.bound_targets = self._bound_targets(
                    t, n_pos, runs, bound_reference
                )
                objective.bound_price_max = target_price
            if np.isfinite(self.deviation_max) and n_pos:
                offset = np.zeros((runs, 4)) if twin_offset is None else twin_offset
                # The twin's planned positions: the no-change plan less the offset's effect.
                moved = np.einsum("rkcd,rd->rkc", trans[:, cost, :2, :], offset)
                objective.twin_positions = plan_free - moved
                objective.deviation_max = self.deviation_max
        else:
            objective = WindowObjective(*args, **common)
        if np.isfinite(self.speed_max):
            # The velocities the window plans, v_{t+1} .. v_{t+W}: later ones are planned later.
            vgain = sens[:, 1 : window + 1, :, 2:, :]
            objective.free_velocities = states[:, 1 : window + 1, 2:] - np.einsum(
                "rkicd,rid->rkc", vgain, ref
            )
            objective.velocity_gain = vgain
            objective.speed_max = float(self.speed_max)
        # With the agent's own state, no delta of the window moves p_T any more at the last
        # step: nothing is left to plan for arrival there.
        arrival = own is None or steps_left > 1
        if np.isfinite(self.terminal_radius) and arrival:
            fgain = sens[:, -1, :, :2, :]
            final_free = states[:, -1, :2] - np.einsum("ricd,rid->rc", fgain, ref)
            radius = float(self.terminal_radius)
            if own is not None:
                # The agent knows where it is: its own final position through the same
                # linearised closed loop (affine in the initial state for eq. (2)).
                final_free = final_free + np.einsum("rcd,rd->rc", trans[:, -1, :2], own - x_ce)
                radius = max(radius - self.terminal_margin(plant), 0.0)
            objective.final_free = final_free
            objective.final_gain = fgain
            objective.goal = goal
            objective.radius = radius
        if self.objective == "posterior":
            objective.penalty = POSTERIOR_PENALTY
        objective.init_multipliers()
        if self._plans_safety(plant) and self.solver != "ipopt":
            return constrain_plan(objective, plant, t, nominal, states, sens, ref)
        return objective

    def _bound_targets(
        self, t: int, n_pos: int, runs: int, reference: FloatArray | None
    ) -> tuple[FloatArray, FloatArray]:
        """The targets' weights ``(G, K)`` over the window's positions ``p_{t+2} ..`` and their
        values ``(R, G)`` (metres)."""
        final = np.zeros(n_pos)
        final[-1] = 1.0
        mean = np.full(n_pos, 1.0 / n_pos)
        weights, values = [], []
        if self.bound_ratio > 0:
            if reference is None:
                raise ValidationError("bound_ratio", self.bound_ratio, "needs the bound reference")
            w = final if self.target == "final" else mean
            weights.append(w)
            values.append(self.bound_ratio * reference[:, t + 2 : t + 2 + n_pos] @ w)
        if self.final_bound > 0:
            weights.append(final)
            values.append(np.full(runs, self.final_bound))
        if self.mean_bound > 0:
            weights.append(mean)
            values.append(np.full(runs, self.mean_bound))
        return np.stack(weights), np.stack(values, axis=1)

    def bound_reference(
        self,
        plant: Plant,
        t: int,
        x_ce: FloatArray,
        nominal: FloatArray,
        rng: RandomSource,
        belief: FilterState | None,
    ) -> FloatArray:
        """The no-change plan's predicted position bounds ``sqrt(tr([J^{-1}]_pp))`` (metres)
        by step, ``(R, T+1)`` (NaN up to ``p_{t+1}``), from the belief at step ``t``: the
        nominal path's own bound that ``bound_ratio`` multiplies."""
        whole = replace(
            self,
            horizon=plant.steps - t,
            final_bound=0.0,
            mean_bound=0.0,
            bound_ratio=0.0,
            terminal_radius=np.inf,
            speed_max=np.inf,
        )
        objective = whole.build_objective(plant, t, x_ce, nominal, rng, belief)
        runs = x_ce.shape[0]
        out = np.full((runs, plant.steps + 1), np.nan)
        zero = np.zeros((runs, objective.n_deltas, 2))
        bounds = objective.predicted_bounds(zero, np.arange(runs))
        out[:, t + 2 : t + 2 + bounds.shape[1]] = np.sqrt(np.maximum(bounds, 0.0))
        return out

    def terminal_margin(self, plant: Plant) -> float:
        """What the planned terminal radius leaves for the disturbance no decision corrects.

        The last decision that moves ``p_T`` is at ``T - 2`` (``delta_t`` first moves
        ``p_{t+2}``); the disturbances ``w_{T-2}`` and ``w_{T-1}`` come after it, and move
        ``p_T`` with covariance ``[A Q A^T + Q]_pp`` (``A`` the one-step state transition:
        eq. (2)'s ``F``; a robot's Jacobian at rest with heading 0). The margin is
        :data:`ARRIVAL_SIGMAS` times the square root of its largest eigenvalue (eq. (2) with
        the letter's ``Q = 1e-4 I``: 3 sqrt(3e-4) = 0.052 m).
        """
        dyn = plant.dynamics
        q = np.asarray(dyn.q, dtype=float)
        if isinstance(dyn, DoubleIntegrator):
            a = dyn.a
        else:
            assert isinstance(dyn, Unicycle)  # the robots (the bicycle is a Unicycle)
            a = dyn.state_jacobian(np.zeros(4), np.zeros(2))
        cov = (a @ q @ a.T + q)[:2, :2]
        return float(ARRIVAL_SIGMAS * np.sqrt(max(np.linalg.eigvalsh(cov).max(), 0.0)))

    def _plans_safety(self, plant: Plant) -> bool:
        """Whether the plan carries ``plant.safety``'s constraints (``plan_constraints``), on
        the double integrator and on the robots alike (:func:`constrain_plan`)."""
        safety = plant.safety
        return bool(self.plan_constraints and safety is not None and not safety.is_empty)

    # -- the controller --------------------------------------------------------------------
    def decide(
        self,
        plant: Plant,
        t: int,
        x_ce: FloatArray,
        nominal: FloatArray,
        rng: RandomSource,
        memory: Any = None,
        belief: Any = None,
        own: FloatArray | None = None,
    ) -> Decision:
        """The change ``delta_t`` for every run (see :class:`~locsec.control.base.Controller`).

        ``own`` ``(R, 4)``: the agent's own state estimate. Given, the terminal requirement
        (and its default goal) is predicted from it rather than from ``x_ce`` (the agent
        knows where it is; the secrecy terms keep ``x_ce`` and the emulated belief).
        """
        runs = x_ce.shape[0]
        memory = dict(memory or {})
        window = min(self.horizon, plant.steps - t)
        if own is not None:
            own = np.asarray(own, dtype=float)
            if own.shape != np.shape(x_ce):
                raise ValidationError("own", own.shape, f"must have the shape of x_ce {x_ce.shape}")
            require_finite("own", own)
        if np.isfinite(self.terminal_radius) and "goal" not in memory:
            if self.terminal_goal is not None:
                memory["goal"] = np.broadcast_to(np.asarray(self.terminal_goal), (runs, 2))
            else:
                zero = np.zeros((runs, window, 2))
                states, _, trans = self._closed_loop(plant, t, x_ce, nominal, zero)
                goal = states[:, -1, :2]
                if own is not None:  # the nominal's end from where the agent is
                    goal = goal + np.einsum("rcd,rd->rc", trans[:, -1, :2], own - x_ce)
                memory["goal"] = goal
        samples = self._samples(x_ce, belief, rng)
        if self.bound_ratio > 0 and "bound_reference" not in memory:
            memory["bound_reference"] = self.bound_reference(plant, t, x_ce, nominal, rng, belief)
        reference_bounds = memory.get("bound_reference")
        twin_offset = memory.get("twin_offset")
        objective = self.build_objective(
            plant,
            t,
            x_ce,
            nominal,
            rng,
            belief,
            memory.get("goal"),
            samples=samples,
            own=own,
            bound_reference=reference_bounds,
            twin_offset=twin_offset,
            target_price=memory.get("target_price"),
        )
        if objective.n_positions == 0 and not objective.has_constraints:
            memory["previous"] = np.zeros((runs, window, 2))
            if self.has_target:  # no position left to move: nothing to reach
                memory["target_met"] = np.ones(runs, bool)
            return Decision(
                np.zeros((runs, 2)),
                memory,
                np.ones(runs, bool),
                np.zeros((runs, 0, 2)),
                np.zeros(runs, bool),
            )
        previous = memory.get("previous")
        starts = self._starts(objective, previous, runs, window)
        # The posterior objective after the first decision: a warm start from the shifted plan
        # and the previous multipliers, solved once (the det J path stays the 0.4.0 one).
        warm = self.objective == "posterior" and previous is not None and self.solver != "ipopt"
        if warm:
            starts = starts[:1]
            warm_multipliers(objective, memory.get("multipliers"))
            base = getattr(objective, "base", objective)
            if getattr(base, "bound_price_max", None) is not None:  # held: not above the cap
                base.bound_multipliers = np.minimum(base.bound_multipliers, base.bound_price_max)
        found: dict[str, Any] = {}
        delta, _, converged, stuck = self.solve(objective, starts, single=warm, found=found)
        if self.objective == "posterior" and "objective" in found:
            memory["multipliers"] = saved_multipliers(found["objective"])
            held = memory["multipliers"].get("bound_multipliers")
            if self.price_hold > 0 and held is not None:
                memory["target_price"] = held_prices(memory.get("target_price"), held, self)

        # A state-feedback policy with kinks (saturation) makes the prediction piecewise
        # affine: re-linearise along the solution until the plan is the closed loop's. Only
        # the runs whose plan is off are solved again (so no run depends on the others).
        # A wheeled robot's is nonlinear everywhere: locsec.control.sequential's trust region.
        def rebuild(reference: FloatArray, rows: NDArray[np.intp] | None = None) -> Any:
            goal = memory.get("goal")
            if rows is None:
                return self.build_objective(
                    plant, t, x_ce, nominal, rng, belief, goal, reference, samples, own,
                    reference_bounds, twin_offset, memory.get("target_price"),
                )  # fmt: skip
            # Some runs only (a robot's curvature): det J's per-run inputs (a robot plans no
            # posterior, so no belief, bound references, twin offsets or target prices).
            pick = lambda v: None if v is None else v[rows]  # noqa: E731
            return self.build_objective(
                plant, t, x_ce[rows], nominal[rows], rng, None, pick(goal), reference,
                (samples[0][rows], samples[1][rows]), pick(own),
            )  # fmt: skip

        def predict(deltas: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
            return self._closed_loop(plant, t, x_ce, nominal, deltas)

        def restart(part: Any, sub: NDArray[np.intp]) -> FloatArray:
            before = None if previous is None else previous[sub]
            return self._starts(part, before, sub.size, window)

        robot = not isinstance(plant.dynamics, DoubleIntegrator)
        refine = refine_plan if robot and self.solver != "ipopt" else relinearise
        rounds = _REFINE_ROBOT if refine is refine_plan else _RELINEARISE_ROBOT
        rounds, plan_tol = (rounds, 1e-6) if robot else (_RELINEARISE, 1e-9)
        refined = refine(
            objective, delta, converged, stuck, rebuild, predict, self.solve, restart,
            self.settings.d_max, rounds, plan_tol,
        )  # fmt: skip
        delta, converged, stuck, objective = refined[:4]
        states, sens, trans = refined.states, refined.sens, refined.trans
        plan = states[:, 2 : objective.n_positions + 2, :2]
        if self._plans_safety(plant):
            # The independent check: every planned step's exact constraints on the closed loop.
            broken = plan_violation(
                plant.safety, plant, t, nominal, states, delta, objective.n_positions
            )
            converged = converged & (broken <= PLAN_TOL)
        memory["previous"] = delta
        if np.isfinite(self.deviation_max):
            # e_{t+1} = d x_{t+1}/d x_t e_t + d x_{t+1}/d delta_t delta_t (module docstring).
            offset = np.zeros((runs, 4)) if twin_offset is None else twin_offset
            step = np.einsum("rab,rb->ra", sens[:, 1, 0], delta[:, 0])
            memory["twin_offset"] = np.einsum("rab,rb->ra", trans[:, 1], offset) + step
        if self.has_target:
            met = np.ones(runs, bool)
            if getattr(objective, "has_targets", False):
                gap = objective.target_constraints(delta, np.arange(runs))
                met = gap.max(axis=1) <= FEASIBLE
            memory["target_met"] = met
        return Decision(delta[:, 0].copy(), memory, converged, plan, stuck)

    def _starts(
        self, objective: Any, previous: FloatArray | None, runs: int, window: int
    ) -> FloatArray:
        """:func:`locsec.control.multistart.plan_starts` for this controller."""
        return plan_starts(
            objective, previous, runs, window, self.settings.d_max, self.objective == "posterior"
        )

    def solve(
        self,
        objective: Any,
        starts: FloatArray,
        single: bool = False,
        found: dict[str, Any] | None = None,
        box: tuple[FloatArray, FloatArray] | None = None,
    ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], NDArray[np.bool_]]:
        """Solve from every start (all runs at once) with this controller's solver and limits;
        keep each run's best feasible point (:func:`locsec.control.multistart.solve_from_starts`).
        """
        return solve_from_starts(
            objective,
            starts,
            self.solver,
            self.settings.d_max,
            self.max_iter,
            self.tol,
            self.max_rounds,
            single,
            found,
            box,
        )
