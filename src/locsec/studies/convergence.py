"""How far the Fig. 2(b) means move when the adversary's particle count doubles.

Computing only: the caller writes the results.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from locsec.config.scenario import letter_scenario
from locsec.sim import metrics
from locsec.sim.rollout import rollout


def particle_convergence(
    particle_counts: Sequence[int] = (250, 500, 1000, 2000, 4000),
    runs: int = 100,
    seed: int = 0,
    alpha: float = 4.5,
    filter: str | None = None,
) -> list[dict[str, Any]]:
    """How far the Fig. 2(b) means move when the adversary's particle count doubles.

    For each ``N`` in ``particle_counts`` (each the double of the previous), reports the largest
    change of the taylor controller's mean det J (at ``alpha``) and of the adversary RMSE from
    the previous ``N``, against the Monte Carlo standard error of the means. ``filter``
    (``"bootstrap"`` or ``"rbpf"``): the adversary's filter (default: the letter scenario's).
    """
    updates: dict[str, Any] = {"monte_carlo.runs": runs, "monte_carlo.seed": seed}
    if filter is not None:
        updates["adversary.filter"] = filter
    scenario = letter_scenario().with_updates(updates)
    plant = scenario.build_plant()
    start = scenario.build_start()
    controller = scenario.build_controller(alpha=alpha)
    out: list[dict[str, Any]] = []
    previous = None
    for n in particle_counts:
        adversary = scenario.build_adversary(plant, particles=n)
        result = rollout(plant, controller, adversary, start, runs, seed)
        det = metrics.mean_det_j(result)
        row: dict[str, Any] = {
            "particles": n,
            "mean_det_j": det,
            "rmse": metrics.adversary_rmse(result),
        }
        if previous is not None:
            row["max_change_det_j"] = float(np.max(np.abs(det - previous[0])))
            row["max_sem_det_j"] = float(np.max(metrics.sem_det_j(result)))
            row["max_change_over_sem"] = float(
                np.max(np.abs(det - previous[0])[1:] / metrics.sem_det_j(result)[1:])
            )
        previous = (det,)
        out.append(row)
    return out
