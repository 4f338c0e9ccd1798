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
from locsec.resampling import systematic_points

__all__ = ["Belief", "OptimalController"]

FloatArray = NDArray[np.float64]
Belief = Literal["point", "particles", "unscented"]

#: Unscented transform in 4-D with kappa = 1/2: 9 sigma points of equal weight 1/9.
_UT_KAPPA = 0.5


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
        for key in ("speed_max", "terminal_radius", "tol"):
            value = float(getattr(self, key))
            if np.isnan(value) or value < 0:
                raise ValidationError(key, value, "must be >= 0 (inf for none)")
        if self.terminal_goal is not None:
            goal = tuple(float(v) for v in self.terminal_goal)
            if len(goal) != 2:
                raise ValidationError("terminal_goal", self.terminal_goal, "must be [x, y]")
            require_finite("terminal_goal", goal)
            object.__setattr__(self, "terminal_goal", goal)

    # -- the problem at step t ----------------------------------------------------------------
    def _nominal_plan(self, plant: Plant, t: int, x_ce: FloatArray, nominal: FloatArray) -> tuple:
        """Nominal inputs ``(R, L, 2)`` and the predicted nominal states ``(R, L+1, 4)``.

        A state-feedback policy is evaluated along the predicted nominal trajectory (its inputs
        are then held fixed while the deltas are optimised).
        """
        steps_left = plant.steps - t
        plan = np.empty((x_ce.shape[0], steps_left, 2))
        states = np.empty((x_ce.shape[0], steps_left + 1, 4))
        states[:, 0] = x_ce
        plan[:, 0] = nominal
        for k in range(steps_left):
            if k > 0:
                plan[:, k] = plant.policy(t + k, states[:, k])
            states[:, k + 1] = plant.dynamics.step(states[:, k], plan[:, k])
        return plan, states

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
    ) -> WindowObjective:
        """The windowed problem of step ``t`` for every run (see :mod:`.objective`)."""
        dt = plant.dynamics.dt
        steps_left = plant.steps - t
        window = min(self.horizon, steps_left)
        n_cost = min(window, steps_left - 1)  # positions p_{t+2} .. p_{t+n_cost+1}
        plan, mean_states = self._nominal_plan(plant, t, x_ce, nominal)
        samples, weights = self._samples(x_ce, belief, rng)
        # Free (nominal) positions of every sample, from p_t to p_{t+n_cost+1}.
        free = np.empty((*samples.shape[:2], n_cost, 2))
        x = samples
        for k in range(n_cost + 1):
            x = plant.dynamics.step(x, plan[:, None, k])
            if k >= 1:
                free[:, :, k - 1] = x[..., :2]
        k_idx = np.arange(n_cost)[:, None]
        i_idx = np.arange(window)[None, :]
        gain = np.where(i_idx <= k_idx, dt * (k_idx + 1 - i_idx), 0.0)
        objective = WindowObjective(
            free, weights, gain, plant.network.nodes, plant.network.rii, float(self.settings.alpha)
        )
        if np.isfinite(self.speed_max):
            # The velocities the window plans, v_{t+1} .. v_{t+W}: later ones are planned later.
            objective.free_velocities = mean_states[:, 1 : window + 1, 2:]
            objective.velocity_gain = np.tril(np.ones((window, window)))
            objective.speed_max = float(self.speed_max)
            objective.speed_multipliers = np.zeros((x_ce.shape[0], window))
        if np.isfinite(self.terminal_radius):
            objective.final_free = mean_states[:, -1, :2]
            objective.final_gain = np.maximum(dt * (steps_left - 1 - np.arange(window)), 0.0)
            objective.goal = goal
            objective.radius = float(self.terminal_radius)
            objective.terminal_multipliers = np.zeros(x_ce.shape[0])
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
        if np.isfinite(self.terminal_radius) and "goal" not in memory:
            if self.terminal_goal is not None:
                memory["goal"] = np.broadcast_to(np.asarray(self.terminal_goal), (runs, 2))
            else:
                memory["goal"] = self._nominal_plan(plant, t, x_ce, nominal)[1][:, -1, :2]
        objective = self.build_objective(plant, t, x_ce, nominal, rng, belief, memory.get("goal"))
        window = objective.n_deltas
        if objective.gain.shape[0] == 0 and not objective.has_constraints:
            memory["previous"] = np.zeros((runs, window, 2))
            return Decision(np.zeros((runs, 2)), memory, np.ones(runs, bool))
        starts = self._starts(objective, memory.get("previous"), runs, window)
        delta, _, converged = self.solve(objective, starts)
        memory["previous"] = delta
        return Decision(delta[:, 0].copy(), memory, converged)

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
        """Solve from every start (all runs at once); keep each run's best feasible point."""
        n_starts, runs, window, _ = starts.shape
        if self.solver == "ipopt":
            from locsec.control.nlp import solve_ipopt

            return solve_ipopt(objective, starts, self.settings.d_max, max_iter=self.max_iter * 5)
        stacked = _tile_objective(objective, n_starts)
        x0 = starts.reshape(n_starts * runs, window * 2)
        d_max = self.settings.d_max

        def run(start: FloatArray) -> Any:
            if self.solver == "newton":
                return minimize_box_newton(
                    stacked, stacked.hessian, start, -d_max, d_max, self.max_iter, self.tol
                )
            return minimize_box(stacked, start, -d_max, d_max, self.max_iter, self.tol)

        result = run(x0)
        x, converged = result.x, result.converged
        violation = np.zeros(n_starts * runs)
        if stacked.has_constraints:
            for _ in range(self.max_rounds):
                worst = stacked.update_multipliers(x.reshape(-1, window, 2))
                violation = _violation(stacked, x.reshape(-1, window, 2))
                if worst <= 1e-6:
                    break
                stacked.penalty *= 4.0
                result = run(x)
                x, converged = result.x, result.converged
            violation = _violation(stacked, x.reshape(-1, window, 2))
        delta = x.reshape(n_starts, runs, window, 2)
        rows = np.arange(n_starts * runs)
        plain = WindowObjective(
            stacked.free_positions,
            stacked.sample_weights,
            stacked.gain,
            stacked.nodes,
            stacked.rii,
            stacked.alpha,
        )
        value = np.sum(x * x, axis=1) + plain.secrecy_cost(delta.reshape(-1, window, 2), rows)
        # Rank: feasible first (to 1e-6), then by objective.
        score = np.where(violation > 1e-6, np.inf, value).reshape(n_starts, runs)
        score = np.where(np.isinf(score).all(axis=0), violation.reshape(n_starts, runs), score)
        best = np.argmin(score, axis=0)
        pick = (best, np.arange(runs))
        ok = converged.reshape(n_starts, runs)[pick] & (
            violation.reshape(n_starts, runs)[pick] <= 1e-6
        )
        return delta[pick], value.reshape(n_starts, runs)[pick], ok


