"""Closed-loop rollout: determinism, common random numbers, the letter's nominal values."""

from __future__ import annotations

import numpy as np
import pytest

from locsec.control import ControllerSettings, TaylorController
from locsec.errors import ValidationError
from locsec.sim import metrics
from locsec.sim.rollout import rollout


def _roll(letter, controller, runs=20, seed=3, particles=300, **kw):
    plant = letter.build_plant()
    adversary = letter.build_adversary(plant, particles=particles)
    return rollout(plant, controller, adversary, letter.build_start(), runs, seed, **kw)


def test_same_seed_identical_results(letter):
    ctrl = letter.build_controller(alpha=2.0)
    a, b = _roll(letter, ctrl), _roll(letter, ctrl)
    for name in ("states", "deltas", "estimates", "det_j"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    c = _roll(letter, ctrl, seed=4)
    assert not np.array_equal(a.states, c.states)


def test_common_random_numbers_across_policies(letter):
    # alpha = 0 gives delta = 0: the taylor rollout must be the nominal one, bit for bit.
    nominal = _roll(letter, letter.build_nominal())
    zero = _roll(letter, TaylorController(ControllerSettings(alpha=0.0)))
    np.testing.assert_array_equal(nominal.states, zero.states)
    np.testing.assert_array_equal(nominal.estimates, zero.estimates)
    # Any policy sees the same disturbances: with the deltas removed, the states agree.
    other = _roll(letter, letter.build_controller(alpha=3.0))
    drift = other.states.copy()
    vel_shift = np.cumsum(other.deltas, axis=1)
    drift[:, 1:, 2:] -= vel_shift
    drift[:, 2:, :2] -= np.cumsum(vel_shift, axis=1)[:, :-1]
    np.testing.assert_allclose(drift, nominal.states, atol=1e-10)


def test_nominal_mean_det_j_matches_noise_free_values(letter):
    # Issue 2: within 0.02 of the noise-free nominal trajectory's det J at every step.
    expected = [0.447, 0.447, 0.527, 0.776, 1.660, 1.000, 2.000, 0.995, 0.461, 0.335, 0.242]
    result = _roll(letter, letter.build_nominal(), runs=100, seed=0, particles=100)
    np.testing.assert_allclose(metrics.mean_det_j(result), expected, atol=0.02)


def test_records_shapes(letter):
    r = _roll(letter, letter.build_controller(alpha=1.0), runs=7)
    assert r.states.shape == (7, 11, 4)
    assert r.deltas.shape == r.nominal.shape == (7, 10, 2)
    assert r.estimates.shape == (7, 11, 4)
    assert r.det_j.shape == (7, 11)
    assert r.converged.shape == r.stuck.shape == r.plan_clearance.shape == (7, 10)
    # taylor is a closed form: it reports no solver and no plan.
    assert r.converged.all() and not r.stuck.any() and np.isinf(r.plan_clearance).all()
    np.testing.assert_array_equal(r.states[:, 0], 0.0)
    np.testing.assert_array_equal(r.det_j, letter.build_network().det_fim(r.states[..., :2]))
    np.testing.assert_allclose(r.controls, r.nominal + r.deltas)


def test_results_do_not_depend_on_chunking(letter):
    ctrl = letter.build_controller(alpha=1.0)
    one_chunk = _roll(letter, ctrl, runs=25, chunk_runs=50)
    chunked = _roll(letter, ctrl, runs=25, chunk_runs=10)
    assert chunked.decision_seconds.shape == (3, 10)
    for name in ("states", "deltas", "estimates", "det_j"):
        np.testing.assert_array_equal(getattr(one_chunk, name), getattr(chunked, name))


def test_first_runs_are_the_same_in_a_larger_study(letter):
    ctrl = letter.build_controller(alpha=1.0)
    small, large = _roll(letter, ctrl, runs=10), _roll(letter, ctrl, runs=30)
    np.testing.assert_array_equal(small.states, large.states[:10])


def test_disturbances_do_not_depend_on_particle_count(letter):
    a = _roll(letter, letter.build_nominal(), particles=50)
    b = _roll(letter, letter.build_nominal(), particles=5000)
    np.testing.assert_array_equal(a.states, b.states)


@pytest.mark.parametrize("source", ["own", "adversary"])
def test_certainty_equivalent_source_at_every_step(letter, source):
    ctrl = letter.with_updates({"controller.certainty_equivalent": source}).build_controller()
    r = _roll(letter, ctrl)
    from locsec.control import taylor_delta

    # With a perfect own estimate "own" decides from the true state; "adversary" from the
    # emulated estimate. At t >= 1 the two differ, so each must match its own source only.
    x = r.states if source == "own" else r.emulated
    other = r.emulated if source == "own" else r.states
    for t in range(letter.steps):
        p_pred = x[:, t, :2] + 2 * x[:, t, 2:] + r.nominal[:, t]
        expected = taylor_delta(p_pred, letter.network.nodes, letter.controller.alpha)
        np.testing.assert_allclose(r.deltas[:, t], expected, atol=1e-12)
        if t >= 1:
            q_pred = other[:, t, :2] + 2 * other[:, t, 2:] + r.nominal[:, t]
            wrong = taylor_delta(q_pred, letter.network.nodes, letter.controller.alpha)
            assert np.abs(r.deltas[:, t] - wrong).max() > 1e-6


def test_filter_is_given_the_applied_input(letter):
    # With input knowledge "applied" the adversary's motion model uses pi + delta; "nominal"
    # gives it pi only. For a policy that changes its input the estimates must differ, and
    # the adversary that knows the applied input tracks far better.
    ctrl = letter.build_controller(alpha=4.5)
    applied = _roll(letter, ctrl)
    blind = _roll(letter.with_updates({"adversary.input_knowledge": "nominal"}), ctrl)
    err_applied = np.linalg.norm(applied.estimates[:, -1, :2] - applied.states[:, -1, :2], axis=1)
    err_blind = np.linalg.norm(blind.estimates[:, -1, :2] - blind.states[:, -1, :2], axis=1)
    assert err_blind.mean() > 3 * err_applied.mean()


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"runs": 0}, "runs"),
        ({"seed": -1}, "seed"),
        ({"self_localization_std": -1.0}, "self_localization_std"),
    ],
)
def test_bad_rollout_arguments(letter, kwargs, field):
    args = {"runs": 2, "seed": 0} | kwargs
    plant = letter.build_plant()
    with pytest.raises(ValidationError) as err:
        rollout(
            plant,
            letter.build_nominal(),
            letter.build_adversary(plant, particles=50),
            letter.build_start(),
            **args,
        )
    assert err.value.field == field


def test_results_do_not_depend_on_workers(letter):
    ctrl = letter.build_controller(alpha=2.0)
    serial = _roll(letter, ctrl, runs=29, chunk_runs=10, workers=1)
    threaded = _roll(letter, ctrl, runs=29, chunk_runs=10, workers=2)
    for name in ("states", "deltas", "estimates", "det_j"):
        np.testing.assert_array_equal(getattr(serial, name), getattr(threaded, name))


def test_extreme_alpha_stays_finite(letter):
    r = _roll(letter, letter.build_controller(alpha=1e6), runs=10)
    for name in ("states", "deltas", "estimates", "det_j"):
        assert np.all(np.isfinite(getattr(r, name))), name
    assert np.all(r.det_j >= 0)


def test_iteration_limit_is_reported_in_results(letter):
    ctrl = letter.build_controller(name="horizon", alpha=4.5, horizon=5, max_iter=1)
    r = _roll(letter, ctrl, runs=10)
    assert not r.converged.all()
    assert metrics.summary(r)["converged_fraction"] < 1.0
    assert np.all(np.isfinite(r.deltas))
