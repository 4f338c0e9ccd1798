r"""The bound of what is possible: the open-loop optimum of the adversary's posterior bound.

Every secrecy result is shown per run (a run's deviation: its largest distance
``max_t ||p_t - p_t^nom||`` from its nominal twin) against this frontier: the largest posterior
position bound any path of the mission can give the adversary at a per-run deviation budget,
with and without the requirement to arrive.

The problem
-----------
Plant: ``scenario.build_plant()``: the network, the double integrator of eq. (2)
(``x_{t+1} = A x_t + B u_t``, ``A = [[I, dt I], [0, I]]``, ``B = [0; I]``), the nominal policy
``pi`` and ``T = steps``; start state ``x_0 = scenario.start``.

*Nominal path.* The noise-free closed loop of the nominal policy
(:func:`locsec.models.mission.nominal_path`): ``x^nom_{t+1} = A x^nom_t + B pi_t(x^nom_t)``, with
its inputs ``pi^nom_t = pi_t(x^nom_t)``.

*Decision variables.* The input changes ``delta_0 .. delta_{T-1}`` applied open loop on the
nominal inputs, ``u_t = pi^nom_t + delta_t``, and the noise-free path of eq. (2). (For a
state-feedback nominal the closed loop ``u_t = pi_t(x_t) + delta'_t`` reaches the same set of
paths: ``delta'_t = delta_t + pi^nom_t - pi_t(x_t)`` is a bijection along a path.) The position
offsets ``y_t = p_t - p^nom_t`` are ``y_0 = y_1 = 0`` and
``y_t = dt sum_{s=0}^{t-2} (t-1-s) delta_s``: a triangular bijection between
``(delta_0 .. delta_{T-2})`` and ``(y_2 .. y_T)`` with diagonal ``dt I``, inverted exactly by
``delta_t = (y_{t+2} - 2 y_{t+1} + y_t) / dt``. ``delta_{T-1}`` moves no position of the mission
and is 0 in every answer. The problem is solved in the offsets (its constraints are discs
there); the deltas are reported.

*Objective.* The adversary's posterior Cramer-Rao bound along the path with the drawn prior
(Bayesian): ``J_0 = P_0^{-1}``, ``P_0 = diag(adversary.prior_std^2)``, and the recursion of
Tichavsky, Muravchik and Nehorai (1998),
``J_{t+1} = (Q + A J_t^{-1} A^T)^{-1} + blockdiag(M(p_{t+1}), 0)``, ``M(p)`` the position FIM of
the filter's likelihood (range: ``sum_j u_j u_j^T / sigma_j^2``; sensor models:
:meth:`~locsec.models.network.Network.measurement_fim`), no measurement at ``t = 0``
(:func:`locsec.core.information.position_pcrb`: the adversary knows the applied input, the filter's
default). In RMSE units, ``b_t = sqrt(tr([J_t^{-1}]_pp))`` (metres):

- ``target="final"``: maximise ``b_T``;
- ``target="mean"``: maximise ``(1/T) sum_{t=1}^{T} b_t``.

Ratios are against the nominal path's own value (``b_opt / b_nominal``).

*Constraints.* ``||p_t - p^nom_t|| <= d`` at every ``t = 0..T`` (the per-run deviation budget
``d``); optionally ``||p_T - p^nom_T|| <= R`` (``arrive_within``); and, for ``t = 2..T`` (the
positions the deltas move), ``||p_t - q_j|| >= c`` from every node (``node_clearance``, default
the controllers' :data:`~locsec.control.optimal.DEFAULT_NODE_CLEARANCE`, 0.25 m: the range FIM
is singular at a node). A scenario with a ``[safety]`` table (keep-out zones, speed or input
limits) is refused, naming the field: those constraints are not part of this bound. So are
uncertain nodes (``network.position_std``, ``candidates``) and the wheeled robots
(``dynamics.kind``): the recursion is eq. (2)'s with known nodes.

Solver
------
Each (target, budget, with or without arrival) is solved in the scaled offsets ``z = y / d``
(unit discs) from several starts:

- *swept* starts: the nominal path (``z = 0``) and ``starts`` random points in the discs (drawn
  once from ``seed``), each first improved by a global search one step at a time (each moved
  position in turn goes to the best of 16 directions at the full and half radius, the centre,
  or 16 points just outside the clearance of each node within reach, the others held; one
  batched evaluation per step, up to 3 passes): the landscape has
  many local optima (60 local solves from random points at 16 m found about 40 different ones,
  the best twice), while the sweep then the local solver reached that best one from 4 of 5
  starts (the nominal path, four compass directions);
- *warm* starts as they are: the previous, smaller budget's optimum (the same path, feasible
  here) and that optimum stretched to this budget, the other target's optimum at this budget,
  and the optimum without arrival (for the problem with it);
- once every problem of a budget is solved, each answer that does better on another problem
  than that problem's own (an answer with arrival is feasible without it, a target's path is
  feasible for the other target) starts its local solver again: no frontier ends below a path
  another problem found.

At small budgets the optima touch a node's clearance (the letter at 2 m: 0.25 m from node
(5, 3)), so there the frontier depends on ``node_clearance``.

From every start at once, the local solver is an augmented Lagrangian on the nodes' clearance
around the project's batched projected Newton solver
(:func:`locsec.control.solver.minimize_box_newton`) in polar coordinates of each disc,
``z_k = rho_k s_k (cos theta_k, sin theta_k)``, ``0 <= s_k <= 1`` (the discs become a box), with
the exact gradient (the adjoint of the recursion,
:func:`locsec.core.information.position_pcrb_gradient`) and the forward difference of that gradient
as Hessian. The best feasible point of all, the starts included (so the frontier never
decreases with the budget), is kept. Its optimality is measured independently of that solver,
in the original variables: the KKT residual ``||grad F + sum_i lambda_i grad h_i||_inf`` of
``F = -b / b_nominal`` in ``z``, with non-negative multipliers fitted by NNLS on the active
constraints ``h_i`` (discs and clearance within ``1e-6 d`` of their bound), or the constraint
violation over ``d`` if larger. ``converged`` is the solver's own test (projected gradient
below ``1e-10``, clearance kept) *and* that residual below :data:`KKT_TOL`.

(SciPy's SLSQP from the same starts reached the same optima on the letter at 6.5 and 16 m, but
on a loaded 2-core machine each of its iterations cost 13 to 30 ms instead of 0.26 ms, OpenBLAS
threads waiting for a core; ``OPENBLAS_NUM_THREADS=1`` removes that. The batched Newton solver
needs no BLAS threads.)

With ``ipopt=True`` every problem is solved again by IPOPT (CasADi, exact Hessian) from the same
starts (those given to the local solver, after the sweep), written independently: the deltas as
variables, the path by eq. (2) from the start state, the recursion in information form
(:func:`locsec.control.nlp.symbolic_information_step`), the constraints as quadratic
inequalities; and once more started at each optimum, where it stays if that is a local optimum
(:meth:`MissionBound.ipopt_confirmation`). IPOPT's answers are evaluated by
:func:`locsec.core.information.position_pcrb` along their own paths.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import nnls

from locsec.config.scenario import Scenario
from locsec.control.optimal import DEFAULT_NODE_CLEARANCE
from locsec.control.solver import minimize_box_newton
from locsec.core.information import position_pcrb, position_pcrb_gradient
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.mission import nominal_path
from locsec.models.network import Network

__all__ = [
    "DEFAULT_DEVIATIONS",
    "DEFAULT_STARTS",
    "KKT_TOL",
    "TARGETS",
    "BoundPoint",
    "MissionBound",
    "mission_bound",
]

FloatArray = NDArray[np.float64]

#: The two objectives: the bound at the mission's end, or its mean over ``t = 1..T``.
TARGETS = ("final", "mean")
#: Deviation budgets (metres) of ``locsec bound``: fine enough to draw the frontier, and the
#: budgets of the issue's independent computation (6.5, 16, 25, 61 m).
DEFAULT_DEVIATIONS = (0.0, 2.5, 5.0, 6.5, 10.0, 16.0, 20.0, 25.0, 30.0, 40.0, 61.0)
#: Random starts per problem besides the structured ones (on the letter's default grid with
#: arrival within 1 m, 8 changed no optimum by more than 2e-15 and took 5.7 times the CPU time).
DEFAULT_STARTS = 0
#: ``converged`` needs the KKT residual (scaled variables, ratio units) below this.
KKT_TOL = 1e-6
#: A point is feasible within this violation of a constraint (metres).
FEASIBLE = 1e-7
#: A constraint is active within this fraction of the budget from its bound.
_ACTIVE = 1e-6
#: Directions per ring of the step-by-step sweep that improves the swept starts
#: (:func:`_sweep`), and its passes at most.
_SWEEP_ANGLES = 16
_SWEEP_CYCLES = 3
#: The local solver: projected-gradient tolerance of the Newton solver (polar coordinates,
#: ratio units), forward-difference step of its Hessian, and the augmented Lagrangian's first
#: penalty (per m^2) and rounds at most.
_NEWTON_TOL = 1e-10
_HESSIAN_STEP = 1e-5
_AL_PENALTY = 10.0
_AL_ROUNDS = 8


# -- the result ------------------------------------------------------------------------------
@dataclass(frozen=True)
class BoundPoint:
    """The optimum of one problem: a target at a deviation budget, with or without arrival.

    Attributes
    ----------
    target : {"final", "mean"}
    deviation : float
        The budget ``d`` (m).
    arrive_within : float or None
        ``R`` (m), or None: no arrival requirement.
    path : ndarray, shape (T+1, 2)
        The optimal noise-free positions.
    deltas : ndarray, shape (T, 2)
        Its input changes (``delta_{T-1} = 0``).
    bound, ratio : float
        The target's value (m) and its ratio to the nominal path's.
    final_bound, mean_bound : float
        Both measures of this path (m): the final bound of the mean-optimal path and vice versa.
    final_ratio, mean_ratio : float
        The same over the nominal path's.
    max_deviation : float
        The achieved ``max_t ||p_t - p^nom_t||`` (m).
    final_offset : float
        ``||p_T - p^nom_T||`` (m).
    effort : float
        ``sum_t ||delta_t||^2``.
    converged : bool
        SLSQP succeeded and the KKT residual is below :data:`KKT_TOL`.
    kkt_residual : float
        The independent optimality measure of the module docstring.
    best_start : str
        The start the optimum came from.
    ipopt_bound, ipopt_ratio : float or None
        IPOPT's optimum from the same starts (``ipopt=True``), evaluated by
        :func:`locsec.core.information.position_pcrb` along its path.
    ipopt_converged : bool or None
        Whether IPOPT reported success for its best feasible point.
    ipopt_at_optimum : float or None
        The ratio IPOPT reaches started at this optimum (equal to ``ratio`` where IPOPT
        confirms it as a local optimum).
    """

    target: str
    deviation: float
    arrive_within: float | None
    path: FloatArray
    deltas: FloatArray
    bound: float
    ratio: float
    final_bound: float
    mean_bound: float
    final_ratio: float
    mean_ratio: float
    max_deviation: float
    final_offset: float
    effort: float
    converged: bool
    kkt_residual: float
    best_start: str
    ipopt_bound: float | None = None
    ipopt_ratio: float | None = None
    ipopt_converged: bool | None = None
    ipopt_at_optimum: float | None = None

    def to_json(self) -> dict[str, Any]:
        """A JSON-able dict (arrays as nested lists)."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["path"] = self.path.tolist()
        out["deltas"] = self.deltas.tolist()
        return out


