"""Reference NLP backend: the windowed secrecy problem solved run by run with CasADi and IPOPT.

Optional (``pip install locsec[nlp]``). It is the reference the batched solvers are checked
against, and a backend of :class:`~locsec.control.optimal.OptimalController` (``solver="ipopt"``).
It loops over runs in Python and is slow by design: one IPOPT solve per run and start.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from locsec.control.objective import WindowObjective
from locsec.errors import LocsecError

__all__ = ["solve_ipopt"]

FloatArray = NDArray[np.float64]


def _casadi():
    try:
        import casadi
    except ImportError:  # pragma: no cover - exercised where casadi is missing
        raise LocsecError("the 'ipopt' solver needs CasADi: pip install 'locsec[nlp]'") from None
    return casadi


def _det_j(ca, px, py, nodes: FloatArray, rii: FloatArray):
    """Symbolic ``det J`` at ``(px, py)``: ``Jxx Jyy - Jxy^2`` from the unit vectors."""
    jxx = jyy = jxy = 0
    for (qx, qy), lam in zip(nodes, rii, strict=True):
        dx, dy = qx - px, qy - py
        d2 = dx * dx + dy * dy
        jxx += lam * dx * dx / d2
        jyy += lam * dy * dy / d2
        jxy += lam * dx * dy / d2
    return jxx * jyy - jxy * jxy


def solve_ipopt(
    objective: WindowObjective,
    starts: FloatArray,
    d_max: float = np.inf,
    tol: float = 1e-10,
    max_iter: int = 500,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Solve every run's windowed problem with IPOPT from every start; keep the best.

    Parameters
    ----------
    objective : WindowObjective
        The batched problem (its speed, terminal and clearance constraints become IPOPT
        inequality constraints).
    starts : ndarray, shape (n_starts, R, W, 2)
    d_max : float
        Box bound on every delta component.

    Returns
    -------
    delta : ndarray, shape (R, W, 2)
    value : ndarray, shape (R,)
        The objective ``sum ||delta||^2 + alpha sum_m w_m sum_k det J``.
    success : ndarray of bool, shape (R,)
    """
    ca = _casadi()
    n_starts, runs, window, _ = starts.shape
    n_samples, n_pos = objective.free_positions.shape[1:3]
    x = ca.SX.sym("delta", window * 2)

    def affine(name: str, count: int) -> tuple[Any, Any, list[tuple[Any, Any]]]:
        """Symbols for ``count`` free points and their gains, and the affine points."""
        free = ca.SX.sym(f"{name}_free", count * 2)
        gain = ca.SX.sym(f"{name}_gain", count * window * 4)
        points = []
        for k in range(count):
            pt = []
            for c in range(2):
                expr = free[2 * k + c]
                for i in range(window):
                    for d in range(2):
                        expr += gain[((k * window + i) * 2 + c) * 2 + d] * x[2 * i + d]
                pt.append(expr)
            points.append(tuple(pt))
        return free, gain, points

    pos_free, pos_gain, plan = affine("pos", n_pos)
    offsets = ca.SX.sym("offsets", n_samples * n_pos * 2)
    weights = ca.SX.sym("w", n_samples)
    value = ca.sumsqr(x)
    for m in range(n_samples):
        for k in range(n_pos):
            base = (m * n_pos + k) * 2
            px, py = plan[k][0] + offsets[base], plan[k][1] + offsets[base + 1]
            value += (
                objective.alpha * weights[m] * _det_j(ca, px, py, objective.nodes, objective.rii)
            )
    params = [pos_free, pos_gain, offsets, weights]
    constraints = []
    if objective.has_speed:
        vel_free, vel_gain, vel = affine("vel", objective.free_velocities.shape[1])
        params += [vel_free, vel_gain]
        constraints += [vx * vx + vy * vy - objective.speed_max**2 for vx, vy in vel]
    if objective.has_terminal:
        end_free, end_gain, (end,) = affine("end", 1)
        goal = ca.SX.sym("goal", 2)
        params += [end_free, end_gain, goal]
        constraints.append((end[0] - goal[0]) ** 2 + (end[1] - goal[1]) ** 2 - objective.radius**2)
    if objective.has_clearance:
        for px, py in plan:
            for qx, qy in objective.nodes:
                constraints.append(objective.clearance**2 - (px - qx) ** 2 - (py - qy) ** 2)
    problem = {"x": x, "p": ca.vertcat(*params), "f": value}
    if constraints:
        problem["g"] = ca.vertcat(*constraints)
    solver = ca.nlpsol(
        "secrecy",
        "ipopt",
        problem,
        {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.tol": tol,
            "ipopt.max_iter": max_iter,
            "ipopt.sb": "yes",
        },
    )
    bound = d_max if np.isfinite(d_max) else ca.inf
    best = np.zeros((runs, window, 2))
    best_value = np.full(runs, np.inf)
    success = np.zeros(runs, dtype=bool)
    for r in range(runs):
        plan_free = objective.plan_free[r]
        pvals = [
            plan_free.ravel(),
            objective.gain[r].ravel(),
            (objective.free_positions[r] - plan_free[None]).ravel(),
            objective.sample_weights[r],
        ]
        if objective.has_speed:
            pvals += [objective.free_velocities[r].ravel(), objective.velocity_gain[r].ravel()]
        if objective.has_terminal:
            goal_r = np.broadcast_to(objective.goal, objective.final_free.shape)[r]
            pvals += [objective.final_free[r], objective.final_gain[r].ravel(), goal_r]
        p = np.concatenate(pvals)
        for s in range(n_starts):
            kwargs = {"x0": starts[s, r].ravel(), "p": p, "lbx": -bound, "ubx": bound}
            if constraints:
                kwargs |= {"lbg": -ca.inf, "ubg": 0.0}
            sol = solver(**kwargs)
            f = float(sol["f"])
            if f < best_value[r]:
                best_value[r] = f
                best[r] = np.asarray(sol["x"]).reshape(window, 2)
                success[r] = solver.stats()["success"]
    return best, best_value, success
