"""The scenario check under input limits against the one-step safety filter (issue 21, item 2).

2000 random moving starts on ``scenarios/keep_out.toml`` (positions in [0, 10]^2, velocities of
at most 5 m/s), for each input limit: how many the check refuses because of the limit, and, of
those it accepts, how many the safety filter loses in 20 noise-free steps with a target pulling
at the zone's centre at 3 per coordinate (decisions flagged infeasible, runs entering the zone
on a segment). Run: ``python docs/start_check_study.py`` (about a minute).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from locsec.config.scenario import load_scenario
from locsec.control.base import Decision
from locsec.sim.step import safety_filter

ROOT = Path(__file__).resolve().parents[1]
CENTRE = np.array([5.0, 5.0])


def study(u_max: float, starts: np.ndarray) -> dict[str, int]:
    scenario = load_scenario(ROOT / "scenarios" / "keep_out.toml")
    plant = scenario.with_updates({"safety.u_max": u_max}).build_plant()
    safety, dyn = plant.safety, plant.dynamics
    problems = [safety.start_problem(x, dyn.dt) for x in starts]
    accepted = np.array([p is None for p in problems])
    by_limit = sum(1 for p in problems if p is not None and "cannot be kept out" in p[1])
    x = starts[accepted]
    worst, flagged = np.full(len(x), np.inf), np.zeros(len(x), bool)
    for _ in range(20):
        pi = np.zeros((len(x), 2))
        gap = CENTRE - x[:, :2]
        target = 3.0 * gap / np.linalg.norm(gap, axis=1, keepdims=True)
        delta, infeasible, _ = safety_filter(safety, x, pi, dyn, np.inf, Decision(target))
        flagged |= infeasible
        x_next = dyn.step(x, pi + delta)
        worst = np.minimum(worst, safety.segment_distance(x[:, :2], x_next[:, :2]).min(axis=1))
        x = x_next
    return {
        "starts": len(starts),
        "refused_by_the_limit": by_limit,
        "accepted": int(accepted.sum()),
        "accepted_with_infeasible_decisions": int(flagged.sum()),
        "accepted_entering": int(np.sum(worst < 0)),
    }


def main() -> None:
    rng = np.random.default_rng(0)
    starts = np.column_stack([rng.uniform(0, 10, (6000, 2)), rng.uniform(-5, 5, (6000, 2))])
    starts = starts[np.linalg.norm(starts[:, 2:], axis=1) <= 5.0][:2000]
    for u_max in (3.0, 2.0, 1.0):
        print(f"u_max = {u_max:g}:", study(u_max, starts), flush=True)


if __name__ == "__main__":
    main()
