"""The posterior-objective horizon controller against locsec 0.4.0's, side by side (issue 19).

What is measured
----------------
The letter scenario's horizon controller with the posterior objective (H = 10, alpha = 300,
terminal radius 1 m; ``letter_scenario().build_controller(name="horizon", ...)``), with the
terminal requirement planned from the certainty-equivalent state as 0.4.0 does (``decide`` not
given ``own``: the same problems in both versions), rolled out over
the same runs and seed (``rollout(..., workers=1)``, one chunk) by this worktree's code and by
locsec 0.4.0 (commit 8579714, exported with ``git archive`` into a temporary directory), each in a
fresh interpreter with its own ``PYTHONPATH``, in interleaved repeats (old, new, old, new, ...):

- ``per_decision_ms``: the time of one decision of one run, ``Rollout.decision_seconds`` (each
  step's ``decide`` call, batched over the chunk's runs) summed over the steps and divided by
  ``runs * T``; the median over repeats of each version and the ratio of the medians. Also per
  step (the window shrinks from 10 to 1 along the mission): medians over repeats.
- quality on the same runs and seed: the mean over runs of the objective value each decision
  reached (``||delta||^2 - alpha * bound``, the value ``OptimalController.solve`` returns for the
  kept start), per step and overall; the converged fraction; and ``locsec.sim.metrics.summary``'s
  final RMSE of the adversary and final posterior bound (PCRB).
- ``det_j_unchanged``: det J horizon rollouts (H = 10, alpha = 4.5; with a speed bound, and with
  terminal radius 1 planned from the certainty-equivalent state as 0.4.0 does, i.e. ``decide``
  not given ``own``) hashed (states, deltas, converged, stuck) under both versions: the det J
  path must be bit for bit the 0.4.0 one. (Given ``own``, as the rollout now does, its arrival
  is planned from the agent's own state: a deliberate change, ``bench_arrival.py``.)
- ``study``: the 100-run study of the new code (same controller as a study runs it, arrival
  from the agent's own state; ``rollout``'s default workers: two threads on two cores) in a
  fresh interpreter: its wall time, against the 60 s target.

Run ``python benchmarks/bench_posterior.py`` (``--quick``: 4 runs, one repeat, a 20-run study).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from common import write_results

HERE = Path(__file__).resolve().parent
WORKTREE = HERE.parent
BASE_COMMIT = "8579714"
TARGETS = {"per_decision_speedup": 10.0, "study_100_runs_seconds": 60.0}

#: The measurement, run in a fresh interpreter under either version's ``src``.
MEASURE = r"""
import hashlib, json, sys, time
import numpy as np
import locsec.control.optimal as opt
from locsec.sim import metrics
from locsec.config.scenario import letter_scenario
from locsec.sim.rollout import rollout

runs, seed, study = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3] == "study"
class CertaintyEquivalentArrival:  # decide() not given the agent's own state (0.4.0's arrival)

    uses_own_state = False

    def __init__(self, inner):
        self.inner = inner

    def __getattr__(self, name):
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def decide(self, *args, **kwargs):
        return self.inner.decide(*args, **kwargs)

scenario = letter_scenario()
plant = scenario.build_plant()
adversary = scenario.build_adversary(plant)
ctrl = scenario.build_controller(
    name="horizon", alpha=300.0, horizon=10, objective="posterior", terminal_radius=1.0
)
if study:  # as a study runs it: arrival from the agent's own state (new code)
    tic = time.perf_counter()
    result = rollout(plant, ctrl, adversary, scenario.start, runs=runs, seed=seed)
    wall = time.perf_counter() - tic
    summary = metrics.summary(result)
    print(json.dumps({"wall_seconds": wall, "runs": runs, "chunks": len(result.decision_seconds),
                      "final_rmse": summary["final_rmse"], "final_pcrb": summary["final_pcrb"],
                      "converged_fraction": summary["converged_fraction"]}))
    raise SystemExit

values, current = {}, {"t": None}
decide, solve = opt.OptimalController.decide, opt.OptimalController.solve

def traced_decide(self, plant, t, *args, **kwargs):
    current["t"] = t
    return decide(self, plant, t, *args, **kwargs)

def traced_solve(self, *args, **kwargs):
    out = solve(self, *args, **kwargs)
    values.setdefault(current["t"], float(np.mean(out[1])))  # the decision's first solve
    return out

opt.OptimalController.decide, opt.OptimalController.solve = traced_decide, traced_solve
# Arrival from x_ce in both versions (0.4.0's problem), so that the same problems are solved.
same = CertaintyEquivalentArrival(ctrl)
result = rollout(plant, same, adversary, scenario.start, runs=runs, seed=seed, workers=1)
summary = metrics.summary(result)
opt.OptimalController.decide, opt.OptimalController.solve = decide, solve

digest = hashlib.sha256()
for options in ({"speed_max": 1.5}, {"terminal_radius": 1.0}):
    detj = scenario.build_controller(name="horizon", alpha=4.5, horizon=10, **options)
    if "terminal_radius" in options:  # arrival from x_ce, as in 0.4.0
        detj = CertaintyEquivalentArrival(detj)
    check = rollout(plant, detj, adversary, scenario.start, runs=10, seed=seed, workers=1)
    for a in (check.states, check.deltas, check.converged, check.stuck):
        digest.update(np.ascontiguousarray(a).tobytes())
