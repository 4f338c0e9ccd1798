"""Reference NLP backend: the windowed secrecy problem solved run by run with CasADi and IPOPT.

Optional (``pip install locsec[nlp]``). It is the reference the batched solvers are checked
against, and a backend of :class:`~locsec.control.optimal.OptimalController` (``solver="ipopt"``).
It loops over runs in Python and is slow by design: one IPOPT solve per run and start.
"""

from __future__ import annotations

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
        The batched problem (its constraints become IPOPT inequality constraints).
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
    free = ca.SX.sym("free", n_samples * n_pos * 2)
    weights = ca.SX.sym("w", n_samples)
    value = ca.sumsqr(x)
    for m in range(n_samples):
        for k in range(n_pos):
            px = free[(m * n_pos + k) * 2] + sum(
                objective.gain[k, i] * x[2 * i] for i in range(window)
            )
            py = free[(m * n_pos + k) * 2 + 1] + sum(
                objective.gain[k, i] * x[2 * i + 1] for i in range(window)
            )
            value += (
                objective.alpha * weights[m] * _det_j(ca, px, py, objective.nodes, objective.rii)
            )
    params = [free, weights]
    constraints = []
    if objective.free_velocities is not None and np.isfinite(objective.speed_max):
        vel = ca.SX.sym("vfree", objective.free_velocities.shape[1] * 2)
        params.append(vel)
        for l_idx in range(objective.free_velocities.shape[1]):
            vx = vel[2 * l_idx] + sum(
                objective.velocity_gain[l_idx, i] * x[2 * i] for i in range(window)
            )
            vy = vel[2 * l_idx + 1] + sum(
                objective.velocity_gain[l_idx, i] * x[2 * i + 1] for i in range(window)
            )
            constraints.append(vx * vx + vy * vy - objective.speed_max**2)
    if objective.final_free is not None and np.isfinite(objective.radius):
        end = ca.SX.sym("end", 4)  # free final position, goal
        params.append(end)
        fx = end[0] + sum(objective.final_gain[i] * x[2 * i] for i in range(window)) - end[2]
        fy = end[1] + sum(objective.final_gain[i] * x[2 * i + 1] for i in range(window)) - end[3]
        constraints.append(fx * fx + fy * fy - objective.radius**2)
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
        pvals = [objective.free_positions[r].ravel(), objective.sample_weights[r]]
        if objective.free_velocities is not None and np.isfinite(objective.speed_max):
            pvals.append(objective.free_velocities[r].ravel())
        if objective.final_free is not None and np.isfinite(objective.radius):
            goal = np.broadcast_to(objective.goal, objective.final_free.shape)[r]
            pvals.append(np.concatenate([objective.final_free[r], goal]))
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
