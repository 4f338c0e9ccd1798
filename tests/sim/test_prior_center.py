"""The adversary's prior: centred on a draw from N(start, std^2) per run, or on the truth."""

from __future__ import annotations

import numpy as np
import pytest

from locsec.config.scenario import letter_scenario
from locsec.sim.rollout import rollout


def _roll(center, controller=None, runs=400, particles=200, seed=5, filter="rbpf"):
    scenario = letter_scenario().with_updates(
        {"adversary.prior_center": center, "adversary.filter": filter}
    )
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=particles)
    ctrl = controller or scenario.build_nominal()
    return rollout(plant, ctrl, adversary, scenario.build_start(), runs, seed)


def test_drawn_is_the_default():
    assert letter_scenario().adversary.prior_center == "drawn"
    assert letter_scenario().build_adversary().prior_center == "drawn"


def test_prior_centre_is_a_draw_from_the_prior():
    std = np.array([1.0, 1.0, 0.1, 0.1])  # the letter scenario's prior std
    drawn, truth = _roll("drawn", filter="bootstrap"), _roll("truth", filter="bootstrap")
    err_drawn = drawn.estimates[:, 0] - drawn.states[:, 0]
    err_truth = truth.estimates[:, 0] - truth.states[:, 0]
    # The t = 0 estimate is the particle mean: the centre plus std / sqrt(N) of sampling noise.
    np.testing.assert_allclose(err_drawn.std(axis=0), std, rtol=0.12)
    np.testing.assert_allclose(err_truth.std(axis=0), std / np.sqrt(200), rtol=0.15)
    assert np.abs(err_drawn.mean(axis=0)).max() < 0.15  # centred on the truth on average
    # The Rao-Blackwellised filter draws the same centres (common random numbers) and holds the
    # velocity exactly in its Kalman part: no sampling noise there.
    rb_drawn, rb_truth = _roll("drawn"), _roll("truth")
    rb_err = rb_truth.estimates[:, 0] - rb_truth.states[:, 0]
    np.testing.assert_allclose(rb_err[:, 2:], 0.0, atol=1e-15)
    np.testing.assert_allclose(rb_err[:, :2].std(axis=0), std[:2] / np.sqrt(200), rtol=0.15)
    np.testing.assert_allclose(
        rb_drawn.estimates[:, 0, 2:], drawn.estimates[:, 0, 2:], atol=4 * 0.1 / np.sqrt(200)
    )


def test_agent_emulates_the_same_prior_and_policies_share_it():
    scenario = letter_scenario()
    a = _roll("drawn", runs=50)
    b = _roll("drawn", controller=scenario.build_controller(alpha=4.5), runs=50)
    # Common random numbers: the same prior centres for every policy.
    np.testing.assert_array_equal(a.estimates[:, 0], b.estimates[:, 0])
    # The agent knows the adversary's prior (not its noise): its emulated filter starts from
    # the same centre, up to its own particles' sampling noise.
    gap = a.emulated[:, 0, :2] - a.estimates[:, 0, :2]
    assert np.abs(gap).max() < 5 * np.sqrt(2 / 200)


def test_bad_prior_center():
    with pytest.raises(ValueError, match="prior_center"):
        letter_scenario().with_updates({"adversary.prior_center": "psychic"})
