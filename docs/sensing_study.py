"""The sensing study (issue 11): secrecy on each kind of network at one effort budget, and the
adversary's filter against the posterior bound for each model.

For the letter's range network and the example networks ``scenarios/bearing.toml``,
``rss.toml`` (path-loss exponent 3) and ``mixed.toml``, each secrecy controller (taylor, and
horizon with H = 10) gets the alpha at which its chi (the largest distance between the mean
trajectories, Fig. 3) is ``CHI_BUDGET`` m, found by bisection on log alpha; at that alpha the
study reports the adversary's final and mean RMSE against the nominal policy's on the same runs
(common random numbers). The filter's RMSE over the root mean square of the per-run PCRBs, at
every step, is reported for the nominal policy (the truth is drawn from the adversary's prior:
``prior_center = "drawn"``).

``python docs/make_results.py sensing`` runs it and stores ``docs/results/sensing.json``.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

SCENARIOS = ("letter", "bearing", "rss", "mixed")
CONTROLLERS = (("taylor", {}), ("horizon", {"horizon": 10}))
CHI_BUDGET = 10.0
RUNS = 100
BISECTIONS = 9
ROOT = Path(__file__).resolve().parents[1]


def _scenario(name: str) -> Any:
    from locsec.config.scenario import letter_scenario, load_scenario

    return (
        letter_scenario()
        if name == "letter"
        else load_scenario(ROOT / "scenarios" / f"{name}.toml")
    )


def _final(result: Any) -> np.ndarray:
    err = result.estimates[:, -1, :2] - result.states[:, -1, :2]
    return np.sum(err * err, axis=-1)


def _at_budget(scenario: Any, name: str, options: dict, nominal: Any, pieces: tuple) -> dict:
    """Bisection on log alpha for chi = CHI_BUDGET (chi grows with alpha)."""
    from locsec.sim import metrics
    from locsec.sim.rollout import rollout

    plant, adversary, start = pieces

    def run(alpha: float) -> tuple[float, Any]:
        result = rollout(
            plant, scenario.build_controller(name, alpha, **options), adversary, start, runs=RUNS
        )
        return metrics.chi(nominal, result), result

    lo, hi = -6.0, 8.0  # log10 alpha
    best = None
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        chi, result = run(10.0**mid)
        if best is None or abs(chi - CHI_BUDGET) < abs(best[1] - CHI_BUDGET):
            best = (10.0**mid, chi, result)
        if chi < CHI_BUDGET:
            lo = mid
        else:
            hi = mid
    alpha, chi, result = best
    sq, base = _final(result), _final(nominal)
    diff = sq - base
    return {
        "alpha": alpha,
        "chi": chi,
        "final_rmse": float(np.sqrt(sq.mean())),
        "nominal_final_rmse": float(np.sqrt(base.mean())),
        "final_ratio": float(np.sqrt(sq.mean() / base.mean())),
        "final_sq_diff": float(diff.mean()),
        "final_sq_diff_se": float(diff.std(ddof=1) / math.sqrt(diff.size)),
        "mean_ratio": float(
            metrics.adversary_rmse(result)[1:].mean() / metrics.adversary_rmse(nominal)[1:].mean()
        ),
        "converged": float(result.converged.mean()),
    }


def run_sensing() -> dict[str, Any]:
    from locsec.sim import metrics
    from locsec.sim.rollout import rollout

    rows, bound = [], {}
    tic = time.perf_counter()
    for sname in SCENARIOS:
        scenario = _scenario(sname)
        plant = scenario.build_plant()
        adversary = scenario.build_adversary(plant)
        start = scenario.build_start()
        nominal = rollout(plant, scenario.build_nominal(), adversary, start, runs=RUNS)
        ratio = metrics.adversary_rmse(nominal)[1:] / np.sqrt(np.mean(nominal.pcrb[:, 1:] ** 2, 0))
        bound[sname] = {
            "min": float(ratio.min()),
            "max": float(ratio.max()),
            "per_step": ratio.tolist(),
        }
        for name, options in CONTROLLERS:
            row = _at_budget(scenario, name, options, nominal, (plant, adversary, start))
            rows.append(
                {
                    "scenario": sname,
                    "kinds": sorted(set(plant.network.kinds)),
                    "controller": name,
                    **row,
                }
            )
            print(
                f"  {sname} {name}: alpha {row['alpha']:.3g} chi {row['chi']:.2f} "
                f"ratio {row['final_ratio']:.3f} ({time.perf_counter() - tic:.0f} s)",
                flush=True,
            )
    return {
        "runs": RUNS,
        "chi_budget": CHI_BUDGET,
        "bisections": BISECTIONS,
        "seed": 0,
        "wall_seconds": time.perf_counter() - tic,
        "rows": rows,
        "rmse_over_pcrb": bound,
    }


def render_sensing(data: dict[str, Any]) -> str:
    """README block: the secrecy table at one chi, and the filter-to-bound ratios."""
    lines = [
        f"Each controller at the alpha where its χ is {data['chi_budget']:g} m (bisection on "
        f"log alpha, {data['runs']} runs, common random numbers with the nominal policy). "
        "Final RMSE ratio: the adversary's final RMSE over the nominal policy's; Δ final MSE: "
        "the paired difference of the final squared error, ± its SE.",
        "",
        "| network | controller | alpha | χ (m) | final RMSE (m) | nominal (m) | ratio "
        "| Δ final MSE (m²) | mean RMSE ratio |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in data["rows"]:
        lines.append(
            f"| {r['scenario']} | {r['controller']} | {r['alpha']:.3g} | {r['chi']:.2f} | "
            f"{r['final_rmse']:.3f} | {r['nominal_final_rmse']:.3f} | ×{r['final_ratio']:.2f} | "
            f"{r['final_sq_diff']:+.3f} ± {r['final_sq_diff_se']:.3f} | ×{r['mean_ratio']:.2f} |"
        )
    bounds = ", ".join(
        f"{name} {b['min']:.2f}–{b['max']:.2f}" for name, b in data["rmse_over_pcrb"].items()
    )
    lines += [
        "",
        f"The nominal policy's filter RMSE over the root mean square PCRB, over steps 1–T "
        f"(truth drawn from the prior): {bounds}.",
    ]
    return "\n".join(lines)