@dataclass(frozen=True)
class MissionBound:
    """The frontiers of :func:`mission_bound`.

    Attributes
    ----------
    scenario : str
        The scenario's name.
    deviations : tuple of float
        The budgets (m), increasing.
    arrive_within : float or None
        ``R`` of the problems with arrival (None: only those without).
    targets : tuple of str
    node_clearance : float
    starts, seed : int
        Random starts per problem and their seed.
    nominal_path : ndarray, shape (T+1, 2)
    nominal_final, nominal_mean : float
        The nominal path's final and mean bounds (m).
    points : tuple of BoundPoint
        One per target, budget and arrival mode (:meth:`frontier` selects).
    wall_seconds : float
    ipopt : bool
        Whether IPOPT solved every problem too.
    """

    scenario: str
    deviations: tuple[float, ...]
    arrive_within: float | None
    targets: tuple[str, ...]
    node_clearance: float
    starts: int
    seed: int
    nominal_path: FloatArray
    nominal_final: float
    nominal_mean: float
    points: tuple[BoundPoint, ...]
    wall_seconds: float = 0.0
    ipopt: bool = False

    def frontier(self, target: str = "final", arrive: bool = False) -> tuple[BoundPoint, ...]:
        """The points of one target, with (``arrive``) or without arrival, by budget."""
        if target not in self.targets:
            raise ValidationError("target", target, f"must be one of {', '.join(self.targets)}")
        if arrive and self.arrive_within is None:
            raise ValidationError("arrive", arrive, "no problem with arrival was solved")
        want = self.arrive_within if arrive else None
        return tuple(p for p in self.points if p.target == target and p.arrive_within == want)

    @property
    def converged(self) -> bool:
        """Every point converged."""
        return all(p.converged for p in self.points)

    def ipopt_agreement(self) -> float | None:
        """``max |ratio - ipopt_ratio| / ipopt_ratio`` over the points (None without IPOPT)."""
        pairs = [(p.ratio, p.ipopt_ratio) for p in self.points if p.ipopt_ratio is not None]
        if not pairs:
            return None
        return max(abs(a - b) / b for a, b in pairs)

    def ipopt_confirmation(self) -> float | None:
        """``max |ratio - ipopt_at_optimum| / ratio``: how far IPOPT moves from our optima
        when started there (0: it confirms each as a local optimum; None without IPOPT)."""
        pairs = [(p.ratio, p.ipopt_at_optimum) for p in self.points if p.ipopt_at_optimum]
        if not pairs:
            return None
        return max(abs(a - b) / a for a, b in pairs)

    def to_json(self) -> dict[str, Any]:
        """Everything but the wall time, JSON-able (same seed: same dict)."""
        return {
            "scenario": self.scenario,
            "deviations": list(self.deviations),
            "arrive_within": self.arrive_within,
            "targets": list(self.targets),
            "node_clearance": self.node_clearance,
            "starts": self.starts,
            "seed": self.seed,
            "kkt_tol": KKT_TOL,
            "converged": self.converged,
            "ipopt": self.ipopt,
            "ipopt_agreement": self.ipopt_agreement(),
            "ipopt_confirmation": self.ipopt_confirmation(),
            "nominal_path": self.nominal_path.tolist(),
            "nominal_final_bound": self.nominal_final,
            "nominal_mean_bound": self.nominal_mean,
            "points": [p.to_json() for p in self.points],
        }


