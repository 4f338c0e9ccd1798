"""The secrecy target's effort against alpha's (issue 19): ``docs/results/target.md``.

``python docs/make_results.py target`` runs it (about 15 min on 2 cores) and writes
``docs/results/target.json``; the block ``target`` of ``docs/results/target.md`` is rendered from
that file.

Letter scenario with ``[mission] arrive_within = 1``, the posterior horizon planner (H = 10), on
the same common random numbers: a ladder of ``alpha`` values, and the secrecy target
``final_bound = B`` with and without ``price_hold = 1``. For each row: its effort (mean over runs
of ``sum_t ||delta_t||^2``), per-run deviation, the final position bound it reached (root mean
square over runs of the PCRB along each run's true path, :attr:`locsec.sim.results.Rollout.pcrb`:
what the plans aim at, with little Monte Carlo noise), and the adversary's final RMSE. A target
row is set beside the alpha ladder at the same reached bound and at the same RMSE (effort linear
between the two alpha rows around it).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

RUNS = 100
ARRIVE_WITHIN = 1.0
POSTERIOR = {"horizon": 10, "objective": "posterior"}
ALPHAS = (30.0, 100.0, 300.0, 1000.0, 3000.0)
BOUNDS = (0.8, 0.9, 1.0)
HOLDS = (0.0, 1.0)


def _row(result: Any, twin: Any, goal: np.ndarray) -> dict[str, Any]:
    from locsec.sim import metrics

    final = result.pcrb[:, -1]
    err = result.estimates[:, -1, :2] - result.states[:, -1, :2]
    sq = np.sum(err * err, axis=-1)
    rmse = float(np.sqrt(sq.mean()))
    offset = np.linalg.norm(result.states[:, -1, :2] - goal, axis=-1)  # from the mission's end
    return {
        "effort": float(metrics.effort_per_run(result).mean()),
        "deviation": float(metrics.deviation_per_run(result, twin).mean()),
        "bound": float(np.sqrt(np.mean(final**2))),
        "final_rmse": [rmse, float(sq.std(ddof=1) / np.sqrt(sq.size) / (2 * rmse))],
        "arrived": float(np.mean(offset <= ARRIVE_WITHIN)),
        "converged": metrics.summary(result)["converged_fraction"],
    }


def run_target() -> dict[str, Any]:
    from locsec.config.scenario import letter_scenario
    from locsec.studies.letter import scenario_roller

    tic = time.perf_counter()
    scenario = letter_scenario().with_updates(
        {"monte_carlo": {"runs": RUNS}, "mission": {"arrive_within": ARRIVE_WITHIN}}
    )
    roll = scenario_roller(scenario)
    goal = scenario.build_mission().goal
    twin = roll(scenario.build_controller("nominal"))
    rows: list[dict[str, Any]] = [{"kind": "nominal", "seconds": 0.0, **_row(twin, twin, goal)}]
    settings = [("alpha", a, 0.0, {}) for a in ALPHAS] + [
        ("target", 1.0, b, {"final_bound": b, "price_hold": h} if h else {"final_bound": b})
        for h in HOLDS
        for b in BOUNDS
    ]
    for kind, alpha, bound, options in settings:
        started = time.perf_counter()
        result = roll(scenario.build_controller("horizon", alpha, **POSTERIOR, **options))
        row = {"kind": kind, "alpha": alpha, "final_bound": bound, **options}
        rows.append({**row, "seconds": time.perf_counter() - started, **_row(result, twin, goal)})
        print(f"  {kind} {options or alpha}: {rows[-1]['seconds']:.0f} s", flush=True)
    return {
        "runs": RUNS,
        "arrive_within": ARRIVE_WITHIN,
        "particles": scenario.adversary.particles,
        "wall_seconds": time.perf_counter() - tic,
        "rows": rows,
    }


def _alpha_effort_at(ladder: list[dict[str, Any]], key: str, value: float) -> float | None:
    """The alpha ladder's effort at ``value`` of ``key`` (linear between its two rows around
    it; None outside the ladder)."""
    xs = [r[key] if key == "bound" else r[key][0] for r in ladder]
    order = np.argsort(xs)
    xs_sorted = np.asarray(xs)[order]
    if not xs_sorted[0] <= value <= xs_sorted[-1]:
        return None
    efforts = np.asarray([ladder[i]["effort"] for i in order])
    return float(np.interp(value, xs_sorted, efforts))


def _label(r: dict[str, Any]) -> str:
    if r["kind"] == "nominal":
        return "nominal"
    if r["kind"] == "alpha":
        return f"α = {r['alpha']:g}"
    hold = f", price_hold = {r['price_hold']:g}" if r.get("price_hold") else ""
    return f"final_bound = {r['final_bound']:g} m{hold}"


def render_target(data: dict[str, Any]) -> str:
    rows = data["rows"]
    nominal = rows[0]
    ladder = [r for r in rows if r["kind"] == "alpha"]
    lines = [
        f"Letter scenario, `[mission] arrive_within = {data['arrive_within']:g}`, "
        f"{data['runs']} runs, {data['particles']} particles, seed 0, the applied-input "
        "Rao-Blackwellised adversary, the posterior horizon planner (H = 10), common random "
        f"numbers (`python docs/make_results.py target`, {data['wall_seconds'] / 60:.0f} min on "
        "2 cores). bound reached: root mean square over runs of the final position's PCRB along "
        "each run's true path (what the plans aim at). alpha's effort at the same bound or RMSE: "
        "linear between the two alpha rows around it (the effort grows faster than linearly, so "
        "this slightly overstates alpha's).",
        "",
        "| policy | effort Σ‖δ‖² | deviation (m) | arrived | bound reached (m) | final RMSE (m) "
        "| alpha's effort at that bound | at that RMSE | wall time |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        at_bound = at_rmse = "–"
        if r["kind"] == "target":
            found = _alpha_effort_at(ladder, "bound", r["bound"])
            at_bound = "outside the ladder" if found is None else f"{found:.1f}"
            found = _alpha_effort_at(ladder, "final_rmse", r["final_rmse"][0])
            at_rmse = "outside the ladder" if found is None else f"{found:.1f}"
        rmse, se = r["final_rmse"]
        lines.append(
            f"| {_label(r)} | {r['effort']:.1f} | {r['deviation']:.1f} | {r['arrived']:.0%} | "
            f"{r['bound']:.3f} | {rmse:.3f} ± {se:.3f} (×{rmse / nominal['final_rmse'][0]:.2f}) "
            f"| {at_bound} | {at_rmse} | {r['seconds']:.0f} s |"
        )
    lines += ["", *_claims(rows, ladder)]
    return "\n".join(lines)


def held_price_ratios(data: dict[str, Any]) -> dict[float, list[float]]:
    """By ``price_hold``: each target row's effort over alpha's at the same reached bound."""
    ladder = [r for r in data["rows"] if r["kind"] == "alpha"]
    out: dict[float, list[float]] = {}
    for r in (r for r in data["rows"] if r["kind"] == "target"):
        found = _alpha_effort_at(ladder, "bound", r["bound"])
        if found is not None and found > 0:
            out.setdefault(r.get("price_hold", 0.0), []).append(r["effort"] / found)
    return out if set(out) == set(HOLDS) else {}


def _claims(rows: list[dict[str, Any]], ladder: list[dict[str, Any]]) -> list[str]:
    out = []
    ratio_by_hold = held_price_ratios({"rows": rows})
    for hold in HOLDS:
        kept = [r for r in rows if r["kind"] == "target" and r.get("price_hold", 0.0) == hold]
        ratios = ratio_by_hold.get(hold, [])
        misses = [abs(r["final_rmse"][0] / r["final_bound"] - 1) for r in kept]
        name = f"price_hold = {hold:g}" if hold else "without price_hold"
        effort = (
            f"its effort is {min(ratios):.2f}–{max(ratios):.2f} times alpha's at the same bound"
            if ratios
            else "no row falls inside the alpha ladder"
        )
        at_rmse = [
            r["effort"] / found
            for r in kept
            if (found := _alpha_effort_at(ladder, "final_rmse", r["final_rmse"][0])) is not None
        ]
        rmse = (
            f" ({min(at_rmse):.2f}–{max(at_rmse):.2f} times alpha's at the same measured RMSE, "
            "whose standard error of about 0.05 m makes that comparison the noisier)"
            if at_rmse
            else ""
        )
        out.append(
            f"- {name}: {effort}{rmse}; the adversary's final RMSE is within "
            f"{max(misses):.0%} of B (mean {np.mean(misses):.0%})."
        )
    return out


def matched_ratios(data: dict[str, Any]) -> dict[str, list[float]]:
    """``benchmarks/results/targets_price_hold.json``: each target's mean effort over the
    bisected alpha's, at the same bound and at the same measured RMSE."""
    return {
        "same_bound": [r["same_bound"]["effort_ratio"] for r in data["bounds"]],
        "same_rmse": [r["effort_ratio_at_same_rmse"] for r in data["bounds"]],
    }