def _tile_objective(objective: WindowObjective, copies: int) -> WindowObjective:
    """The same problem repeated ``copies`` times along the run axis (one copy per start)."""

    def tile(arr: FloatArray | None) -> FloatArray | None:
        return None if arr is None else np.concatenate([arr] * copies)

    goal = (
        None
        if objective.goal is None
        else np.broadcast_to(objective.goal, (objective.free_positions.shape[0], 2))
    )
    return WindowObjective(
        tile(objective.free_positions),
        tile(objective.sample_weights),
        objective.gain,
        objective.nodes,
        objective.rii,
        objective.alpha,
        tile(objective.free_velocities),
        objective.velocity_gain,
        objective.speed_max,
        tile(objective.final_free),
        objective.final_gain,
        tile(goal),
        objective.radius,
        objective.penalty,
        tile(objective.speed_multipliers),
        tile(objective.terminal_multipliers),
    )


def _violation(objective: WindowObjective, delta: FloatArray) -> FloatArray:
    """Largest constraint violation per row (0 when every constraint holds)."""
    speed, terminal = objective.constraint_values(delta, np.arange(delta.shape[0]))
    out = np.zeros(delta.shape[0])
    if speed is not None:
        out = np.maximum(out, speed.max(axis=1))
    if terminal is not None:
        out = np.maximum(out, terminal)
    return np.maximum(out, 0.0)
