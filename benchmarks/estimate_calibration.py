"""The pre-run estimate against measured runs (issues 22 and 24: within 3x of time and peak memory).

What is measured
----------------
Every shipped scenario (``scenarios/*.toml``) with each controller of
:data:`locsec.control.registry.CONTROLLERS`, as ``locsec run`` plans and runs it
(:func:`locsec.studies.plan.plan_run`: the nominal, the random and the controller's rollouts),
at each size of ``--sizes`` (``RUNSxPARTICLES``; default ``2x50`` and ``100x1000``: one chunk
of runs and two chunks on two threads, 50 to 1e5 particles per step, so that the model is not
tuned to one size). Each case runs in a fresh interpreter, as ``locsec run`` does, which reports
the plan's estimate (memory, and time: particle-steps / 1e7 + the seconds of
:mod:`locsec.studies.estimate`), the wall time of ``plan.run()``, its peak resident memory
(``ru_maxrss``) and the wall time of a second ``plan.run()`` in the same process (what the
one-off costs of a process, :data:`locsec.studies.estimate.FIRST_CALL_SECONDS`, leave). With
``--before REV`` the estimate of ``src/locsec/studies/estimate.py`` at git revision ``REV`` is
computed for the same plan and stored beside it (the before/after ratios of one measurement).
Printed and stored: the ratios estimate / measured for time and memory; the target is 1/3 .. 3.
A case the plan refuses (a controller the scenario does not support) is stored with its message.

A sweep file (``scenarios/sweep_alpha.toml``) is run as ``locsec sweep`` runs it (every point
in this process, the size of ``--sizes`` set on every point). ``locsec sweep`` checks the memory
of its largest point before it starts and shows no time estimate (its progress bar counts the
points), so its memory ratio is measured and its time ratio is not applicable; the sum of the
points' own estimates (each point is a ``locsec run`` of two rollouts) is stored beside it for
information.

The machine is shared: the 1-minute load average before and after each case is stored.

Run: ``PYTHONPATH=src python benchmarks/estimate_calibration.py --before e27222f`` (writes
``benchmarks/results/estimate_calibration.json``).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from common import write_results

ROOT = Path(__file__).resolve().parents[1]


def before_module(rev: str) -> Any:
    """``locsec.studies.estimate`` as it was at git revision ``rev`` (imported under another
    name, beside the current one)."""
    text = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{rev}:src/locsec/studies/estimate.py"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    path = Path(tempfile.mkdtemp()) / "estimate_before.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("estimate_before", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def seconds_of(est: Any) -> float:
    """The time an :class:`~locsec.memory.Estimate` shows (``describe``)."""
    return float(est.seconds)


def cpu_seconds() -> float:
    """User and system CPU seconds of this process so far (every thread)."""
    import resource

    usage = resource.getrusage(resource.RUSAGE_SELF)
    return float(usage.ru_utime + usage.ru_stime)


def child_sweep(path: str, runs: int, particles: int, before: str | None) -> dict[str, Any]:
    import resource
    import time

    from locsec.studies import estimate
    from locsec.studies.sweep import load_sweep, run_sweep

    sweep = load_sweep(path, {"monte_carlo.runs": runs, "adversary.particles": particles})
    # What `locsec sweep` checks (locsec.studies.sweep.build_sweep): the largest point's memory.
    biggest = max(
        estimate.estimate_rollouts(
            2, p.monte_carlo.runs, p.steps, p.adversary.particles, len(p.network.nodes), 1
        ).memory
        for p in sweep.points
    )
    points = sum(
        seconds_of(estimate.estimate_study(p, 2, [(p.controller.name, {})])) for p in sweep.points
    )
    out: dict[str, Any] = {}
    if before:
        old = before_module(before)
        out["estimate_seconds_points_before"] = sum(
            seconds_of(old.estimate_study(p, 2, [(p.controller.name, {})])) for p in sweep.points
        )
    tic = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        run_sweep(sweep, Path(tmp) / "sweep", workers=1)
    seconds = time.perf_counter() - tic
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return {
        "sweep_points": len(sweep.points),
        "time_ratio": None,
        "time_not_applicable": "`locsec sweep` shows no time estimate (its progress counts the "
        "points); each point is a `locsec run` of its scenario, calibrated by the scenario rows",
        "measured_seconds": seconds,
        "estimate_seconds_points": points,
        "points_time_ratio": points / seconds,
        "estimate_bytes": biggest,
        "measured_peak_bytes": peak,
        "memory_ratio": biggest / peak,
        **out,
    }


def child(
    path: str, controller: str, runs: int, particles: int, before: str | None
) -> dict[str, Any]:
    import resource
    import time

    from locsec.config.files import parse_toml
    from locsec.config.scenario import file_kind, load_scenario
    from locsec.errors import LocsecError
    from locsec.studies.plan import plan_run

    if file_kind(parse_toml(Path(path).read_text())) != "scenario":
        return child_sweep(path, runs, particles, before)
    scenario = load_scenario(path)
    try:
        if controller != scenario.controller.name:
            scenario = scenario.with_updates({"controller.name": controller})
        plan = plan_run(scenario, runs=runs, particles=particles)
    except LocsecError as exc:
        return {"refused": str(exc)}
    est = plan.estimate
    est_seconds = seconds_of(est)
    out: dict[str, Any] = {}
    if before:
        old = before_module(before).estimate_study(
            plan.scenario, 3, [(plan.scenario.controller.name, {})], est.what
        )
        out = {"estimate_seconds_before": seconds_of(old), "estimate_bytes_before": old.memory}
    # first the estimates alone (what a timed-out case keeps)
    print(json.dumps({"estimate_seconds": est_seconds, "estimate": est.describe(), **out}))
    sys.stdout.flush()
    cpu = cpu_seconds()
    tic = time.perf_counter()
    plan.run()
    seconds = time.perf_counter() - tic
    cpu = cpu_seconds() - cpu
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    tic = time.perf_counter()
    plan.run()
    warm = time.perf_counter() - tic
    if before:
        out["time_ratio_before"] = out["estimate_seconds_before"] / seconds
        out["cpu_time_ratio_before"] = out["estimate_seconds_before"] / cpu
        out["memory_ratio_before"] = out["estimate_bytes_before"] / peak
    return {
        "estimate_seconds": est_seconds,
        "measured_seconds": seconds,
        "measured_cpu_seconds": cpu,
        "second_run_seconds": warm,
        "time_ratio": est_seconds / seconds,
        "cpu_time_ratio": est_seconds / cpu,
        "estimate_bytes": est.memory,
        "measured_peak_bytes": peak,
        "memory_ratio": est.memory / peak,
        "estimate": est.describe(),
        "what": est.what,
        **out,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--child", nargs=4, metavar=("PATH", "CONTROLLER", "RUNS", "PARTICLES"))
    parser.add_argument("--sizes", nargs="*", default=["2x50", "100x1000"])
    parser.add_argument("--scenarios", nargs="*", default=None)
    parser.add_argument("--controllers", nargs="*", default=None)
    parser.add_argument("--before", default=None, help="git revision of the estimate to compare")
    parser.add_argument("--name", default="estimate_calibration", help="results/<name>.json")
    parser.add_argument(
        "--timeout", type=float, default=300.0, help="seconds of a case before it is stopped"
    )
    parser.add_argument("--log", default=None, help="append each case as a JSON line to this file")
    args = parser.parse_args()
    if args.child:
        path, controller, runs, particles = args.child
        print(json.dumps(child(path, controller, int(runs), int(particles), args.before)))
        return
    from locsec.control.registry import CONTROLLERS

    paths = args.scenarios or sorted(str(p) for p in (ROOT / "scenarios").glob("*.toml"))
    names = args.controllers or sorted(CONTROLLERS)
    cases = []
    for size in args.sizes:
        runs, particles = (int(x) for x in size.split("x"))
        for path in paths:
            sweep = "[grid]" in Path(path).read_text()
            for name in names[:1] if sweep else names:
                command = [sys.executable, __file__, "--child", path, name, str(runs)]
                command += [str(particles)] + (["--before", args.before] if args.before else [])
                load = os.getloadavg()[0]
                try:
                    done = subprocess.run(
                        command, capture_output=True, text=True, timeout=args.timeout
                    )
                    lines = done.stdout.strip().splitlines()
                    result = json.loads(lines[-1]) if lines else {"failed": done.stderr[-500:]}
                except subprocess.TimeoutExpired as exc:
                    text = exc.stdout.decode() if isinstance(exc.stdout, bytes) else exc.stdout
                    lines = (text or "").strip().splitlines()
                    result = {**(json.loads(lines[0]) if lines else {})}
                    result["timed_out_seconds"] = args.timeout
                    if "estimate_seconds" in result:  # at most this ratio
                        result["time_ratio_at_most"] = result["estimate_seconds"] / args.timeout
                case = {
                    "scenario": Path(path).stem,
                    "controller": "(sweep)" if sweep else name,
                    "runs": runs,
                    "particles": particles,
                    **result,
                    "load_average_1min": [load, os.getloadavg()[0]],
                }
                cases.append(case)
                print(line_of(case), flush=True)
                if args.log:
                    with open(args.log, "a", encoding="utf-8") as fh:
                        fh.write(json.dumps(case) + "\n")
    measured = [c for c in cases if "memory_ratio" in c]
    timed = [c for c in measured if c.get("time_ratio") is not None]
    within = {
        "time_ratio": sum(1 / 3 <= c["time_ratio"] <= 3 for c in timed),
        "cpu_time_ratio": sum(1 / 3 <= c["cpu_time_ratio"] <= 3 for c in timed),
        "memory_ratio": sum(1 / 3 <= c["memory_ratio"] <= 3 for c in measured),
    }
    summary = {
        "within_3x": within,
        "timed_cases": len(timed),
        "measured_cases": len(measured),
        "timed_out": [
            f"{c['scenario']} {c['controller']} {c['runs']}x{c['particles']}"
            for c in cases
            if "timed_out_seconds" in c
        ],
    }
    if args.before:
        summary["within_3x_before"] = {
            key: sum(1 / 3 <= c[key] <= 3 for c in timed if key in c)
            for key in ("time_ratio_before", "cpu_time_ratio_before", "memory_ratio_before")
        }
    print(json.dumps(summary))
    write_results(
        args.name,
        {
            "sizes": args.sizes,
            "before": args.before,
            **summary,
            "cases": cases,
            "load_average_1min": os.getloadavg()[0],
        },
    )


def line_of(case: dict[str, Any]) -> str:
    size = f"{case['runs']:4d}x{case['particles']:<5d}"
    head = f"{case['scenario']:16s} {case['controller']:9s} {size}"
    if "memory_ratio" not in case:
        keys = ("refused", "failed", "timed_out_seconds", "time_ratio_at_most")
        return f"{head} {json.dumps({k: case[k] for k in keys if k in case})}"
    time = case["time_ratio"]
    text = f"{head} time " + ("  n/a " if time is None else f"{time:6.2f}")
    if "cpu_time_ratio" in case:
        text += f" cpu {case['cpu_time_ratio']:6.2f}"
    text += f" ({case.get('estimate_seconds', case.get('estimate_seconds_points', 0)):7.2f} s est"
    text += f" / {case['measured_seconds']:7.2f} s"
    if "second_run_seconds" in case:
        text += f", cpu {case['measured_cpu_seconds']:6.2f}"
        text += f", again {case['second_run_seconds']:6.2f}"
    text += f") memory {case['memory_ratio']:5.2f}"
    if "time_ratio_before" in case:
        text += f"  before: time {case['time_ratio_before']:6.2f} cpu "
        text += f"{case['cpu_time_ratio_before']:6.2f} memory "
        text += f"{case['memory_ratio_before']:5.2f}"
    return text + f"  load {case['load_average_1min'][0]:.1f}"


if __name__ == "__main__":
    main()
