"""Regenerate every measured table and claim of the README from runs of the code.

``python docs/make_results.py [letter] [emulation] [compare]`` runs the chosen studies at their
defaults (all three without arguments), stores their numbers in ``docs/results/*.json`` and
rewrites the README's blocks between ``<!-- results:NAME:begin -->`` and
``<!-- results:NAME:end -->`` from those files. ``--render-only`` rewrites the README from the
stored JSON without running anything; ``tests/project/test_readme_results.py`` checks that the
README equals that rendering, so no number in these blocks is typed by hand.

- ``mission``: secrecy that keeps the mission (``[mission] arrive_within = 1``): per-run
  deviation, arrival, final/mean/smoother RMSE, beside the open-loop bound at that deviation
  (``docs/mission_study.py``, about 10 min on 2 cores).
- ``target``: the secrecy target's effort against alpha's at the same reached bound and RMSE,
  with and without ``price_hold`` (``docs/target_study.py``, about 15 min on 2 cores).
- ``letter``: ``locsec reproduce`` at its defaults (Figs. 2 and 3, the letter's claims).
- ``emulation``: the agent's emulated adversary, independent (default) against oracle, on common
  random numbers (sum of mean det J and the adversary's final RMSE with standard errors).
- ``compare``: ``locsec compare letter`` at its defaults (about 20 min on 2 cores); also writes
  ``docs/compare-letter.csv`` and redraws ``docs/pareto.png``.
- ``convergence``: how far the Fig. 2(b) means move when the particle count doubles, seeds 0-2.
- ``secrecy``: the adversary's real error: taylor, horizon (det J) and horizon (posterior
  objective) watched by every adversary (``locsec compare --objectives det_j,posterior
  --adversaries applied,nominal,none,smoother,bootstrap``), with the filter's RMSE against the
  posterior bound at every step; redraws ``docs/secrecy.png``.
- ``uncertain``: nodes known only roughly (std 0.5, 1, 2 m): planning with the nominal nodes,
  the expected det J or the worst over drawn node sets, on the same runs
  (``docs/uncertain_study.py``).
- ``sensing``: secrecy on the range, bearing, RSS and mixed networks at one chi budget, and the
  filter's RMSE against the PCRB per model (``docs/sensing_study.py``).
- ``safety``: the keep-out scenario's zone entries over 1000 runs, the smallest margin with no
  entry over a grid, and secrecy with against without the constraints
  (``docs/safety_study.py``, about 10 min on 2 cores).
- ``segments``: zone entries at the samples and on the segments between them, with the segment
  rows against the samples-only rows (``docs/segment_study.py``).
- ``robots``: the same on the unicycle and the bicycle keep-out example, with the robots'
  safety filter and without ``[safety]`` (``docs/segment_study.py``).
- ``robots_horizon``: the robots' horizon row's further seeds (9 × 100 runs, about 7 s of
  CPU a run on one core; resumable: each finished seed is written at once and kept); the
  ``robots`` block pools them with its own 100 runs.
- ``robots_planned``: the robots' horizon row with and without the zone and speed rows carried
  along its plan, on the same 100 runs (``docs/segment_study.py``, about 20 min on one core).

The blocks are rewritten wherever their markers are: in ``README.md`` and in every page of the
docs site (``docs/**/*.md``); each block lives in one file.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS))
from mission_study import render_mission, run_mission  # noqa: E402
from safety_study import jsonable as _jsonable  # noqa: E402
from safety_study import render_safety, run_safety  # noqa: E402
from segment_study import (  # noqa: E402
    render_robots,
    render_robots_planned,
    render_segments,
    run_robots,
    run_robots_horizon,
    run_robots_planned,
    run_segments,
)
from sensing_study import render_sensing, run_sensing  # noqa: E402
from target_study import render_target, render_target_matched, run_target  # noqa: E402
from uncertain_study import render_uncertain, run_uncertain  # noqa: E402

RESULTS = DOCS / "results"
README = DOCS.parent / "README.md"
STUDIES = (
    "mission",
    "target",
    "letter",
    "emulation",
    "compare",
    "convergence",
    "secrecy",
    "uncertain",
    "sensing",
    "safety",
    "segments",
    "robots",
    "robots_planned",
)
#: Studies whose results another study's block renders (``robots_horizon``: in ``robots``).
POOLED = ("robots_horizon",)
#: The adversaries of the secrecy study (``locsec compare --adversaries``).
SECRECY_ADVERSARIES = ("applied", "nominal", "none", "smoother", "bootstrap")


# -- running -----------------------------------------------------------------------------------
def _per_run_sum(result: Any) -> tuple[float, float]:
    """Sum over t of the mean det J and its standard error over runs."""
    sums = result.det_j.sum(axis=1)
    return float(sums.mean()), float(sums.std(ddof=1) / np.sqrt(sums.size))


def _final_rmse(result: Any) -> tuple[float, float]:
    """The adversary's final position RMSE and its standard error (delta method)."""
    err = result.estimates[:, -1, :2] - result.states[:, -1, :2]
    sq = np.sum(err * err, axis=-1)
    rmse = float(np.sqrt(sq.mean()))
    return rmse, float(sq.std(ddof=1) / np.sqrt(sq.size) / (2 * rmse))


