"""The uncertain-node study (issue 11): planning against node draws versus the nominal nodes.

The letter's network with every node's true position drawn per run around the nominal one
(``position_std`` 0.5, 1 and 2 m; the adversary knows its own nodes). For each std, taylor
(alpha 4.5) and horizon (H = 10, alpha 4.5) plan with ``controller.nodes`` = ``nominal``,
``expected`` or ``worst`` (16 drawn node sets), all on the same runs (common random numbers:
the same true nodes, disturbances and measurement noise). Reported: the adversary's final and
mean position RMSE, the paired difference of the final squared error against nominal planning
with its standard error, the sum of the mean det J at the true nodes, and chi.

``python docs/make_results.py uncertain`` runs it and stores ``docs/results/uncertain.json``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

STDS = (0.5, 1.0, 2.0)
MODES = ("nominal", "expected", "worst")
CONTROLLERS = (("taylor", 4.5, {}), ("horizon", 4.5, {"horizon": 10}))
RUNS = {"taylor": 200, "horizon": 100}


def _errors(result: Any) -> np.ndarray:
    """Squared position errors of the adversary's estimates, ``(R, T+1)``."""
    err = result.estimates[..., :2] - result.states[..., :2]
    return np.sum(err * err, axis=-1)


def run_uncertain() -> dict[str, Any]:
    from dataclasses import replace

    from locsec.config.scenario import letter_scenario
    from locsec.sim import metrics
    from locsec.sim.rollout import rollout

    rows = []
    tic = time.perf_counter()
    for std in STDS:
        scenario = letter_scenario().with_updates({"network.position_std": std})
        plant = scenario.build_plant()
        adversary = scenario.build_adversary(plant)
        start = scenario.build_start()
        for name, alpha, options in CONTROLLERS:
            runs = RUNS[name]
            nominal = rollout(plant, scenario.build_nominal(), adversary, start, runs=runs)
            by_mode = {}
            for mode in MODES:
                controller = scenario.build_controller(name, alpha, **options)
                controller = replace(controller, settings=replace(controller.settings, nodes=mode))
                by_mode[mode] = rollout(plant, controller, adversary, start, runs=runs)
                print(f"  std {std} {name} {mode}: {time.perf_counter() - tic:.0f} s", flush=True)
            base = _errors(by_mode["nominal"])
            for mode, result in by_mode.items():
                sq = _errors(result)
                diff = sq[:, -1] - base[:, -1]
                sums = result.det_j.sum(axis=1)
                rows.append(
                    {
                        "position_std": std,
                        "controller": name,
                        "alpha": alpha,
                        "nodes": mode,
                        "runs": runs,
                        "final_rmse": float(np.sqrt(sq[:, -1].mean())),
                        "final_rmse_se": float(metrics.rmse_se(result)[-1]),
                        "mean_rmse": float(metrics.adversary_rmse(result)[1:].mean()),
                        "final_sq_diff": float(diff.mean()),
                        "final_sq_diff_se": float(diff.std(ddof=1) / np.sqrt(runs)),
                        "sum_det_j": float(sums.mean()),
                        "sum_det_j_se": float(sums.std(ddof=1) / np.sqrt(runs)),
                        "chi": float(metrics.chi(nominal, result)),
                        "nominal_final_rmse": float(np.sqrt(_errors(nominal)[:, -1].mean())),
                        "converged": float(result.converged.mean()),
                    }
                )
    return {
        "stds": list(STDS),
        "node_draws": 16,
        "worst_power": 16.0,
        "seed": 0,
        "wall_seconds": time.perf_counter() - tic,
        "rows": rows,
    }


def render_uncertain(data: dict[str, Any]) -> str:
    """README block: one table, and which planning beats nominal planning, with z-scores."""
    lines = [
        f"The letter's network with each run's true nodes drawn around the nominal ones "
        f"(std per coordinate below; the adversary knows its own nodes). Every planning uses "
        f"the same runs; `expected` and `worst` plan with {data['node_draws']} drawn node sets. "
        "Δ final MSE: the paired difference of the adversary's final squared error against "
        "nominal planning (positive: planning against the draws hides better), ± its SE.",
        "",
        "| node std (m) | controller | nodes | runs | final RMSE (m) | Δ final MSE (m²) "
        "| mean RMSE (m) | Σ det J | χ |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    groups: dict[str, list[str]] = {"better": [], "worse": [], "suggestive": [], "tie": []}
    for row in data["rows"]:
        delta = (
            "–"
            if row["nodes"] == "nominal"
            else f"{row['final_sq_diff']:+.3f} ± {row['final_sq_diff_se']:.3f}"
        )
        lines.append(
            f"| {row['position_std']:g} | {row['controller']} α={row['alpha']:g} | "
            f"{row['nodes']} | {row['runs']} | {row['final_rmse']:.3f} ± "
            f"{row['final_rmse_se']:.3f} | {delta} | {row['mean_rmse']:.3f} | "
            f"{row['sum_det_j']:.2f} | {row['chi']:.1f} |"
        )
        if row["nodes"] == "nominal":
            continue
        z = row["final_sq_diff"] / max(row["final_sq_diff_se"], 1e-300)
        label = f"{row['nodes']} ({row['controller']}, {row['position_std']:g} m, z = {z:+.1f})"
        key = "better" if z > 3 else "worse" if z < -3 else "suggestive" if abs(z) > 2 else "tie"
        groups[key].append(label)
    n = sum(len(v) for v in groups.values())
    lines.append("")
    lines.append(
        f"Of these {n} comparisons with nominal planning (final error, z = Δ / SE; |z| > 3 is "
        f"about the Bonferroni level for {n} tests at 5 %): better by more than 3 SE: "
        f"{', '.join(groups['better']) or 'none'}; worse by more than 3 SE: "
        f"{', '.join(groups['worse']) or 'none'}; between 2 and 3 SE (suggestive only): "
        f"{', '.join(groups['suggestive']) or 'none'}; the rest within 2 SE."
    )
    return "\n".join(lines)
