"""The exact batched QP of the constrained P2 (13) against general QP solvers, per decision.

What is measured
----------------
- ``batched``: :func:`locsec.core.qp.solve_qp` (argument checks included) on ``R`` = 1e2,
  1e3, 1e4, 1e5 and 1e6 agents with 4 constraint rows each and the box ``|delta_i| <= 1``:
  seconds per call, nanoseconds per decision and decisions per second, at the default kernel
  (``"auto"``: the compiled kernel from :data:`locsec.core.qp.COMPILED_MIN_RUNS` agents where
  numba is installed; which one ran is stored per size) and with ``kernel = "numpy"``
  (``random_numpy``, ``safety_numpy``) side by side, for two mixes:
  ``random`` (unit rows of random direction, offsets uniform in [0, 2]: the rows bind in about
  half of the agents and two rows in about a tenth: the solver's hard case) and ``safety``
  (the rows :meth:`locsec.models.safety.Safety.constraints` builds on the ``keep_out`` scenario: one
  keep-out disc, the speed limit through an 8-gon, 9 rows, and the input box ``|u_i| <= 3``
  with the scenario's ``D = inf``, at the states of a constrained closed loop with random
  secrecy targets; see :func:`safety_problems`. With ``D = 1`` the letter's box and the speed
  limit contradict each other at the last steps, where the nominal input itself accelerates
  past the limit: that is measured in ``safety_d1_infeasible_fraction``).
  Each mix records the fraction of agents where a row binds, where two bind, and where the
  problem is infeasible (least-violation answer).
- ``reference``: the same problems one agent after another by (a) DAQP through qpsolvers
  (``qpsolvers.solve_problem``), (b) DAQP called directly (``daqp.solve``, the dual active-set
  method in C), (c) OSQP set up once and updated per agent (``eps 1e-9``), (d) a compiled
  cvxpy problem with Clarabel (``cp.Parameter`` target, DPP): microseconds per decision, the
  ratio to the batched solver's per-decision time at 1e6 agents, and the largest difference of
  the answers on the feasible instances.

How
---
Each figure is the median (:func:`common.median_seconds`) of repeated timings after one untimed
call; the references run on the first ``REFERENCE_AGENTS`` instances of the ``random`` mix.
Ratios are between figures measured side by side in the same run. The load average at the start
is recorded: run on an idle machine.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings
from typing import Any

import numpy as np

import locsec.core.qp as qp
from common import median_seconds, write_results
from locsec.config.scenario import load_scenario
from locsec.core.qp import solve_qp

SIZES = (100, 1_000, 10_000, 100_000, 1_000_000)
ROWS = 4
D_MAX = 1.0
REFERENCE_AGENTS = 2000
#: Agents simulated for the ``safety`` mix (their 10 steps' problems are tiled beyond that).
SAFETY_DISTINCT = 20_000
TARGET_DECISIONS_PER_SECOND = 1e6
SCENARIO = os.path.join(os.path.dirname(__file__), "..", "scenarios", "keep_out.toml")


def random_problems(runs: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Targets, unit rows and offsets: the ``random`` mix."""
    rng = np.random.default_rng(seed)
    angle = rng.uniform(0.0, 2.0 * np.pi, (runs, ROWS))
    a = np.stack([np.cos(angle), np.sin(angle)], axis=2)
    return {
        "target": rng.normal(0.0, 1.0, (runs, 2)),
        "A": a,
        "b": rng.uniform(0.0, 2.0, (runs, ROWS)),
        "lower": np.full((runs, 2), -D_MAX),
        "upper": np.full((runs, 2), D_MAX),
    }


