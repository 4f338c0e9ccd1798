"""The safety study: does the safety filter keep the runs out of the keep-out zone, which margin
is enough, and what do the constraints cost in secrecy?

``python docs/safety_study.py`` runs it (about 10-15 min on the shared 2-core machine), writes
``docs/results/safety.json`` and prints the README block (:func:`render_safety`). It is also the
``safety`` study of ``docs/make_results.py``.

On ``scenarios/keep_out.toml`` (the letter's case study with a 1 m disc on the nominal path, a
5 m/s speed limit and an input limit of 3), every policy rolled out with the same seed (common
random numbers):

1. ``entries``: over the scenario's noise (``Q = 1e-4 I``) and default margin, how many runs'
   true path enters the zone (``Rollout.zone_clearance < 0``) and how many enter the margin band
   (clearance below the margin), for nominal, random, taylor and horizon at alpha 1 and 4.5.
2. ``margins``: the same counts over a grid of margins for ``Q = 1e-4 I`` and ``1e-3 I``, for
   taylor at alpha 4.5 and (for reference, it passes closest) the nominal policy, also at a
   stress level ``Q = 1e-2 I``; and the smallest grid margin with no entry
   (:func:`smallest_safe_margin`). Not for the horizon controller: with the constraints
   carried along its plans, 100 runs take 60-80 s on the shared machine.
3. ``secrecy``: with the ``[safety]`` table against the same scenario without it: sum of mean
   det J, the adversary's final and mean RMSE (with standard errors), chi against the same
   scenario's nominal policy, the infeasible fraction and the largest slack.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
RESULTS = DOCS / "results"
SCENARIO = ROOT / "scenarios" / "keep_out.toml"

#: Monte Carlo runs of every rollout, and the seed of every policy (common random numbers).
RUNS = 1000
SEED = 0
#: The alphas of the entry counts and of the secrecy table.
ALPHAS = (1.0, 4.5)
#: The horizon controller's window (the README's secrecy table and emulation study use H = 10).
HORIZON = 10
#: The margins searched (m).
MARGINS = (0.0, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.5)
#: Disturbance levels ``Q = q I`` of the margin search; the last is a stress level beyond the
#: brief (ten times the second), run for the cheap policies only.
NOISES = (1e-4, 1e-3)
STRESS_NOISE = 1e-2
#: Runs of the horizon controller: with the constraints carried along its plans
#: (``plan_constraints``, the default) 100 runs took 60-80 s on the shared 2-core machine, so
#: the two alphas get the runs that fit in about 5 min.
HORIZON_RUNS = 1000
#: Particles of the adversary in the nominal policy's margin search: the nominal policy is open
#: loop, so its paths do not depend on the adversary (checked against part 1's runs).
NOMINAL_PARTICLES = 50

FloatArray = NDArray[np.float64]


# -- the logic -------------------------------------------------------------------------------
def entry_counts(clearance: Any, margin: float) -> dict[str, int | float]:
    """Runs that enter a zone and runs that enter its margin band.

    Parameters
    ----------
    clearance : array_like, shape (R, Z)
        Each run's smallest signed distance from each zone (``Rollout.zone_clearance``;
        negative inside).
    margin : float
        The safety margin (m).

    Returns
    -------
    dict
        ``entries`` (runs with a clearance below 0 for some zone), ``in_band`` (below
        ``margin``, entries included), ``min_clearance`` (m, ``inf`` without zones) and
        ``runs``.
    """
    c = np.asarray(clearance, dtype=float)
    if c.ndim != 2:
        raise ValueError(f"clearance must have shape (R, Z), not {c.shape}")
    closest = c.min(axis=1) if c.shape[1] else np.full(c.shape[0], np.inf)
    return {
        "runs": int(c.shape[0]),
        "entries": int(np.sum(closest < 0.0)),
        "in_band": int(np.sum(closest < margin)),
        "min_clearance": float(closest.min()) if closest.size else float("inf"),
    }


def smallest_safe_margin(margins: Sequence[float], entries: Sequence[int]) -> dict[str, Any]:
    """The smallest margin of a grid whose runs enter no zone.

    Parameters
    ----------
    margins : sequence of float
        The grid (any order).
    entries : sequence of int
        Runs that entered a zone at each margin.

    Returns
    -------
    dict
        ``margin``: the smallest grid margin with 0 entries (None if none); ``from_on``: the
        smallest grid margin from which every larger grid margin also has 0 entries (None if the
        largest has entries); ``at_smallest``: whether it is the grid's smallest margin (the
        grid does not resolve the answer: the smallest grid margin already suffices).
    """
    if len(margins) != len(entries) or not margins:
        raise ValueError("margins and entries must be non-empty and of the same length")
    order = np.argsort(np.asarray(margins, dtype=float), kind="stable")
    grid = [float(margins[k]) for k in order]
    count = [int(entries[k]) for k in order]
    zero = [m for m, n in zip(grid, count, strict=True) if n == 0]
    from_on = None
    for m, n in zip(reversed(grid), reversed(count), strict=True):
        if n != 0:
            break
        from_on = m
    first = zero[0] if zero else None
    return {"margin": first, "from_on": from_on, "at_smallest": first == grid[0]}


def paired_differences(a: Any, b: Any) -> dict[str, float]:
    """``a`` minus ``b`` on the same runs (common random numbers), with paired standard errors.

    ``sum_det_j``: the mean over runs of ``sum_t det J`` (its SE from the per-run differences);
    ``final_rmse``: the adversary's final position RMSE, its SE by the delta method on each
    run's influence ``e_r^2 / (2 RMSE)`` differenced run by run.
    """
    da = a.det_j.sum(axis=1) - b.det_j.sum(axis=1)
    n = da.size

    def final_sq(r: Any) -> FloatArray:
        err = r.estimates[:, -1, :2] - r.states[:, -1, :2]
        return np.sum(err * err, axis=-1)

    sa, sb = final_sq(a), final_sq(b)
    ra, rb = np.sqrt(sa.mean()), np.sqrt(sb.mean())
    influence = sa / (2 * ra) - sb / (2 * rb)
    return {
        "sum_det_j": float(da.mean()),
        "sum_det_j_se": float(da.std(ddof=1) / np.sqrt(n)),
        "final_rmse": float(ra - rb),
        "final_rmse_se": float(influence.std(ddof=1) / np.sqrt(n)),
    }


def clearance_of(result: Any, safety: Any) -> FloatArray:
    """Each run's smallest signed distance from each zone of ``safety`` (R, Z), computed from
    the true path (for rollouts without the constraints, which do not record it)."""
    return safety.signed_distance(result.states[..., :2]).min(axis=1)


# -- running -----------------------------------------------------------------------------------
def _say(text: str, tic: float) -> None:
    print(f"[{time.perf_counter() - tic:6.0f} s] {text}", file=sys.stderr, flush=True)


def _roller(scenario: Any, runs: int, seed: int) -> Callable[[Any], Any]:
    from locsec.sim.rollout import rollout

    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant)
    start = scenario.build_start()

    def roll(controller: Any) -> Any:
        return rollout(plant, controller, adversary, start, runs, seed)

    return roll


def _policies(scenario: Any, alphas: Sequence[float]) -> dict[str, Any]:
    out = {"nominal": scenario.build_nominal(), "random": scenario.build_random()}
    for a in alphas:
        out[f"taylor α={a:g}"] = scenario.build_controller(name="taylor", alpha=a)
    for a in alphas:
        out[f"horizon H={HORIZON} α={a:g}"] = scenario.build_controller(
            name="horizon", alpha=a, horizon=HORIZON
        )
    return out


def _secrecy_row(result: Any, nominal: Any) -> dict[str, Any]:
    from locsec.sim import metrics

    s = metrics.summary(result, nominal)
    keys = (
        "sum_det_j",
        "sum_det_j_se",
        "final_rmse",
        "final_rmse_se",
        "mean_rmse",
        "mean_rmse_se",
        "chi",
        "effort",
        "final_offset",
        "infeasible_fraction",
        "max_slack",
    )
    return {k: s.get(k) for k in keys}


def run_safety(
    runs: int = RUNS,
    seed: int = SEED,
    margins: Sequence[float] = MARGINS,
    horizon_runs: int = HORIZON_RUNS,
) -> dict[str, Any]:
    """Run the study (see the module docstring) and return its numbers."""
    import locsec
    from locsec.config.scenario import load_scenario

    tic = time.perf_counter()
    base = load_scenario(SCENARIO)
    safety = base.build_safety()
    margin0 = safety.margin
    q0 = float(np.atleast_1d(base.dynamics.q)[0])
    free = base.with_updates({"safety": {}})  # the same scenario without its [safety] table
    if not free.build_safety().is_empty:
        raise RuntimeError("the scenario without [safety] still has constraints")
    seconds: dict[str, float] = {}

    # 1. entry counts at the scenario's noise and margin; 3. the same runs without [safety].
    constrained, unconstrained = {}, {}
    for table, scenario, out in (("keep_out", base, constrained), ("free", free, unconstrained)):
        for label, ctrl in _policies(scenario, ALPHAS).items():
            n = horizon_runs if label.startswith("horizon") else runs
            t0 = time.perf_counter()
            out[label] = _roller(scenario, n, seed)(ctrl)
            seconds[f"{table}: {label}"] = time.perf_counter() - t0
            _say(f"{table}, {label} ({n} runs): {seconds[f'{table}: {label}']:.0f} s", tic)
    entries = {}
    for label, r in constrained.items():
        entries[label] = {
            **entry_counts(r.zone_clearance, margin0),
            "infeasible_fraction": float(r.infeasible.mean()),
            "max_slack": float(r.slack.max()),
            "converged_fraction": float(r.converged.mean()),
            # The same runs without the constraints: what the filter prevented.
            "without_safety": entry_counts(clearance_of(unconstrained[label], safety), margin0),
        }
    secrecy = {}
    for label, r in constrained.items():
        # The horizon rows have fewer runs: compare them with the nominal's first runs (the
        # same random streams, see locsec.sim.rollout).
        n = r.runs
        secrecy[label] = {
            "runs": n,
            "with": _secrecy_row(r, _first(constrained["nominal"], n)),
            "without": _secrecy_row(unconstrained[label], _first(unconstrained["nominal"], n)),
            # Deviation of the constrained mean path from the unconstrained nominal's.
            "chi_vs_free_nominal": _secrecy_row(r, _first(unconstrained["nominal"], n))["chi"],
            "paired": paired_differences(r, unconstrained[label]),
        }

    # 2. the margin search (taylor at alpha 4.5 with the scenario's adversary; the open-loop
    # nominal's path does not depend on the adversary, so it runs with few particles).
    searched: list[dict[str, Any]] = []
    plans = [(q, "taylor α=4.5", 4.5, "taylor") for q in NOISES]
    # horizon at alpha 1: of the horizon rows, the one that passes closest to the zone
    plans += [(q, f"horizon H={HORIZON} α=1", 1.0, "horizon") for q in NOISES]
    plans += [(q, "nominal", None, None) for q in (*NOISES, STRESS_NOISE)]
    for q, label, alpha, name in plans:
        counts = []
        for m in margins:
            s = base.with_updates({"dynamics.q": q, "safety.margin": m})
            if alpha is None:
                s = s.with_updates({"adversary.particles": NOMINAL_PARTICLES})
            options = {"horizon": HORIZON} if name == "horizon" else {}
            ctrl = (
                s.build_nominal()
                if alpha is None
                else s.build_controller(name=name, alpha=alpha, **options)
            )
            n = horizon_runs if name == "horizon" else runs
            r = _roller(s, n, seed)(ctrl)
            if alpha is None and q == q0 and m == margin0:  # the same paths as in part 1
                gap = float(np.max(np.abs(r.states - constrained["nominal"].states)))
                if gap > 0.0:
                    raise RuntimeError(f"nominal paths depend on the particle count ({gap})")
            counts.append(
                {
                    "margin": m,
                    **entry_counts(r.zone_clearance, m),
                    "infeasible_fraction": float(r.infeasible.mean()),
                    "max_slack": float(r.slack.max()),
                }
            )
        searched.append(_search_row(q, label, counts))
        _say(f"margins, Q = {q:g} I, {label}: done", tic)

    horizon = _policies(base, (ALPHAS[0],))[f"horizon H={HORIZON} α={ALPHAS[0]:g}"]
    return {
        "settings": {
            "scenario": "scenarios/keep_out.toml",
            "locsec": locsec.__version__,
            "runs": runs,
            "horizon_runs": horizon_runs,
            "seed": seed,
            "particles": base.adversary.particles,
            "nominal_particles_in_margin_search": NOMINAL_PARTICLES,
            "filter": base.adversary.filter,
            "emulation": base.adversary.emulation,
            "q": q0,
            "margin": margin0,
            "gains": list(safety.gains),
            "speed_max": safety.speed_max,
            "u_max": safety.u_max,
            "zones": [repr(z) for z in safety.keep_out],
            "alphas": list(ALPHAS),
            "horizon": HORIZON,
            "horizon_plan_constraints": getattr(horizon, "plan_constraints", None),
            "margins": list(margins),
            "noises": list(NOISES),
            "stress_noise": STRESS_NOISE,
            "rollout_seconds": seconds,
            "wall_seconds": time.perf_counter() - tic,
        },
        "entries": entries,
        "margins": searched,
        "secrecy": secrecy,
    }


def _first(result: Any, n: int) -> Any:
    """The first ``n`` runs of a rollout (the arrays with a run axis)."""
    from dataclasses import fields, replace

    if n == result.runs:
        return result
    cut = {
        f.name: getattr(result, f.name)[:n]
        for f in fields(result)
        if isinstance(getattr(result, f.name), np.ndarray)
        and f.name != "decision_seconds"
        and getattr(result, f.name).shape[:1] == (result.runs,)
    }
    return replace(result, **cut)


def _search_row(q: float, label: str, counts: list[dict[str, Any]]) -> dict[str, Any]:
    answer = smallest_safe_margin([c["margin"] for c in counts], [c["entries"] for c in counts])
    return {"q": q, "policy": label, "grid": counts, **answer}


# -- rendering ---------------------------------------------------------------------------------
def _pm(row: dict[str, Any], key: str, digits: int = 3) -> str:
    return f"{row[key]:.{digits}f} ± {row[key + '_se']:.{digits}f}"


def _answer(row: dict[str, Any]) -> str:
    """One margin search's answer in words."""
    if row["margin"] is None:
        return "no grid margin suffices"
    if row["at_smallest"]:
        text = f"{row['margin']:g} already suffices on this grid"
    else:
        text = f"{row['margin']:g} m"
    if row["from_on"] != row["margin"]:
        text += (
            " (but a larger grid margin has entries again)"
            if row["from_on"] is None
            else f" (with no entry at every larger one from {row['from_on']:g} m)"
        )
    return text


