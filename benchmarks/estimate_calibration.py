"""The pre-run estimate against measured runs (issue 24: within 3x of time and peak memory).

What is measured
----------------
Every shipped scenario (``scenarios/*.toml``) with each controller of
:data:`locsec.control.registry.CONTROLLERS`, as ``locsec run`` plans and runs it
(:func:`locsec.studies.plan.plan_run`: the nominal, the random and the controller's rollouts),
at ``--runs`` runs (default 2) and ``--particles`` particles (default 50). Each case runs in a
fresh interpreter, which reports the plan's estimate (memory, and time: particle-steps / 1e7 +
the per-step and per-decision seconds of :mod:`locsec.studies.estimate`), the wall time of
``plan.run()`` and its peak resident memory (``ru_maxrss``). Printed and stored: the ratios
estimate / measured for time and memory; the target is 1/3 .. 3. A case the plan refuses (a
controller the scenario does not support) is stored with its message.

The machine is shared: the load average is stored with the results.

Run: ``PYTHONPATH=src python benchmarks/estimate_calibration.py`` (writes
``benchmarks/results/estimate_calibration.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from common import write_results

ROOT = Path(__file__).resolve().parents[1]


def child(path: str, controller: str, runs: int, particles: int) -> dict[str, Any]:
    import resource
    import time

    from locsec.config.scenario import load_scenario
    from locsec.errors import LocsecError
    from locsec.studies.plan import plan_run

    scenario = load_scenario(path)
    try:
        if controller != scenario.controller.name:
            scenario = scenario.with_updates({"controller.name": controller})
        plan = plan_run(scenario, runs=runs, particles=particles)
    except LocsecError as exc:
        return {"refused": str(exc)}
    est = plan.estimate
    est_seconds = est.particle_steps / 1e7 + est.step_seconds
    tic = time.perf_counter()
    plan.run()
    seconds = time.perf_counter() - tic
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return {
        "estimate_seconds": est_seconds,
        "measured_seconds": seconds,
        "time_ratio": est_seconds / seconds,
        "estimate_bytes": est.memory,
        "measured_peak_bytes": peak,
        "memory_ratio": est.memory / peak,
        "estimate": est.describe(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--child", nargs=4, metavar=("PATH", "CONTROLLER", "RUNS", "PARTICLES"))
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--particles", type=int, default=50)
    parser.add_argument("--scenarios", nargs="*", default=None)
    parser.add_argument("--controllers", nargs="*", default=None)
    args = parser.parse_args()
    if args.child:
        path, controller, runs, particles = args.child
        print(json.dumps(child(path, controller, int(runs), int(particles))))
        return
    from locsec.control.registry import CONTROLLERS

    paths = args.scenarios or sorted(str(p) for p in (ROOT / "scenarios").glob("*.toml"))
    names = args.controllers or sorted(CONTROLLERS)
    cases = []
    for path in paths:
        for name in names:
            done = subprocess.run(
                [
                    sys.executable,
                    __file__,
                    "--child",
                    path,
                    name,
                    str(args.runs),
                    str(args.particles),
                ],
                capture_output=True,
                text=True,
            )
            lines = done.stdout.strip().splitlines()
            result = json.loads(lines[-1]) if lines else {"failed": done.stderr[-500:]}
            case = {"scenario": Path(path).stem, "controller": name, **result}
            cases.append(case)
            if "time_ratio" in case:
                print(
                    f"{case['scenario']:16s} {name:9s} time {case['estimate_seconds']:8.2f} s est "
                    f"/ {case['measured_seconds']:7.2f} s = {case['time_ratio']:6.2f}   memory "
                    f"ratio {case['memory_ratio']:5.2f}",
                    flush=True,
                )
            else:
                print(f"{case['scenario']:16s} {name:9s} {result}", flush=True)
    measured = [c for c in cases if "time_ratio" in c]
    within = {
        key: sum(1 / 3 <= c[key] <= 3 for c in measured) for key in ("time_ratio", "memory_ratio")
    }
    print(f"within 3x of {len(measured)} measured cases: {within}")
    write_results(
        "estimate_calibration",
        {
            "runs": args.runs,
            "particles": args.particles,
            "cases": cases,
            "within_3x": within,
            "measured_cases": len(measured),
            "load_average_1min": os.getloadavg()[0],
        },
    )


if __name__ == "__main__":
    main()