def run_letter() -> dict[str, Any]:
    from locsec import studies as experiments
    from locsec.sim import metrics

    exp = experiments.reproduce()
    scenario = exp.scenario
    plant = scenario.build_plant()
    state = scenario.build_start()[None].copy()
    path = [state[0, :2].copy()]
    for t in range(plant.steps):
        state = plant.dynamics.step(state, plant.policy(t, state))
        path.append(state[0, :2].copy())
    noise_free = plant.network.det_fim(np.array(path))
    curves = {"nominal": exp.nominal, "random": exp.random}
    curves |= {f"taylor α = {a:g}": exp.secrecy[a] for a in exp.fig2_alphas}
    return {
        "settings": {
            "runs": scenario.monte_carlo.runs,
            "seed": scenario.monte_carlo.seed,
            "particles": scenario.adversary.particles,
            "emulation": scenario.adversary.emulation,
            "input_knowledge": scenario.adversary.input_knowledge,
            "rii": "1/sigma^2 (network.rii unset)",
        },
        "noise_free_nominal": noise_free.tolist(),
        "mean_det_j": {k: metrics.mean_det_j(r).tolist() for k, r in curves.items()},
        "sem_det_j": {k: metrics.sem_det_j(r).tolist() for k, r in curves.items()},
        "fig3": [{"alpha": a, "psi": p, "chi": c} for a, p, c, _ in exp.fig3_rows()],
        "final_offset": {k: metrics.final_offset(r, exp.nominal) for k, r in curves.items()},
        "nominal_path_length": metrics.nominal_path_length(exp.nominal),
    }


def run_emulation() -> dict[str, Any]:
    from locsec.config.scenario import letter_scenario
    from locsec.sim import metrics
    from locsec.sim.rollout import rollout

    scenario = letter_scenario()
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant)
    start = scenario.build_start()
    mc = scenario.monte_carlo
    controllers = {
        "taylor α = 1": scenario.build_controller(alpha=1.0),
        "taylor α = 4.5": scenario.build_controller(alpha=4.5),
        "horizon H=10 α = 1": scenario.build_controller(name="horizon", alpha=1.0, horizon=10),
    }
    nominal = rollout(plant, scenario.build_nominal(), adversary, start, mc.runs, mc.seed)
    rows = [{"policy": "nominal", "emulation": "", **_stats(nominal, nominal, metrics)}]
    for label, ctrl in controllers.items():
        for mode in ("independent", "oracle"):
            result = rollout(plant, ctrl, adversary, start, mc.runs, mc.seed, emulation=mode)
            rows.append({"policy": label, "emulation": mode, **_stats(result, nominal, metrics)})
    return {"runs": mc.runs, "seed": mc.seed, "particles": adversary.n_particles, "rows": rows}


def _stats(result: Any, nominal: Any, metrics: Any) -> dict[str, float]:
    total, total_se = _per_run_sum(result)
    rmse, rmse_se = _final_rmse(result)
    return {
        "sum_det_j": total,
        "sum_det_j_se": total_se,
        "final_rmse": rmse,
        "final_rmse_se": rmse_se,
        "chi": metrics.chi(nominal, result),
    }


def run_compare() -> dict[str, Any]:
    from locsec import studies as experiments
    from locsec.config.scenario import letter_scenario
    from locsec.output import report

    cmp = experiments.compare(letter_scenario())
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "compare"
        report.write_comparison(cmp, out)
        shutil.copyfile(out / "compare.csv", DOCS / "compare-letter.csv")
        shutil.copyfile(out / "pareto.png", DOCS / "pareto.png")
    rows = [dict(zip(experiments.COMPARE_COLUMNS, r, strict=True)) for r in cmp.rows()]
    return {
        "runs": cmp.scenario.monte_carlo.runs,
        "particles": cmp.scenario.adversary.particles,
        "wall_seconds": cmp.wall_seconds,
        "rows": rows,
        "pareto": experiments.pareto_dominance(cmp),
    }


def run_secrecy() -> dict[str, Any]:
    from locsec import studies as experiments
    from locsec.config.scenario import letter_scenario
    from locsec.output import report
    from locsec.sim import metrics

    cmp = experiments.compare(
        letter_scenario(),
        controllers=("taylor", "horizon"),
        alphas=(1.0, 4.5),
        horizons=(10,),
        horizon_d_max=(float("inf"),),
        horizon_alphas=(),
        objectives=("det_j", "posterior"),
        adversaries=SECRECY_ADVERSARIES,
        posterior_alphas=(30.0, 100.0),
    )
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "secrecy"
        report.write_comparison(cmp, out)
        shutil.copyfile(out / "secrecy.png", DOCS / "secrecy.png")
    rows = [dict(zip(experiments.COMPARE_COLUMNS, r, strict=True)) for r in cmp.rows()]
    # The applied adversary's RMSE against the root mean square of the per-run PCRBs, per step.
    view = cmp.watched["applied"]
    labelled = {"nominal": view["nominal"]}
    for key in cmp.results:
        labelled |= {f"{cmp.label(*key)} α={a:g}": r for a, r in view[key].items()}
    ratio = {
        label: (
            metrics.adversary_rmse(r)[1:] / np.sqrt(np.mean(r.pcrb[:, 1:] ** 2, axis=0))
        ).tolist()
        for label, r in labelled.items()
    }
    return {
        "runs": cmp.scenario.monte_carlo.runs,
        "particles": cmp.scenario.adversary.particles,
        "wall_seconds": cmp.wall_seconds,
        "rows": rows,
        "rmse_over_pcrb": ratio,
    }


