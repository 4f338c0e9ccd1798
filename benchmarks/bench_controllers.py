"""One control decision of each secrecy controller, against general QP and NLP solvers.

What is measured
----------------
- ``controllers``: one ``decide`` call of each controller built by
  ``letter_scenario().build_controller(name=..., alpha=2.0)`` (``taylor``, ``exact``,
  ``horizon`` with H = 5, ``expected``) for a single agent (R = 1) and batched over 100 agents:
  microseconds per call, microseconds per decision (call time over R) and decisions per second.
- ``taylor_delta``: the closed form of P2 (13) alone (:func:`locsec.control.taylor_delta`, with
  the box ``D = 1``) for one agent and batched over 1e5 agents.
- ``qp``: a general QP solver on the same problem P2 (13), ``min ||d||^2 + alpha z . d`` subject
  to ``|d_i| <= D = 1`` with ``z = grad det J(p_pred)`` (:func:`locsec.core.fisher.grad_det_fim`),
  one agent after another: (a) cvxpy with one compiled, DPP-parametrised problem (``cp.Parameter``
  for ``z``; OSQP and Clarabel, ``warm_start=True``) and (b) OSQP set up once (``update(q=...)``
  and ``solve()`` per decision, warm starts on). Tolerances are tight (1e-9) so that every answer
  can be checked against ``taylor_delta`` to 1e-5 on the timed instances (and, untimed, on the
  same instances with ``z`` scaled by 10, where the box binds).
- ``nlp``: the NLP reference of the ``exact`` and ``horizon`` controllers
  (``solver="ipopt"``, CasADi/IPOPT run agent by agent) on the same decision for a few agents,
  against the batched projected Newton solver; per-decision ratio and the largest difference of
  the two answers. ``solve_ipopt`` builds its CasADi problem at every call, so its per-decision
  cost is also given as the marginal cost of one more agent (slope between 1 and ``k`` agents).

How
---
The decision is the one at step ``t = 3`` of the letter scenario: the certainty-equivalent states
are the adversary filter's estimates after three measurements along nominal (uncontrolled) truths
simulated with a fixed seed, the nominal input is ``plant.policy(3, x)``, and ``belief`` is the
filter state itself (``expected`` averages over it). Each figure is the median
(:func:`common.median_seconds`) of repeated timings; calls shorter than ~20 ms are looped so that
one timing lasts at least that long, and the loop time divided by its length is reported. Ratios
are between figures measured side by side in the same run.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from common import median_seconds, write_results
from locsec.adversary import FilterState
from locsec.config.scenario import letter_scenario
from locsec.control import taylor_delta
from locsec.core.fisher import grad_det_fim

ALPHA = 2.0
D_MAX = 1.0
T_DECIDE = 3
AGENTS = 100
CONTROLLERS = ("taylor", "exact", "horizon", "expected")
TOL = 1e-5
#: The answers are also checked (untimed) with z scaled by this, where the box mostly binds.
ACTIVE_SCALE = 10.0
TARGETS = {
    "taylor_batched_decisions_per_second": 1e7,
    "taylor_single_agent_us": 20.0,
    "taylor_speedup_over_cvxpy_per_decision": 1000.0,
}


def per_call(fn: Callable[[], Any], repeats: int, min_seconds: float = 0.02) -> float:
    """Median seconds of one ``fn()``; fast calls are looped to last ``min_seconds`` per timing."""
    tic = time.perf_counter()
    fn()
    once = time.perf_counter() - tic
    inner = max(1, int(min_seconds / max(once, 1e-9)))
    if inner == 1:
        return median_seconds(fn, repeats)

    def loop() -> None:
        for _ in range(inner):
            fn()

    return median_seconds(loop, repeats) / inner


def decision_inputs(runs: int, seed: int = 0) -> dict[str, Any]:
    """Certainty-equivalent states, nominal inputs and filter beliefs at step ``T_DECIDE``."""
    scenario = letter_scenario()
    plant = scenario.build_plant()
    pf = scenario.build_adversary(plant)
    rng = np.random.default_rng(seed)
    x = np.tile(scenario.build_start(), (runs, 1))
    belief = pf.init(rng, runs)
    for t in range(T_DECIDE):
        u = plant.policy(t, x)
        x = plant.dynamics.step(x, u, rng.standard_normal((runs, 4)))
        belief = pf.step(belief, u, plant.network.sample(x[:, :2], rng), rng)
    x_ce = pf.estimate(belief)
    return {
        "scenario": scenario,
        "plant": plant,
        "x_ce": x_ce,
        "nominal": plant.policy(T_DECIDE, x_ce),
        "belief": belief,
    }


def first(belief: FilterState, r: int) -> FilterState:
    return FilterState(belief.particles[:r], belief.log_weights[:r])


def bench_controllers(inp: dict[str, Any], repeats: int) -> dict[str, Any]:
    scenario, plant = inp["scenario"], inp["plant"]
    out: dict[str, Any] = {}
    for name in CONTROLLERS:
        controller = scenario.build_controller(name=name, alpha=ALPHA)
        out[name] = {}
        for r in (1, AGENTS):
            rng = np.random.default_rng(7)
            belief = first(inp["belief"], r)
            x_ce, nominal = inp["x_ce"][:r], inp["nominal"][:r]

            def call(
                c: Any = controller,
                x: np.ndarray = x_ce,
                u: np.ndarray = nominal,
                b: FilterState = belief,
                g: np.random.Generator = rng,
            ) -> Any:
                return c.decide(plant, T_DECIDE, x, u, g, memory=None, belief=b)

            seconds = per_call(call, repeats)
            decision = call()
            out[name][str(r)] = {
                "agents": r,
                "us_per_call": seconds * 1e6,
                "us_per_decision": seconds / r * 1e6,
                "decisions_per_second": r / seconds,
                "converged_fraction": (
                    None if decision.converged is None else float(np.mean(decision.converged))
                ),
            }
    return out


def predicted_positions(inp: dict[str, Any]) -> np.ndarray:
    return inp["plant"].dynamics.predict_position(inp["x_ce"], inp["nominal"], steps=2)


def bench_taylor_delta(inp: dict[str, Any], repeats: int, batch: int) -> dict[str, Any]:
    net = inp["plant"].network
    alpha = ALPHA * inp["plant"].dynamics.dt
    p_pred = predicted_positions(inp)
    one = p_pred[:1]
    many = np.tile(p_pred, (batch // p_pred.shape[0] + 1, 1))[:batch]
    t_one = per_call(lambda: taylor_delta(one, net.nodes, alpha, D_MAX, net.rii), repeats)
    t_many = per_call(lambda: taylor_delta(many, net.nodes, alpha, D_MAX, net.rii), repeats)
    controller = inp["scenario"].build_controller(name="taylor", alpha=ALPHA)
    x_many = np.tile(inp["x_ce"], (batch // AGENTS + 1, 1))[:batch]
    u_many = np.tile(inp["nominal"], (batch // AGENTS + 1, 1))[:batch]
    rng = np.random.default_rng(0)
    t_ctrl = per_call(
        lambda: controller.decide(inp["plant"], T_DECIDE, x_many, u_many, rng), repeats
    )
    return {
        "d_max": D_MAX,
        "single_agent": {"us_per_decision": t_one * 1e6, "decisions_per_second": 1.0 / t_one},
        "batched": {
            "agents": batch,
            "seconds_per_call": t_many,
            "ns_per_decision": t_many / batch * 1e9,
            "decisions_per_second": batch / t_many,
        },
        "controller_decide_batched": {
            "agents": batch,
            "note": "TaylorController.decide (prediction included), letter's D = inf",
            "ns_per_decision": t_ctrl / batch * 1e9,
            "decisions_per_second": batch / t_ctrl,
        },
    }


def qp_instances(inp: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, float]:
    """Gradients ``z`` of the timed instances, their closed-form answers, and alpha."""
    net = inp["plant"].network
    alpha = ALPHA * inp["plant"].dynamics.dt
    p_pred = predicted_positions(inp)
    z = grad_det_fim(p_pred, net.nodes, net.rii)
    return z, taylor_delta(p_pred, net.nodes, alpha, D_MAX, net.rii), alpha


def bench_cvxpy(z: np.ndarray, expected: np.ndarray, alpha: float, repeats: int) -> dict:
    import cvxpy as cp

    d = cp.Variable(2)
    zp = cp.Parameter(2)
    problem = cp.Problem(cp.Minimize(cp.sum_squares(d) + alpha * (zp @ d)), [cp.abs(d) <= D_MAX])
    if not problem.is_dpp():
        raise RuntimeError("the parametrised P2 must be DPP")
    solvers = {
        "OSQP": (
            cp.OSQP,
            {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": False, "max_iter": 100_000},
        ),
        "CLARABEL": (cp.CLARABEL, {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}),
    }
    out = {"cvxpy": cp.__version__}
    for label, (solver, options) in solvers.items():
        answers = np.empty_like(z)

        def solve_all(s: Any = solver, o: dict = options, a: np.ndarray = answers) -> None:
            for k in range(z.shape[0]):
                zp.value = z[k]
                problem.solve(solver=s, warm_start=True, **o)
                a[k] = d.value

        solve_all()  # compiles the problem (the cache makes later solves reuse it)
        seconds = median_seconds(solve_all, repeats) / z.shape[0]
        err = float(np.max(np.abs(answers - expected)))
        # Untimed: the same instances with z scaled by ACTIVE_SCALE, so that the box binds.
        boxed = np.empty_like(z)
        for k in range(z.shape[0]):
            zp.value = ACTIVE_SCALE * z[k]
            problem.solve(solver=solver, warm_start=True, **options)
            boxed[k] = d.value
        err_boxed = float(np.max(np.abs(boxed - closed_form(ACTIVE_SCALE * z, alpha))))
        out[label] = {
            "us_per_decision": seconds * 1e6,
            "decisions_per_second": 1.0 / seconds,
            "max_abs_error_vs_taylor_delta": err,
            "max_abs_error_vs_taylor_delta_box_active": err_boxed,
            "matches_taylor_delta": bool(err <= TOL and err_boxed <= TOL),
        }
    return out


def closed_form(z: np.ndarray, alpha: float) -> np.ndarray:
    """P2's solution for given gradients (what ``taylor_delta`` computes from ``p_pred``)."""
    return np.clip(-0.5 * alpha * z, -D_MAX, D_MAX)


