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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from locsec.config.scenario import Scenario
from locsec.control.optimal import DEFAULT_NODE_CLEARANCE
from locsec.errors import ValidationError
from locsec.studies.bound_ipopt import IpoptAnswer, IpoptReference
from locsec.studies.bound_problem import (
    KKT_TOL,
    BoundMission,
    BoundProblem,
    build_mission,
    target_value,
)
from locsec.studies.bound_solve import (
    Solved,
    from_offsets,
    problem_starts,
    solve_problem,
    unreachable,
)

__all__ = [
    "DEFAULT_DEVIATIONS",
    "DEFAULT_STARTS",
    "KKT_TOL",
    "TARGETS",
    "BoundPoint",
    "MissionBound",
    "bound_tasks",
    "check_bound_scenario",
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


# -- checks ----------------------------------------------------------------------------------
def check_bound_scenario(scenario: Any) -> None:
    """Refuse what the mission bound does not model (a ``[safety]`` table, uncertain nodes, a
    wheeled robot), naming the field: before any solve (or a progress bar) starts."""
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
        zones = len(safety.keep_out)
        raise ValidationError("safety.keep_out", f"{zones} zone{'s' * (zones != 1)}", why)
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


# -- the study -------------------------------------------------------------------------------
def bound_tasks(
    deviations: Sequence[float], arrive_within: float | None, targets: Sequence[str], ipopt: bool
) -> int:
    """The steps :func:`mission_bound` reports to its ``progress``: every problem's first solve
    (budgets x targets, twice with ``arrive_within``), and with ``ipopt`` each IPOPT solve."""
    problems = len(deviations) * len(targets) * (1 if arrive_within is None else 2)
    return problems * (2 if ipopt else 1)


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
    progress: Callable[[int], object] | None = None,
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
    progress : callable, optional
        Called with 1 after each problem's first solve and each IPOPT solve, out of
        :func:`bound_tasks` in all (a progress bar's ``update``).

    Returns
    -------
    MissionBound

    Raises
    ------
    ValidationError
        For a bad argument, a ``[safety]`` table, uncertain nodes or a wheeled robot.
    """
    tic = time.perf_counter()
    check_bound_scenario(scenario)
    budgets = _check_deviations(deviations)
    arrive = None if arrive_within is None else _check_number("arrive_within", arrive_within)
    goals = _check_targets(targets)
    n_random = _check_count("starts", starts, 0, 1000)
    seed = _check_count("seed", seed, 0, 10**18)
    clearance = _check_number("node_clearance", node_clearance)
    max_iter = _check_count("max_iter", max_iter, 1, 100_000)
    if not isinstance(ipopt, bool):
        raise ValidationError("ipopt", ipopt, "must be true or false")
    if progress is not None and not callable(progress):
        raise ValidationError("progress", type(progress).__name__, "must be callable or None")
    tick = progress or (lambda k: None)
    mission = build_mission(scenario, clearance)
    steps = mission.steps
    if steps < 2:
        raise ValidationError("steps", steps, "must be at least 2 (the deltas first move p_2)")
    nominal_bounds = mission.bounds(np.zeros((1, steps - 1, 2)))[0]
    reference = {t: float(target_value(nominal_bounds, t)) for t in TARGETS}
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
        problem = BoundProblem(mission, target, radii, d, reference[target])
        why = unreachable(problem) if clearance > 0 else None
        if why is not None:
            raise ValidationError("node_clearance", clearance, why)
        earlier = answers.get(key)
        if earlier is None:  # first solve: sweeps, continuation, related optima
            lower = [b for b in budgets if b < d]
            previous = (lower[-1], answers[(target, mode, lower[-1])].offsets) if lower else None
            swept, warm = problem_starts(problem, random_z, previous, related)
            starts: dict[str, FloatArray] = {}
        else:  # again: the earlier answer and the new warm starts only
            swept = {}
            warm = {"earlier answer": from_offsets(problem, earlier.offsets)}
            warm |= {k: from_offsets(problem, y) for k, y in related.items()}
            starts = earlier.starts
        solved, used = solve_problem(problem, swept, warm, max_iter)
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
                tick(1)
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

    reference_solver = IpoptReference(mission, reference) if ipopt else None
    points = []
    for mode in modes:
        for d in budgets:
            for target in goals:
                answer = answers[(target, mode, d)]
                ipopt_result = None
                if reference_solver is not None and answer.problem is not None:
                    assert answer.solved is not None  # every problem's answer was solved
                    ipopt_result = reference_solver.solve(
                        answer.problem, answer.starts, answer.solved.z
                    )
                if reference_solver is not None:
                    tick(1)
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
    mission: BoundMission,
    target: str,
    d: float,
    mode: float | None,
    offsets: FloatArray,
    solved: Solved | None,
    reference: dict[str, float],
    ipopt_result: IpoptAnswer | None,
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


def _better_paths(
    answers: dict[tuple[str, float | None, float], _Answer], key: tuple[str, float | None, float]
) -> dict[str, FloatArray]:
    """The other answers at ``key``'s budget whose paths (projected into its discs) do better
    on ``key``'s problem than its own answer, by name."""
    problem, solved = answers[key].problem, answers[key].solved
    assert problem is not None and solved is not None  # called for solved problems only
    out = {}
    for (target, mode, d), answer in answers.items():
        if d != key[2] or (target, mode) == key[:2]:
            continue
        z = from_offsets(problem, answer.offsets)
        if problem.value(z[None])[0] > solved.value * (1.0 + 1e-12):
            out[f"{target} optimum" + ("" if mode is None else " with arrival")] = answer.offsets
    return out


class _Answer(NamedTuple):
    """One problem's answer: its offsets, the solver's record (None at budget 0), every start
    the local solver was given (for IPOPT) and the problem."""

    offsets: FloatArray
    solved: Solved | None
    starts: dict[str, FloatArray]
    problem: BoundProblem | None = None
