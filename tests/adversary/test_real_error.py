"""The adversary's real error and its bound in the results, with standard errors (issue 10)."""

from __future__ import annotations

import numpy as np
import pytest

from locsec.config.scenario import letter_scenario
from locsec.core.information import position_pcrb
from locsec.sim import metrics
from locsec.sim.results import Rollout
from locsec.sim.rollout import rollout


def _synthetic(rng, runs=400, steps=5):
    states = rng.normal(0, 1, (runs, steps + 1, 4))
    estimates = (
        states
        + rng.normal(0, 0.5, (runs, steps + 1, 4)) * np.linspace(1, 2, steps + 1)[None, :, None]
    )
    return Rollout(
        states=states,
        nominal=np.zeros((runs, steps, 2)),
        deltas=np.zeros((runs, steps, 2)),
        estimates=estimates,
        det_j=rng.uniform(0, 1, (runs, steps + 1)),
        converged=np.ones((runs, steps), bool),
        decision_seconds=np.zeros((1, steps)),
        controller="x",
        alpha=0.0,
        pcrb=rng.uniform(0.5, 1.0, (runs, steps + 1)),
    )


def _jackknife(values, stat):
    n = len(values)
    leave_one_out = np.array([stat(np.delete(values, i, axis=0)) for i in range(n)])
    return np.sqrt((n - 1) / n * np.sum((leave_one_out - leave_one_out.mean(axis=0)) ** 2, axis=0))


def test_standard_errors_against_the_jackknife(rng):
    r = _synthetic(rng)
    err = r.estimates[..., :2] - r.states[..., :2]
    sq = np.sum(err**2, axis=-1)
    jack_rmse = _jackknife(sq, lambda v: np.sqrt(v.mean(axis=0)))
    np.testing.assert_allclose(metrics.rmse_se(r), jack_rmse, rtol=0.05)
    jack_mean = _jackknife(sq, lambda v: np.sqrt(v.mean(axis=0))[1:].mean())
    assert metrics.mean_rmse_se(r) == pytest.approx(float(jack_mean), rel=0.05)
    s = metrics.summary(r)
    sums = r.det_j.sum(axis=1)
    assert s["sum_det_j_se"] == pytest.approx(sums.std(ddof=1) / np.sqrt(len(sums)))
    assert s["final_rmse_se"] == pytest.approx(metrics.rmse_se(r)[-1])
    assert s["final_pcrb_se"] == pytest.approx(r.pcrb[:, -1].std(ddof=1) / np.sqrt(len(sums)))
    one = _synthetic(rng, runs=1)
    # Undefined with one run: NaN, never a reassuring 0 (issue 19).
    assert np.isnan(metrics.summary(one)["final_rmse_se"])
    assert np.isnan(metrics.summary(one)["mean_rmse_se"])
    assert np.isnan(metrics.summary(one)["sum_det_j_se"])


def test_nominal_pcrb_equals_the_recursion_on_the_noise_free_path():
    # Issue 10: the pcrb column of the nominal policy equals the bound on the noise-free
    # nominal path to 1e-3 (the letter's process noise is small).
    scenario = letter_scenario()
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=50)
    result = rollout(plant, scenario.build_nominal(), adversary, scenario.build_start(), 50, 0)
    state = scenario.build_start()[None].copy()
    path = [state[0, :2]]
    for t in range(plant.steps):
        state = plant.dynamics.step(state, plant.policy(t, state))
        path.append(state[0, :2])
    free = position_pcrb(np.array(path), plant.network, plant.dynamics, adversary.prior_std)
    np.testing.assert_allclose(metrics.pcrb(result), free, atol=1e-3)
    assert np.all(np.diff(free[:6]) < 0)  # the bound falls while measurements come in
