"""The scenario check under input limits against the safety filter, with and without its
look-ahead (issue 21, item 2).

2000 random moving starts on ``scenarios/keep_out.toml`` (positions in [0, 10]^2, velocities of
at most 5 m/s), for each input limit: how many the check refuses because of the limit, and, of
those it accepts, how many the safety filter loses in 20 noise-free steps with a target pulling
at the zone's centre at 3 per coordinate (decisions flagged infeasible, runs entering the zone
on a segment), for the one-step filter (``look_ahead=False``) and the default filter (its
look-ahead replaces an answer after which the state is no longer savable: decisions replaced).
Run: ``python docs/start_check_study.py`` (a few minutes).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from locsec.config.scenario import load_scenario
from locsec.control.base import Decision
from locsec.sim.step import filtered_change

ROOT = Path(__file__).resolve().parents[1]
CENTRE = np.array([5.0, 5.0])


def study(u_max: float, starts: np.ndarray) -> dict[str, int]:
    scenario = load_scenario(ROOT / "scenarios" / "keep_out.toml")
    plant = scenario.with_updates({"safety.u_max": u_max}).build_plant()
    safety, dyn = plant.safety, plant.dynamics
    problems = [safety.start_problem(x, dyn.dt) for x in starts]
    accepted = np.array([p is None for p in problems])
    by_limit = sum(1 for p in problems if p is not None and "cannot be kept out" in p[1])
    out = {"starts": len(starts), "refused_by_the_limit": by_limit, "accepted": int(accepted.sum())}
    for look_ahead in (False, True):
        x = starts[accepted]
        worst, flagged = np.full(len(x), np.inf), np.zeros(len(x), bool)
        replaced = 0
        for _ in range(20):
            pi = np.zeros((len(x), 2))
            gap = CENTRE - x[:, :2]
            target = 3.0 * gap / np.linalg.norm(gap, axis=1, keepdims=True)
            delta, infeasible, _, ahead = filtered_change(
                safety, x, pi, dyn, np.inf, Decision(target), look_ahead=look_ahead
            )
            flagged |= infeasible
            replaced += int(ahead.sum())
            x_next = dyn.step(x, pi + delta)
            worst = np.minimum(worst, safety.segment_distance(x[:, :2], x_next[:, :2]).min(axis=1))
            x = x_next
        name = "look_ahead" if look_ahead else "one_step"
        out[f"{name}_with_infeasible_decisions"] = int(flagged.sum())
        out[f"{name}_entering"] = int(np.sum(worst < 0))
        if look_ahead:
            out["look_ahead_decisions_replaced"] = replaced
    return out


def main() -> None:
    rng = np.random.default_rng(0)
    starts = np.column_stack([rng.uniform(0, 10, (6000, 2)), rng.uniform(-5, 5, (6000, 2))])
    starts = starts[np.linalg.norm(starts[:, 2:], axis=1) <= 5.0][:2000]
    for u_max in (3.0, 2.0, 1.0):
        print(f"u_max = {u_max:g}:", study(u_max, starts), flush=True)


if __name__ == "__main__":
    main()