print(json.dumps({
    "decision_seconds": result.decision_seconds.tolist(),
    "runs": runs,
    "objective_per_step": [values.get(t) for t in range(plant.steps)],
    "converged_fraction": summary["converged_fraction"],
    "converged_per_step": result.converged.mean(axis=0).tolist(),
    "final_rmse": summary["final_rmse"],
    "final_pcrb": summary["final_pcrb"],
    "mean_rmse": summary["mean_rmse"],
    "effort": summary["effort"],
    "det_j_hash": digest.hexdigest(),
}))
"""


def run(src: Path, *args: Any) -> dict[str, Any]:
    """The measurement under the code in ``src``, in a fresh interpreter."""
    env = {**os.environ, "PYTHONPATH": str(src)}
    out = subprocess.run(
        [sys.executable, "-c", MEASURE, *map(str, args)],
        check=True,
        env=env,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def per_decision(m: dict[str, Any]) -> tuple[float, list[float]]:
    """Seconds of one run's decision (all steps) and per step, from ``decision_seconds``."""
    seconds = np.asarray(m["decision_seconds"])  # (chunks, T): one chunk here
    runs = m["runs"]
    return float(seconds.sum() / (runs * seconds.shape[1])), (seconds.sum(0) / runs).tolist()


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="4 runs, one repeat")
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--study-runs", type=int, default=100)
    args = parser.parse_args(argv)
    runs = 4 if args.quick else args.runs
    repeats = 1 if args.quick else args.repeats
    study_runs = 20 if args.quick else args.study_runs
    seed = 0
    load = os.getloadavg()[0]
    new_src = WORKTREE / "src"
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(
            ["git", "-C", str(WORKTREE), "archive", BASE_COMMIT, "src"],
            check=True,
            capture_output=True,
        )
        subprocess.run(["tar", "-x", "-C", tmp], input=archive.stdout, check=True)
        old_src = Path(tmp) / "src"
        measured: dict[str, list[dict[str, Any]]] = {"old": [], "new": []}
        for rep in range(repeats):
            order = ("old", "new") if rep % 2 == 0 else ("new", "old")
            for which in order:
                src = old_src if which == "old" else new_src
                tic = time.perf_counter()
                m = run(src, runs, seed, "rollout")
                m["process_seconds"] = time.perf_counter() - tic
                measured[which].append(m)
                print(f"repeat {rep} {which}: {per_decision(m)[0] * 1e3:.1f} ms per decision")
    tic = time.perf_counter()
    study = run(new_src, study_runs, seed, "study")
    study["process_seconds"] = time.perf_counter() - tic

    def side(which: str) -> dict[str, Any]:
        ms = measured[which]
        totals = [per_decision(m)[0] for m in ms]
        steps = np.median([per_decision(m)[1] for m in ms], axis=0)
        first = ms[0]
        objective = [v for v in first["objective_per_step"] if v is not None]
        return {
            "per_decision_ms_median": float(np.median(totals)) * 1e3,
            "per_decision_ms_repeats": [t * 1e3 for t in totals],
            "per_step_ms_median": (steps * 1e3).tolist(),
            "objective_per_step": first["objective_per_step"],
            "objective_mean": float(np.mean(objective)),
            "converged_fraction": first["converged_fraction"],
            "converged_per_step": first["converged_per_step"],
            "final_rmse": first["final_rmse"],
            "final_pcrb": first["final_pcrb"],
            "mean_rmse": first["mean_rmse"],
            "effort": first["effort"],
            "det_j_hash": first["det_j_hash"],
        }

    old, new = side("old"), side("new")
    speedup = old["per_decision_ms_median"] / new["per_decision_ms_median"]
    data = {
        "quick": args.quick,
        "load_average_at_start": load,
        "setup": {
            "scenario": "letter",
            "controller": "horizon, objective posterior, H = 10, alpha = 300, terminal_radius 1",
            "runs": runs,
            "seed": seed,
            "repeats": repeats,
            "workers": 1,
            "base_commit": BASE_COMMIT,
        },
        "old_0_4_0": old,
        "new": new,
        "per_decision_speedup": speedup,
        "per_step_speedup": (
            np.asarray(old["per_step_ms_median"]) / np.asarray(new["per_step_ms_median"])
        ).tolist(),
        "det_j_unchanged": old["det_j_hash"] == new["det_j_hash"],
        "study": study,
        "targets": TARGETS,
        "met": {
            "per_decision_speedup": speedup >= TARGETS["per_decision_speedup"],
            "study_100_runs_seconds": (
                None if args.quick else study["wall_seconds"] <= TARGETS["study_100_runs_seconds"]
            ),
        },
    }
    path = write_results("posterior", data)
    print(json.dumps({k: data[k] for k in ("per_decision_speedup", "det_j_unchanged", "met")}))
    print(f"wrote {path}")
    return data


if __name__ == "__main__":
    main()