# -- the mission -----------------------------------------------------------------------------
@dataclass(frozen=True)
class _Mission:
    """The checked plant and nominal path of one scenario, with the objective's evaluation."""

    network: Network
    dynamics: DoubleIntegrator
    prior_std: FloatArray
    start: FloatArray
    nominal_states: FloatArray  # (T+1, 4)
    nominal_inputs: FloatArray  # (T, 2)
    clearance: float

    @property
    def steps(self) -> int:
        return self.nominal_inputs.shape[0]

    @property
    def nominal(self) -> FloatArray:
        return self.nominal_states[:, :2]

    def positions(self, offsets: FloatArray) -> FloatArray:
        """Paths ``(R, T+1, 2)`` from offsets ``(R, T-1, 2)`` of ``p_2 .. p_T``."""
        pos = np.repeat(self.nominal[None], offsets.shape[0], axis=0)
        pos[:, 2:] += offsets
        return pos

    def bounds(self, offsets: FloatArray) -> FloatArray:
        """``b_t`` ``(R, T+1)`` along the paths of ``offsets`` ``(R, T-1, 2)``."""
        return position_pcrb(self.positions(offsets), self.network, self.dynamics, self.prior_std)

    def evaluate(self, offsets: FloatArray, target: str) -> tuple[FloatArray, FloatArray]:
        """The target's value ``(R,)`` and its gradient in the offsets ``(R, T-1, 2)``."""
        weights = np.zeros((offsets.shape[0], self.steps + 1))
        if target == "final":
            weights[:, -1] = 1.0
        else:
            weights[:, 1:] = 1.0 / self.steps
        bounds, grad = position_pcrb_gradient(
            self.positions(offsets), self.network, self.dynamics, weights, self.prior_std
        )
        return (bounds * weights).sum(axis=1), grad[:, 2:]

    def deltas(self, offsets: FloatArray) -> FloatArray:
        """The input changes ``(T, 2)`` of offsets ``(T-1, 2)``: the module docstring's inverse."""
        y = np.concatenate([np.zeros((2, 2)), offsets])  # y_0 .. y_T
        out = np.zeros((self.steps, 2))
        out[:-1] = (y[2:] - 2.0 * y[1:-1] + y[:-2]) / self.dynamics.dt
        return out


def _target_value(bounds: FloatArray, target: str) -> FloatArray:
    """The target from bounds ``(..., T+1)``."""
    return bounds[..., -1] if target == "final" else bounds[..., 1:].mean(axis=-1)


# -- one problem -----------------------------------------------------------------------------
@dataclass(frozen=True)
class _Problem:
    """One target at one budget: the free steps' radii and the scaled constraints."""

    mission: _Mission
    target: str
    radii: FloatArray  # (T-1,) of p_2 .. p_T
    scale: float  # the budget d > 0
    reference: float  # the nominal path's target value

    @property
    def free(self) -> NDArray[np.bool_]:
        return self.radii > 0.0

    def offsets(self, z: FloatArray) -> FloatArray:
        """Offsets ``(T-1, 2)`` of the free steps' scaled offsets ``z`` (flat)."""
        y = np.zeros((self.radii.size, 2))
        y[self.free] = self.scale * z.reshape(-1, 2)
        return y

    def value(self, z: FloatArray) -> FloatArray:
        """The target's value (m) of scaled offsets ``(K, 2 n_free)``, batched: ``(K,)``."""
        y = np.zeros((z.shape[0], self.radii.size, 2))
        y[:, self.free] = self.scale * z.reshape(z.shape[0], -1, 2)
        return _target_value(self.mission.bounds(y), self.target)

    def shortfall(self, z: FloatArray) -> FloatArray:
        """How far each of scaled offsets ``(K, 2 n_free)`` comes inside the nodes' clearance,
        summed over steps and nodes (m, 0 where it keeps it), ``(K,)``."""
        if self.mission.clearance <= 0:
            return np.zeros(z.shape[0])
        p = self.mission.nominal[2:][self.free] + self.scale * z.reshape(z.shape[0], -1, 2)
        dist = np.linalg.norm(p[:, :, None, :] - self.mission.network.nodes, axis=-1)
        return np.maximum(0.0, self.mission.clearance - dist).sum(axis=(1, 2))

    def objective(self, z: FloatArray) -> tuple[float, FloatArray]:
        """``F(z) = -b / b_nominal`` and its gradient."""
        value, grad = self.mission.evaluate(self.offsets(z)[None], self.target)
        g = -self.scale * grad[0, self.free] / self.reference
        return -float(value[0]) / self.reference, g.ravel()

    def _node_offsets(self, zz: FloatArray) -> FloatArray:
        """``p_t - q_j`` ``(k, S, 2)`` of the free steps."""
        p = self.mission.nominal[2:][self.free] + self.scale * zz
        return p[:, None, :] - self.mission.network.nodes[None]

    def violation(self, z: FloatArray) -> float:
        """The largest constraint violation (m)."""
        zz = z.reshape(-1, 2)
        worst = np.max(self.scale * np.linalg.norm(zz, axis=1) - self.radii[self.free])
        if self.mission.clearance > 0:
            dist = np.linalg.norm(self._node_offsets(zz), axis=-1)
            worst = max(worst, float(np.max(self.mission.clearance - dist)))
        return max(0.0, float(worst))

    def project(self, z: FloatArray) -> FloatArray:
        """``z`` with each step pulled radially into its disc (rounding of the solver)."""
        zz = z.reshape(-1, 2).copy()
        rho = self.radii[self.free] / self.scale
        norm = np.linalg.norm(zz, axis=1)
        over = norm > rho
        zz[over] *= (rho[over] / norm[over])[:, None]
        return zz.ravel()

    def kkt_residual(self, z: FloatArray) -> float:
        """Stationarity of the Lagrangian with NNLS multipliers on the active constraints
        (scaled variables, ratio units), or the violation over ``d`` if larger."""
        _, g = self.objective(z)
        zz = z.reshape(-1, 2)
        k = zz.shape[0]
        columns = []
        rho = self.radii[self.free] / self.scale
        norm = np.linalg.norm(zz, axis=1)
        for i in np.flatnonzero(norm >= rho - _ACTIVE * rho):
            col = np.zeros((k, 2))
            col[i] = zz[i] / norm[i]  # d/dz of ||z_i|| - rho_i
            columns.append(col.ravel())
        if self.mission.clearance > 0:
            diff = self._node_offsets(zz)
            dist = np.linalg.norm(diff, axis=-1)
            for i, j in np.argwhere(dist <= self.mission.clearance + _ACTIVE * self.scale):
                col = np.zeros((k, 2))
                col[i] = -diff[i, j] / dist[i, j]  # d/dz of (c - ||p - q||) / d
                columns.append(col.ravel())
        stationarity = float(np.max(np.abs(g)))
        if columns:
            a = np.stack(columns, axis=1)
            lam, _ = nnls(a, -g)
            stationarity = float(np.max(np.abs(g + a @ lam)))
        return max(stationarity, self.violation(z) / self.scale)


