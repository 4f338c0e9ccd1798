"""The IPOPT reference of the mission bound (:mod:`locsec.studies.bound`, ``ipopt=True``):
every problem solved again by IPOPT (CasADi, exact Hessian), formulated independently of the
local solver, and its answers evaluated along their own paths."""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from locsec.errors import ValidationError
from locsec.studies.bound_problem import FEASIBLE, BoundMission, BoundProblem, target_value

__all__ = ["IpoptAnswer", "IpoptReference", "offsets_of_deltas"]

FloatArray = NDArray[np.float64]


class IpoptReference:
    """Every problem solved by IPOPT (CasADi) from given starts, formulated independently:
    the deltas ``delta_0 .. delta_{T-2}`` as variables, the path by eq. (2) from the start
    state, the recursion in information form (:func:`locsec.control.nlp.symbolic_information_step`),
    the budget, arrival and clearance as quadratic inequalities with the radii as parameters."""

    def __init__(self, mission: BoundMission, reference: dict[str, float]) -> None:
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
                if info is not None  # a range network (net.plain)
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
        self, problem: BoundProblem, starts: dict[str, FloatArray], optimum: FloatArray
    ) -> IpoptAnswer:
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
        return IpoptAnswer(best, success, at_optimum)

    def _run(self, problem: BoundProblem, z0: FloatArray) -> tuple[float, bool]:
        """One IPOPT solve from scaled offsets ``z0``: the value (m) of its answer evaluated
        by :func:`locsec.core.information.position_pcrb` (``-inf`` if infeasible) and its flag."""
        m, solver = self.mission, self._solvers[problem.target]
        x0 = m.deltas(problem.offsets(z0))[:-1].ravel()
        sol = solver(x0=x0, p=problem.radii, lbg=-self.ca.inf, ubg=0.0)
        deltas = np.zeros((m.steps, 2))
        deltas[:-1] = np.asarray(sol["x"]).reshape(-1, 2)
        offsets = offsets_of_deltas(m, deltas)
        fixed = np.linalg.norm(offsets[~problem.free], axis=1)
        z = offsets[problem.free].ravel() / problem.scale
        if problem.violation(z) > FEASIBLE or np.max(fixed, initial=0.0) > FEASIBLE:
            return -math.inf, False
        value = float(target_value(m.bounds(offsets[None])[0], problem.target))
        return value, bool(solver.stats()["success"])


class IpoptAnswer(NamedTuple):
    best: float  # from the same starts (m)
    success: bool
    at_optimum: float  # started at our optimum (m)


def offsets_of_deltas(mission: BoundMission, deltas: FloatArray) -> FloatArray:
    """Offsets ``(T-1, 2)`` of ``p_2 .. p_T`` of the path of eq. (2) with ``u = pi^nom + delta``
    (rolled out from the start, independently of :meth:`BoundMission.deltas`)."""
    x = mission.start.copy()
    path = [x[:2]]
    for t in range(mission.steps):
        x = mission.dynamics.step(x, mission.nominal_inputs[t] + deltas[t])
        path.append(x[:2])
    return np.array(path)[2:] - mission.nominal[2:]
