"""Arrival planned from the agent's own state against arrival planned from x_ce (issue 19, B).

What is measured
----------------
The letter scenario's horizon controller with the posterior objective (H = 10, alpha = 300,
``terminal_radius = 1`` m), ``rollout`` over the same runs and seed, twice:

- ``x_ce`` (0.4.0's way): the terminal requirement and its goal predicted from the
  certainty-equivalent state (the agent's emulation of the adversary's estimate): the same
  controller behind a wrapper with ``uses_own_state = False``, so ``decide`` gets no ``own``;
- ``own``: as the rollout runs it, ``decide(..., own=own)`` (``uses_own_state``), the
  requirement predicted from the agent's own state with the planned radius less
  ``OptimalController.terminal_margin`` (0.052 m here).

For each: every run's final offset ``||p_T - p_T^nominal||`` from the nominal policy's
noise-free end point (the default goal: the start is known, the schedule open loop), its mean,
90th percentile and maximum, the fraction of runs within 1 m; ``locsec.sim.metrics.summary``'s
``final_offset`` (against the nominal rollout's mean end), effort, converged fraction, the
adversary's final RMSE and the final PCRB (what arrival costs in secrecy).

Run ``python benchmarks/bench_arrival.py`` (``--quick``: 20 runs).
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

RADIUS = 1.0
TARGETS = {"fraction_within_radius": 0.99}


class CertaintyEquivalentArrival:
    """A controller whose ``decide`` is not given the agent's own state (0.4.0's arrival)."""

    uses_own_state = False

    def __init__(self, inner: Any) -> None:
        self.inner = inner

    def __getattr__(self, name: str) -> Any:
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def decide(self, *args: Any, **kwargs: Any) -> Any:
        return self.inner.decide(*args, **kwargs)


def nominal_end(scenario: Any, plant: Any) -> np.ndarray:
    """The nominal policy's noise-free end point from the scenario's start."""
    x = np.asarray(scenario.start, dtype=float)[None]
    for t in range(plant.steps):
        x = plant.dynamics.step(x, plant.policy(t, x))
    return x[0, :2]


def measure(controller: Any, scenario: Any, plant: Any, runs: int, seed: int) -> dict[str, Any]:
    adversary = scenario.build_adversary(plant)
    tic = time.perf_counter()
    result = rollout(plant, controller, adversary, scenario.start, runs=runs, seed=seed)
    wall = time.perf_counter() - tic
    nominal = rollout(plant, scenario.build_nominal(), adversary, scenario.start, runs, seed)
    offset = np.linalg.norm(result.states[:, -1, :2] - nominal_end(scenario, plant), axis=1)
    summary = metrics.summary(result, nominal)
    return {
        "final_offset_mean": float(offset.mean()),
        "final_offset_p90": float(np.percentile(offset, 90)),
        "final_offset_max": float(offset.max()),
        "fraction_within_radius": float(np.mean(offset <= RADIUS)),
        "summary_final_offset": summary["final_offset"],
        "effort": summary["effort"],
        "converged_fraction": summary["converged_fraction"],
        "final_rmse": summary["final_rmse"],
        "final_pcrb": summary["final_pcrb"],
        "wall_seconds": wall,
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="20 runs")
    parser.add_argument("--runs", type=int, default=100)
    args = parser.parse_args(argv)
    runs = 20 if args.quick else args.runs
    seed = 0
    load = os.getloadavg()[0]
    scenario = letter_scenario()
    plant = scenario.build_plant()
    ctrl = scenario.build_controller(
        name="horizon", alpha=300.0, horizon=10, objective="posterior", terminal_radius=RADIUS
    )
    out = {
        "x_ce": measure(CertaintyEquivalentArrival(ctrl), scenario, plant, runs, seed),
        "own": measure(ctrl, scenario, plant, runs, seed),
    }
    data = {
        "quick": args.quick,
        "load_average_at_start": load,
        "setup": {
            "scenario": "letter",
            "controller": "horizon, objective posterior, H = 10, alpha = 300",
            "terminal_radius": RADIUS,
            "planned_margin": ctrl.terminal_margin(plant),
            "nominal_end": nominal_end(scenario, plant).tolist(),
            "runs": runs,
            "seed": seed,
        },
        **out,
        "targets": TARGETS,
        "met": {
            "fraction_within_radius": out["own"]["fraction_within_radius"]
            >= TARGETS["fraction_within_radius"]
        },
    }
    path = write_results("arrival", data)
    print(json.dumps({k: data[k] for k in ("x_ce", "own", "met")}, indent=1))
    print(f"wrote {path}")
    return data


if __name__ == "__main__":
    main()