def safety_problems(runs: int, seed: int = 0, d_max: float | None = None) -> dict[str, np.ndarray]:
    """The ``keep_out`` scenario's rows at the states of a constrained closed loop.

    At most ``SAFETY_DISTINCT`` agents are simulated: the nominal schedule plus the constrained
    P2's answer for a random secrecy target ``N(0, 1.5^2)`` per step, the scenario's
    disturbance; the states, nominal inputs and targets of every step are pooled and tiled to
    ``runs`` problems.
    """
    scenario = load_scenario(SCENARIO)
    plant, safety = scenario.build_plant(), scenario.build_safety()
    rng = np.random.default_rng(seed)
    agents = min(runs, SAFETY_DISTINCT)
    x = np.tile(scenario.build_start(), (agents, 1))
    pooled: list[dict[str, np.ndarray]] = []
    for t in range(plant.steps):
        pi = plant.policy(t, x)
        box = scenario.controller.d_max if d_max is None else d_max
        cons = safety.constraints(x, pi, plant.dynamics, d_max=box)
        target = rng.normal(0.0, 1.5, (agents, 2))
        pooled.append(
            {"target": target, "A": cons.A, "b": cons.b, "lower": cons.lower, "upper": cons.upper}
        )
        res = solve_qp(target, cons.A, cons.b, cons.lower, cons.upper)
        x = plant.dynamics.step(x, pi + res.delta, rng.standard_normal((agents, 4)))
    pick = rng.permutation(agents * plant.steps)
    reps = -(-runs // (agents * plant.steps))
    index = np.tile(pick, reps)[:runs]
    return {key: np.concatenate([p[key] for p in pooled])[index] for key in pooled[0]}


def bench_batched(
    make: Any, repeats: int, sizes: tuple[int, ...], kernel: str = "auto"
) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for runs in sizes:
        prob = make(runs)
        reps = repeats if runs <= 100_000 else max(1, repeats // 2)
        inner = max(1, 20_000 // runs)

        def call(p: dict[str, np.ndarray] = prob, k: int = inner) -> Any:
            for _ in range(k):
                res = solve_qp(p["target"], p["A"], p["b"], p["lower"], p["upper"], kernel)
            return res

        seconds = median_seconds(call, reps) / inner
        res = call()
        out[str(runs)] = {
            "agents": runs,
            "kernel": "numba" if qp._use_compiled(kernel, runs) is not None else "numpy",
            "rows": int(prob["A"].shape[1]),
            "seconds_per_call": seconds,
            "ns_per_decision": seconds / runs * 1e9,
            "decisions_per_second": runs / seconds,
            "binding_fraction": float(np.mean(res.active.any(axis=1))),
            "two_binding_fraction": float(np.mean(res.active.sum(axis=1) >= 2)),
            "infeasible_fraction": float(np.mean(res.infeasible)),
        }
    return out


def bench_reference(prob: dict[str, np.ndarray], repeats: int) -> dict[str, Any]:
    """The same problems one agent after another by general QP solvers."""
    import cvxpy as cp
    import daqp
    import osqp
    import qpsolvers
    from scipy import sparse

    h2 = 2.0 * np.eye(2)
    rows = prob["A"].shape[1]
    out: dict[str, Any] = {}

    def record(name: str, fn: Any, n: int, reps: int) -> None:
        """Time ``fn(k)`` for the first ``n`` instances; compare with the batched answers."""
        sub = {key: value[:n] for key, value in prob.items()}
        ours = solve_qp(sub["target"], sub["A"], sub["b"], sub["lower"], sub["upper"])
        answers = np.full((n, 2), np.nan)

        def run_all() -> None:
            for k in range(n):
                answers[k] = fn(k)

        seconds = median_seconds(run_all, reps, warmup=1) / n
        ok = ~ours.infeasible
        found = np.isfinite(answers).all(axis=1) & ok
        out[name] = {
            "instances": n,
            "us_per_decision": seconds * 1e6,
            "decisions_per_second": 1.0 / seconds,
            "max_abs_difference": float(np.max(np.abs(answers[found] - ours.delta[found]))),
            "answered_fraction_of_feasible": float(found.sum() / max(ok.sum(), 1)),
            "infeasible_instances": int((~ok).sum()),
        }

    n_all = prob["target"].shape[0]

    def via_qpsolvers(k: int) -> np.ndarray:
        problem = qpsolvers.Problem(
            h2,
            -2.0 * prob["target"][k],
            prob["A"][k],
            prob["b"][k],
            lb=prob["lower"][k],
            ub=prob["upper"][k],
        )
        sol = qpsolvers.solve_problem(problem, solver="daqp", primal_tol=1e-12)
        return sol.x if sol.found else np.full(2, np.nan)

    record("qpsolvers_daqp", via_qpsolvers, n_all, repeats)

    a_all = np.ascontiguousarray(prob["A"])
    upper = np.ascontiguousarray(np.concatenate([prob["upper"], prob["b"]], axis=1))
    lower = np.concatenate([prob["lower"], np.full(prob["b"].shape, -1e30)], axis=1)
    lower = np.ascontiguousarray(lower)
    f_all = np.ascontiguousarray(-2.0 * prob["target"])

    def via_daqp(k: int) -> np.ndarray:
        x, _, flag, _ = daqp.solve(h2, f_all[k], a_all[k], upper[k], lower[k], primal_tol=1e-12)
        return x if flag == 1 else np.full(2, np.nan)

    record("daqp_direct", via_daqp, n_all, repeats)

    # OSQP set up once on the pattern [I; A] (column-major nonzeros: 1, A[:, 0], 1, A[:, 1]).
    pattern = sparse.csc_matrix(np.vstack([np.eye(2), np.ones((rows, 2))]))
    solver = osqp.OSQP()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        solver.setup(
            sparse.csc_matrix(h2),
            np.zeros(2),
            pattern,
            np.full(rows + 2, -1e30),
            np.full(rows + 2, 1e30),
            verbose=False,
            eps_abs=1e-9,
            eps_rel=1e-9,
            max_iter=100_000,
            polishing=False,
        )

    def via_osqp(k: int) -> np.ndarray:
        a = prob["A"][k]
        solver.update(
            q=-2.0 * prob["target"][k],
            Ax=np.concatenate([[1.0], a[:, 0], [1.0], a[:, 1]]),
            l=np.concatenate([prob["lower"][k], np.full(rows, -1e30)]),
            u=np.concatenate([prob["upper"][k], prob["b"][k]]),
        )
        result = solver.solve()
        return result.x if result.info.status_val in (1, 2) else np.full(2, np.nan)

    record("osqp_updated", via_osqp, n_all, max(1, repeats // 2))

    c_par, a_par, b_par = cp.Parameter(2), cp.Parameter((rows, 2)), cp.Parameter(rows)
    lo_par, hi_par = cp.Parameter(2), cp.Parameter(2)
    d = cp.Variable(2)
    problem = cp.Problem(
        cp.Minimize(cp.sum_squares(d - c_par)),
        [a_par @ d <= b_par, d >= lo_par, d <= hi_par],
    )

    def via_cvxpy(k: int) -> np.ndarray:
        c_par.value, a_par.value, b_par.value = prob["target"][k], prob["A"][k], prob["b"][k]
        lo_par.value, hi_par.value = prob["lower"][k], prob["upper"][k]
        problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
        return d.value if problem.status == "optimal" else np.full(2, np.nan)

    record("cvxpy_clarabel", via_cvxpy, min(n_all, 300), 1)
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, a few seconds")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else args.repeats
    sizes = SIZES[:3] if args.quick else SIZES
    load = os.getloadavg()[0]
    tic = time.perf_counter()
    batched = {  # the default kernel ("auto"), and the NumPy path side by side
        "random": bench_batched(random_problems, repeats, sizes),
        "safety": bench_batched(safety_problems, repeats, sizes),
        "random_numpy": bench_batched(random_problems, repeats, sizes, "numpy"),
        "safety_numpy": bench_batched(safety_problems, repeats, sizes, "numpy"),
    }
    compiled_over_numpy = {
        mix: {
            size: batched[mix][size]["decisions_per_second"]
            / batched[f"{mix}_numpy"][size]["decisions_per_second"]
            for size in batched[mix]
        }
        for mix in ("random", "safety")
    }
    with_d1 = safety_problems(SAFETY_DISTINCT, d_max=1.0)
    d1 = solve_qp(with_d1["target"], with_d1["A"], with_d1["b"], with_d1["lower"], with_d1["upper"])
    n_ref = 200 if args.quick else REFERENCE_AGENTS
    reference = bench_reference(random_problems(n_ref, seed=1), 1 if args.quick else 3)
    largest = str(sizes[-1])
    ours_us = batched["random"][largest]["ns_per_decision"] / 1e3
    ratios = {
        f"{name}_over_batched_{largest}": reference[name]["us_per_decision"] / ours_us
        for name in ("qpsolvers_daqp", "daqp_direct", "osqp_updated", "cvxpy_clarabel")
    }
    results = {
        "quick": args.quick,
        "load_average_1m_at_start": load,
        "rows": ROWS,
        "d_max": D_MAX,
        "batched": batched,
        "safety_d1_infeasible_fraction": float(np.mean(d1.infeasible)),
        "reference": reference,
        "ratios": ratios,
        "targets": {"batched_decisions_per_second": TARGET_DECISIONS_PER_SECOND},
        "default_over_numpy_decisions_per_second": compiled_over_numpy,
        "met": {
            mix: bool(batched[mix][largest]["decisions_per_second"] >= TARGET_DECISIONS_PER_SECOND)
            for mix in ("random", "safety")
        },
        "max_abs_difference_vs_references": max(
            reference[name]["max_abs_difference"]
            for name in ("qpsolvers_daqp", "daqp_direct", "osqp_updated", "cvxpy_clarabel")
        ),
        "wall_seconds": time.perf_counter() - tic,
    }
    path = write_results("qp", results)
    for mix, rows in batched.items():
        for size, row in rows.items():
            print(
                f"{mix:12s} R={size:>8s} {row['kernel']}: {row['decisions_per_second']:.3g}/s "
                f"({row['ns_per_decision']:.0f} ns each; binding {row['binding_fraction']:.2f},"
                f" two {row['two_binding_fraction']:.2f}, infeasible"
                f" {row['infeasible_fraction']:.3f})"
            )
    for name in ("qpsolvers_daqp", "daqp_direct", "osqp_updated", "cvxpy_clarabel"):
        ref = reference[name]
        print(
            f"{name:16s}: {ref['us_per_decision']:.1f} us/decision, max |diff| "
            f"{ref['max_abs_difference']:.2g}, x{ratios[f'{name}_over_batched_{largest}']:.0f}"
        )
    print(f"wrote {path}")
    return results


if __name__ == "__main__":
    main()
