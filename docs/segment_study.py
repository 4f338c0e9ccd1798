"""Segment safety measured (issue 21): zone entries at the samples and on the segments between
them, with segment rows (the default) against the samples-only rows, on the same runs.

``python docs/make_results.py segments`` runs it and writes ``docs/results/segments.json``; the
block ``segments`` of ``docs/results/safety.md`` is rendered from it.

``scenarios/keep_out.toml`` (a 1 m disc on the nominal path, 5 m/s, input limit 3, the default
margin 0.1 m, the letter's noise), from its start at rest and from a moving start that the
scenario check accepts; nominal, taylor at alpha 1 and 4.5 and horizon H = 10 at alpha 1, every
policy on the same seed. A run enters a zone at a sample when ``Rollout.zone_clearance < 0``,
on a segment when ``Rollout.segment_clearance < 0`` (the straight path between two samples,
eq. (2)).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "keep_out.toml"
RUNS = 1000
#: The horizon controller carries the constraints along its plans (about 0.25 s a run on 2 cores):
#: as many runs as the others, as issue 21 asks.
HORIZON_RUNS = 1000
STARTS = {
    "at rest (0, 0)": [0.0, 0.0, 0.0, 0.0],
    "moving (3, 3) at (0.6, 0.6)": [3.0, 3.0, 0.6, 0.6],
}
POLICIES = (
    ("nominal", "nominal", None, {}),
    ("taylor α = 1", "taylor", 1.0, {}),
    ("taylor α = 4.5", "taylor", 4.5, {}),
    ("horizon H=10 α = 1", "horizon", 1.0, {"horizon": 10}),
)


def run_segments() -> dict[str, Any]:
    from locsec.config.scenario import load_scenario
    from locsec.studies.letter import scenario_roller

    tic = time.perf_counter()
    rows = []
    for start_label, start in STARTS.items():
        for segments in (True, False):
            base = load_scenario(SCENARIO).with_updates(
                {"start": start, "safety.segments": segments}
            )
            for label, name, alpha, options in POLICIES:
                runs = HORIZON_RUNS if name == "horizon" else RUNS
                scenario = base.with_updates({"monte_carlo.runs": runs})
                controller = (
                    scenario.build_nominal()
                    if alpha is None
                    else scenario.build_controller(name, alpha, **options)
                )
                t0 = time.perf_counter()
                r = scenario_roller(scenario)(controller)
                samples = r.zone_clearance.min(axis=1)
                between = r.segment_clearance.min(axis=1)
                rows.append(
                    {
                        "start": start_label,
                        "segments": segments,
                        "policy": label,
                        "runs": runs,
                        "sample_entries": int(np.sum(samples < 0)),
                        "segment_entries": int(np.sum(between < 0)),
                        "margin_band_segments": int(np.sum(between < scenario.safety.margin)),
                        "min_sample_clearance": float(samples.min()),
                        "min_segment_clearance": float(between.min()),
                        "infeasible_fraction": float(r.infeasible.mean()),
                        "unsafe_state_fraction": float(r.unsafe_state.mean()),
                        "seconds": time.perf_counter() - t0,
                    }
                )
                print(f"  {start_label}, segments={segments}, {label}: "
                      f"{rows[-1]['seconds']:.0f} s", flush=True)  # fmt: skip
    return {"wall_seconds": time.perf_counter() - tic, "rows": rows}


def unsafe_header(data: dict[str, Any], text: str = "decisions in an unsafe state") -> str:
    """The ``unsafe_state`` column's header, where the stored study recorded it."""
    return f" {text} |" if all("unsafe_state_fraction" in r for r in data["rows"]) else ""


def unsafe_cell(data: dict[str, Any], row: dict[str, Any]) -> str:
    if not unsafe_header(data):
        return ""
    if row.get("safety") is False:  # no safety filter: nothing is flagged
        return " – |"
    return f" {row['unsafe_state_fraction']:.2%} |"


def ahead_header(data: dict[str, Any], text: str = "decisions replaced by the look-ahead") -> str:
    """The ``looked_ahead`` column's header, where the stored study recorded it."""
    return f" {text} |" if all("looked_ahead_fraction" in r for r in data["rows"]) else ""


