"""The local solver of the mission bound (:mod:`locsec.studies.bound`, its module docstring):
the starts of one problem, the step-by-step global sweep that improves them, and the augmented
Lagrangian on the nodes' clearance around the batched projected Newton solver in polar
coordinates of each disc, from every start at once."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from locsec.control.solver import minimize_box_newton
from locsec.errors import ValidationError
from locsec.studies.bound_problem import FEASIBLE, KKT_TOL, BoundProblem

__all__ = [
    "Polar",
    "Solved",
    "from_offsets",
    "polish",
    "problem_starts",
    "solve_problem",
    "sweep",
    "unreachable",
]

FloatArray = NDArray[np.float64]

#: Directions per ring of the step-by-step sweep that improves the swept starts
#: (:func:`sweep`), and its passes at most.
_SWEEP_ANGLES = 16
_SWEEP_CYCLES = 3
#: The local solver: projected-gradient tolerance of the Newton solver (polar coordinates,
#: ratio units), forward-difference step of its Hessian, and the augmented Lagrangian's first
#: penalty (per m^2) and rounds at most.
_NEWTON_TOL = 1e-10
_HESSIAN_STEP = 1e-5
_AL_PENALTY = 10.0
_AL_ROUNDS = 8


@dataclass(frozen=True)
class Solved:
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


def sweep(problem: BoundProblem, z0: FloatArray, cycles: int = _SWEEP_CYCLES) -> FloatArray:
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


def _sweep_candidates(problem: BoundProblem) -> list[FloatArray]:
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


def _sweep_score(problem: BoundProblem, z: FloatArray) -> FloatArray:
    """The target's value where the clearance is kept; below every such value, minus the
    shortfall elsewhere (so that a start too close to a node is first moved out)."""
    short = problem.shortfall(z)
    return np.where(short > 0, -1e9 - short, problem.value(z))


def solve_problem(
    problem: BoundProblem, swept: dict[str, FloatArray], warm: dict[str, FloatArray], max_iter: int
) -> tuple[Solved, dict[str, FloatArray]]:
    """The local solver from every start (the ``swept`` ones after :func:`sweep`, the
    ``warm`` ones as they are); the best feasible point, the starts themselves included (so
    the frontier never decreases with the budget). Returns it and the starts the local solver
    was given (for IPOPT)."""
    starts = {name: sweep(problem, z0) for name, z0 in swept.items()} | warm
    names = list(starts)
    z0 = np.stack([starts[k] for k in names])
    z, ok = polish(problem, z0, max_iter)
    z = np.stack([problem.project(row) for row in z])
    best: Solved | None = None
    polished = zip(z, ok, names, strict=True)
    unchanged = zip(z0, [False] * len(names), names, strict=True)
    for point, success, name in [*polished, *unchanged]:
        if problem.violation(point) > FEASIBLE:
            continue
        value = float(problem.value(point[None])[0])
        if best is None or value > best.value:
            best = Solved(point, value, bool(success), math.nan, name)
    if best is None:
        raise ValidationError(
            "node_clearance",
            problem.mission.clearance,
            f"no start led to a path that keeps it from every node (budget {problem.scale:g} m)",
        )
    kkt = problem.kkt_residual(best.z)
    return Solved(best.z, best.value, best.converged and kkt <= KKT_TOL, kkt, best.start), starts


def unreachable(problem: BoundProblem) -> str | None:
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


def polish(
    problem: BoundProblem, z0: FloatArray, max_iter: int
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Local optima from starts ``z0`` ``(K, 2 n_free)``, all at once: an augmented Lagrangian
    on the nodes' clearance around the batched projected Newton solver of
    :func:`locsec.control.solver.minimize_box_newton` in polar coordinates of each disc,
    ``z_k = rho_k s_k (cos theta_k, sin theta_k)`` with ``0 <= s_k <= 1`` (the discs become a
    box; the Hessian is the forward difference of the exact gradient). Returns the points and
    whether each met the solver's tolerance with the clearance kept (``FEASIBLE``)."""
    polar = Polar(problem)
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


class Polar:
    """The problem in polar coordinates ``x = (s_1 .. s_n, theta_1 .. theta_n)`` with the
    clearance's augmented-Lagrangian terms, batched over rows (see :func:`polish`)."""

    def __init__(self, problem: BoundProblem) -> None:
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


def problem_starts(
    problem: BoundProblem,
    random_z: FloatArray,
    previous: tuple[float, FloatArray] | None,
    related: dict[str, FloatArray],
) -> tuple[dict[str, FloatArray], dict[str, FloatArray]]:
    """The starts of one problem (:mod:`locsec.studies.bound`'s docstring): those swept first
    (the nominal path, the random draws) and the warm ones (the previous budget's optimum as it
    is and stretched to this budget; ``related``: other problems' optima at this budget, by
    name), all as scaled offsets inside the discs."""
    rho = problem.radii[problem.free] / problem.scale
    swept = {"nominal": np.zeros(2 * rho.size)}
    for i, z in enumerate(random_z):
        swept[f"random {i}"] = (rho[:, None] * z[problem.free]).ravel()
    warm = {}
    if previous is not None:
        d_prev, y_prev = previous
        warm["previous budget"] = from_offsets(problem, y_prev)
        if d_prev > 0:
            warm["stretched"] = from_offsets(problem, y_prev, problem.scale / d_prev)
    warm |= {name: from_offsets(problem, y) for name, y in related.items()}
    return swept, warm


def from_offsets(problem: BoundProblem, offsets: FloatArray, stretch: float = 1.0) -> FloatArray:
    """Scaled start from known offsets ``(T-1, 2)`` (times ``stretch``), projected."""
    return problem.project(stretch * offsets[problem.free].ravel() / problem.scale)
