"""Reference NLP backend: the windowed secrecy problem solved run by run with CasADi and IPOPT.

Optional (``pip install locsec[nlp]``). It is the reference the batched solvers are checked
against, and a backend of :class:`~locsec.control.optimal.OptimalController` (``solver="ipopt"``).
It loops over runs in Python and is slow by design: one IPOPT solve per run and start.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from locsec.errors import LocsecError

__all__ = [
    "solve_ipopt",
    "symbolic_information_step",
    "symbolic_network_fim",
    "symbolic_range_fim",
]

FloatArray = NDArray[np.float64]
#: IPOPT's return status when CasADi caught an exception inside the solve: the only one a
#: solve of these symbolic problems (no Python callbacks) can raise is a KeyboardInterrupt.
_INTERRUPTED = frozenset({"NonIpopt_Exception_Thrown", "User_Requested_Stop"})


def casadi_module():
    try:
        import casadi
    except ImportError:  # pragma: no cover - exercised where casadi is missing
        raise LocsecError("the 'ipopt' solver needs CasADi: pip install 'locsec[nlp]'") from None
    return casadi


def symbolic_range_fim(ca: Any, px: Any, py: Any, nodes: FloatArray, info: FloatArray) -> Any:
    """Symbolic range FIM ``J(p) = sum_j info_j u_j u_j^T`` of eq. (1) at ``(px, py)``: a 2x2
    CasADi matrix (``info_j``: the RIIs of the secrecy metric, or ``1 / sigma_j^2`` of the
    likelihood)."""
    jxx = jyy = jxy = 0
    for (qx, qy), lam in zip(nodes, info, strict=True):
        dx, dy = qx - px, qy - py
        d2 = dx * dx + dy * dy
        jxx += lam * dx * dx / d2
        jyy += lam * dy * dy / d2
        jxy += lam * dx * dy / d2
    return ca.vertcat(ca.horzcat(jxx, jxy), ca.horzcat(jxy, jyy))


def symbolic_network_fim(ca: Any, px: Any, py: Any, network: Any) -> Any:
    """Symbolic FIM of a network of sensor models (:mod:`locsec.core.sensing`), 2x2.

    ``J = sum_j a_j(d) u u^T + b_j(d) u_perp u_perp^T - sum_groups v v^T / W``, the same terms
    as :meth:`locsec.models.network.Network.fim` (which is also the likelihood's information,
    :meth:`~locsec.models.network.Network.measurement_fim`).
    """
    c = network._coefficients
    jxx = jyy = jxy = 0
    vs = {ref: [0, 0] for ref in network._groups.refs}
    group_of = {}
    for ref, idx, w in zip(
        network._groups.refs, network._groups.members, network._groups.weights, strict=True
    ):
        for j, wj in zip(idx.tolist(), w.tolist(), strict=True):
            group_of[j] = (ref, wj)
    for j, (qx, qy) in enumerate(network.nodes.tolist()):
        dx, dy = qx - px, qy - py
        d2 = dx * dx + dy * dy
        d = ca.sqrt(d2)
        a = float(c.a1[j]) * (d / float(c.d0[j])) ** (-float(c.m[j])) + float(c.a2[j]) / d2
        b = float(c.b2[j]) / d2
        ux, uy = dx / d, dy / d
        jxx += a * ux * ux + b * uy * uy
        jyy += a * uy * uy + b * ux * ux
        jxy += (a - b) * ux * uy
        if j in group_of:
            ref, wj = group_of[j]
            vs[ref][0] += wj * ux
            vs[ref][1] += wj * uy
    for ref, total in zip(network._groups.refs, network._groups.totals, strict=True):
        vx, vy = vs[ref]
        jxx -= vx * vx / total
        jyy -= vy * vy / total
        jxy -= vx * vy / total
    return ca.vertcat(ca.horzcat(jxx, jxy), ca.horzcat(jxy, jyy))


def symbolic_information_step(ca: Any, j: Any, f: Any, q: Any, m: Any) -> Any:
    """One step of the Bayesian information recursion, symbolic (information form):
    ``J^+ = (F J^{-1} F^T + Q)^{-1} + E M E^T`` with the 2x2 position information ``M``."""
    predicted = ca.inv(f @ ca.inv(j) @ f.T + q)
    update = ca.SX.zeros(4, 4)
    update[:2, :2] = m
    return predicted + update


def _det2(m: Any) -> Any:
    return m[0, 0] * m[1, 1] - m[0, 1] * m[0, 1]


def _posterior_term(
    ca, objective: Any, plan: list[tuple[Any, Any]]
) -> tuple[Any, list[Any], list[Any]]:
    """Symbolic ``sum_k w_k tr([J_{t+k}^{-1}]_pp)`` of the posterior objective
    (:mod:`locsec.control.posterior`): the Bayesian information recursion written out in
    CasADi, ``J^- = (F J^{-1} F^T + Q)^{-1}``, then ``J^+ = J^- + E M(p) E^T``, with the
    per-run parameters ``J_t`` (16 entries) and ``p_{t+1}`` (2) returned as symbols, and every
    planned position's ``tr([J^{-1}]_pp)`` (for the secrecy targets)."""
    f = ca.DM(objective.transition)
    q = ca.DM(objective.process_noise)
    info0 = ca.SX.sym("info0", 16)
    first = ca.SX.sym("first", 2)
    if objective.network is not None:  # sensor models: the network's own terms
        raise LocsecError("the 'ipopt' posterior reference supports range networks only")

    def update(j, px, py):
        m = symbolic_range_fim(ca, px, py, objective.nodes, objective.meas_info)
        return symbolic_information_step(ca, j, f, q, m)

    j = update(ca.reshape(info0, 4, 4), first[0], first[1])
    total = 0
    bounds = []
    for k, (px, py) in enumerate(plan):
        j = update(j, px, py)
        cov = ca.inv(j)
        bounds.append(cov[0, 0] + cov[1, 1])
        weight = float(objective.target_weights[k])
        if weight:
            total += weight * bounds[-1]
    return total, [info0, first], bounds


