"""A secrecy target instead of alpha: measured RMSE against the target, effort against alpha.

What is measured (issue 19, part C)
-----------------------------------
The letter scenario's horizon controller with the posterior objective (H = 10,
``terminal_radius = 1`` m, arrival from the agent's own state), ``rollout`` over the same runs
and seed (default workers):

- for three final-bound targets ``B`` (``final_bound``: the least-effort plan whose predicted
  final position bound ``sqrt(tr([J^{-1}]_pp))`` reaches ``B``): the adversary's measured final
  RMSE (``locsec.sim.metrics.summary(result)["final_rmse"]``) against ``B`` (ratio and relative
  error), the final PCRB, the converged fraction (a decision whose target is out of reach at the
  capped price is not converged), and the per-run effort ``sum_t ||delta_t||^2``;
- for each, the alpha (same controller with ``objective = "posterior"`` and ``alpha`` instead of
  a target) whose measured final RMSE is the same, found by bisection on ``log alpha`` over the
  same runs and seed (common random numbers make final RMSE a deterministic function of
  alpha); the two controllers' per-run efforts side by side on the same runs: means, medians,
  90th percentiles, the paired mean difference with its standard error, and the fraction of
  runs where the target controller spends no more.

- ``price_cap_sensitivity``: at ``B = 0.9``, the same with the best-effort price cap
  ``locsec.control.posterior.TARGET_PRICE_MAX`` (default 1e4 effort per metre of bound) set to
  3e3 and 1e3: what chasing dear targets late in the mission costs.

Each bound also has the alpha that reaches the target's *bound* (``same_bound``: the mean over runs
of the final PCRB along the true paths, what the plans aim at; a smooth function of alpha), with
the same paired comparison. ``--price-hold K`` gives the targets ``price_hold = K`` (each run's
later decisions pay at most ``K`` times its first price).

Run ``python benchmarks/bench_targets.py`` (``--quick``: 20 runs, 4 bisection steps;
``--price-hold 1 --name targets_price_hold`` for the held price).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

import numpy as np

from common import write_results
from locsec.config.scenario import letter_scenario
from locsec.sim import metrics
from locsec.sim.rollout import rollout

BOUNDS = (0.8, 0.9, 1.0)
TARGETS = {"mean_relative_error": 0.15}
OPTIONS = {"horizon": 10, "objective": "posterior", "terminal_radius": 1.0}


def measure(controller: Any, scenario: Any, plant: Any, runs: int, seed: int) -> dict[str, Any]:
    adversary = scenario.build_adversary(plant)
    tic = time.perf_counter()
    result = rollout(plant, controller, adversary, scenario.start, runs=runs, seed=seed)
    wall = time.perf_counter() - tic
    summary = metrics.summary(result)
    effort = metrics.effort_per_run(result)
    return {
        "final_rmse": summary["final_rmse"],
        "final_rmse_se": summary["final_rmse_se"],
        "final_pcrb": summary["final_pcrb"],
        "converged_fraction": summary["converged_fraction"],
        "effort_mean": float(effort.mean()),
        "effort_median": float(np.median(effort)),
        "effort_p90": float(np.percentile(effort, 90)),
        "wall_seconds": wall,
        "_effort": effort,
    }


def matching_alpha(
    scenario: Any,
    plant: Any,
    value: float,
    runs: int,
    seed: int,
    steps: int,
    key: str = "final_rmse",
    cache: dict[float, dict[str, Any]] | None = None,
) -> tuple[float, dict[str, Any], list[tuple[float, float]]]:
    """The alpha whose ``key`` (the final RMSE, or the final PCRB) is ``value`` (bisection on
    log alpha in [1, 1e4]; ``cache``: rollouts by alpha, shared between bisections)."""
    lo, hi = np.log(1.0), np.log(1e4)
    trace = []
    best: tuple[float, dict[str, Any]] | None = None
    cache = {} if cache is None else cache
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        alpha = float(np.exp(mid))
        if alpha not in cache:
            ctrl = scenario.build_controller(name="horizon", alpha=alpha, **OPTIONS)
            cache[alpha] = measure(ctrl, scenario, plant, runs, seed)
        m = cache[alpha]
        trace.append((alpha, m[key]))
        if best is None or abs(m[key] - value) < abs(best[1][key] - value):
            best = (alpha, m)
        if m[key] < value:
            lo = mid
        else:
            hi = mid
    assert best is not None
    return best[0], best[1], trace


def paired(target: dict[str, Any], alpha: dict[str, Any], runs: int) -> dict[str, float]:
    """The per-run efforts of the target and of an alpha on the same runs, compared."""
    diff = target["_effort"] - alpha["_effort"]
    return {
        "effort_ratio": float(target["_effort"].mean() / alpha["_effort"].mean()),
        "effort_paired_mean_difference": float(diff.mean()),
        "effort_paired_difference_se": float(diff.std(ddof=1) / np.sqrt(runs)),
        "fraction_runs_target_effort_no_more": float(
            np.mean(target["_effort"] <= alpha["_effort"] + 1e-9)
        ),
    }


def public(m: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in m.items() if not k.startswith("_")}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="20 runs, 4 bisection steps")
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--steps", type=int, default=8, help="bisection steps on log alpha")
    parser.add_argument(
        "--price-hold", type=float, default=0.0, help="the targets' price_hold (0: re-bought)"
    )
    parser.add_argument("--name", default="targets", help="results/<name>.json")
    args = parser.parse_args(argv)
    hold = {"price_hold": args.price_hold} if args.price_hold else {}
    runs = 20 if args.quick else args.runs
    steps = 4 if args.quick else args.steps
    seed = 0
    load = os.getloadavg()[0]
    scenario = letter_scenario()
    plant = scenario.build_plant()
    nominal = measure(scenario.build_nominal(), scenario, plant, runs, seed)
    rows = []
    cache: dict[float, dict[str, Any]] = {}
    for bound in BOUNDS:
        ctrl = scenario.build_controller(name="horizon", final_bound=bound, **OPTIONS, **hold)
        target = measure(ctrl, scenario, plant, runs, seed)
        alpha, matched, trace = matching_alpha(
            scenario, plant, target["final_rmse"], runs, seed, steps, cache=cache
        )
        # The alpha that reaches the same bound (the mean over runs of the final PCRB): what the
        # plans aim at, a smooth function of alpha where the RMSE carries the filter's noise.
        bound_alpha, bound_matched, bound_trace = matching_alpha(
            scenario, plant, target["final_pcrb"], runs, seed, steps, "final_pcrb", cache
        )
        diff = target["_effort"] - matched["_effort"]
        rows.append(
            {
                "final_bound": bound,
                "target": public(target),
                "rmse_over_bound": target["final_rmse"] / bound,
                "rmse_relative_error": abs(target["final_rmse"] - bound) / bound,
                "matched_alpha": alpha,
                "alpha": public(matched),
                "alpha_bisection": trace,
                "effort_paired_mean_difference": float(diff.mean()),
                "effort_paired_difference_se": float(diff.std(ddof=1) / np.sqrt(runs)),
                "fraction_runs_target_effort_no_more": float(
                    np.mean(target["_effort"] <= matched["_effort"] + 1e-9)
                ),
                "effort_ratio_at_same_rmse": paired(target, matched, runs)["effort_ratio"],
                "same_bound": {
                    "matched_alpha": bound_alpha,
                    "alpha": public(bound_matched),
                    "alpha_bisection": bound_trace,
                    **paired(target, bound_matched, runs),
                },
            }
        )
        print(
            json.dumps(
                {k: rows[-1][k] for k in ("final_bound", "rmse_over_bound", "matched_alpha")}
            )
        )
    import locsec.control.posterior as posterior

    caps = []
    default_cap = posterior.TARGET_PRICE_MAX
    for cap in (3e3, 1e3):
        posterior.TARGET_PRICE_MAX = cap
        try:
            ctrl = scenario.build_controller(name="horizon", final_bound=0.9, **OPTIONS, **hold)
            caps.append({"price_cap": cap, **public(measure(ctrl, scenario, plant, runs, seed))})
        finally:
            posterior.TARGET_PRICE_MAX = default_cap
    mean_error = float(np.mean([r["rmse_relative_error"] for r in rows]))
    data = {
        "quick": args.quick,
        "load_average_at_start": load,
        "setup": {
            "scenario": "letter",
            "controller": OPTIONS,
            "runs": runs,
            "seed": seed,
            "bisection_steps": steps,
            "price_hold": args.price_hold,
        },
        "nominal": public(nominal),
        "bounds": rows,
        "price_cap_default": default_cap,
        "price_cap_sensitivity": {"final_bound": 0.9, "runs": caps},
        "mean_relative_error": mean_error,
        "targets": TARGETS,
        "met": {"mean_relative_error": mean_error <= TARGETS["mean_relative_error"]},
    }
    path = write_results(args.name, data)
    print(json.dumps({"mean_relative_error": mean_error, "met": data["met"]}))
    print(f"wrote {path}")
    return data


if __name__ == "__main__":
    main()
