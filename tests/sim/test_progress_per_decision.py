"""The rollout's progress moves with every decision (issue 22: decisions, not only runs, for
the optimising controllers). Root cause it guards: progress was said once per chunk of runs, so
a bar over slow planners sat still for minutes and its ETA was a guess."""

from __future__ import annotations

import numpy as np

from locsec.config.scenario import letter_scenario
from locsec.sim.rollout import rollout


def _roll(runs, chunk_runs, workers, progress):
    scenario = letter_scenario()
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=50)
    ctrl = scenario.build_controller("taylor", 1.0)
    return rollout(
        plant, ctrl, adversary, scenario.build_start(), runs, 0,
        chunk_runs=chunk_runs, workers=workers, progress=progress,
    )  # fmt: skip


def test_progress_is_said_after_every_decision_and_adds_up_to_the_runs():
    calls: list[int] = []
    _roll(20, 10, 1, calls.append)
    # two chunks of 10 runs, 10 decisions each: one run's worth per decision
    assert calls == [1] * 20


def test_progress_adds_up_with_threads_and_uneven_chunks():
    calls: list[int] = []
    result = _roll(35, 20, 2, calls.append)
    assert sum(calls) == 35 and all(c > 0 for c in calls)
    assert len(calls) >= 2 * 10  # both chunks said something at (almost) every decision
    same = _roll(35, 20, 2, None)
    np.testing.assert_array_equal(result.states, same.states)  # progress changes nothing
