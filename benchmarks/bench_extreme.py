"""Extreme but valid inputs against the pre-run estimate (issue 24: within 10x, or refused).

What is measured
----------------
The cases of issue 24 where the optimisers used to spend every iteration limit: the letter with
``network.sigma = 1e-6`` and ``controller.alpha = 1e6`` under each optimising controller
(``exact``, ``horizon``, ``expected``, ``taylor``), and ``network.rii = 1e12`` with the exact
controller; the keep-out scenario with a 1e6 m disc
(radius ``999998`` m, its edge 2 m ahead of a start moving at 0.5 m/s towards it) and
``speed_max = u_max = 1e-6`` (the agent cannot brake: it enters the zone in every run); the
keep-out scenario with 100 discs over the path (the safety filter's least-violation search).
Each case is planned as ``locsec run`` plans it (:func:`locsec.studies.plan.plan_run`) in a
fresh interpreter, which reports the estimate (time: particle-steps / 1e7 + the per-step and
per-decision seconds) and the wall and CPU time of ``plan.run()`` (bounded by ``--timeout``: a
case that runs longer is stored as timed out). Stored: the ratio measured / estimate (target
<= 10), the ratio measured / the bound the estimate's message names (every solve spending its
work budget, :func:`locsec.studies.estimate.budget_seconds`; target <= 1), both for the wall
and the CPU time, the converged fraction of the controller's decisions, or the refusal's
message.

The machine is shared: the load average is stored with the results.

Run: ``PYTHONPATH=src python benchmarks/bench_extreme.py`` (writes
``benchmarks/results/extreme.json``).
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
SCALE = {"network.sigma": [1e-6, 1e-6, 1e-6], "controller.alpha": 1e6}
DISC = {
    "start": [0.0, 0.0, 0.5, 0.0],
    "safety.keep_out": [{"center": [1e6, 0.0], "radius": 999998.0}],
    "safety.speed_max": 1e-6,
    "safety.u_max": 1e-6,
}
#: 100 discs of radius 0.3 m on a 2 m grid over the letter's path (issue 24: about a minute per
#: 10-step run, the least-violation search's ``m^4``).
DISCS = {
    "safety.keep_out": [
        {"center": [1.0 + 2 * i, 1.0 + 2 * j], "radius": 0.3} for i in range(10) for j in range(10)
    ]
}
#: name -> (scenario, updates)
CASES: dict[str, tuple[str, dict[str, Any]]] = {
    **{
        f"letter sigma 1e-6 alpha 1e6 {name}": ("letter", {**SCALE, "controller.name": name})
        for name in ("exact", "horizon", "expected", "taylor")
    },
    **{
        f"keep_out 1e6 m disc, limits 1e-6, {name}": (
            "keep_out",
            {**DISC, "controller.name": name},
        )
        for name in ("exact", "horizon", "taylor")
    },
    "letter rii 1e12 alpha 1e6 exact": (
        "letter",
        {"network.rii": 1e12, "controller.alpha": 1e6, "controller.name": "exact"},
    ),
    "keep_out 100 discs, taylor": ("keep_out", {**DISCS, "controller.name": "taylor"}),
}


def child(case: str, runs: int, particles: int) -> dict[str, Any]:
    import time

    import numpy as np

    from locsec.config.scenario import load_scenario
    from locsec.errors import LocsecError
    from locsec.studies.plan import plan_run

    name, updates = CASES[case]
    path = str(ROOT / "scenarios" / f"{name}.toml")
    try:
        scenario = load_scenario(path).with_updates(updates)
        plan = plan_run(scenario, runs=runs, particles=particles)
    except LocsecError as exc:
        return {"refused": str(exc)}
    import resource

    from locsec.studies import estimate

    est = plan.estimate
    est_seconds = est.seconds
    # the bound the message names: every solve spends its work budget
    name = plan.scenario.controller.name
    bound = est_seconds + estimate.budget_seconds(plan.scenario, name)
    bound -= estimate.controller_cost(plan.scenario, name)[1]
    usage = resource.getrusage(resource.RUSAGE_SELF)
    cpu = usage.ru_utime + usage.ru_stime
    tic = time.perf_counter()
    experiment = plan.run()
    seconds = time.perf_counter() - tic
    usage = resource.getrusage(resource.RUSAGE_SELF)
    cpu = usage.ru_utime + usage.ru_stime - cpu
    fractions = {}
    for alpha, rollout in experiment.secrecy.items():
        conv = getattr(rollout, "converged", None)
        if conv is not None:
            fractions[f"{alpha:g}"] = float(np.mean(conv))
    return {
        "estimate_seconds": est_seconds,
        "measured_seconds": seconds,
        "ratio_measured_to_estimate": seconds / est_seconds,
        "measured_cpu_seconds": cpu,
        "cpu_ratio_measured_to_estimate": cpu / est_seconds,
        "bound_seconds": bound,
        "ratio_measured_to_bound": seconds / bound,
        "cpu_ratio_measured_to_bound": cpu / bound,
        "estimate": est.describe(),
        "converged_fraction": fractions,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--child", nargs=3, metavar=("CASE", "RUNS", "PARTICLES"))
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--particles", type=int, default=100)
    parser.add_argument("--timeout", type=float, default=600.0)
    parser.add_argument("--cases", nargs="*", default=None)
    parser.add_argument("--name", default="extreme", help="results/<name>.json")
    args = parser.parse_args()
    if args.child:
        case, runs, particles = args.child
        print(json.dumps(child(case, int(runs), int(particles))))
        return
    cases = []
    for case in args.cases or list(CASES):
        command = [sys.executable, __file__, "--child", case, str(args.runs), str(args.particles)]
        try:
            done = subprocess.run(command, capture_output=True, text=True, timeout=args.timeout)
            lines = done.stdout.strip().splitlines()
            result = json.loads(lines[-1]) if lines else {"failed": done.stderr[-500:]}
        except subprocess.TimeoutExpired:
            result = {"timed_out_seconds": args.timeout}
        if "ratio_measured_to_estimate" in result:
            result["within_10x"] = result["ratio_measured_to_estimate"] <= 10
            result["within_10x_cpu"] = result["cpu_ratio_measured_to_estimate"] <= 10
            result["within_bound"] = result["ratio_measured_to_bound"] <= 1
            result["within_bound_cpu"] = result["cpu_ratio_measured_to_bound"] <= 1
        cases.append({"case": case, **result})
        print(case, json.dumps(result), flush=True)
    write_results(
        args.name,
        {
            "runs": args.runs,
            "particles": args.particles,
            "cases": cases,
            "load_average_1min": os.getloadavg()[0],
        },
    )


if __name__ == "__main__":
    main()
