"""Secrecy that keeps the mission (issue 19): the README's leading secrecy table.

``python docs/make_results.py mission`` runs it (about 10 min on 2 cores) and writes
``docs/results/mission.json``; the README block ``mission`` is rendered from that file.

Every policy runs on the letter's scenario with ``[mission] arrive_within = 1`` (the agent must
end within 1 m of the nominal end point), on the same common random numbers as its nominal twin.
Effort is per run: a run's largest distance from its nominal twin (``deviation``, mean and p90
over runs), never the letter's chi alone. Each row sits beside the open-loop bound of what any
controller could give the adversary at that deviation (:func:`locsec.studies.bound.mission_bound`,
final bound, arriving within 1 m), and its share of that bound's gain over nominal. The last rows
run the same controllers without the mission: the secrecy they buy by not arriving.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

RUNS = 100
ARRIVE_WITHIN = 1.0
POSTERIOR = {"horizon": 10, "objective": "posterior"}
MEAN = {"target": "mean"}
#: The alpha of the rows with a deviation budget: large enough that the budget binds.
BUDGET_ALPHA = 1e4
#: A row is within a budget when its mean deviation is at most the budget plus this (m): the
#: budget rows plan the budget exactly, met to the solver's feasibility tolerance.
DEVIATION_TOL = 1e-6
#: ``(label, controller name, alpha, options, with the mission)``.
POLICIES: tuple[tuple[str, str, float, dict[str, Any], bool], ...] = (
    ("nominal", "nominal", 0.0, {}, True),
    ("taylor (the letter's), α = 1", "taylor", 1.0, {}, True),
    ("taylor (the letter's), α = 4.5", "taylor", 4.5, {}, True),
    *(
        (f"horizon H=10, posterior final, α = {a:g}", "horizon", a, POSTERIOR, True)
        for a in (100.0, 300.0, 700.0, 1000.0)
    ),
    # The per-run deviation budget in the plan (``deviation_max``), as the bound limits it; a
    # large alpha then spends the budget on the final bound.
    *(
        (
            f"horizon H=10, posterior final, α = {BUDGET_ALPHA:g}, deviation_max = {d:g} m",
            "horizon",
            BUDGET_ALPHA,
            POSTERIOR | {"deviation_max": d},
            True,
        )
        for d in (6.5, 16.0, 25.0)
    ),
    *(
        (f"horizon H=10, posterior mean, α = {a:g}", "horizon", a, POSTERIOR | MEAN, True)
        for a in (100.0, 200.0, 300.0)
    ),
    *(
        (
            f"horizon H=10, posterior, final_bound = {b:g} m",
            "horizon",
            1.0,
            POSTERIOR | {"final_bound": b},
            True,
        )
        for b in (0.8, 0.9, 1.0)
    ),
    ("taylor (the letter's), α = 4.5, no mission", "taylor", 4.5, {}, False),
    ("horizon H=10, posterior final, α = 100, no mission", "horizon", 100.0, POSTERIOR, False),
)


def _final_sq(result: Any, estimates: np.ndarray) -> np.ndarray:
    err = estimates[:, -1, :2] - result.states[:, -1, :2]
    return np.sum(err * err, axis=-1)


def _path_sq(result: Any, estimates: np.ndarray) -> np.ndarray:
    """Each run's mean squared position error over t = 1..T."""
    err = estimates[:, 1:, :2] - result.states[:, 1:, :2]
    return np.mean(np.sum(err * err, axis=-1), axis=1)


def _rmse(sq: np.ndarray) -> tuple[float, float]:
    """RMSE and its standard error (delta method) from per-run squared errors."""
    rmse = float(np.sqrt(sq.mean()))
    return rmse, float(sq.std(ddof=1) / np.sqrt(sq.size) / (2 * rmse))