def run_convergence() -> dict[str, Any]:
    from locsec import studies as experiments

    counts = {"rbpf": (250, 500, 1000, 2000, 4000), "bootstrap": (1000, 2000, 4000, 8000, 16000)}
    tables: dict[str, dict[str, dict[str, list[float]]]] = {}
    for filter_name, filter_counts in counts.items():
        table = tables.setdefault(filter_name, {})
        for alpha in (1.0, 4.5):
            for seed in (0, 1, 2):
                rows = experiments.particle_convergence(
                    filter_counts, runs=100, seed=seed, alpha=alpha, filter=filter_name
                )
                for row in rows[1:]:
                    key = f"{row['particles'] // 2} → {row['particles']}"
                    table.setdefault(key, {}).setdefault(f"{alpha:g}", []).append(
                        row["max_change_over_sem"]
                    )
    return {"runs": 100, "seeds": [0, 1, 2], "tables": tables}


# -- rendering ---------------------------------------------------------------------------------
def _f(value: float, digits: int = 3) -> str:
    return f"{value:.{digits}f}"


def render_letter(data: dict[str, Any]) -> str:
    s = data["settings"]
    det, sem = data["mean_det_j"], data["sem_det_j"]
    steps = len(data["noise_free_nominal"])
    head = "| t | " + " | ".join(str(t) for t in range(steps)) + " |"
    lines = [
        f"`locsec reproduce` at its defaults ({s['runs']} runs, seed {s['seed']}, "
        f"{s['particles']} particles, {s['emulation']} emulation, the adversary knows the "
        f"{s['input_knowledge']} input, RII = 1/σ²):",
        "",
        head,
        "| " + " | ".join(["---"] * (steps + 1)) + " |",
        "| noise-free nominal det J | " + " | ".join(_f(v) for v in data["noise_free_nominal"]),
    ]
    lines[-1] += " |"
    for label, values in det.items():
        name = "nominal, mean det J" if label == "nominal" else label
        lines.append(f"| {name} | " + " | ".join(_f(v) for v in values) + " |")
    fig3 = data["fig3"]
    lines += [
        "",
        "| α | " + " | ".join(f"{r['alpha']:g}" for r in fig3) + " |",
        "| --- | " + " | ".join("---" for _ in fig3) + " |",
        "| ψ (largest reduction of mean det J, m⁻⁴) | "
        + " | ".join(_f(r["psi"]) for r in fig3)
        + " |",
        "| χ (m, largest mean-trajectory change) | "
        + " | ".join(_f(r["chi"], 2) for r in fig3)
        + " |",
        "",
    ]
    nominal = np.array(det["nominal"])
    free = np.array(data["noise_free_nominal"])
    lines.append(
        f"- The nominal mean det J matches the noise-free nominal trajectory within "
        f"{np.max(np.abs(nominal - free)):.3f} at every step. det J at the origin is "
        f"{free[0]:.6f} (exactly 1225/4250 + 400/6800 + 2500/25000)."
    )
    sem_n = np.array(sem["nominal"])

    def versus(label: str) -> tuple[np.ndarray, np.ndarray]:
        d = np.array(det[label]) - nominal
        return d, np.hypot(np.array(sem[label]), sem_n)

    d, se = versus("taylor α = 4.5")
    below, above = int(np.sum(d[1:] < 0)), [t for t in range(1, steps) if d[t] > 0]
    significant = int(np.sum(d[1:] < -2 * se[1:]))
    verdict = "Holds" if below > (steps - 1) / 2 else "Does not hold"
    lines.append(
        f"- **{verdict}:** the letter's controller at α = 4.5 lowers mean det J below nominal on "
        f"{below} of the {steps - 1} steps after t = 0 ({significant} by more than two standard "
        f"errors); above nominal at t = {', '.join(map(str, above)) or 'none'}. Sum over t: "
        f"{sum(det['taylor α = 4.5']):.2f} against {nominal.sum():.2f}."
    )
    psi = [r["psi"] for r in fig3]
    chi = [r["chi"] for r in fig3]
    up = bool(np.all(np.diff(psi) > 0) and np.all(np.diff(chi) > 0))
    lines.append(
        f"- **{'Holds' if up else 'Does not hold'}:** ψ and χ grow with α (ψ "
        f"{'' if np.all(np.diff(psi) > 0) else 'not '}strictly increasing, χ "
        f"{'' if np.all(np.diff(chi) > 0) else 'not '}strictly increasing over α = "
        f"{fig3[0]['alpha']:g}..{fig3[-1]['alpha']:g})."
    )
    d1, _ = versus("taylor α = 1")
    late = [t for t in range(1, steps) if d1[t] > 0]
    ends_above = bool(d1[-1] > 0)
    lines.append(
        f"- **{'Holds' if ends_above else 'Does not hold'}, as the letter's Fig. 2(b) shows "
        f"α = 1 ending above nominal:** α = 1 is above nominal at t = "
        f"{', '.join(map(str, late)) or 'none'}; summed over t it gives "
        f"{sum(det['taylor α = 1']):.2f} against nominal {nominal.sum():.2f}."
    )
    dr, _ = versus("random")
    raised, lowered = int(np.sum(dr[1:] > 0)), int(np.sum(dr[1:] < 0))
    ratio = sum(det["random"]) / nominal.sum() - 1
    verdict = "Holds" if raised > lowered and ratio > 0 else "Does not hold"
    lines.append(
        f"- **{verdict}** (the random policy raises det J): it raises mean det J on {raised} of "
        f"the {steps - 1} steps and lowers it on {lowered}; its sum over t is "
        f"{100 * ratio:+.0f} % against nominal ({sum(det['random']):.2f} against "
        f"{nominal.sum():.2f})."
    )
    offsets = data["final_offset"]
    length = data["nominal_path_length"]
    lines.append(
        f"- Mission: the nominal path is {length:.1f} m long; the agent ends on average "
        + ", ".join(f"{offsets[k]:.1f} m ({k})" for k in offsets if k != "nominal")
        + f" from the nominal end point (nominal itself: {offsets['nominal']:.2f} m). "
        "`run` and `compare` warn above 25 % of the path length."
    )
    return "\n".join(lines)