@dataclass(frozen=True)
class _Solved:
    z: FloatArray
    value: float
    converged: bool
    kkt: float
    start: str


def _ring(angles: int) -> FloatArray:
    """The sweep's candidate points in the unit disc ``(K, 2)``: ``angles`` directions at
    radii 1 and 1/2, and the centre."""
    a = 2.0 * np.pi * np.arange(angles) / angles
    circle = np.stack([np.cos(a), np.sin(a)], axis=-1)
    return np.concatenate([circle, 0.5 * circle, np.zeros((1, 2))])


def _sweep(problem: _Problem, z0: FloatArray, cycles: int = _SWEEP_CYCLES) -> FloatArray:
    """A global search one step at a time: each moved position in turn goes to the best of its
    :func:`_sweep_candidates` with the others held (:func:`_sweep_score`: paths that keep the
    nodes' clearance first), one batched evaluation per step, for ``cycles`` passes
    (alternating direction) or until a pass gains nothing. Its answer starts the local
    solver."""
    candidates = _sweep_candidates(problem)
    z = z0.reshape(-1, 2).copy()
    current = _sweep_score(problem, z.ravel()[None])[0]
    for cycle in range(cycles):
        before = current
        order = range(z.shape[0]) if cycle % 2 == 0 else range(z.shape[0] - 1, -1, -1)
        for k in order:
            trial = np.repeat(z[None], candidates[k].shape[0], axis=0)
            trial[:, k] = candidates[k]
            scores = _sweep_score(problem, trial.reshape(trial.shape[0], -1))
            best = int(np.argmax(scores))
            if scores[best] > current:
                current, z = scores[best], trial[best]
        if current <= before + 1e-9 * abs(before):
            break
    return z.ravel()


def _sweep_candidates(problem: _Problem) -> list[FloatArray]:
    """Each moved step's candidates (scaled offsets ``(K_k, 2)``): :func:`_ring` in its disc,
    and points just outside the clearance of every node within reach, in 16 directions around
    it, that lie in the disc (the bound grows towards a node, where the range information is
    singular: at small budgets optima hug a node's clearance)."""
    ring = _ring(_SWEEP_ANGLES)
    rho = problem.radii[problem.free] / problem.scale
    out = [r * ring for r in rho]
    c = problem.mission.clearance
    if c <= 0:
        return out
    a = 2.0 * np.pi * np.arange(_SWEEP_ANGLES) / _SWEEP_ANGLES
    around = (c + FEASIBLE) * np.stack([np.cos(a), np.sin(a)], axis=-1)  # (A, 2) m
    nominal = problem.mission.nominal[2:][problem.free]
    for k, (p, r) in enumerate(zip(nominal, problem.radii[problem.free], strict=True)):
        points = (problem.mission.network.nodes[:, None] + around - p).reshape(-1, 2)
        inside = np.linalg.norm(points, axis=1) <= r
        out[k] = np.concatenate([out[k], points[inside] / problem.scale])
    return out


def _sweep_score(problem: _Problem, z: FloatArray) -> FloatArray:
    """The target's value where the clearance is kept; below every such value, minus the
    shortfall elsewhere (so that a start too close to a node is first moved out)."""
    short = problem.shortfall(z)
    return np.where(short > 0, -1e9 - short, problem.value(z))


def _solve(
    problem: _Problem, swept: dict[str, FloatArray], warm: dict[str, FloatArray], max_iter: int
) -> tuple[_Solved, dict[str, FloatArray]]:
    """The local solver from every start (the ``swept`` ones after :func:`_sweep`, the
    ``warm`` ones as they are); the best feasible point, the starts themselves included (so
    the frontier never decreases with the budget). Returns it and the starts the local solver
    was given (for IPOPT)."""
    starts = {name: _sweep(problem, z0) for name, z0 in swept.items()} | warm
    names = list(starts)
    z0 = np.stack([starts[k] for k in names])
    z, ok = _polish(problem, z0, max_iter)
    z = np.stack([problem.project(row) for row in z])
    best: _Solved | None = None
    polished = zip(z, ok, names, strict=True)
    unchanged = zip(z0, [False] * len(names), names, strict=True)
    for point, success, name in [*polished, *unchanged]:
        if problem.violation(point) > FEASIBLE:
            continue
        value = float(problem.value(point[None])[0])
        if best is None or value > best.value:
            best = _Solved(point, value, bool(success), math.nan, name)
    if best is None:
        raise ValidationError(
            "node_clearance",
            problem.mission.clearance,
            f"no start led to a path that keeps it from every node (budget {problem.scale:g} m)",
        )
    kkt = problem.kkt_residual(best.z)
    return _Solved(best.z, best.value, best.converged and kkt <= KKT_TOL, kkt, best.start), starts