def _row(result: Any, twin: Any, goal: np.ndarray) -> dict[str, Any]:
    from locsec.sim import metrics

    deviation = metrics.deviation_per_run(result, twin)
    # From the mission's end point for every row, also those run without the mission.
    offset = np.linalg.norm(result.states[:, -1, :2] - goal, axis=-1)
    row = {
        "deviation": float(deviation.mean()),
        "deviation_p90": float(np.percentile(deviation, 90)),
        "chi": metrics.chi(twin, result),
        "effort": float(metrics.effort_per_run(result).mean()),
        "final_rmse": _rmse(_final_sq(result, result.estimates)),
        "mean_rmse": _rmse(_path_sq(result, result.estimates)),
        "smoothed_rmse": _rmse(_path_sq(result, result.smoothed)),
        "converged": metrics.summary(result)["converged_fraction"],
    }
    row["arrived"] = float(np.mean(offset <= ARRIVE_WITHIN))
    row["goal_offset"] = float(offset.mean())
    row["goal_offset_p90"] = float(np.percentile(offset, 90))
    return row


def _bound_at(frontier: list[dict[str, Any]], deviation: float) -> float:
    """The frontier's ratio at ``deviation`` (linear between its budgets; concave in practice,
    so the interpolation is a slight underestimate of the bound between them)."""
    budgets = [p["deviation"] for p in frontier]
    ratios = [p["ratio"] for p in frontier]
    return float(np.interp(deviation, budgets, ratios))


def _stored() -> dict[str, dict[str, Any]]:
    """The rows of a previous run of this study (same runs and radius), by label: a row is a
    deterministic function of its settings and the seed, so it is not computed twice."""
    path = Path(__file__).resolve().parent / "results" / "mission.json"
    if not path.exists():
        return {}
    data = json.loads(path.read_text(encoding="utf-8"))
    if data.get("runs") != RUNS or data.get("arrive_within") != ARRIVE_WITHIN:
        return {}
    return {r["label"]: r for r in data.get("rows", [])}


def run_mission() -> dict[str, Any]:
    from locsec.config.scenario import letter_scenario
    from locsec.studies.bound import mission_bound
    from locsec.studies.letter import scenario_roller

    tic = time.perf_counter()
    base = letter_scenario().with_updates({"monte_carlo": {"runs": RUNS}})
    missions = {
        True: base.with_updates({"mission": {"arrive_within": ARRIVE_WITHIN}}),
        False: base,
    }
    goal = missions[True].build_mission().goal
    twins = {
        keep: scenario_roller(s)(s.build_controller("nominal")) for keep, s in missions.items()
    }
    stored = _stored()
    rows = []
    for label, name, alpha, options, keep in POLICIES:
        if label in stored:
            rows.append({**stored[label], "target": options.get("target", "final")})
            continue
        scenario = missions[keep]
        started = time.perf_counter()
        result = (
            twins[keep]
            if name == "nominal"
            else scenario_roller(scenario)(scenario.build_controller(name, alpha, **options))
        )
        rows.append(
            {
                "label": label,
                "mission": keep,
                "alpha": alpha,
                "target": options.get("target", "final"),
                "seconds": time.perf_counter() - started,
                **_row(result, twins[keep], goal),
            }
        )
        print(f"  {label}: {rows[-1]['seconds']:.0f} s", flush=True)
    frontiers = {}
    for keep in (True, False):
        found = mission_bound(
            base,
            arrive_within=ARRIVE_WITHIN if keep else None,
            deviations=(0.0, 2.5, 5.0, 6.5, 10.0, 16.0, 20.0, 25.0, 30.0, 40.0, 61.0, 80.0),
            targets=("final", "mean"),
        )
        for target in ("final", "mean"):
            frontiers[f"{target}_{str(keep).lower()}"] = [
                {"deviation": p.deviation, "ratio": p.ratio}
                for p in found.frontier(target, arrive=keep)
            ]
    return {
        "runs": RUNS,
        "arrive_within": ARRIVE_WITHIN,
        "particles": base.adversary.particles,
        # Of every row, also those kept from a previous run, and the bound.
        "wall_seconds": time.perf_counter()
        - tic
        + sum(r["seconds"] for r in rows if r["label"] in stored),
        "rows": rows,
        "frontier": frontiers,
    }