def render_emulation(data: dict[str, Any]) -> str:
    lines = [
        f"Letter scenario, {data['runs']} runs, seed {data['seed']}, {data['particles']} "
        "particles, the same random numbers for both emulations (± one standard error):",
        "",
        "| policy | emulation | Σ mean det J | final RMSE (m) | χ (m) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in data["rows"]:
        lines.append(
            f"| {r['policy']} | {r['emulation']} | {r['sum_det_j']:.3f} ± {r['sum_det_j_se']:.3f}"
            f" | {r['final_rmse']:.3f} ± {r['final_rmse_se']:.3f} | {r['chi']:.2f} |"
        )
    return "\n".join(lines)


def _label(row: dict[str, Any]) -> str:
    text = row["controller"]
    if row["horizon"] is not None:
        text += f" H={row['horizon']:g}"
    if row["controller"] == "horizon" and row["d_max"] not in (None, float("inf")):
        text += f", D={row['d_max']:g}"
    return text


def render_compare(data: dict[str, Any]) -> str:
    rows = data["rows"]
    by_error = data["pareto"].get("final_rmse", {})
    # The det J frontier: every key but the per-adversary real-error frontiers.
    data = {**data, "pareto": {k: v for k, v in data["pareto"].items() if k != "final_rmse"}}
    dominating = {
        (_label(v["best"]), v["best"]["alpha"]) for v in data["pareto"].values() if v["best"]
    }
    keep = [
        r
        for r in rows
        if r["controller"] in ("nominal", "random", "taylor")
        or (_label(r), r["alpha"]) in dominating
        or (r["controller"] in ("exact", "expected") and r["alpha"] in (1.0, 5.0))
        or (r["controller"] == "horizon" and r["d_max"] == float("inf") and r["alpha"] == 1.0)
    ]
    # Rows with the per-run effort: dominance is at no larger per-run deviation (and no lower
    # arrival), pareto_dominance's rule; older rows only had the letter's chi.
    per_run = all("deviation" in r for r in data["rows"])
    effort, key = ("per-run deviation", "deviation") if per_run else ("χ", "chi")
    short = "dev" if per_run else "χ"
    lines = [
        f"`locsec compare` at its defaults ({data['runs']} runs, {data['particles']} particles, "
        f"{data['wall_seconds'] / 60:.0f} min on 2 cores); the full table is "
        "`docs/compare-letter.csv`. **Bold**: the best row dominating "
        f"a taylor row (lower Σ det J at no larger {effort}"
        + (
            ", each run paired with its nominal twin; χ, the letter's distance between mean "
            "paths, is shown beside it). No mission is required here: see each row's final "
            "offset, and the README's mission table for secrecy that keeps the mission, beside "
            "the bound."
            if per_run
            else "). These rows predate the per-run effort: χ is the letter's distance between "
            "*mean* paths, not what each run spends, no mission is required (see each row's final "
            "offset), and no bound is drawn, so the dominance below is the letter's view only; "
            "secrecy at the same per-run effort, keeping the mission and beside the bound, is the "
            "README's mission table. Rerun `python docs/make_results.py compare` for the per-run "
            "dominance."
        ),
        "",
        "| controller | α | final RMSE ± SE (m) | final PCRB (m) | Σ mean det J | χ (m) | "
        + ("deviation per run (m) | " if per_run else "")
        + "final offset (m) | effort mean / median / p90 | converged | µs / decision / agent |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
        + (" --- |" if per_run else ""),
    ]
    for r in keep:
        mark = "**" if (_label(r), r["alpha"]) in dominating else ""
        alpha = "" if r["alpha"] is None else f"{r['alpha']:g}"
        rmse = f"{r['final_rmse']:.3f}"
        if "final_rmse_se" in r:
            rmse += f" ± {r['final_rmse_se']:.3f}"
        bound = f"{r['final_pcrb']:.3f}" if "final_pcrb" in r else "–"
        lines.append(
            f"| {_label(r)} | {alpha} | {rmse} | {bound} | {mark}{r['sum_det_j']:.3f}{mark} | "
            + (f"{r['chi']:.2f} | {mark}{r['deviation']:.2f}{mark} | " if per_run else "")
            + ("" if per_run else f"{mark}{r['chi']:.2f}{mark} | ")
            + f"{r['final_offset']:.2f} | {r['effort']:.2f} / "
            f"{r['effort_median']:.2f} / {r['effort_p90']:.2f} | "
            f"{r['converged_fraction']:.3f} | {r['decision_us']:.1f} |"
        )
    lines.append("")
    dominated = [k for k, v in data["pareto"].items() if v["best"]]
    missing = [k for k, v in data["pareto"].items() if not v["best"]]
    by_horizon = [
        k
        for k, v in data["pareto"].items()
        if any(name.startswith("horizon") for name in v["dominated_by"])
    ]
    others = [k for k in dominated if k not in by_horizon]
    lines.append(
        f"- **Pareto:** {len(by_horizon)} of the {len(data['pareto'])} taylor rows are dominated "
        "by a horizon setting"
        + (f", {', '.join(others)} only by another controller" if others else "")
        + (f"; not dominated: {', '.join(missing)}" if missing else "")
        + ". The best dominating row for each ("
        + "; ".join(
            f"{k} ({v['sum_det_j']:.2f}, {short} {v[key]:.2f}) by {_label(v['best'])} "
            f"α={v['best']['alpha']:g} ({v['best']['sum_det_j']:.2f}, {short} "
            f"{v['best'][key]:.2f})"
            for k, v in data["pareto"].items()
            if v["best"]
        )
        + ")."
    )
    for adversary, frontier in by_error.items():
        beaten = [k for k, v in frontier.items() if v["best"]]
        lines.append(
            f"- **Real error ({adversary} adversary):** for {len(beaten)} of the "
            f"{len(frontier)} taylor rows another setting leaves the adversary a larger final "
            f"RMSE at no larger {effort} (the final RMSE's standard error is about 0.035-0.05 "
            "m: small differences are noise)"
            + (
                "; the largest for each: "
                + "; ".join(
                    f"{k} ({v['final_rmse']:.3f} m, {short} {v[key]:.2f}) by "
                    f"{_label(v['best'])} α={v['best']['alpha']:g} "
                    f"({v['best']['final_rmse']:.3f} m, {short} {v['best'][key]:.2f})"
                    for k, v in frontier.items()
                    if v["best"]
                )
                if beaten
                else ""
            )
            + "."
        )
    by = {(_label(r), r["alpha"]): r for r in rows}
    taylor1, taylor2 = by.get(("taylor", 1.0)), by.get(("taylor", 2.0))
    exact1, exact2 = by.get(("exact", 1.0)), by.get(("exact", 2.0))
    if taylor1 and taylor2 and exact1 and exact2:
        worse = (
            exact1["sum_det_j"] > taylor1["sum_det_j"]
            and exact2["sum_det_j"] > taylor2["sum_det_j"]
        )
        lines.append(
            f"- **Removing the Taylor approximation alone "
            f"{'does not help' if worse else 'helps'}:** the one-step `exact` controller gives "
            f"Σ det J {exact1['sum_det_j']:.2f} at α = 1 and {exact2['sum_det_j']:.2f} at α = 2, "
            f"against taylor's {taylor1['sum_det_j']:.2f} and {taylor2['sum_det_j']:.2f}"
            + (
                ": taylor's overshoot with D = ∞ carries the agent away from the network, the "
                "exact myopic step does not; looking ahead is what pays."
                if worse
                else "."
            )
        )
    nominal = by[("nominal", None)]
    taylor45 = by.get(("taylor", 4.5)) or by.get(("taylor", 5.0))
    horizon = by.get(("horizon H=10", 1.0))
    if taylor45 and horizon:
        lines.append(
            "- **Secrecy in det J reaches the adversary's real error only weakly** (the "
            "adversary knows the applied input): its final-position "
            f"RMSE is {nominal['final_rmse']:.3f} m nominal, {taylor45['final_rmse']:.3f} m "
            f"with taylor α = {taylor45['alpha']:g} (Σ det J "
            f"{100 * (taylor45['sum_det_j'] / nominal['sum_det_j'] - 1):+.0f} %) and "
            f"{horizon['final_rmse']:.3f} m with horizon H=10 α = 1 (Σ det J "
            f"{100 * (horizon['sum_det_j'] / nominal['sum_det_j'] - 1):+.0f} %)."
        )
    worst = min(r["converged_fraction"] for r in rows)
    stuck = max(r["stuck_fraction"] for r in rows)
    lines.append(
        f"- Solver: the lowest converged fraction of any row is {worst:.3f}, the highest stuck "
        f"fraction {stuck:.3f} (a decision counts converged only when its projected-gradient "
        "and complementarity measures meet the tolerance)."
    )
    return "\n".join(lines)


def render_convergence(data: dict[str, Any]) -> str:
    names = {"rbpf": "Rao-Blackwellised (the default)", "bootstrap": "bootstrap"}
    lines = [
        "| filter | doubling | α = 1 | α = 4.5 |",
        "| --- | --- | --- | --- |",
    ]
    verdicts = []
    for filter_name, table in data["tables"].items():
        first = None
        for key, by_alpha in table.items():
            cells = [", ".join(f"{v:.2f}" for v in by_alpha[a]) for a in ("1", "4.5")]
            lines.append(f"| {names[filter_name]} | {key} | {cells[0]} | {cells[1]} |")
            passed = all(v < 1 for a in ("1", "4.5") for v in by_alpha[a])
            if passed and first is None:
                first = key.split(" → ")[0]
            elif not passed:
                first = None
        verdicts.append(
            f"{names[filter_name]}: "
            + (
                f"from N = {first} on, every doubling measured moves the means by less than one "
                "standard error for every seed at both α"
                if first
                else "no count measured passes for every seed at both α"
            )
        )
    lines.append("")
    lines.append(
        f"Largest |Δ mean det J(t)| / SE(t) over t = 1..10 when N doubles, {data['runs']} runs, "
        f"seeds {', '.join(map(str, data['seeds']))} (the taylor controller). "
        + "; ".join(verdicts)
        + "."
    )
    return "\n".join(lines)


def render_secrecy(data: dict[str, Any]) -> str:
    rows = data["rows"]
    adversaries = list(dict.fromkeys(r["adversary"] for r in rows))
    by = {
        (r["controller"], r["objective"], r["alpha"], r["adversary"]): r
        for r in rows
        if r["controller"] != "random"
    }
    policies = list(dict.fromkeys(k[:3] for k in by))
    nominal = {a: by[("nominal", None, None, a)] for a in adversaries}

    def name(policy: tuple[Any, ...]) -> str:
        controller, objective, alpha = policy
        if controller == "nominal":
            return "nominal"
        text = "taylor (the letter's)" if controller == "taylor" else f"{controller} H=10"
        return f"{text}, {objective}, α = {alpha:g}"

    head = " | ".join(
        "path RMSE: smoother" if a == "smoother" else f"final RMSE: {a}" for a in adversaries
    )
    lines = [
        f"Letter scenario, {data['runs']} runs, {data['particles']} particles, seed 0, the same "
        "runs watched by every adversary (`python docs/make_results.py secrecy`, "
        f"{data['wall_seconds'] / 60:.0f} min on 2 cores). Each cell: the adversary's final "
        "position RMSE (m) ± SE and its ratio to the nominal policy's against the same "
        "adversary (`applied`, `nominal`, `none`: the default Rao-Blackwellised filter with that "
        "input knowledge; `bootstrap`: the bootstrap filter, applied inputs, same particle "
        "count); mean RMSE is over t = 1..10 against the `applied` adversary; the smoother's "
        "column is its smoothed path error over t = 1..10.",
        "",
        f"| policy | χ (m) | {head} | mean RMSE (m) | final PCRB (m) | Σ mean det J |",
        "| --- | --- | " + "--- | " * len(adversaries) + "--- | --- | --- |",
    ]
    for policy in policies:
        applied = by[(*policy, "applied")]
        mean_ratio = applied["mean_rmse"] / nominal["applied"]["mean_rmse"]
        cells = []
        for a in adversaries:
            r = by[(*policy, a)]
            key = "mean_rmse" if a == "smoother" else "final_rmse"
            se = "mean_rmse_se" if a == "smoother" else "final_rmse_se"
            ratio = r[key] / nominal[a][key]
            cells.append(f"{r[key]:.3f} ± {r[se]:.3f} (×{ratio:.2f})")
        lines.append(
            f"| {name(policy)} | {applied['chi']:.2f} | " + " | ".join(cells) + " | "
            f"{applied['mean_rmse']:.3f} (×{mean_ratio:.2f})"
            f" | {applied['final_pcrb']:.3f} | {applied['sum_det_j']:.3f} |"
        )
    taylor = by.get(("taylor", "det_j", 4.5, "applied"))
    best = max(
        (by[(*p, "applied")] for p in policies if p[1] == "posterior"),
        key=lambda r: r["final_rmse"] if taylor is None or r["chi"] <= taylor["chi"] else -1,
        default=None,
    )
    if taylor is not None and best is not None:
        gain = best["final_rmse"] / nominal["applied"]["final_rmse"]
        mean_gain = best["mean_rmse"] / nominal["applied"]["mean_rmse"]
        letter = taylor["final_rmse"] / nominal["applied"]["final_rmse"]
        within = best["chi"] <= taylor["chi"]
        lines += [
            "",
            "χ is a distance between *mean* paths; runs that scatter keep it small while each "
            "leaves its mission. Against the `applied` adversary, the posterior objective at "
            f"α = {best['alpha']:g} raises the final RMSE to ×{gain:.2f} of nominal and the mean "
            f"RMSE to ×{mean_gain:.2f} at χ = {best['chi']:.1f} m "
            + ("within" if within else "**beyond**")
            + f" the χ = {taylor['chi']:.1f} m of the letter's controller at α = 4.5 (×"
            f"{letter:.2f}), but its runs end {best['final_offset']:.1f} m from where their "
            f"nominal twins end, the letter's {taylor['final_offset']:.1f} m: neither keeps the "
            "mission. Secrecy that keeps it is the table of the mission-keeping study.",
        ]
    ratios = data["rmse_over_pcrb"]
    low = min(min(v) for v in ratios.values())
    high = max(max(v) for v in ratios.values())
    worst_low = min(ratios, key=lambda k: min(ratios[k]))
    worst_high = max(ratios, key=lambda k: max(ratios[k]))
    lines += [
        "",
        "The `applied` filter's RMSE against the posterior bound (root mean square over runs of "
        "each run's PCRB along its true path) at every step t = 1..10: between "
        f"{low:.2f} ({worst_low}) and {high:.2f} ({worst_high}) for every policy above.",
    ]
    return "\n".join(lines)


RENDER = {
    "mission": render_mission,
    "target": render_target,
    "letter": render_letter,
    "emulation": render_emulation,
    "compare": render_compare,
    "convergence": render_convergence,
    "secrecy": render_secrecy,
    "uncertain": render_uncertain,
    "sensing": render_sensing,
    "safety": render_safety,
    "segments": render_segments,
    "robots": render_robots,
    "robots_planned": render_robots_planned,
}
RUN = {
    "mission": run_mission,
    "target": run_target,
    "letter": run_letter,
    "emulation": run_emulation,
    "compare": run_compare,
    "convergence": run_convergence,
    "secrecy": run_secrecy,
    "uncertain": run_uncertain,
    "sensing": run_sensing,
    "safety": run_safety,
    "segments": run_segments,
    "robots": run_robots,
    "robots_horizon": run_robots_horizon,
    "robots_planned": run_robots_planned,
}


def _number(value: Any, unit: str) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if value is None:
        return "–"
    text = f"{value:.3g}"
    return text if unit == "1/s" else f"{text} {unit}".strip()


def render_performance(data: dict[str, Any]) -> str:
    """The headline table of ``benchmarks/results/all.json`` (``python benchmarks/run_all.py``)."""
    machine = data.get("machine", {})
    reused = [
        f"{script} ({data.get(name, {}).get('machine', {}).get('date', '?')[:16]}, locsec "
        f"{data.get(name, {}).get('machine', {}).get('locsec', '?')})"
        for script, name in (
            ("bench_filter", "filter"),
            ("bench_controllers", "controllers"),
            ("bench_fisher", "fisher"),
            ("bench_reproduce", "reproduce"),
            ("bench_rbpf", "rbpf"),
            ("bench_sensing", "sensing"),
            ("bench_envs", "envs"),
            ("bench_animate", "animate"),
            ("bench_stonesoup", "stonesoup"),
            ("bench_bound", "bound"),
            ("bench_compare", "compare_speed"),
            ("bench_silence", "silence"),
            ("bench_qp", "qp"),
        )
        if data.get("runs", {}).get(script, {}).get("reused")
    ]
    lines = [
        f"One run of `python benchmarks/run_all.py` (locsec {machine.get('locsec', '?')}, "
        f"{machine.get('cpus', '?')} cores, {machine.get('date', '?')}; medians of repeated "
        "timings, competitors side by side in the same run"
        + (
            f"; not rerun this time, their last results reused: {', '.join(reused)}"
            if reused
            else ""
        )
        + "):",
        "",
        "| figure | measured | target | met |",
        "| --- | --- | --- | --- |",
    ]
    for row in data["summary"]:
        met = "" if row["met"] is None else ("yes" if row["met"] else "**no**")
        lines.append(
            f"| {row['figure']} | {_number(row['value'], row['unit'])} | "
            f"{row['target'] or ''} | {met} |"
        )
    return "\n".join(lines)


def render_bound(data: dict[str, Any]) -> str:
    """The frontier of ``benchmarks/results/bound.json`` (``python benchmarks/bench_bound.py``)."""
    frontier = data["frontier"]
    budgets = sorted({p["deviation"] for p in frontier})
    arrive = sorted({p["arrive_within"] for p in frontier if p["arrive_within"] is not None})
    r = arrive[0] if arrive else None
    columns = [("final", None), ("final", r), ("mean", None), ("mean", r)]
    by = {(p["target"], p["arrive_within"], p["deviation"]): p for p in frontier}

    def head(target: str, mode: float | None) -> str:
        return f"{target}" + ("" if mode is None else f", arrive within {mode:g} m")

    timing = data["timing"]["locsec"]
    lines = [
        f"`python benchmarks/bench_bound.py` on the letter ({data['problems']} problems, "
        f"{timing['wall_seconds_median']:.1f} s wall, {timing['cpu_seconds_median']:.1f} s CPU "
        f"at load {data['load_average_at_start'][0]:.1f} on {data['machine']['cpus']} cores; "
        f"every point converged: {'yes' if data['converged'] else 'no'}, largest KKT residual "
        f"{data['max_kkt_residual']:.1e}; IPOPT from the same starts differs by at most "
        f"{data['ipopt_agreement_same_starts']:.1e} and stays at each optimum to "
        f"{data['ipopt_confirmation_at_optima']:.0e}). The bound's ratio to the nominal path's:",
        "",
        "| deviation budget (m) | " + " | ".join(head(t, m) for t, m in columns) + " |",
        "| --- |" + " --- |" * len(columns),
    ]
    for d in budgets:
        cells = [by.get((t, m, d)) for t, m in columns]
        lines.append(
            f"| {d:g} | "
            + " | ".join("" if c is None else f"×{c['ratio']:.3f}" for c in cells)
            + " |"
        )
    lines.append("")
    lines.append(
        "Against the issue's independent computation (multi-start L-BFGS): "
        + "; ".join(
            f"{row['target']} at {row['deviation']:g} m"
            + (
                ""
                if row["arrive_within"] is None
                else f" (arrive within {row['arrive_within']:g} m)"
            )
            + f" ×{row['locsec']:.2f} (issue ×{row['issue']:.2f})"
            for row in data["issue"]
        )
        + "."
    )
    return "\n".join(lines)


def render_timings(data: dict[str, Any]) -> str:
    """The README's command timings: ``benchmarks/bench_compare.py`` (``compare_speed.json``,
    given), ``bench_reproduce.py`` (``reproduce.json``) and ``bench_silence.py``
    (``silence.json``), from the same results folder."""
    folder = DOCS.parent / "benchmarks" / "results"

    def stored(name: str) -> dict[str, Any]:
        path = folder / f"{name}.json"
        return json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}

    reproduce, silence = stored("reproduce"), stored("silence")
    runs_5 = data["runs_5"]["after"]
    loads = [r["load_average_1m"] for r in runs_5["runs"]]
    parts = [
        f"`locsec compare letter --runs 5` {runs_5['median_wall_seconds']:.1f} s (median of "
        f"{len(runs_5['runs'])}, figures included, 1-minute load {min(loads):.1f}–"
        f"{max(loads):.1f} with its own workers)"
    ]
    if "default" in data:
        parts.append(f"the default `locsec compare` {data['default']['wall_seconds']:.0f} s")
    if "defaults" in reproduce:
        parts.append(
            f"`locsec reproduce` {reproduce['defaults']['median_wall_seconds']:.1f} s "
            f"({reproduce['defaults_numpy']['median_wall_seconds']:.1f} s with `--kernel numpy`, "
            "as without the `fast` extra)"
        )
    machine = data["machine"]
    text = (
        f"Measured on {machine.get('cpus', '?')} cores ({machine.get('date', '?')[:10]}): "
        f"{'; '.join(parts)}."
    )
    if silence:
        text += (
            f" No command is silent for more than {silence['longest_silence_seconds']:.1f} s with "
            f"its progress on ({len(silence['commands'])} commands and cases). "
        )
    return text + (
        "From `benchmarks/bench_compare.py`, `bench_reproduce.py` and `bench_silence.py`; "
        "[performance](docs/performance.md)."
    )