def ahead_cell(data: dict[str, Any], row: dict[str, Any]) -> str:
    if not ahead_header(data):
        return ""
    if row.get("safety") is False:
        return " – |"
    return f" {row['looked_ahead_fraction']:.2%} |"


def render_segments(data: dict[str, Any]) -> str:
    lines = [
        f"`scenarios/keep_out.toml`, the letter's noise, margin 0.1 m, seed 0 (`python "
        f"docs/make_results.py segments`, {data['wall_seconds'] / 60:.0f} min on 2 cores): runs "
        "whose true path enters the zone at a sample and on a segment between samples, with the "
        "segment rows (`[safety] segments = true`, the default) and with the samples-only rows "
        "(`false`), on the same runs.",
        "",
        "| start | rows | policy | runs | entries at samples | entries on segments | "
        "segments within the margin | closest approach on segments (m) | infeasible decisions |"
        + unsafe_header(data),
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |" + unsafe_header(data, "---"),
    ]
    for r in data["rows"]:
        rows = "segments" if r["segments"] else "samples only"
        lines.append(
            f"| {r['start']} | {rows} | {r['policy']} | {r['runs']} | {r['sample_entries']} | "
            f"{r['segment_entries']} | {r['margin_band_segments']} | "
            f"{r['min_segment_clearance']:.3f} | {r['infeasible_fraction']:.2%} |"
            + unsafe_cell(data, r)
        )
    return "\n".join(lines)


# -- the robots ------------------------------------------------------------------------------
ROBOT_SCENARIO = ROOT / "scenarios" / "unicycle_keep_out.toml"
ROBOT_POLICIES = (
    ("nominal", "nominal", None, {}),
    ("taylor α = 1", "taylor", 1.0, {}),
    ("taylor α = 2 (the example's)", "taylor", 2.0, {}),
    ("taylor α = 4.5", "taylor", 4.5, {}),
    ("horizon H=10 α = 1", "horizon", 1.0, {"horizon": 10, "plan_constraints": False}),
)
#: The horizon row plans without the zone rows (``plan_constraints = false``: the rollout's
#: filter alone keeps the applied step safe; :func:`run_robots_planned` sets the planned rows
#: beside it) and is the slow row: at H = 10 and the example's box 0.5, its 100 runs took
#: 680 s on 2 shared cores. So the robots study runs 100 (seed 0, the other rows' first 100) and
#: ``robots_horizon`` 9 seeds more of 100 each, resumable, pooled into 1000 runs (1.8 h).
ROBOT_HORIZON_RUNS = 100
#: Seeds of the horizon row's further runs (``run_robots_horizon``): 1000 runs with seed 0's.
ROBOT_HORIZON_SEEDS = range(1, 10)


def run_robots() -> dict[str, Any]:
    """``scenarios/unicycle_keep_out.toml`` (and the same with a bicycle) with the robots'
    safety filter and without the ``[safety]`` table, on the same runs."""
    from locsec.config.scenario import parse_scenario
    from locsec.studies.letter import scenario_roller

    tic = time.perf_counter()
    rows = []
    for robot in ("unicycle", "bicycle"):
        for safe in (True, False):
            text = ROBOT_SCENARIO.read_text(encoding="utf-8")
            if not safe:  # the example's [safety] tables are its last lines
                text = text[: text.index("[safety]")]
            base = parse_scenario(text).with_updates({"dynamics.kind": robot})
            for label, name, alpha, options in ROBOT_POLICIES:
                if name == "horizon" and (robot != "unicycle" or not safe):
                    continue
                runs = ROBOT_HORIZON_RUNS if name == "horizon" else RUNS
                scenario = base.with_updates({"monte_carlo.runs": runs})
                controller = (
                    scenario.build_nominal()
                    if alpha is None
                    else scenario.build_controller(name, alpha, **options)
                )
                t0 = time.perf_counter()
                r = scenario_roller(scenario)(controller)
                rows.append(_robot_row(robot, safe, label, runs, r, time.perf_counter() - t0))
                print(f"  {robot}, safety={safe}, {label}: "
                      f"{rows[-1]['seconds']:.0f} s", flush=True)  # fmt: skip
    return {"wall_seconds": time.perf_counter() - tic, "rows": rows}


