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
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from locsec.adversary import FilterState
from locsec.control.base import ControllerSettings, Decision, Plant
from locsec.control.objective import WindowObjective
from locsec.control.solver import minimize_box, minimize_box_newton
from locsec.errors import ValidationError, require_finite
from locsec.policies import policy_jacobian
from locsec.resampling import systematic_points

__all__ = ["DEFAULT_NODE_CLEARANCE", "Belief", "OptimalController"]

FloatArray = NDArray[np.float64]
Belief = Literal["point", "particles", "unscented"]

#: Unscented transform in 4-D with kappa = 1/2: 9 sigma points of equal weight 1/9.
_UT_KAPPA = 0.5
#: A constraint counts as met within this violation (metres, m/s).
_FEASIBLE = 1e-6
#: Added to the clearance the optimiser enforces, so that a plan met to ``_FEASIBLE`` is still
#: at least ``node_clearance`` from every node.
_CLEARANCE_SLACK = 2e-6
#: Re-linearisations of a state-feedback policy's closed loop at most.
_RELINEARISE = 4
#: Default clearance from every node of a planned position, metres.
DEFAULT_NODE_CLEARANCE = 0.25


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
        (``inf``: no requirement).
    terminal_goal : (float, float), optional
        Default: the nominal policy's noise-free end point from the state at the first decision.
    node_clearance : float
        No planned position closer than this to any node, metres (a constraint of the
        optimisation; 0: none). Keeps the planner off the jump of ``det J`` at a node.
    max_iter, tol : int, float
        Solver limits (per augmented-Lagrangian round).
    max_rounds : int
        Augmented-Lagrangian rounds at most (with constraints).
    solver : {"newton", "spg", "ipopt"}
        Batched projected Newton with the analytic Hessian (default), the first-order spectral
        projected gradient, or CasADi/IPOPT run by run (the slow reference; ``locsec[nlp]``).
    """

    settings: ControllerSettings = field(default_factory=ControllerSettings)
    horizon: int = 1
    belief: Belief = "point"
    samples: int = 64
    speed_max: float = np.inf
    terminal_radius: float = np.inf
    terminal_goal: tuple[float, float] | None = None
    node_clearance: float = DEFAULT_NODE_CLEARANCE
    max_iter: int = 100
    tol: float = 1e-7
    max_rounds: int = 12
    solver: Literal["newton", "spg", "ipopt"] = "newton"
    name: str = "exact"

    def __post_init__(self) -> None:
        for key in ("horizon", "samples", "max_iter", "max_rounds"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValidationError(key, value, "must be a positive integer")
        if self.solver not in ("newton", "spg", "ipopt"):
            raise ValidationError("solver", self.solver, "must be 'newton', 'spg' or 'ipopt'")
        if self.belief not in ("point", "particles", "unscented"):
            raise ValidationError(
                "belief", self.belief, "must be 'point', 'particles' or 'unscented'"
            )
        for key in ("speed_max", "terminal_radius", "tol", "node_clearance"):
            value = float(getattr(self, key))
            if np.isnan(value) or value < 0:
                raise ValidationError(key, value, "must be >= 0 (inf for none)")
        if not np.isfinite(self.node_clearance):
            raise ValidationError("node_clearance", self.node_clearance, "must be finite")
        if self.terminal_goal is not None:
            goal = tuple(float(v) for v in self.terminal_goal)
            if len(goal) != 2:
                raise ValidationError("terminal_goal", self.terminal_goal, "must be [x, y]")
            require_finite("terminal_goal", goal)
            object.__setattr__(self, "terminal_goal", goal)

    # -- the problem at step t ----------------------------------------------------------------
    def _closed_loop(
        self, plant: Plant, t: int, x_ce: FloatArray, nominal: FloatArray, deltas: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The closed loop ``u_k = pi(x_k) + delta_k`` predicted from ``x_ce`` to the mission end.

        ``u_t = nominal + delta_t`` (the nominal input of this step is given); later inputs are
        the policy's reaction to the predicted state. Returns the states ``(R, L+1, 4)``, their
        sensitivities ``d x_{t+k} / d delta_{t+i}`` ``(R, L+1, W, 4, 2)`` and the transitions
        ``d x_{t+k} / d x_t`` ``(R, L+1, 4, 4)``, linearised along this path (exact for an
        open-loop or affine policy).
        """
        dyn, runs = plant.dynamics, x_ce.shape[0]
        steps_left, window = plant.steps - t, deltas.shape[1]
        a, b = dyn.a, dyn.b
        states = np.empty((runs, steps_left + 1, 4))
        sens = np.zeros((runs, steps_left + 1, window, 4, 2))
        trans = np.empty((runs, steps_left + 1, 4, 4))
        states[:, 0] = x_ce
        trans[:, 0] = np.eye(4)
        for k in range(steps_left):
            if k == 0:
                pi, phi = nominal, np.broadcast_to(a, (runs, 4, 4))
            else:
                pi = plant.policy(t + k, states[:, k])
                phi = a + b @ policy_jacobian(plant.policy, t + k, states[:, k])
            u = pi + deltas[:, k] if k < window else pi
            states[:, k + 1] = dyn.step(states[:, k], u)
            sens[:, k + 1] = np.einsum("rab,rwbc->rwac", phi, sens[:, k])
            if k < window:
                sens[:, k + 1, k] += b
            trans[:, k + 1] = phi @ trans[:, k]
        return states, sens, trans

    def _samples(
        self, x_ce: FloatArray, belief: FilterState | None, rng: np.random.Generator
    ) -> tuple[FloatArray, FloatArray]:
        """Belief samples ``(R, M, 4)`` and their weights ``(R, M)``."""
        runs = x_ce.shape[0]
        if self.belief == "point":
            return x_ce[:, None, :], np.ones((runs, 1))
        if belief is None:
            raise ValidationError("belief", self.belief, "needs the emulated filter's particles")
        weights = np.exp(belief.log_weights)
        mean = np.matmul(weights[:, None, :], belief.particles)[:, 0]
        if self.belief == "particles":
            if weights.shape[1] <= self.samples:
                samples, sample_w = belief.particles, weights
            else:
                idx = systematic_points(weights, self.samples, rng)
                samples = np.take_along_axis(belief.particles, idx[..., None], axis=1)
                sample_w = np.full(idx.shape, 1.0 / self.samples)
            return samples + (x_ce - mean)[:, None, :], sample_w
        centred = belief.particles - mean[:, None, :]
        cov = np.einsum("rn,rni,rnj->rij", weights, centred, centred)
        eigval, eigvec = np.linalg.eigh(cov)
        root = eigvec * np.sqrt(np.clip(eigval, 0.0, None) * (4 + _UT_KAPPA))[:, None, :]
        offsets = np.concatenate(
            [np.zeros((runs, 1, 4)), root.transpose(0, 2, 1), -root.transpose(0, 2, 1)], axis=1
        )
        return x_ce[:, None, :] + offsets, np.full((runs, 9), 1.0 / 9.0)

    def build_objective(
        self,
        plant: Plant,
        t: int,
        x_ce: FloatArray,
        nominal: FloatArray,
        rng: np.random.Generator,
        belief: FilterState | None = None,
        goal: FloatArray | None = None,
        reference: FloatArray | None = None,
        samples: tuple[FloatArray, FloatArray] | None = None,
    ) -> WindowObjective:
        """The windowed problem of step ``t`` for every run (see :mod:`.objective`).

        The closed-loop prediction is linearised along the path of the ``reference`` deltas
        ``(R, W, 2)`` (default: zero, the nominal prediction). ``samples`` (the belief samples
        and weights) are drawn from ``belief`` when not given.
        """
        runs = x_ce.shape[0]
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
        objective = WindowObjective(
            plan_free[:, None] + offsets,
            weights,
            gain,
            plant.network.nodes,
            plant.network.rii,
            float(self.settings.alpha),
            plan_free=plan_free,
            clearance=self.node_clearance + _CLEARANCE_SLACK if self.node_clearance > 0 else 0.0,
        )
        if np.isfinite(self.speed_max):
            # The velocities the window plans, v_{t+1} .. v_{t+W}: later ones are planned later.
            vgain = sens[:, 1 : window + 1, :, 2:, :]
            objective.free_velocities = states[:, 1 : window + 1, 2:] - np.einsum(
                "rkicd,rid->rkc", vgain, ref
            )
            objective.velocity_gain = vgain
            objective.speed_max = float(self.speed_max)
        if np.isfinite(self.terminal_radius):
            fgain = sens[:, -1, :, :2, :]
            objective.final_free = states[:, -1, :2] - np.einsum("ricd,rid->rc", fgain, ref)
            objective.final_gain = fgain
            objective.goal = goal
            objective.radius = float(self.terminal_radius)
        objective.init_multipliers()
        return objective

    # -- the controller --------------------------------------------------------------------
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
        runs = x_ce.shape[0]
        memory = dict(memory or {})
        window = min(self.horizon, plant.steps - t)
        if np.isfinite(self.terminal_radius) and "goal" not in memory:
            if self.terminal_goal is not None:
                memory["goal"] = np.broadcast_to(np.asarray(self.terminal_goal), (runs, 2))
            else:
                zero = np.zeros((runs, window, 2))
                memory["goal"] = self._closed_loop(plant, t, x_ce, nominal, zero)[0][:, -1, :2]
        samples = self._samples(x_ce, belief, rng)
        objective = self.build_objective(
            plant, t, x_ce, nominal, rng, belief, memory.get("goal"), samples=samples
        )
        if objective.n_positions == 0 and not objective.has_constraints:
            memory["previous"] = np.zeros((runs, window, 2))
            return Decision(
                np.zeros((runs, 2)),
                memory,
                np.ones(runs, bool),
                np.zeros((runs, 0, 2)),
                np.zeros(runs, bool),
            )
        starts = self._starts(objective, memory.get("previous"), runs, window)
        delta, _, converged, stuck = self.solve(objective, starts)
        # A state-feedback policy with kinks (saturation) makes the prediction piecewise
        # affine: re-linearise along the solution until the plan is the closed loop's.
        for _ in range(_RELINEARISE):
            states = self._closed_loop(plant, t, x_ce, nominal, delta)[0]
            plan = states[:, 2 : objective.n_positions + 2, :2]
            linear = objective.plan_positions(delta, np.arange(runs))
            if np.max(np.abs(plan - linear), initial=0.0) <= 1e-9:
                break
            objective = self.build_objective(
                plant, t, x_ce, nominal, rng, belief, memory.get("goal"), delta, samples
            )
            delta, _, converged, stuck = self.solve(
                objective,
                np.concatenate(
                    [delta[None], self._starts(objective, memory.get("previous"), runs, window)]
                ),
            )
        else:
            states = self._closed_loop(plant, t, x_ce, nominal, delta)[0]
            plan = states[:, 2 : objective.n_positions + 2, :2]
            linear = objective.plan_positions(delta, np.arange(runs))
            converged = converged & (np.max(np.abs(plan - linear), axis=(1, 2)) <= 1e-9)
        memory["previous"] = delta
        return Decision(delta[:, 0].copy(), memory, converged, plan, stuck)

    def _starts(
        self, objective: WindowObjective, previous: FloatArray | None, runs: int, window: int
    ) -> FloatArray:
        """Starting points ``(5, R, W, 2)``: the shifted previous solution, the origin, and the
        Taylor step (the minimiser of the linearised objective in the box) scaled by 1, 1/2, 2.

        The problem is not convex; a few starts, solved together, find better local optima.
        """
        zero = np.zeros((runs, window, 2))
        _, grad0 = objective(zero.reshape(runs, -1), np.arange(runs))
        d_max = self.settings.d_max
        taylor = -0.5 * grad0.reshape(runs, window, 2)
        shifted = zero.copy()
        if previous is not None and previous.shape[1] > 1:
            keep = min(window, previous.shape[1] - 1)
            shifted[:, :keep] = previous[:, 1 : keep + 1]
        scaled = [np.clip(f * taylor, -d_max, d_max) for f in (1.0, 0.5, 2.0)]
        return np.stack([shifted, zero, *scaled])

    def solve(self, objective: WindowObjective, starts: FloatArray) -> tuple[FloatArray, ...]:
        """Solve from every start (all runs at once); keep each run's best feasible point.

        Returns the deltas ``(R, W, 2)``, the objective values, and per run whether the kept
        point converged (optimality measure below ``tol`` and every constraint met to 1e-6)
        and whether its line search got stuck.
        """
        n_starts, runs, window, _ = starts.shape
        if self.solver == "ipopt":
            from locsec.control.nlp import solve_ipopt

            delta, value, ok = solve_ipopt(
                objective, starts, self.settings.d_max, max_iter=self.max_iter * 5
            )
            return delta, value, ok, np.zeros(runs, bool)
        stacked = objective.tile(n_starts)
        x0 = starts.reshape(n_starts * runs, window * 2)
        d_max = self.settings.d_max

        def run(start: FloatArray) -> Any:
            if self.solver == "newton":
                return minimize_box_newton(
                    stacked, stacked.hessian, start, -d_max, d_max, self.max_iter, self.tol
                )
            return minimize_box(stacked, start, -d_max, d_max, self.max_iter, self.tol)

        result = run(x0)
        x = result.x
        complementarity = np.zeros(x.shape[0])
        if stacked.has_constraints:
            complementarity = stacked.complementarity(x.reshape(-1, window, 2))
            previous = np.full(x.shape[0], np.inf)
            for _ in range(self.max_rounds):
                violation = stacked.update_multipliers(x.reshape(-1, window, 2))
                measure = np.maximum(violation, complementarity)
                if np.max(measure, initial=0.0) <= _FEASIBLE:
                    break
                # Raise the penalty only of the rows whose measure did not fall enough.
                slow = (measure > _FEASIBLE) & (measure > 0.25 * previous)
                stacked.penalty = np.where(slow, 4.0 * stacked.penalty, stacked.penalty)
                previous = measure
                result = run(x)
                x = result.x
                complementarity = stacked.complementarity(x.reshape(-1, window, 2))
        violation = stacked.violation(x.reshape(-1, window, 2))
        delta = x.reshape(n_starts, runs, window, 2)
        rows = np.arange(n_starts * runs)
        value = stacked.value(delta.reshape(-1, window, 2), rows)
        # Rank: feasible first, then by objective.
        score = np.where(violation > _FEASIBLE, np.inf, value).reshape(n_starts, runs)
        score = np.where(np.isinf(score).all(axis=0), violation.reshape(n_starts, runs), score)
        best = np.argmin(score, axis=0)
        pick = (best, np.arange(runs))
        kkt = np.maximum(violation, complementarity) <= _FEASIBLE
        ok = (result.converged & kkt).reshape(n_starts, runs)[pick]
        stuck = result.stuck.reshape(n_starts, runs)[pick]
        return delta[pick], value.reshape(n_starts, runs)[pick], ok, stuck