def render_safety(data: dict[str, Any]) -> str:
    """The README block ``safety`` from ``docs/results/safety.json``."""
    s = data["settings"]
    runs = s["runs"]
    lines = [
        f"`scenarios/keep_out.toml` ({runs} runs per policy, {s['horizon_runs']} for horizon, "
        f"seed {s['seed']} for every policy, "
        f"{s['particles']} particles, Q = {s['q']:g} I, margin {s['margin']:g} m, gains "
        f"{s['gains'][0]:g}/{s['gains'][1]:g}; `python docs/safety_study.py`, "
        f"{s['wall_seconds'] / 60:.0f} min on 2 cores; measured before the segment rows, with "
        "the samples-only rows, `segments = false`). Runs whose true path enters the disc at a "
        "sample (clearance < 0) or its margin band (clearance < margin), with the safety filter "
        "and on the same runs without the `[safety]` table; between the samples, see below:",
        "",
        "| policy | enter the zone | enter the band | closest approach (m) | infeasible "
        "| without [safety]: enter | without: closest (m) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for label, e in data["entries"].items():
        w = e["without_safety"]
        lines.append(
            f"| {label} | {e['entries']} | {e['in_band']} | {e['min_clearance']:.3f} | "
            f"{e['infeasible_fraction']:.3f} | {w['entries']} | {w['min_clearance']:.3f} |"
        )
    total = sum(e["entries"] for e in data["entries"].values())
    band = sum(e["in_band"] for e in data["entries"].values())
    prevented = {k: e["without_safety"]["entries"] for k, e in data["entries"].items()}
    closest = min(data["entries"].items(), key=lambda kv: kv[1]["min_clearance"])
    lines += [
        "",
        f"- **Entries:** {total} of the {sum(e['runs'] for e in data['entries'].values())} "
        f"constrained runs enter the zone at a sample and {band} its margin band"
        + (
            f" (no entry in n runs bounds a policy's per-run entry probability by 3/n at 95 % "
            f"confidence: {3 / runs:.3f} for {runs} runs"
            + (
                f", {3 / s['horizon_runs']:.3f} for {s['horizon_runs']}"
                if s["horizon_runs"] != runs
                else ""
            )
            + ")"
            if total == 0
            else ""
        )
        + "; without the constraints "
        + ", ".join(f"{n} ({k})" for k, n in prevented.items() if n)
        + (" enter it" if any(prevented.values()) else "none enter it")
        + f". The closest constrained approach is {closest[1]['min_clearance']:.3f} m "
        f"({closest[0]}).",
        "",
        f"Margin search ({runs} runs each; Q = {s['stress_noise']:g} I is a stress level beyond "
        "the letter's, for the nominal policy only): runs entering the zone at each margin "
        "(closest approach in m).",
        "",
        "| Q | policy | " + " | ".join(f"m = {m:g}" for m in s["margins"]) + " | smallest m |",
        "| --- | --- | " + "--- | " * len(s["margins"]) + "--- |",
    ]
    for row in data["margins"]:
        cells = [f"{c['entries']} ({c['min_clearance']:.2f})" for c in row["grid"]]
        answer = "none on the grid" if row["margin"] is None else f"{row['margin']:g}"
        if row["at_smallest"]:
            answer += " (the grid's smallest)"
        lines.append(
            f"| {row['q']:g} I | {row['policy']} | " + " | ".join(cells) + f" | {answer} |"
        )
    lines.append("")
    for q in (*s["noises"], s["stress_noise"]):
        rows = [r for r in data["margins"] if r["q"] == q]
        text = "; ".join(f"{r['policy']}: {_answer(r)}" for r in rows)
        lines.append(f"- **Smallest margin with no entry, Q = {q:g} I:** {text}.")
    lines.append(
        f"- The horizon controller carries the constraints along its plans (`plan_constraints = "
        f"{s['horizon_plan_constraints']}`); it ran {s['horizon_runs']} runs per setting."
    )
    lines += [
        "",
        "Secrecy with the constraints against the same scenario without `[safety]` (common "
        f"random numbers; {runs} runs, the horizon rows {s['horizon_runs']}; ± one standard "
        "error; χ against each scenario's own nominal policy on the same runs; the adversary "
        "knows the applied input):",
        "",
        "| policy | Σ mean det J: with | without | final RMSE (m): with | without | "
        "mean RMSE (m): with | without | χ (m): with | without | infeasible | largest slack |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for label, row in data["secrecy"].items():
        w, o = row["with"], row["without"]
        lines.append(
            f"| {label} | {_pm(w, 'sum_det_j')} | {_pm(o, 'sum_det_j')} | "
            f"{_pm(w, 'final_rmse')} | {_pm(o, 'final_rmse')} | {_pm(w, 'mean_rmse')} | "
            f"{_pm(o, 'mean_rmse')} | {w['chi']:.2f} | {o['chi']:.2f} | "
            f"{w['infeasible_fraction']:.3f} | {w['max_slack']:.3g} |"
        )
    changes = []
    for label, row in data["secrecy"].items():
        if label in ("nominal", "random"):
            continue
        w, o, d = row["with"], row["without"], row["paired"]
        changes.append(
            f"{label}: Σ det J {d['sum_det_j']:+.3f} ± {d['sum_det_j_se']:.3f} "
            f"({100 * (w['sum_det_j'] / o['sum_det_j'] - 1):+.1f} %), final RMSE "
            f"{d['final_rmse']:+.3f} ± {d['final_rmse_se']:.3f} m"
        )
    lines.append("")
    rows = data["secrecy"]
    infeasible = max(r["with"]["infeasible_fraction"] for r in rows.values())
    slack = max(r["with"]["max_slack"] for r in rows.values())
    lines.append(
        f"- **Feasibility:** the largest infeasible fraction of any policy is {infeasible:.3f} "
        f"and the largest slack {slack:.3g} m/s²"
        + (": every decision met every constraint." if slack == 0 and infeasible == 0 else ".")
    )
    lines.append(
        "- **Deviation from the unconstrained mission:** χ of each constrained mean path against "
        "the unconstrained nominal's: "
        + ", ".join(f"{k} {r['chi_vs_free_nominal']:.2f} m" for k, r in rows.items())
        + " (the open-loop nominal schedule does not win back the speed the barrier and the "
        "speed limit take away, so the constrained nominal path itself ends elsewhere)."
    )
    lines.append(
        "- **What the constraints change** (with minus without, run by run on the same random "
        "numbers, ± the paired standard error): " + "; ".join(changes) + "."
    )
    return "\n".join(lines)


def jsonable(value: Any) -> Any:
    """Plain Python values (an unbounded D stays ``inf``: Python's JSON writes Infinity)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def main() -> None:
    data = jsonable(run_safety())
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "safety.json").write_text(json.dumps(data, indent=1), encoding="utf-8")
    print(render_safety(data))


if __name__ == "__main__":
    main()