def _unreachable(problem: _Problem) -> str | None:
    """Why no path of the problem keeps the clearance, if a step's whole disc lies inside a
    node's clearance (checked before solving); None otherwise."""
    mission = problem.mission
    dist = np.linalg.norm(mission.nominal[2:, None] - mission.network.nodes, axis=-1)  # (T-1, S)
    inside = dist + problem.radii[:, None] < mission.clearance
    if not inside.any():
        return None
    k, j = (int(i) for i in np.argwhere(inside)[0])
    return (
        f"no path within the budget keeps it from every node: at t = {k + 2} the nominal "
        f"position is {dist[k, j]:.3g} m from node {j}, and the budget there is "
        f"{problem.radii[k]:g} m"
    )


def _polish(
    problem: _Problem, z0: FloatArray, max_iter: int
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Local optima from starts ``z0`` ``(K, 2 n_free)``, all at once: an augmented Lagrangian
    on the nodes' clearance around the batched projected Newton solver of
    :func:`locsec.control.solver.minimize_box_newton` in polar coordinates of each disc,
    ``z_k = rho_k s_k (cos theta_k, sin theta_k)`` with ``0 <= s_k <= 1`` (the discs become a
    box; the Hessian is the forward difference of the exact gradient). Returns the points and
    whether each met the solver's tolerance with the clearance kept (``FEASIBLE``)."""
    polar = _Polar(problem)
    x = polar.from_cartesian(z0)
    # At a disc's centre the angle is free: point it along the steepest ascent there (the
    # default angle 0 would send every such step east first).
    centre = np.linalg.norm(z0.reshape(z0.shape[0], -1, 2), axis=-1) == 0.0
    if centre.any():
        y = np.zeros((z0.shape[0], problem.radii.size, 2))
        y[:, problem.free] = problem.scale * z0.reshape(z0.shape[0], -1, 2)
        _, grad = problem.mission.evaluate(y, problem.target)
        ascent = np.arctan2(grad[:, problem.free, 1], grad[:, problem.free, 0])
        x[:, polar.n :][centre] = ascent[centre]
    lam = np.zeros((x.shape[0], polar.n_clearance))
    mu = _AL_PENALTY
    ok = np.zeros(x.shape[0], dtype=bool)
    violation = np.inf
    for _ in range(_AL_ROUNDS):
        polar.multipliers, polar.penalty = lam, mu
        res = minimize_box_newton(
            polar.fun, polar.hess, x, polar.lower, polar.upper, max_iter=max_iter, tol=_NEWTON_TOL
        )
        x = res.x
        c = polar.clearance(polar.to_cartesian(x))  # (K, m), <= 0 where kept
        worst = np.max(c, axis=1, initial=0.0)
        # Complementarity: a positive multiplier on a constraint the point has left.
        slack = np.max(np.where(lam > 0, -c, 0.0), axis=1, initial=0.0)
        ok = res.converged & (worst <= FEASIBLE) & (slack <= FEASIBLE)
        if np.all((worst <= FEASIBLE) & (slack <= FEASIBLE)):
            break
        lam = np.maximum(0.0, lam + mu * c)
        if worst.max() > 0.25 * violation:  # too slow a decrease: a stiffer penalty
            mu *= 10.0
        violation = worst.max()
    return polar.to_cartesian(x), ok


class _Polar:
    """The problem in polar coordinates ``x = (s_1 .. s_n, theta_1 .. theta_n)`` with the
    clearance's augmented-Lagrangian terms, batched over rows (see :func:`_polish`)."""

    def __init__(self, problem: _Problem) -> None:
        self.problem = problem
        self.rho = problem.radii[problem.free] / problem.scale
        self.n = self.rho.size
        self.lower = np.concatenate([np.zeros(self.n), np.full(self.n, -np.inf)])
        self.upper = np.concatenate([np.ones(self.n), np.full(self.n, np.inf)])
        nodes = problem.mission.network.nodes.shape[0]
        self.n_clearance = self.n * nodes if problem.mission.clearance > 0 else 0
        self.multipliers = np.zeros((0, self.n_clearance))
        self.penalty = _AL_PENALTY

    def to_cartesian(self, x: FloatArray) -> FloatArray:
        s, theta = x[:, : self.n], x[:, self.n :]
        r = self.rho * s
        return np.stack([r * np.cos(theta), r * np.sin(theta)], axis=-1).reshape(x.shape[0], -1)

    def from_cartesian(self, z: FloatArray) -> FloatArray:
        zz = z.reshape(z.shape[0], -1, 2)
        s = np.clip(np.linalg.norm(zz, axis=-1) / self.rho, 0.0, 1.0)
        return np.concatenate([s, np.arctan2(zz[..., 1], zz[..., 0])], axis=1)

    def clearance(self, z: FloatArray) -> FloatArray:
        """``c - ||p_k - q_j||`` (m) of every moved step and node, ``(K, m)``."""
        if self.n_clearance == 0:
            return np.zeros((z.shape[0], 0))
        dist = np.linalg.norm(self._node_offsets(z), axis=-1)
        return self.problem.mission.clearance - dist.reshape(z.shape[0], -1)

    def _node_offsets(self, z: FloatArray) -> FloatArray:
        """``p_k - q_j`` ``(K, n, S, 2)``."""
        problem = self.problem
        p = problem.mission.nominal[2:][problem.free] + problem.scale * z.reshape(z.shape[0], -1, 2)
        return p[:, :, None, :] - problem.mission.network.nodes

    def fun(self, x: FloatArray, rows: NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
        """``F = -b / b_nominal`` plus the clearance terms, and the gradient in ``x``."""
        problem = self.problem
        z = self.to_cartesian(x)
        y = np.zeros((x.shape[0], problem.radii.size, 2))
        y[:, problem.free] = problem.scale * z.reshape(x.shape[0], -1, 2)
        value, grad = problem.mission.evaluate(y, problem.target)
        f = -value / problem.reference
        gz = -problem.scale * grad[:, problem.free] / problem.reference  # (K, n, 2)
        if self.n_clearance:
            diff = self._node_offsets(z)  # (K, n, S, 2)
            dist = np.maximum(np.linalg.norm(diff, axis=-1), 1e-12)
            c = (problem.mission.clearance - dist).reshape(x.shape[0], -1)
            push = np.maximum(0.0, c + self.multipliers[rows] / self.penalty)  # (K, m)
            f = f + 0.5 * self.penalty * np.sum(push * push, axis=1)
            dc = -problem.scale * diff / dist[..., None]  # d c / d z_k
            weight = (self.penalty * push).reshape(dist.shape)
            gz = gz + np.einsum("kns,knsc->knc", weight, dc)
        s, theta = x[:, : self.n], x[:, self.n :]
        cos, sin = np.cos(theta), np.sin(theta)
        g_s = self.rho * (cos * gz[..., 0] + sin * gz[..., 1])
        g_theta = self.rho * s * (-sin * gz[..., 0] + cos * gz[..., 1])
        return f, np.concatenate([g_s, g_theta], axis=1)

    def hess(self, x: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
        """Forward differences of the exact gradient (symmetrised), one batched evaluation
        (central ones cost twice as much and changed no optimum of the letter's grid)."""
        r, n = x.shape
        trial = x[:, None, :] + np.concatenate([np.zeros((1, n)), _HESSIAN_STEP * np.eye(n)])
        _, g = self.fun(trial.reshape(r * (n + 1), n), np.repeat(rows, n + 1))
        g = g.reshape(r, n + 1, n)
        h = (g[:, 1:] - g[:, :1]) / _HESSIAN_STEP
        return 0.5 * (h + h.transpose(0, 2, 1))


def _starts(
    problem: _Problem,
    random_z: FloatArray,
    previous: tuple[float, FloatArray] | None,
    related: dict[str, FloatArray],
) -> tuple[dict[str, FloatArray], dict[str, FloatArray]]:
    """The starts of one problem (module docstring): those swept first (the nominal path, the
    random draws) and the warm ones (the previous budget's optimum as it is and stretched to
    this budget; ``related``: other problems' optima at this budget, by name), all as scaled
    offsets inside the discs."""
    rho = problem.radii[problem.free] / problem.scale
    swept = {"nominal": np.zeros(2 * rho.size)}
    for i, z in enumerate(random_z):
        swept[f"random {i}"] = (rho[:, None] * z[problem.free]).ravel()
    warm = {}
    if previous is not None:
        d_prev, y_prev = previous
        warm["previous budget"] = _from_offsets(problem, y_prev)
        if d_prev > 0:
            warm["stretched"] = _from_offsets(problem, y_prev, problem.scale / d_prev)
    warm |= {name: _from_offsets(problem, y) for name, y in related.items()}
    return swept, warm


def _from_offsets(problem: _Problem, offsets: FloatArray, stretch: float = 1.0) -> FloatArray:
    """Scaled start from known offsets ``(T-1, 2)`` (times ``stretch``), projected."""
    return problem.project(stretch * offsets[problem.free].ravel() / problem.scale)


# -- checks ----------------------------------------------------------------------------------
def _check_scenario(scenario: Any) -> None:
    if not isinstance(scenario, Scenario):
        raise ValidationError("scenario", type(scenario).__name__, "must be a locsec Scenario")
    if scenario.dynamics.kind != "double_integrator":
        raise ValidationError(
            "dynamics.kind",
            scenario.dynamics.kind,
            "the mission bound is for the double integrator of eq. (2)",
        )
    safety = scenario.safety
    why = (
        "the mission bound has no [safety] constraints: bound the scenario without its "
        "[safety] table"
    )
    if safety.keep_out:
        raise ValidationError("safety.keep_out", f"{len(safety.keep_out)} zones", why)
    for name in ("speed_max", "u_max"):
        if math.isfinite(getattr(safety, name)):
            raise ValidationError(f"safety.{name}", getattr(safety, name), why)
    if scenario.build_node_uncertainty() is not None:
        field = (
            "network.position_std" if scenario.network.position_std is not None else "network.node"
        )
        raise ValidationError(
            field, "uncertain nodes", "the mission bound needs known nodes (no position_std)"
        )


def _check_number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValidationError(name, value, "must be a number")
    value = float(value)
    if not math.isfinite(value) or value < 0:
        raise ValidationError(name, value, "must be a finite number >= 0")
    if value > 1e6:
        raise ValidationError(name, value, "must be at most 1e6 m")
    return value


def _check_count(name: str, value: Any, low: int, high: int) -> int:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | np.integer)
        or not low <= value <= high
    ):
        raise ValidationError(name, value, f"must be an integer in [{low}, {high}]")
    return int(value)


def _check_deviations(deviations: Any) -> tuple[float, ...]:
    if isinstance(deviations, str | bytes) or not isinstance(deviations, Sequence | np.ndarray):
        raise ValidationError("deviations", deviations, "must be a sequence of numbers")
    values = [_check_number(f"deviations[{k}]", d) for k, d in enumerate(deviations)]
    if not values:
        raise ValidationError("deviations", list(deviations), "needs at least one budget")
    if len(values) > 1000:
        raise ValidationError("deviations", len(values), "at most 1000 budgets")
    return tuple(sorted(set(values)))


def _check_targets(targets: Any) -> tuple[str, ...]:
    if isinstance(targets, str) or not isinstance(targets, Sequence):
        raise ValidationError("targets", targets, "must be a sequence of target names")
    for k, t in enumerate(targets):
        if t not in TARGETS:
            raise ValidationError(f"targets[{k}]", t, f"must be one of {', '.join(TARGETS)}")
    if not targets:
        raise ValidationError("targets", list(targets), "needs at least one target")
    return tuple(t for t in TARGETS if t in targets)


def _mission(scenario: Scenario, clearance: float) -> _Mission:
    plant = scenario.build_plant()
    states = nominal_path(plant, scenario.build_start())
    inputs = np.stack([plant.policy(t, states[t][None])[0] for t in range(plant.steps)])
    return _Mission(
        plant.network,
        plant.dynamics,
        np.asarray(scenario.adversary.prior_std, dtype=float),
        states[0],
        states,
        inputs,
        clearance,
    )


# -- the study -------------------------------------------------------------------------------
def mission_bound(
    scenario: Scenario,
    deviations: Sequence[float] = DEFAULT_DEVIATIONS,
    arrive_within: float | None = None,
    targets: Sequence[str] = TARGETS,
    starts: int = DEFAULT_STARTS,
    seed: int = 0,
    ipopt: bool = False,
    node_clearance: float = DEFAULT_NODE_CLEARANCE,
    max_iter: int = 500,
) -> MissionBound:
    """The open-loop optimum of the adversary's posterior bound at each deviation budget.

    Parameters
    ----------
    scenario : Scenario
        Its plant, start, adversary prior (``adversary.prior_std``) and network. No
        ``[safety]`` table, known nodes, the double integrator (module docstring).
    deviations : sequence of float
        Per-run deviation budgets ``d >= 0`` (m); solved in increasing order.
    arrive_within : float, optional
        Also solve every problem with ``||p_T - p^nom_T|| <= arrive_within`` (m).
    targets : sequence of {"final", "mean"}
    starts : int
        Random starts per problem, besides the structured ones.
    seed : int
        Seed of the random starts (:class:`numpy.random.SeedSequence`).
    ipopt : bool
        Solve every problem with IPOPT from the same starts too (``locsec[nlp]``).
    node_clearance : float
        Smallest distance kept from every node by ``p_2 .. p_T`` (m; 0: none).
    max_iter : int
        SLSQP iterations per start at most.

    Returns
    -------
    MissionBound

    Raises
    ------
    ValidationError
        For a bad argument, a ``[safety]`` table, uncertain nodes or a wheeled robot.
    """
    tic = time.perf_counter()
    _check_scenario(scenario)
    budgets = _check_deviations(deviations)
    arrive = None if arrive_within is None else _check_number("arrive_within", arrive_within)
    goals = _check_targets(targets)
    n_random = _check_count("starts", starts, 0, 1000)
    seed = _check_count("seed", seed, 0, 10**18)
    clearance = _check_number("node_clearance", node_clearance)
    max_iter = _check_count("max_iter", max_iter, 1, 100_000)
    if not isinstance(ipopt, bool):
        raise ValidationError("ipopt", ipopt, "must be true or false")
    mission = _mission(scenario, clearance)
    steps = mission.steps
    if steps < 2:
        raise ValidationError("steps", steps, "must be at least 2 (the deltas first move p_2)")
    nominal_bounds = mission.bounds(np.zeros((1, steps - 1, 2)))[0]
    reference = {t: float(_target_value(nominal_bounds, t)) for t in TARGETS}
    if min(reference.values()) <= 0:
        raise ValidationError(
            "adversary.prior_std",
            list(mission.prior_std),
            "gives a nominal bound of 0 (no uncertainty to raise): ratios are undefined",
        )
    # Random points in the unit disc for each moved step, once for every problem.
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    angle = rng.uniform(0.0, 2.0 * np.pi, (n_random, steps - 1))
    radius = np.sqrt(rng.uniform(0.0, 1.0, (n_random, steps - 1)))
    random_z = radius[..., None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    modes = (None,) if arrive is None else (None, arrive)
    answers: dict[tuple[str, float | None, float], _Answer] = {}

    def solve(key: tuple[str, float | None, float], related: dict[str, FloatArray]) -> None:
        """Solve one problem (or again, from more warm starts) and keep its best answer."""
        target, mode, d = key
        radii = np.full(steps - 1, d)
        if mode is not None:
            radii[-1] = min(d, mode)
        if d == 0.0 or not np.any(radii > 0):
            answers[key] = _Answer(np.zeros((steps - 1, 2)), None, {})
            return
        problem = _Problem(mission, target, radii, d, reference[target])
        why = _unreachable(problem) if clearance > 0 else None
        if why is not None:
            raise ValidationError("node_clearance", clearance, why)
        earlier = answers.get(key)
        if earlier is None:  # first solve: sweeps, continuation, related optima
            lower = [b for b in budgets if b < d]
            previous = (lower[-1], answers[(target, mode, lower[-1])].offsets) if lower else None
            swept, warm = _starts(problem, random_z, previous, related)
            starts: dict[str, FloatArray] = {}
        else:  # again: the earlier answer and the new warm starts only
            swept = {}
            warm = {"earlier answer": _from_offsets(problem, earlier.offsets)}
            warm |= {k: _from_offsets(problem, y) for k, y in related.items()}
            starts = earlier.starts
        solved, used = _solve(problem, swept, warm, max_iter)
        answers[key] = _Answer(problem.offsets(solved.z), solved, starts | used, problem)

    for d in budgets:
        for mode in modes:
            for target in goals:
                related = {
                    f"{o} optimum": answers[(o, mode, d)].offsets
                    for o in goals
                    if o != target and (o, mode, d) in answers
                }
                if mode is not None:
                    related["without arrival"] = answers[(target, None, d)].offsets
                solve((target, mode, d), related)
        # Every answer at this budget starts the other problems once more where it does better
        # than their own (an answer with arrival is feasible without; the other target's path
        # is feasible for this one): no frontier ends below another problem's path.
        for _ in range(2):
            improved = False
            for key in [k for k in answers if k[2] == d and answers[k].problem is not None]:
                better = _better_paths(answers, key)
                if better:
                    solve(key, better)
                    improved = True
            if not improved:
                break

    reference_solver = _IpoptReference(mission, reference) if ipopt else None
    points = []
    for mode in modes:
        for d in budgets:
            for target in goals:
                answer = answers[(target, mode, d)]
                ipopt_result = (
                    reference_solver.solve(answer.problem, answer.starts, answer.solved.z)
                    if reference_solver is not None and answer.problem is not None
                    else None
                )
                points.append(
                    _point(
                        mission,
                        target,
                        d,
                        mode,
                        answer.offsets,
                        answer.solved,
                        reference,
                        ipopt_result,
                    )
                )
    return MissionBound(
        scenario=scenario.name,
        deviations=budgets,
        arrive_within=arrive,
        targets=goals,
        node_clearance=clearance,
        starts=n_random,
        seed=seed,
        nominal_path=mission.nominal.copy(),
        nominal_final=reference["final"],
        nominal_mean=reference["mean"],
        points=tuple(points),
        wall_seconds=time.perf_counter() - tic,
        ipopt=ipopt,
    )


def _point(
    mission: _Mission,
    target: str,
    d: float,
    mode: float | None,
    offsets: FloatArray,
    solved: _Solved | None,
    reference: dict[str, float],
    ipopt_result: _IpoptAnswer | None,
) -> BoundPoint:
    bounds = mission.bounds(offsets[None])[0]
    final, mean = float(bounds[-1]), float(bounds[1:].mean())
    value = final if target == "final" else mean
    deltas = mission.deltas(offsets)
    norms = np.linalg.norm(offsets, axis=1)
    ipopt_bound = None if ipopt_result is None else ipopt_result.best
    return BoundPoint(
        target=target,
        deviation=d,
        arrive_within=mode,
        path=mission.positions(offsets[None])[0],
        deltas=deltas,
        bound=value,
        ratio=value / reference[target],
        final_bound=final,
        mean_bound=mean,
        final_ratio=final / reference["final"],
        mean_ratio=mean / reference["mean"],
        max_deviation=float(norms.max(initial=0.0)),
        final_offset=float(norms[-1]),
        effort=float(np.sum(deltas * deltas)),
        converged=True if solved is None else solved.converged,
        kkt_residual=0.0 if solved is None else solved.kkt,
        best_start="nominal" if solved is None else solved.start,
        ipopt_bound=ipopt_bound,
        ipopt_ratio=None if ipopt_bound is None else ipopt_bound / reference[target],
        ipopt_converged=None if ipopt_result is None else ipopt_result.success,
        ipopt_at_optimum=None
        if ipopt_result is None
        else ipopt_result.at_optimum / reference[target],
    )


# -- the IPOPT reference ---------------------------------------------------------------------
class _IpoptReference:
    """Every problem solved by IPOPT (CasADi) from given starts, formulated independently:
    the deltas ``delta_0 .. delta_{T-2}`` as variables, the path by eq. (2) from the start
    state, the recursion in information form (:func:`locsec.control.nlp.symbolic_information_step`),
    the budget, arrival and clearance as quadratic inequalities with the radii as parameters."""

    def __init__(self, mission: _Mission, reference: dict[str, float]) -> None:
        from locsec.control.nlp import casadi_module

        if np.any(mission.prior_std <= 0):
            i = int(np.argmax(mission.prior_std <= 0))
            raise ValidationError(
                f"adversary.prior_std[{i}]",
                float(mission.prior_std[i]),
                "must be > 0 for the IPOPT reference (its information form inverts P_0)",
            )
        self.ca = casadi_module()
        self.mission = mission
        self.reference = reference
        self._solvers: dict[str, Any] = {}

    def _build(self, target: str) -> Any:
        from locsec.control.nlp import (
            symbolic_information_step,
            symbolic_network_fim,
            symbolic_range_fim,
        )

        ca, m = self.ca, self.mission
        steps, net = m.steps, m.network
        x = ca.SX.sym("delta", 2 * (steps - 1))
        radii = ca.SX.sym("radii", steps - 1)
        a, b = ca.DM(m.dynamics.a), ca.DM(m.dynamics.b)
        f, q = a, ca.DM(m.dynamics.q)
        state = ca.DM(m.start)
        j = ca.DM(np.diag(1.0 / m.prior_std**2))
        bounds, g = [], []
        info = 1.0 / np.asarray(net.sigma, dtype=float) ** 2 if net.plain else None
        for t in range(steps):
            delta = x[2 * t : 2 * t + 2] if t < steps - 1 else ca.DM.zeros(2)
            state = a @ state + b @ (ca.DM(m.nominal_inputs[t]) + delta)
            px, py = state[0], state[1]
            fim = (
                symbolic_range_fim(ca, px, py, net.nodes, info)
                if net.plain
                else symbolic_network_fim(ca, px, py, net)
            )
            j = symbolic_information_step(ca, j, f, q, fim)
            cov = ca.inv(j)
            bounds.append(ca.sqrt(cov[0, 0] + cov[1, 1]))
            if t >= 1:  # p_{t+1}, t + 1 = 2 .. T
                dx, dy = px - m.nominal[t + 1, 0], py - m.nominal[t + 1, 1]
                g.append(dx * dx + dy * dy - radii[t - 1] ** 2)
                if m.clearance > 0:
                    for qx, qy in net.nodes.tolist():
                        g.append(m.clearance**2 - (px - qx) ** 2 - (py - qy) ** 2)
        value = bounds[-1] if target == "final" else sum(bounds) / steps
        problem = {"x": x, "p": radii, "f": -value / self.reference[target], "g": ca.vertcat(*g)}
        options = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.tol": 1e-12,
            "ipopt.max_iter": 1000,
            "ipopt.sb": "yes",
            # The starts are near optima: a small first barrier parameter keeps IPOPT from
            # pushing them deep into the interior first (with the default 0.1 it often ends
            # in another local optimum).
            "ipopt.mu_init": 1e-6,
        }
        return ca.nlpsol(f"bound_{target}", "ipopt", problem, options)

    def solve(
        self, problem: _Problem, starts: dict[str, FloatArray], optimum: FloatArray
    ) -> _IpoptAnswer:
        """IPOPT's best feasible value from the same starts, and its value started at our
        ``optimum`` (scaled offsets): it stays there if that is a local optimum."""
        target = problem.target
        if target not in self._solvers:
            self._solvers[target] = self._build(target)
        best, success = -math.inf, False
        for z0 in starts.values():
            value, ok = self._run(problem, z0)
            if value > best:
                best, success = value, ok
        at_optimum, _ = self._run(problem, optimum)
        return _IpoptAnswer(best, success, at_optimum)

    def _run(self, problem: _Problem, z0: FloatArray) -> tuple[float, bool]:
        """One IPOPT solve from scaled offsets ``z0``: the value (m) of its answer evaluated
        by :func:`locsec.core.information.position_pcrb` (``-inf`` if infeasible) and its flag."""
        m, solver = self.mission, self._solvers[problem.target]
        x0 = m.deltas(problem.offsets(z0))[:-1].ravel()
        sol = solver(x0=x0, p=problem.radii, lbg=-self.ca.inf, ubg=0.0)
        deltas = np.zeros((m.steps, 2))
        deltas[:-1] = np.asarray(sol["x"]).reshape(-1, 2)
        offsets = _offsets_of_deltas(m, deltas)
        fixed = np.linalg.norm(offsets[~problem.free], axis=1)
        z = offsets[problem.free].ravel() / problem.scale
        if problem.violation(z) > FEASIBLE or np.max(fixed, initial=0.0) > FEASIBLE:
            return -math.inf, False
        value = float(_target_value(m.bounds(offsets[None])[0], problem.target))
        return value, bool(solver.stats()["success"])


def _better_paths(
    answers: dict[tuple[str, float | None, float], _Answer], key: tuple[str, float | None, float]
) -> dict[str, FloatArray]:
    """The other answers at ``key``'s budget whose paths (projected into its discs) do better
    on ``key``'s problem than its own answer, by name."""
    own = answers[key]
    out = {}
    for (target, mode, d), answer in answers.items():
        if d != key[2] or (target, mode) == key[:2]:
            continue
        z = _from_offsets(own.problem, answer.offsets)
        if own.problem.value(z[None])[0] > own.solved.value * (1.0 + 1e-12):
            out[f"{target} optimum" + ("" if mode is None else " with arrival")] = answer.offsets
    return out


class _Answer(NamedTuple):
    """One problem's answer: its offsets, the solver's record (None at budget 0), every start
    the local solver was given (for IPOPT) and the problem."""

    offsets: FloatArray
    solved: _Solved | None
    starts: dict[str, FloatArray]
    problem: _Problem | None = None


class _IpoptAnswer(NamedTuple):
    best: float  # from the same starts (m)
    success: bool
    at_optimum: float  # started at our optimum (m)


def _offsets_of_deltas(mission: _Mission, deltas: FloatArray) -> FloatArray:
    """Offsets ``(T-1, 2)`` of ``p_2 .. p_T`` of the path of eq. (2) with ``u = pi^nom + delta``
    (rolled out from the start, independently of :meth:`_Mission.deltas`)."""
    x = mission.start.copy()
    path = [x[:2]]
    for t in range(mission.steps):
        x = mission.dynamics.step(x, mission.nominal_inputs[t] + deltas[t])
        path.append(x[:2])
    return np.array(path)[2:] - mission.nominal[2:]