def _robot_row(
    robot: str, safe: bool, label: str, runs: int, r: Any, seconds: float
) -> dict[str, Any]:
    """One row of the robots' table: zone entries at the samples and on the segments of the
    true paths of rollout ``r``, its flags and its mean final offset."""
    from locsec.config.scenario import load_scenario

    zones = load_scenario(ROBOT_SCENARIO).build_safety_or_none()
    path = r.states[..., :2]
    samples = zones.signed_distance(path).min(axis=(1, 2))
    between = zones.segment_distance(path[:, :-1], path[:, 1:]).min(axis=(1, 2))
    return {
        "robot": robot,
        "safety": safe,
        "policy": label,
        "runs": runs,
        "sample_entries": int(np.sum(samples < 0)),
        "segment_entries": int(np.sum(between < 0)),
        # entries in runs where no decision was flagged infeasible
        "unflagged_entries": int(np.sum((between < 0) & ~r.infeasible.any(axis=1)))
        if r.infeasible is not None
        else int(np.sum(between < 0)),
        "min_segment_clearance": float(between.min()),
        "infeasible_fraction": (float(r.infeasible.mean()) if r.infeasible is not None else 0.0),
        "unsafe_state_fraction": (
            float(r.unsafe_state.mean()) if r.unsafe_state is not None else 0.0
        ),
        "looked_ahead_fraction": (
            float(r.looked_ahead.mean()) if r.looked_ahead is not None else 0.0
        ),
        # entries in runs where no decision was taken in an unsafe state
        "entries_without_unsafe_state": int(np.sum((between < 0) & ~r.unsafe_state.any(axis=1)))
        if r.unsafe_state is not None
        else int(np.sum(between < 0)),
        "final_offset": float(np.linalg.norm(r.states[:, -1, :2] - r.goal, axis=-1).mean())
        if r.goal is not None
        else None,
        "seconds": seconds,
    }


def run_robots_horizon() -> dict[str, Any]:
    """The horizon row's further runs: :data:`ROBOT_HORIZON_SEEDS`, 100 runs each, beside the
    100 runs of seed 0 in ``robots.json`` (resumable: a seed already in the results file is
    kept, each finished seed is written at once)."""
    from locsec.config.scenario import parse_scenario
    from locsec.store import write_json
    from locsec.studies.letter import scenario_roller

    path = ROOT / "docs" / "results" / "robots_horizon.json"
    data = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {"rows": []}
    done = {row["seed"] for row in data["rows"]}
    label, name, alpha, options = ROBOT_POLICIES[-1]
    for seed in ROBOT_HORIZON_SEEDS:
        if seed in done:
            continue
        scenario = parse_scenario(ROBOT_SCENARIO.read_text(encoding="utf-8")).with_updates(
            {"monte_carlo.runs": ROBOT_HORIZON_RUNS, "monte_carlo.seed": seed}
        )
        controller = scenario.build_controller(name, alpha, **options)
        t0 = time.perf_counter()
        r = scenario_roller(scenario, workers=1)(controller)
        row = _robot_row("unicycle", True, label, ROBOT_HORIZON_RUNS, r, time.perf_counter() - t0)
        data["rows"].append(row | {"seed": seed})
        write_json(path, data)
        print(f"  seed {seed}: {row['seconds']:.0f} s", flush=True)
    return data


def run_robots_planned() -> dict[str, Any]:
    """The unicycle keep-out example's horizon row (H = 10, alpha 1, 100 runs of seed 0) with
    the planner carrying the zone and speed rows along its plan (``plan_constraints``, the
    default) and without them (the filter alone), on the same runs: entries, the share of
    converged decisions, the adversary's final error and det J, and the final offset."""
    from locsec.config.scenario import parse_scenario
    from locsec.studies.letter import scenario_roller

    label, name, alpha, options = ROBOT_POLICIES[-1]
    scenario = parse_scenario(ROBOT_SCENARIO.read_text(encoding="utf-8")).with_updates(
        {"monte_carlo.runs": ROBOT_HORIZON_RUNS}
    )
    rows = []
    for planned in (True, False):
        chosen = options | {"plan_constraints": planned}
        controller = scenario.build_controller(name, alpha, **chosen)
        t0 = time.perf_counter()
        r = scenario_roller(scenario, workers=1)(controller)
        row = _robot_row("unicycle", True, label, ROBOT_HORIZON_RUNS, r, time.perf_counter() - t0)
        error = np.linalg.norm(r.estimates[:, -1, :2] - r.states[:, -1, :2], axis=-1)
        rows.append(
            row
            | {
                "plan_constraints": planned,
                "converged_fraction": float(np.mean(r.converged)),
                "final_rmse": float(np.sqrt(np.mean(error**2))),
                "mean_det_j": float(np.mean(r.det_j[:, 1:])),
            }
        )
        print(f"  plan_constraints={planned}: {row['seconds']:.0f} s", flush=True)
    return {"rows": rows}


