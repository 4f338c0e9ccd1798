"""Run every benchmark and combine their results, with a summary of the headline figures.

Each benchmark (:data:`BENCHMARKS`: the filters, controllers, Fisher kernels, ``reproduce``,
``compare``, the longest silence of every command, ...)
runs in a fresh interpreter, one after the other (so that no two compete for the two cores), with
``--quick`` passed through; each writes its own ``results/<name>.json``. This script then reads
them back and writes ``results/all.json``: every benchmark's output under its name, the wall time
and exit status of each run, and a top-level ``summary`` table of the headline figures, each with
its target and whether the target is met (``null`` where a figure is missing, e.g. in a quick
run or after a failure).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from common import RESULTS, write_results

HERE = Path(__file__).resolve().parent
#: script -> the name of the JSON file it writes
BENCHMARKS = {
    "bench_filter": "filter",
    "bench_controllers": "controllers",
    "bench_fisher": "fisher",
    "bench_reproduce": "reproduce",
    "bench_rbpf": "rbpf",
    "bench_sensing": "sensing",
    "bench_envs": "envs",
    "bench_animate": "animate",
    "bench_stonesoup": "stonesoup",
    "bench_bound": "bound",
    "bench_compare": "compare_speed",
    "bench_silence": "silence",
    "bench_qp": "qp",
}


def get(data: dict[str, Any], *path: str) -> Any:
    """``data[path[0]][path[1]]...``, or None if any key is missing."""
    for key in path:
        if not isinstance(data, dict) or key not in data:
            return None
        data = data[key]
    return data


def row(
    benchmark: str,
    figure: str,
    value: Any,
    unit: str,
    target: float | None = None,
    at_least: bool = True,
) -> dict[str, Any]:
    """One summary line; ``met`` compares ``value`` with ``target`` (None if either is missing)."""
    met = None
    if target is not None and isinstance(value, int | float) and not isinstance(value, bool):
        met = bool(value >= target) if at_least else bool(value <= target)
    elif target is None and isinstance(value, bool):
        met = value
    return {
        "benchmark": benchmark,
        "figure": figure,
        "value": value,
        "unit": unit,
        "target": None if target is None else (">= " if at_least else "<= ") + f"{target:g}",
        "met": met,
    }


def summary(results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    f = results.get("filter", {})
    c = results.get("controllers", {})
    h = results.get("fisher", {})
    r = results.get("reproduce", {})
    rate = 1e7
    names = {"rbpf": "Rao-Blackwellised", "bootstrap": "bootstrap"}
    rows = []
    for kind in ("rbpf", "bootstrap"):
        rows.append(
            row(
                "filter",
                f"{names[kind]} filter, compiled kernel, particle-steps/s, R=100, N=1e4, 1 thread",
                get(
                    f,
                    "variants",
                    "10000",
                    f"{kind}_numba",
                    "one_thread",
                    "particle_steps_per_second",
                ),
                "1/s",
                get(f, "targets", "particle_steps_per_second_at_R100_N1e4"),
            )
        )
    for kind in ("rbpf", "bootstrap"):
        for n, label in (("1000", "1e3"), ("10000", "1e4"), ("100000", "1e5")):
            rows.append(
                row(
                    "filter",
                    f"{names[kind]}, compiled, speed-up over Stone Soup, N={label}, 1 vs 1 thread",
                    get(f, "ratio_over_stonesoup", n, f"{kind}_numba", "one_thread_vs_one_thread"),
                    "x",
                    get(f, "targets", "speedup_over_stonesoup"),
                )
            )
    for kind in ("rbpf", "bootstrap"):
        for n, label in (("1000", "1e3"), ("10000", "1e4"), ("100000", "1e5")):
            rows.append(
                row(
                    "filter",
                    f"{names[kind]}, compiled step over NumPy's draws alone, N={label}, 1 thread",
                    get(f, "variants", n, f"{kind}_numba", "one_thread", "over_draws_numpy"),
                    "x",
                    get(f, "targets", "step_over_draws_alone"),
                    at_least=False,
                )
            )
        rows.append(
            row(
                "filter",
                f"{names[kind]}, compiled step over the kernel's own draws alone, N=1e4, 1 thread",
                get(f, "variants", "10000", f"{kind}_numba", "one_thread", "over_draws_kernel"),
                "x",
            )
        )
    for kind in ("rbpf", "bootstrap"):
        rows.append(
            row(
                "filter",
                f"{names[kind]} filter, NumPy kernel, particle-steps/s, R=100, N=1e4, 1 thread",
                get(
                    f,
                    "variants",
                    "10000",
                    f"{kind}_numpy",
                    "one_thread",
                    "particle_steps_per_second",
                ),
                "1/s",
            )
        )
    rows += [
        row(
            "filter",
            "Stone Soup particle-steps/s, N=1e4, 1 thread",
            get(f, "stonesoup", "10000", "one_thread", "particle_steps_per_second"),
            "1/s",
        ),
        row(
            "filter",
            "peak memory of one step, R=100, N=1e5, compiled kernel (Rao-Blackwellised)",
            get(f, "variants", "100000", "rbpf_numba", "peak_step_mib"),
            "MiB",
        ),
        row(
            "filter",
            "peak memory of one step, R=100, N=1e5, NumPy kernel (Rao-Blackwellised)",
            get(f, "variants", "100000", "rbpf_numpy", "peak_step_mib"),
            "MiB",
        ),
        row(
            "filter",
            "compiled and NumPy kernels: position RMSE within 3 paired SE, every example network",
            get(f, "kernel_agreement", "agree_within_3_se"),
            "",
        ),
        row(
            "filter",
            "position RMSE agrees with Stone Soup (all steps within 3 SE)",
            get(f, "agreement", "agree_within_3_se"),
            "",
        ),
        row(
            "controllers",
            "taylor_delta decisions/s, 1e5 agents batched",
            get(c, "taylor_delta", "batched", "decisions_per_second"),
            "1/s",
            rate,
        ),
        row(
            "controllers",
            "taylor_delta, single agent",
            get(c, "taylor_delta", "single_agent", "us_per_decision"),
            "us",
            20.0,
            at_least=False,
        ),
        row(
            "controllers",
            "TaylorController.decide, single agent",
            get(c, "controllers", "taylor", "1", "us_per_call"),
            "us",
            20.0,
            at_least=False,
        ),
        row(
            "controllers",
            "speed-up per decision over compiled cvxpy, taylor_delta single agent",
            get(c, "ratios", "cvxpy_fastest_over_taylor_delta_single"),
            "x",
            1000.0,
        ),
        row(
            "controllers",
            "speed-up per decision over compiled cvxpy, taylor_delta batched",
            get(c, "ratios", "cvxpy_fastest_over_taylor_delta_batched"),
            "x",
            1000.0,
        ),
        row(
            "controllers",
            "OSQP (set up once) per decision",
            get(c, "osqp_direct", "us_per_decision"),
            "us",
        ),
        row(
            "controllers",
            "QP answers equal taylor_delta to 1e-5",
            get(c, "targets", "met", "qp_answers_match_taylor_delta"),
            "",
        ),
        row(
            "controllers",
            "exact: IPOPT / batched Newton (R=100) per decision",
            get(c, "nlp_reference", "exact", "ratio_ipopt_over_newton_batched_100"),
            "x",
        ),
        row(
            "controllers",
            "horizon: IPOPT / batched Newton (R=100) per decision",
            get(c, "nlp_reference", "horizon", "ratio_ipopt_over_newton_batched_100"),
            "x",
        ),
        row(
            "fisher",
            "det_fim per-node cost, S=10000 / S=10",
            get(h, "flatness_ratio_S10000_over_S10", "det_fim"),
            "x",
            2.0,
            at_least=False,
        ),
        row(
            "fisher",
            "grad_det_fim per-node cost, S=10000 / S=10",
            get(h, "flatness_ratio_S10000_over_S10", "grad_det_fim"),
            "x",
            2.0,
            at_least=False,
        ),
        row(
            "reproduce",
            "locsec reproduce at the defaults (Rao-Blackwellised, N=2000, kernel auto), wall time",
            get(r, "defaults", "median_wall_seconds"),
            "s",
            get(r, "targets", "defaults_seconds"),
            at_least=False,
        ),
        row(
            "reproduce",
            "locsec reproduce at the defaults, CPU time (user + system)",
            get(r, "defaults", "median_cpu_seconds"),
            "s",
        ),
        row(
            "reproduce",
            "locsec reproduce at the defaults with --kernel numpy, wall time",
            get(r, "defaults_numpy", "median_wall_seconds"),
            "s",
        ),
        row(
            "reproduce",
            "locsec reproduce, 0.2.0's default (bootstrap, N=8000), wall time",
            get(r, "bootstrap_8000", "median_wall_seconds"),
            "s",
        ),
        row(
            "reproduce",
            "defaults over --kernel numpy, wall-time ratio (same run)",
            get(r, "ratio_defaults_over_defaults_numpy"),
            "x",
        ),
        row(
            "reproduce",
            "locsec reproduce at N=1e5, wall time",
            get(r, "particles_1e5", "median_wall_seconds"),
            "s",
            get(r, "targets", "particles_1e5_seconds"),
            at_least=False,
        ),
        row(
            "reproduce",
            "locsec reproduce at N=1e5, CPU time (user + system)",
            get(r, "particles_1e5", "median_cpu_seconds"),
            "s",
        ),
    ]
    b = results.get("rbpf", {})
    rows.append(
        row(
            "rbpf",
            "Rao-Blackwellised / bootstrap filter step time, N=2000, R=50",
            get(b, "step_time", "2000", "rbpf_over_bootstrap"),
            "x",
        )
    )
    flat = get(results.get("sensing", {}), "flatness_ratio_S10000_over_S10")
    rows.append(
        row(
            "sensing",
            "largest per-node cost ratio S=10000 / S=10, every sensor model, det J and gradient",
            None if not flat else max(v for m in flat.values() for v in m.values()),
            "x",
            2.0,
            at_least=False,
        )
    )
    env_rows = get(results.get("envs", {}), "rows") or []
    default = next((e for e in env_rows if e.get("default")), None)
    rows.append(
        row(
            "envs",
            "vector env / SyncVectorEnv steps per second, 256 episodes, default particles",
            None if default is None else default["ratio"],
            "x",
            50.0,
        )
    )
    rows.append(
        row(
            "envs",
            "one-thread ceiling of that ratio at default particles: SyncVectorEnv cycle / "
            "the vector env's own random draws alone",
            None if default is None else default.get("ratio_ceiling"),
            "x",
        )
    )
    fewest = min(env_rows, key=lambda e: e["particles"], default=None)
    rows.append(
        row(
            "envs",
            "vector env / SyncVectorEnv steps per second, 256 episodes, "
            + ("" if fewest is None else f"{fewest['particles']} particles"),
            None if fewest is None else fewest["ratio"],
            "x",
            50.0,
        )
    )
    interop = results.get("stonesoup", {})
    rows.append(
        row(
            "stonesoup",
            "Stone Soup PF re-filtering locsec rollouts: position RMSE within 3 paired SE",
            get(interop, "agree_within_3_se"),
            "",
        )
    )
    anim = results.get("animate", {})
    rows.append(
        row(
            "animate",
            "locsec map letter (20 runs, PNG), command wall time",
            get(anim, "map", "cli_median_seconds"),
            "s",
            get(anim, "map", "target_seconds"),
            at_least=False,
        )
    )
    rows.append(
        row(
            "animate",
            "locsec animate letter (GIF, one frame per step), command wall time",
            get(anim, "animate", "cli_median_seconds"),
            "s",
            get(anim, "animate", "target_seconds"),
            at_least=False,
        )
    )
    bound = results.get("bound", {})
    rows.append(
        row(
            "bound",
            f"mission_bound letter ({get(bound, 'problems')} problems), wall time",
            get(bound, "timing", "locsec", "wall_seconds_median"),
            "s",
        )
    )
    rows.append(
        row(
            "bound",
            "mission_bound letter: every point converged (KKT residual)",
            get(bound, "converged"),
            "",
        )
    )
    peak = get(r, "particles_1e5", "peak_rss_mib")
    peak_target = get(r, "targets", "particles_1e5_peak_gib")
    rows.append(
        row(
            "reproduce",
            "locsec reproduce at N=1e5, peak RSS",
            None if peak is None else peak / 1024.0,
            "GiB",
            peak_target,
            at_least=False,
        )
    )
    c = results.get("compare_speed", {})
    rows += [
        row(
            "compare_speed",
            "locsec compare letter --runs 5, wall time (median, figures included)",
            get(c, "runs_5", "after", "median_wall_seconds"),
            "s",
            get(c, "targets", "runs_5_seconds"),
            at_least=False,
        ),
        row(
            "compare_speed",
            "locsec compare letter at its defaults (100 runs, every controller), wall time",
            get(c, "default", "wall_seconds"),
            "s",
            get(c, "targets", "default_seconds"),
            at_least=False,
        ),
    ]
    quiet = results.get("silence", {})
    rows.append(
        row(
            "silence",
            "longest silence of any command with its progress on "
            f"({len(get(quiet, 'commands') or {})} commands and cases: bench_silence)",
            get(quiet, "longest_silence_seconds"),
            "s",
            get(quiet, "targets", "longest_silence_seconds"),
            at_least=False,
        )
    )
    q = results.get("qp", {})
    safety = get(q, "batched", "safety") or {}
    if safety:
        largest = str(max(int(k) for k in safety))
        biggest = safety[largest]
        agents = f"{int(largest):.0e} agents batched"
        rows += [
            row(
                "qp",
                f"the keep-out QP ({biggest['rows']} rows), {agents}, decisions/s, default kernel "
                f"({biggest.get('kernel', 'numpy')})",
                biggest["decisions_per_second"],
                "1/s",
                get(q, "targets", "batched_decisions_per_second"),
            ),
            row(
                "qp",
                f"the keep-out QP, {agents}, decisions/s, NumPy kernel (same run)",
                get(q, "batched", "safety_numpy", largest, "decisions_per_second"),
                "1/s",
            ),
        ]
    return rows


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="pass --quick to every benchmark")
    parser.add_argument(
        "--only", nargs="*", choices=sorted(BENCHMARKS), help="run only these benchmarks"
    )
    parser.add_argument(
        "--reuse",
        action="store_true",
        help="run nothing: summarise every benchmark's stored results/<name>.json",
    )
    args = parser.parse_args(argv)
    runs: dict[str, Any] = {}
    results: dict[str, dict[str, Any]] = {}
    for script, name in BENCHMARKS.items():
        if args.reuse or (args.only and script not in args.only):
            # Not run this time: the summary reuses its last results file, marked as such.
            out = RESULTS / f"{name}.json"
            if out.exists():
                results[name] = json.loads(out.read_text())
                runs[script] = {"reused": True}
            continue
        command = [sys.executable, str(HERE / f"{script}.py"), *(["--quick"] if args.quick else [])]
        print(f"running {script}{' --quick' if args.quick else ''} ...", file=sys.stderr)
        out = RESULTS / f"{name}.json"
        before = out.stat().st_mtime if out.exists() else None
        tic = time.perf_counter()
        done = subprocess.run(
            command, cwd=HERE, env=os.environ.copy(), stdout=subprocess.DEVNULL, check=False
        )
        wall = time.perf_counter() - tic
        fresh = out.exists() and out.stat().st_mtime != before
        runs[script] = {"returncode": done.returncode, "wall_seconds": wall, "fresh": fresh}
        print(f"  {script}: exit {done.returncode} in {wall:.1f} s", file=sys.stderr)
        if done.returncode == 0 and fresh:
            results[name] = json.loads(out.read_text())
    table = summary(results)
    combined = {"quick": args.quick, "summary": table, "runs": runs, **results}
    path = write_results("all", combined)
    width = max(len(r["figure"]) for r in table)
    for r in table:
        value = r["value"]
        shown = "-" if value is None else (f"{value:.4g}" if isinstance(value, float) else value)
        met = {True: "met", False: "NOT met", None: ""}[r["met"]]
        print(f"{r['figure']:<{width}}  {shown!s:>10} {r['unit']:<4} {r['target'] or '':>9} {met}")
    print(f"wrote {path}")
    return combined


if __name__ == "__main__":
    main()
