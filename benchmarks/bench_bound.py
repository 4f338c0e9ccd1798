"""``locsec bound`` on the letter: wall and CPU time, the frontier against the issue's figures.

What is measured
----------------
- :func:`locsec.studies.mission_bound` on the letter scenario at the default budgets
  (0 to 61 m, 11 budgets), both targets, with and without arrival within 1 m (44 problems):
  wall time and process CPU time, median of ``--repeats`` runs; interleaved with the same call
  with ``ipopt=True`` (every problem solved by IPOPT from the same starts too), so that both
  medians see the same load. The load average at the start is recorded: the machine is shared.
- The answers: the final and mean bound ratios at the budgets of the issue's independent
  computation (multi-start L-BFGS) beside its figures and their quotient (the task: at least
  0.97); whether every point converged and the largest KKT residual; IPOPT's largest relative
  difference from the same starts and started at these optima.

``--quick``: budgets 0, 6.5, 16 only, one repeat.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

import numpy as np

from common import write_results
from locsec.config.scenario import letter_scenario
from locsec.studies import DEFAULT_DEVIATIONS, mission_bound

#: The issue's figures: (target, budget m, arrive within m or None) -> ratio, and the final
#: ratio of the mean-optimal path (its budget not stated: compared at 6.5 and 16 m).
ISSUE = {
    ("final", 6.5, 1.0): 1.14,
    ("final", 16.0, 1.0): 1.35,
    ("final", 25.0, 1.0): 1.54,
    ("final", 25.0, None): 1.67,
    ("final", 61.0, None): 2.00,
    ("mean", 6.5, 1.0): 1.18,
    ("mean", 16.0, 1.0): 1.21,
}
ISSUE_MEAN_PATH_FINAL = 0.93


def timed(fn: Any) -> tuple[Any, float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - wall, time.process_time() - cpu


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    budgets = (0.0, 6.5, 16.0) if args.quick else DEFAULT_DEVIATIONS
    repeats = 1 if args.quick else args.repeats
    scenario = letter_scenario()
    load = os.getloadavg()
    runs: dict[str, list[tuple[float, float]]] = {"locsec": [], "locsec+ipopt": []}
    result = with_ipopt = None
    for _ in range(repeats):  # interleaved: both see the same load
        result, wall, cpu = timed(lambda: mission_bound(scenario, budgets, arrive_within=1.0))
        runs["locsec"].append((wall, cpu))
        with_ipopt, wall, cpu = timed(
            lambda: mission_bound(scenario, budgets, arrive_within=1.0, ipopt=True)
        )
        runs["locsec+ipopt"].append((wall, cpu))
    timing = {
        name: {
            "wall_seconds_median": float(np.median([w for w, _ in t])),
            "cpu_seconds_median": float(np.median([c for _, c in t])),
            "wall_seconds": [w for w, _ in t],
        }
        for name, t in runs.items()
    }
    by_key = {(p.target, p.deviation, p.arrive_within): p for p in result.points}
    issue = []
    for (target, d, arrive), theirs in ISSUE.items():
        p = by_key.get((target, d, arrive))
        if p is not None:
            issue.append(
                {
                    "target": target,
                    "deviation": d,
                    "arrive_within": arrive,
                    "issue": theirs,
                    "locsec": p.ratio,
                    "locsec_over_issue": p.ratio / theirs,
                    "other_target_ratio": p.mean_ratio if target == "final" else p.final_ratio,
                }
            )
    out = {
        "problems": len(result.points),
        "budgets": list(budgets),
        "load_average_at_start": list(load),
        "timing": timing,
        "ipopt_over_locsec_wall": timing["locsec+ipopt"]["wall_seconds_median"]
        / timing["locsec"]["wall_seconds_median"],
        "converged": result.converged,
        "max_kkt_residual": max(p.kkt_residual for p in result.points),
        "ipopt_agreement_same_starts": with_ipopt.ipopt_agreement(),
        "ipopt_confirmation_at_optima": with_ipopt.ipopt_confirmation(),
        "same_answers_with_and_without_ipopt": all(
            a.ratio == b.ratio for a, b in zip(result.points, with_ipopt.points, strict=True)
        ),
        "issue": issue,
        "issue_mean_path_final_ratio": ISSUE_MEAN_PATH_FINAL,
        "frontier": [
            {
                "target": p.target,
                "deviation": p.deviation,
                "arrive_within": p.arrive_within,
                "ratio": p.ratio,
                "final_ratio": p.final_ratio,
                "mean_ratio": p.mean_ratio,
                "ipopt_ratio": q.ipopt_ratio,
            }
            for p, q in zip(result.points, with_ipopt.points, strict=True)
        ],
    }
    path = write_results("bound", out)
    print(
        f"mission_bound, letter, {len(result.points)} problems: "
        f"{timing['locsec']['wall_seconds_median']:.1f} s wall, "
        f"{timing['locsec']['cpu_seconds_median']:.1f} s CPU (load {load[0]:.1f}); with IPOPT "
        f"{timing['locsec+ipopt']['wall_seconds_median']:.1f} s"
    )
    for row in issue:
        print(
            f"  {row['target']:5s} d={row['deviation']:4g} R={row['arrive_within']}: "
            f"x{row['locsec']:.3f} (issue x{row['issue']:.2f}, {row['locsec_over_issue']:.3f})"
        )
    print(
        f"  IPOPT same starts {out['ipopt_agreement_same_starts']:.2e}, at optima "
        f"{out['ipopt_confirmation_at_optima']:.2e}; wrote {path}"
    )
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