def bench_osqp(z: np.ndarray, expected: np.ndarray, alpha: float, repeats: int) -> dict:
    import osqp
    import scipy.sparse as sp

    solver = osqp.OSQP()
    solver.setup(
        sp.csc_matrix(2.0 * np.eye(2)),  # OSQP minimises x'Px / 2 + q'x
        alpha * z[0],
        sp.csc_matrix(np.eye(2)),
        -D_MAX * np.ones(2),
        D_MAX * np.ones(2),
        verbose=False,
        warm_starting=True,
        polishing=False,
        eps_abs=1e-9,
        eps_rel=1e-9,
        max_iter=100_000,
    )
    answers = np.empty_like(z)
    iterations = np.empty(z.shape[0])

    def solve_all() -> None:
        for k in range(z.shape[0]):
            solver.update(q=alpha * z[k])
            result = solver.solve()
            answers[k] = result.x
            iterations[k] = result.info.iter

    seconds = median_seconds(solve_all, repeats) / z.shape[0]
    err = float(np.max(np.abs(answers - expected)))
    its = float(np.median(iterations))
    boxed = np.empty_like(z)
    for k in range(z.shape[0]):  # untimed: the box binds
        solver.update(q=alpha * ACTIVE_SCALE * z[k])
        boxed[k] = solver.solve().x
    err_boxed = float(np.max(np.abs(boxed - closed_form(ACTIVE_SCALE * z, alpha))))
    return {
        "osqp": osqp.__version__,
        "us_per_decision": seconds * 1e6,
        "decisions_per_second": 1.0 / seconds,
        "median_iterations": its,
        "max_abs_error_vs_taylor_delta": err,
        "max_abs_error_vs_taylor_delta_box_active": err_boxed,
        "matches_taylor_delta": bool(err <= TOL and err_boxed <= TOL),
    }


