"""Rollouts side by side in worker processes (locsec.studies.workers): a comparison rolled out
in two processes is the one rolled out here, bit for bit, and its progress adds up."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from locsec import studies as experiments
from locsec.config.scenario import letter_scenario
from locsec.studies.workers import RolloutPool


@pytest.fixture(scope="module")
def scenario():
    return letter_scenario().with_updates({"monte_carlo.runs": 3, "adversary.particles": 40})


def _compare(scenario, workers, progress=None):
    return experiments.compare(
        scenario,
        controllers=("taylor", "horizon"),
        alphas=(0.5, 3.0),
        horizons=(3,),
        horizon_d_max=(math.inf, 0.5),
        horizon_alphas=(),
        progress=progress,
        bound=False,
        workers=workers,
    )


def _arrays(rollout):
    return {k: v for k, v in vars(rollout).items() if isinstance(v, np.ndarray)}


def test_two_processes_give_the_rollouts_computed_here(scenario):
    counted, lock = [], threading.Lock()

    def progress(n):
        with lock:
            counted.append(n)

    here, there = _compare(scenario, 1), _compare(scenario, 2, progress)
    assert list(here.results) == list(there.results)  # the rows in the same order
    pairs = [(here.nominal, there.nominal), (here.random, there.random)]
    for key, by_alpha in here.results.items():
        assert list(by_alpha) == list(there.results[key])
        pairs += [(by_alpha[a], there.results[key][a]) for a in by_alpha]
    for mine, theirs in pairs:
        a, b = _arrays(mine), _arrays(theirs)
        assert a.keys() == b.keys() and len(a) > 5
        for name in a:
            if name != "decision_seconds":  # the only wall-clock field
                np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    rows = 2 + sum(len(v) for v in here.results.values())
    assert sum(counted) == rows * scenario.monte_carlo.runs  # every decision's share arrived


def test_a_pool_of_one_rolls_out_here_in_order(scenario):
    with RolloutPool(scenario, workers=1) as pool:
        assert pool.workers == 1
        future = pool.submit(scenario.build_nominal())
        assert future.done()  # computed at once, in this process
    assert future.result().runs == 3


def test_an_interrupted_pool_kills_its_workers(scenario):
    """Ctrl-C while a worker rolls out a long study (minutes): the workers are gone at once."""
    heavy = scenario.with_updates({"monte_carlo.runs": 400, "adversary.particles": 2000})
    controller = heavy.build_controller("horizon", 1.0, horizon=10)
    with pytest.raises(KeyboardInterrupt), RolloutPool(heavy, workers=2) as pool:
        pool.submit(controller)
        processes = list(pool._pool._processes.values())
        raise KeyboardInterrupt
    for process in processes:
        process.join(timeout=5)
        assert not process.is_alive()


@pytest.mark.parametrize("workers", [0, -2, 1.5, "2", True])
def test_a_bad_worker_count_is_named(scenario, workers):
    from locsec.errors import ValidationError

    with pytest.raises(ValidationError, match="workers"):
        RolloutPool(scenario, workers=workers)
    with pytest.raises(ValidationError, match="workers"):
        _compare(scenario, workers)