def render_robots_planned(data: dict[str, Any]) -> str:
    """The planned rows' table (:func:`run_robots_planned`)."""
    lines = [
        "The horizon row (H = 10, α = 1, seed 0, 100 runs) with the planner carrying the "
        "zone and speed rows along its plan (`plan_constraints`, the default with a "
        "`[safety]` table) and without them, the filter alone (`python docs/make_results.py "
        "robots_planned`): both through the robots' safety filter, on the same runs.",
        "",
        "| plan rows | entries on segments | closest approach on segments (m) | "
        "converged decisions | adversary's final RMSE (m) | mean det J | final offset (m) "
        "| seconds |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in data["rows"]:
        lines.append(
            f"| {'yes' if r['plan_constraints'] else 'no'} | {r['segment_entries']} | "
            f"{r['min_segment_clearance']:.3f} | {r['converged_fraction']:.1%} | "
            f"{r['final_rmse']:.3f} | {r['mean_det_j']:.4g} | {r['final_offset']:.2f} | "
            f"{r['seconds']:.0f} |"
        )
    by = {r["plan_constraints"]: r for r in data["rows"]}
    if True in by and False in by:
        lines += [
            "",
            f"With the rows {by[True]['converged_fraction']:.0%} of the decisions converge, "
            f"against {by[False]['converged_fraction']:.0%} without. The trust region judges "
            "each step on the augmented Lagrangian the solver minimises, at the multipliers "
            "the model holds (judged on the objective and the violation alone, steps along "
            "the curved zone row were refused round after round: "
            "41% of the decisions converged with the rows: this study's file at commit "
            "796e195). The rest "
            "are plans that meet the heading tracker's saturation and its heading error, kinks "
            "of the closed loop where the linear model is off by metres: flagged not converged "
            "(the plan still goes through the filter). The filter keeps both rows out of the "
            "disc.",
        ]
    return "\n".join(lines)


#: Fields of a robots' row that add up over seeds, that take the worst, and that average.
_SUMMED = ("runs", "sample_entries", "segment_entries", "unflagged_entries",
           "entries_without_unsafe_state", "seconds")  # fmt: skip
_AVERAGED = ("infeasible_fraction", "unsafe_state_fraction", "looked_ahead_fraction",
             "final_offset")  # fmt: skip


def with_horizon_seeds(data: dict[str, Any], seeds: dict[str, Any]) -> dict[str, Any]:
    """``data`` (``robots.json``) with its horizon row pooled with the rows of the further seeds
    (``robots_horizon.json``, :func:`run_robots_horizon`): counts and seconds summed, the closest
    approach the least, the fractions and the final offset weighted by runs."""
    rows = []
    for row in data["rows"]:
        if row["policy"] == ROBOT_POLICIES[-1][0] and seeds.get("rows"):
            parts = [row, *seeds["rows"]]
            row = dict(row)
            for key in _SUMMED:
                row[key] = sum(part[key] for part in parts)
            row["min_segment_clearance"] = min(part["min_segment_clearance"] for part in parts)
            for key in _AVERAGED:
                row[key] = sum(part[key] * part["runs"] for part in parts) / row["runs"]
            row["seeds"] = [0, *(part["seed"] for part in seeds["rows"])]
        rows.append(row)
    return data | {"rows": rows}


def render_robots(data: dict[str, Any]) -> str:
    further = ROOT / "docs" / "results" / "robots_horizon.json"
    if further.exists():
        data = with_horizon_seeds(data, json.loads(further.read_text(encoding="utf-8")))
    pooled = [r for r in data["rows"] if "seeds" in r]
    lines = [
        "`scenarios/unicycle_keep_out.toml` (a unicycle on a heading tracker, a 1 m disc on its "
        "path at (12.4, 2.4), 1.5 m/s, margin 0.1 m, box 0.5 per input, Q = 1e-4 I) and the "
        "same with "
        '`dynamics.kind = "bicycle"`, seed 0 (`python docs/make_results.py robots`, '
        f"{data['wall_seconds'] / 60:.0f} min on 2 cores): runs whose true path enters the disc "
        "at a sample and on a segment, with the robots' safety filter and without the "
        "`[safety]` table, on the same runs."
        + "".join(
            f" The {r['policy']} row pools seeds {r['seeds'][0]}–{r['seeds'][-1]} of "
            f"{ROBOT_HORIZON_RUNS} runs each (`python docs/make_results.py robots_horizon` adds "
            f"the seeds after 0; {r['seconds'] / 3600:.1f} h of rollouts); its first "
            f"{ROBOT_HORIZON_RUNS} runs are the other rows' first {ROBOT_HORIZON_RUNS}. It "
            "plans without the zone rows (`plan_constraints = false`): the filter alone keeps "
            "it out (with the rows, the table below)."
            for r in pooled
        ),
        "",
        "| robot | [safety] | policy | runs | entries at samples | entries on segments | "
        "closest approach on segments (m) | infeasible decisions |"
        + unsafe_header(data)
        + ahead_header(data),
        "| --- | --- | --- | --- | --- | --- | --- | --- |"
        + unsafe_header(data, "---")
        + ahead_header(data, "---"),
    ]
    for r in data["rows"]:
        lines.append(
            f"| {r['robot']} | {'yes' if r['safety'] else 'no'} | {r['policy']} | {r['runs']} | "
            f"{r['sample_entries']} | {r['segment_entries']} | "
            f"{r['min_segment_clearance']:.3f} | "
            + (f"{r['infeasible_fraction']:.2%} |" if r["safety"] else "– |")
            + unsafe_cell(data, r)
            + ahead_cell(data, r)
        )
    if ahead_header(data):
        return "\n".join(lines + _robot_entries_with_look_ahead(data))
    entered = [r for r in data["rows"] if r["safety"] and r["segment_entries"]]
    if entered:
        listed = "; ".join(
            f"{r['robot']} {r['policy']}: {r['segment_entries']} of {r['runs']} runs, with "
            f"{r['infeasible_fraction']:.2%} of its decisions flagged infeasible"
            for r in entered
        )
        lines += [
            "",
            f"Entries with the filter ({listed}) follow flagged decisions: the box `d_max` on "
            "each input bounds how fast the robot can turn (the bicycle turns at "
            "v tan(delta_f) / L, slowly at low speed) and brake, and the one-step filter does "
            "not look ahead, so a secrecy step can bring the robot where no admissible input "
            "avoids the zone. Entries in runs without any flagged decision: "
            + ", ".join(str(r.get("unflagged_entries", "not recorded")) for r in entered)
            + ".",
        ]
    return "\n".join(lines)


def _robot_entries_with_look_ahead(data: dict[str, Any]) -> list[str]:
    """What the robots' entries with the filter follow, where the look-ahead is recorded."""
    entered = [r for r in data["rows"] if r["safety"] and r["segment_entries"]]
    text = (
        "The box `d_max` on each input bounds how fast a robot can turn (the bicycle at "
        "v tan(delta_f) / L, slowly at low speed) and brake (around a nominal that speeds up "
        "again), so the one-step filter alone can bring it where no admissible input avoids "
        "the zone. The look-ahead (`locsec.models.robot_savable`) replaces a decision after "
        "which no escape rule (brake as far as the box allows, turn to either end or straight) "
        "keeps the noise-free robot out until the mission's end: from a state so certified, it "
        "never enters."
    )
    if not entered:
        return ["", text + " Entries with the filter: none."]
    listed = "; ".join(
        f"{r['robot']} {r['policy']}: {r['segment_entries']} of {r['runs']} runs, "
        f"{r['entries_without_unsafe_state']} of them without a decision in an unsafe state"
        for r in entered
    )
    return [
        "",
        text + f" Entries with the filter ({listed}): the certificate holds for the "
        "noise-free prediction only, and where a disturbance takes the state out of it and no "
        "candidate is certified, the one-step answer is kept.",
    ]