def render_target_matched(data: dict[str, Any]) -> str:
    """The held-price targets against the alpha bisected to the same bound and to the same
    RMSE, paired on the same runs (``benchmarks/bench_targets.py --price-hold 1``)."""
    setup = data["setup"]
    lines = [
        f"The letter scenario, the posterior horizon planner (H = {setup['controller']['horizon']},"
        f" `terminal_radius = {setup['controller']['terminal_radius']:g}`), {setup['runs']} runs, "
        f"seed {setup['seed']}, `price_hold = {setup['price_hold']:g}`; alpha bisected on "
        f"log alpha ({setup['bisection_steps']} steps) to reach the target row's bound (the mean "
        "over runs of the final PCRB) and, separately, its measured final RMSE, on the same runs "
        "(`python benchmarks/bench_targets.py --price-hold 1 --name targets_price_hold`, "
        f"1-minute load {data['load_average_at_start']:.1f} at the start). Effort: mean over runs "
        "of Σ‖δ‖²; paired: the mean of the per-run differences, target minus alpha, ± its "
        "standard error.",
        "",
        "| final_bound | target: effort, bound, RMSE | alpha at the same bound | effort ratio, "
        "paired difference | alpha at the same RMSE | effort ratio, paired difference |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in data["bounds"]:
        t, same = r["target"], r["same_bound"]
        lines.append(
            f"| {r['final_bound']:g} m | {t['effort_mean']:.1f}, {t['final_pcrb']:.3f} m, "
            f"{t['final_rmse']:.3f} m | α = {same['matched_alpha']:.0f}: "
            f"{same['alpha']['effort_mean']:.1f}, {same['alpha']['final_pcrb']:.3f} m | "
            f"×{same['effort_ratio']:.2f}, {same['effort_paired_mean_difference']:+.1f} ± "
            f"{same['effort_paired_difference_se']:.1f} | α = {r['matched_alpha']:.0f}: "
            f"{r['alpha']['effort_mean']:.1f}, {r['alpha']['final_rmse']:.3f} m | "
            f"×{r['effort_ratio_at_same_rmse']:.2f}, "
            f"{r['effort_paired_mean_difference']:+.1f} ± {r['effort_paired_difference_se']:.1f} |"
        )
    ratios = matched_ratios(data)
    lines += [
        "",
        f"At the same bound the held target costs {min(ratios['same_bound']):.2f}–"
        f"{max(ratios['same_bound']):.2f} times alpha's effort, at the same RMSE "
        f"{min(ratios['same_rmse']):.2f}–{max(ratios['same_rmse']):.2f} times (the RMSE carries "
        "the filter's noise, so its bisection lands on alphas farther apart).",
    ]
    return "\n".join(lines)