def render_mission(data: dict[str, Any]) -> str:
    rows = data["rows"]
    nominal = next(r for r in rows if r["label"] == "nominal")
    radius = data["arrive_within"]

    def ratio(r: dict[str, Any], key: str) -> str:
        value, se = r[key]
        return f"{value:.3f} ± {se:.3f} (×{value / nominal[key][0]:.2f})"

    lines = [
        f"Letter scenario, {data['runs']} runs, {data['particles']} particles, seed 0, the "
        f"applied-input Rao-Blackwellised adversary (`python docs/make_results.py mission`, "
        f"{data['wall_seconds'] / 60:.0f} min on 2 cores). Mission rows: `[mission] "
        f"arrive_within = {radius:g}`; each run is paired with its nominal twin on the same random "
        "numbers. deviation: a run's largest distance from its twin (mean, p90 over runs); "
        "arrived: the share of runs ending within the radius of the mission's end; RMSE ± SE "
        "(× the nominal's): final position, mean over t = 1..10, and the smoother's path; "
        "bound: the open-loop optimum of the posterior bound the row's controller targets (final, "
        'or mean over t = 1..10 for `target = "mean"`) at the row\'s mean deviation (`locsec '
        "bound`, arriving within the radius for mission rows, × the nominal path's), and the share "
        "of its gain over nominal that the row's RMSE of the same kind reaches.",
        "",
        "| policy | deviation mean / p90 (m) | arrived | end offset mean / p90 (m) | effort "
        "Σ‖δ‖² | final RMSE | mean RMSE | smoother path RMSE | bound at that deviation | "
        "share of the bound's gain |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        target = r.get("target", "final")
        frontier = data["frontier"][f"{target}_{str(r['mission']).lower()}"]
        bound = _bound_at(frontier, r["deviation"])
        key = "final_rmse" if target == "final" else "mean_rmse"
        gain = r[key][0] / nominal[key][0]
        share = "–" if bound <= 1.0 + 1e-9 else f"{(gain - 1) / (bound - 1):.0%}"
        arrived = f"{r['arrived']:.0%}"
        offset = f"{r['goal_offset']:.2f} / {r['goal_offset_p90']:.2f}"
        lines.append(
            f"| {r['label']} | {r['deviation']:.1f} / {r['deviation_p90']:.1f} | {arrived} | "
            f"{offset} | {r['effort']:.1f} | {ratio(r, 'final_rmse')} | {ratio(r, 'mean_rmse')} "
            f"| {ratio(r, 'smoothed_rmse')} | ×{bound:.2f} | {share} |"
        )
    return "\n".join([*lines, "", *_claims(data, nominal)])


BUDGETS = (6.5, 16.0, 25.0)


def _claims(data: dict[str, Any], nominal: dict[str, Any]) -> list[str]:
    """The study's findings in words, from its rows: the best final RMSE at each per-run
    deviation budget among the rows that keep the mission (at least 99 % arrive), the letter's
    controller, and the secrecy targets against the alpha rows."""
    kept = [r for r in data["rows"] if r["mission"] and r["arrived"] >= 0.99 and r["alpha"]]
    final = data["frontier"]["final_true"]

    def ratio(r: dict[str, Any], key: str = "final_rmse") -> float:
        return r[key][0] / nominal[key][0]

    parts = []
    for budget in BUDGETS:
        inside = [
            r
            for r in kept
            if r["deviation"] <= budget + DEVIATION_TOL and r.get("target") != "mean"
        ]
        best = max(inside, key=ratio, default=None)
        text = f"≤ {budget:g} m: " + (
            f"×{ratio(best):.2f} ({best['label']}, {best['deviation']:.1f} m)" if best else "none"
        )
        parts.append(text + f", bound ×{_bound_at(final, budget):.2f}")
    means = [
        r
        for r in kept
        if r.get("target") == "mean" and r["deviation"] <= BUDGETS[1] + DEVIATION_TOL
    ]
    best_mean = max(means, key=lambda r: ratio(r, "mean_rmse"), default=None)
    mean_text = (
        f"×{ratio(best_mean, 'mean_rmse'):.2f} ({best_mean['label']}, "
        f"{best_mean['deviation']:.1f} m; bound "
        f"×{_bound_at(data['frontier']['mean_true'], BUDGETS[1]):.2f} at {BUDGETS[1]:g} m)"
        if best_mean
        else "no mean-target row within it"
    )
    letter = [r for r in kept if r["label"].startswith("taylor")]
    lines = [
        "Keeping the mission, the best final RMSE at each per-run deviation budget: "
        + "; ".join(parts)
        + f'. The mean RMSE with `target = "mean"` within {BUDGETS[1]:g} m: {mean_text}. '
        + "Wall time of a 100-run study with the mission, on 2 cores: "
        + ", ".join(
            f"{r['label'].split('posterior final, ', 1)[1]} {r['seconds']:.0f} s"
            for r in kept
            if r["label"].startswith("horizon H=10, posterior final")
        )
        + ". The letter's controller, made to arrive: "
        + ", ".join(f"×{ratio(r):.2f} at {r['deviation']:.1f} m" for r in letter)
        + "."
    ]
    budgeted = [r for r in kept if "deviation_max" in r["label"]]
    plain = [r for r in kept if r["label"].startswith("horizon H=10, posterior final, α")]
    plain = [r for r in plain if "deviation_max" not in r["label"]]
    if budgeted and plain:
        lines[0] += (
            " The `deviation_max` rows spend their budget as the bound does, not effort: "
            f"Σ‖δ‖² {min(r['effort'] for r in budgeted):.0f}–"
            f"{max(r['effort'] for r in budgeted):.0f} against "
            f"{min(r['effort'] for r in plain):.0f}–{max(r['effort'] for r in plain):.0f} "
            "for the alpha rows without a budget: at the same per-run deviation they move the "
            "agent more often and harder."
        )
    alphas = [
        r
        for r in kept
        if "final_bound" not in r["label"]
        and "deviation_max" not in r["label"]
        and r.get("target") != "mean"
    ]
    targets = []
    for r in (r for r in kept if "final_bound" in r["label"]):
        bound = float(r["label"].rsplit("=", 1)[1].split()[0])
        twin = min(alphas, key=lambda a: abs(a["final_rmse"][0] - r["final_rmse"][0]))
        targets.append(
            f"`final_bound = {bound:g}` gives {r['final_rmse'][0]:.3f} m "
            f"({r['final_rmse'][0] / bound - 1:+.0%}) at effort {r['effort']:.1f} ("
            f"{r['converged']:.0%} of decisions met it), α = {twin['alpha']:g} "
            f"{twin['final_rmse'][0]:.3f} m at {twin['effort']:.1f}"
        )
    if targets:
        lines.append(
            "The secrecy target against the alpha row of the nearest final RMSE: "
            + "; ".join(targets)
            + "."
            + _held_price_claim()
        )
    return lines


def _held_price_claim() -> str:
    """The held-price target's effort against alpha's, from ``docs/results/target.json``
    (``python docs/make_results.py target``), if it has run."""
    path = Path(__file__).resolve().parent / "results" / "target.json"
    if not path.exists():
        return ""
    from target_study import held_price_ratios

    ratios = held_price_ratios(json.loads(path.read_text(encoding="utf-8")))
    if not ratios:
        return ""
    free, held = ratios[0.0], ratios[1.0]
    text = (
        " Re-bought at every decision, the target costs "
        f"{min(free):.2f}–{max(free):.2f} times the effort of the alpha that reaches the same "
        "bound; held at its first decision's price (`price_hold = 1`), "
        f"{min(held):.2f}–{max(held):.2f} times"
    )
    bench = path.parents[2] / "benchmarks" / "results" / "targets_price_hold.json"
    if bench.exists():  # the alpha bisected to the same bound, paired on the same runs
        from target_study import matched_ratios

        paired = matched_ratios(json.loads(bench.read_text(encoding="utf-8")))["same_bound"]
        text += (
            f" between the alpha rows, {min(paired):.2f}–{max(paired):.2f} times against the "
            "alpha bisected to the same bound on the same runs (at each decision no per-run "
            "target can plan a bound for less effort than alpha, Everett's theorem)"
        )
    return text + " ([the target study](docs/results/target.md))."