def bench_nlp(inp: dict[str, Any], agents: int, repeats: int) -> dict[str, Any]:
    scenario, plant = inp["scenario"], inp["plant"]
    out: dict[str, Any] = {}
    for name in ("exact", "horizon"):
        newton = scenario.build_controller(name=name, alpha=ALPHA)
        ipopt = scenario.build_controller(name=name, alpha=ALPHA, solver="ipopt")

        def call(c: Any, r: int) -> Any:
            return c.decide(
                plant,
                T_DECIDE,
                inp["x_ce"][:r],
                inp["nominal"][:r],
                np.random.default_rng(0),
                memory=None,
                belief=first(inp["belief"], r),
            )

        t_ip_one = median_seconds(lambda c=ipopt: call(c, 1), repeats)
        t_ip = median_seconds(lambda c=ipopt: call(c, agents), repeats)
        t_nw = per_call(lambda c=newton: call(c, agents), repeats)
        t_nw_batch = per_call(lambda c=newton: call(c, AGENTS), repeats)
        diff = np.abs(call(newton, agents).delta - call(ipopt, agents).delta)
        ipopt_per = t_ip / agents
        marginal = (t_ip - t_ip_one) / (agents - 1) if agents > 1 else t_ip
        newton_batch_per = t_nw_batch / AGENTS
        out[name] = {
            "agents": agents,
            "ipopt_us_per_decision": ipopt_per * 1e6,
            "ipopt_marginal_us_per_decision": marginal * 1e6,
            "newton_us_per_decision_same_agents": t_nw / agents * 1e6,
            "newton_us_per_decision_batched_100": newton_batch_per * 1e6,
            "ratio_ipopt_over_newton_batched_100": ipopt_per / newton_batch_per,
            "ratio_ipopt_marginal_over_newton_batched_100": marginal / newton_batch_per,
            "ratio_ipopt_over_newton_same_agents": t_ip / t_nw,
            "max_abs_delta_difference": float(diff.max()),
        }
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, a few seconds")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else args.repeats
    load = os.getloadavg()[0]
    inp = decision_inputs(AGENTS)

    controllers = bench_controllers(inp, repeats)
    closed = bench_taylor_delta(inp, repeats, 10_000 if args.quick else 100_000)
    z, expected, alpha = qp_instances(inp)
    n_qp = 20 if args.quick else AGENTS
    cvx = bench_cvxpy(z[:n_qp], expected[:n_qp], alpha, 1 if args.quick else 3)
    direct = bench_osqp(z[:n_qp], expected[:n_qp], alpha, repeats)
    nlp = bench_nlp(inp, 2 if args.quick else 5, 1 if args.quick else 3)

    taylor_single = closed["single_agent"]["us_per_decision"]
    taylor_batched_us = closed["batched"]["ns_per_decision"] / 1e3
    cvx_us = cvx["OSQP"]["us_per_decision"]
    cvx_best_us = min(cvx["OSQP"]["us_per_decision"], cvx["CLARABEL"]["us_per_decision"])
    ratios = {
        "cvxpy_osqp_over_taylor_delta_single": cvx_us / taylor_single,
        "cvxpy_osqp_over_taylor_delta_batched": cvx_us / taylor_batched_us,
        "cvxpy_fastest_over_taylor_delta_single": cvx_best_us / taylor_single,
        "cvxpy_fastest_over_taylor_delta_batched": cvx_best_us / taylor_batched_us,
        "osqp_direct_over_taylor_delta_single": direct["us_per_decision"] / taylor_single,
        "osqp_direct_over_taylor_delta_batched": direct["us_per_decision"] / taylor_batched_us,
        "cvxpy_osqp_over_taylor_controller_single": (
            cvx_us / controllers["taylor"]["1"]["us_per_decision"]
        ),
    }
    target = TARGETS
    met = {
        "taylor_delta_batched_decisions_per_second": (
            closed["batched"]["decisions_per_second"]
            >= target["taylor_batched_decisions_per_second"]
        ),
        "taylor_controller_batched_decisions_per_second": (
            closed["controller_decide_batched"]["decisions_per_second"]
            >= target["taylor_batched_decisions_per_second"]
        ),
        "taylor_delta_single_agent_us": taylor_single <= target["taylor_single_agent_us"],
        "taylor_controller_single_agent_us": (
            controllers["taylor"]["1"]["us_per_call"] <= target["taylor_single_agent_us"]
        ),
        "speedup_over_cvxpy_single_agent": (
            ratios["cvxpy_fastest_over_taylor_delta_single"]
            >= target["taylor_speedup_over_cvxpy_per_decision"]
        ),
        "speedup_over_cvxpy_batched": (
            ratios["cvxpy_fastest_over_taylor_delta_batched"]
            >= target["taylor_speedup_over_cvxpy_per_decision"]
        ),
        "qp_answers_match_taylor_delta": bool(
            cvx["OSQP"]["matches_taylor_delta"]
            and cvx["CLARABEL"]["matches_taylor_delta"]
            and direct["matches_taylor_delta"]
        ),
    }
    results = {
        "quick": args.quick,
        "load_average_1m_at_start": load,
        "scenario": "letter",
        "decision_step": T_DECIDE,
        "belief_particles": int(inp["belief"].particles.shape[1]),
        "alpha": ALPHA,
        "qp_d_max": D_MAX,
        "qp_instances": int(n_qp),
        "qp_active_box_fraction": float(np.mean(np.abs(expected[:n_qp]) >= D_MAX)),
        "qp_active_box_fraction_scaled_check": float(
            np.mean(np.abs(closed_form(ACTIVE_SCALE * z[:n_qp], alpha)) >= D_MAX)
        ),
        "controllers": controllers,
        "taylor_delta": closed,
        "cvxpy": cvx,
        "osqp_direct": direct,
        "nlp_reference": nlp,
        "ratios": ratios,
        "targets": {**target, "met": met},
    }
    write_results("controllers", results)
    return results


if __name__ == "__main__":
    import json

    print(json.dumps(main(), indent=2))