def solve_ipopt(
    objective: Any,  # a WindowObjective or PosteriorObjective (duck-typed)
    starts: FloatArray,
    d_max: float = np.inf,
    tol: float = 1e-10,
    max_iter: int = 500,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Solve every run's windowed problem with IPOPT from every start; keep the best.

    Parameters
    ----------
    objective : WindowObjective
        The batched problem (its speed, terminal and clearance constraints, and a posterior
        objective's secrecy targets, become IPOPT inequality constraints).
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
    ca = casadi_module()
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
    posterior = getattr(objective, "info0", None) is not None
    targets = posterior and getattr(objective, "has_targets", False)
    if posterior:  # the posterior objective (certainty-equivalent plan only)
        term, extra, bounds = _posterior_term(ca, objective, plan)
        value -= objective.alpha * term
    for m in range(n_samples if not posterior else 0):
        for k in range(n_pos):
            base = (m * n_pos + k) * 2
            px, py = plan[k][0] + offsets[base], plan[k][1] + offsets[base + 1]
            if getattr(objective.network, "members", None) is not None:
                raise LocsecError(
                    "the 'ipopt' reference plans with one node set; use solver = 'newton' "
                    "with controller.nodes = 'expected' or 'worst'"
                )
            if objective.network is not None:  # sensor models
                det = _det2(symbolic_network_fim(ca, px, py, objective.network))
            else:
                det = _det2(symbolic_range_fim(ca, px, py, objective.nodes, objective.rii))
            value += objective.alpha * weights[m] * det
    params = [pos_free, pos_gain, offsets, weights] + (extra if posterior else [])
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
    if targets:  # secrecy targets: sum_k W_ik sqrt(bound_k) >= B_i
        n_targets = objective.bound_weights.shape[0]
        target = ca.SX.sym("target", n_targets)
        params.append(target)
        for i, row in enumerate(objective.bound_weights):
            reached = sum(float(w) * ca.sqrt(b) for w, b in zip(row, bounds, strict=True) if w)
            constraints.append(target[i] - reached)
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
        if posterior:
            pvals += [objective.info0[r].T.ravel(), objective.first_position[r]]
        if objective.has_speed:
            pvals += [objective.free_velocities[r].ravel(), objective.velocity_gain[r].ravel()]
        if objective.has_terminal:
            goal_r = np.broadcast_to(objective.goal, objective.final_free.shape)[r]
            pvals += [objective.final_free[r], objective.final_gain[r].ravel(), goal_r]
        if targets:
            pvals.append(objective.bound_targets[r])
        p = np.concatenate(pvals)
        for s in range(n_starts):
            kwargs = {"x0": starts[s, r].ravel(), "p": p, "lbx": -bound, "ubx": bound}
            if constraints:
                kwargs |= {"lbg": -ca.inf, "ubg": 0.0}
            sol = solver(**kwargs)
            if solver.stats()["return_status"] in _INTERRUPTED:
                # CasADi catches a KeyboardInterrupt raised inside IPOPT (Ctrl-C, SIGTERM) and
                # returns as if the solve had failed: raise it again, or the run goes on.
                raise KeyboardInterrupt
            f = float(sol["f"])
            if f < best_value[r]:
                best_value[r] = f
                best[r] = np.asarray(sol["x"]).reshape(window, 2)
                success[r] = solver.stats()["success"]
    return best, best_value, success