#: Blocks rendered from files that other scripts write (not run by this one).
EXTERNAL = {
    "timings": (DOCS.parent / "benchmarks" / "results" / "compare_speed.json", render_timings),
    "performance": (DOCS.parent / "benchmarks" / "results" / "all.json", render_performance),
    "bound": (DOCS.parent / "benchmarks" / "results" / "bound.json", render_bound),
    "target_matched": (
        DOCS.parent / "benchmarks" / "results" / "targets_price_hold.json",
        render_target_matched,
    ),
}


def block(name: str) -> tuple[str, str]:
    return f"<!-- results:{name}:begin -->", f"<!-- results:{name}:end -->"


def pages() -> list[Path]:
    """The files whose results blocks are rendered: the README and every docs page."""
    return [README, *sorted(DOCS.glob("**/*.md"))]


def rendered_readme(text: str) -> str:
    """``text`` (the README or a docs page) with every results block it holds rendered from the
    stored JSON."""
    sources = {name: (RESULTS / f"{name}.json", RENDER[name]) for name in STUDIES} | EXTERNAL
    for name, (path, render) in sources.items():
        begin, end = block(name)
        if begin not in text or not path.exists():
            continue
        body = render(json.loads(path.read_text(encoding="utf-8")))
        start, stop = text.index(begin), text.index(end) + len(end)
        text = text[:start] + f"{begin}\n{body}\n{end}" + text[stop:]
    return text


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    names = STUDIES + POOLED
    parser.add_argument("studies", nargs="*", help=f"any of {', '.join(names)} (default all)")
    parser.add_argument("--render-only", action="store_true")
    args = parser.parse_args(argv)
    unknown = sorted(set(args.studies) - set(names))
    if unknown:
        parser.error(f"unknown studies {unknown}; choose from {', '.join(names)}")
    RESULTS.mkdir(exist_ok=True)
    if not args.render_only:
        for name in args.studies or names:
            print(f"running {name} ...", file=sys.stderr)
            data = _jsonable(RUN[name]())
            (RESULTS / f"{name}.json").write_text(json.dumps(data, indent=1), encoding="utf-8")
    for page in pages():
        text = page.read_text(encoding="utf-8")
        new = rendered_readme(text)
        if new != text:
            page.write_text(new, encoding="utf-8")


if __name__ == "__main__":
    main()
