"""Other adversaries watching the same runs, the smoothed track, and compare across them
(issue 10, items 4 and 5)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from locsec import studies as experiments
from locsec.adversary import AdversaryFilter, ParticleFilter
from locsec.config.scenario import letter_scenario
from locsec.errors import ValidationError
from locsec.sim import metrics
from locsec.sim.rollout import observe, rollout


@pytest.fixture(scope="module")
def letter():
    scenario = letter_scenario().with_updates({"monte_carlo.runs": 12, "adversary.particles": 300})
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant)
    ctrl = scenario.build_controller(name="taylor", alpha=2.0)
    result = rollout(plant, ctrl, adversary, scenario.build_start(), runs=12, seed=3)
    return scenario, plant, adversary, result


def test_the_same_adversary_watching_again_gives_the_same_estimates(letter):
    _, plant, adversary, result = letter
    again = observe(result, plant, adversary, seed=3)
    np.testing.assert_array_equal(again.estimates, result.estimates)
    np.testing.assert_array_equal(again.covariances, result.covariances)
    np.testing.assert_array_equal(again.smoothed, result.smoothed)
    # Another seed draws other particles: not the same estimates.
    other = observe(result, plant, adversary, seed=4)
    assert not np.array_equal(other.estimates, result.estimates)


def test_recorded_covariances_and_ranges_are_the_filters(letter):
    _, plant, _, result = letter
    assert result.ranges.shape == (12, 10, 3)
    # The ranges are eq. (1) at the true positions: their noise has the letter's unit std.
    noise = result.ranges - plant.network.ranges(result.states[:, 1:, :2])
    assert abs(noise.std() - 1.0) < 0.15
    # Covariances symmetric PSD; the prior's position variance is prior_std^2.
    cov = result.covariances
    np.testing.assert_allclose(cov, np.swapaxes(cov, -1, -2), atol=1e-12)
    assert np.linalg.eigvalsh(cov).min() > -1e-12
    np.testing.assert_allclose(
        np.diagonal(cov[:, 0], axis1=-2, axis2=-1).mean(0)[:2], 1.0, rtol=0.2
    )


def test_input_knowledge_watchers_differ_and_nominal_knowledge_is_worse(letter):
    scenario, plant, _, result = letter
    nominal = observe(result, plant, experiments.watching_adversary(scenario, "nominal"), 3)
    applied = metrics.summary(result)
    assert nominal.adversary == "nominal+rbpf"  # the scenario's filter, nominal inputs
    # taylor alpha=2 moves the agent off the nominal schedule: an adversary that assumes the
    # nominal input loses track.
    assert metrics.summary(nominal)["final_rmse"] > 2 * applied["final_rmse"]
    np.testing.assert_array_equal(nominal.states, result.states)


def test_smoothed_track_ends_at_the_filtered_estimate_and_helps_on_average(letter):
    _, _, _, result = letter
    np.testing.assert_allclose(result.smoothed[:, -1], result.estimates[:, -1], atol=1e-12)
    s = metrics.summary(result)
    assert s["smoothed_rmse"] < s["mean_rmse"]
    assert s["smoothed_rmse_se"] > 0


def test_rbpf_watcher_is_close_to_the_bootstrap_filter(letter):
    scenario, plant, _, result = letter
    rb = observe(result, plant, experiments.watching_adversary(scenario, "bootstrap"), 3)
    assert rb.adversary == "applied" and result.adversary == "applied+rbpf"
    a, b = metrics.summary(result), metrics.summary(rb)
    assert abs(a["final_rmse"] - b["final_rmse"]) < 4 * (a["final_rmse_se"] + b["final_rmse_se"])


def test_observe_needs_recorded_ranges(letter):
    _, plant, adversary, result = letter
    with pytest.raises(ValidationError, match="ranges"):
        observe(dataclasses.replace(result, ranges=None), plant, adversary, 3)


def test_compare_across_objectives_and_adversaries():
    scenario = letter_scenario().with_updates({"adversary.particles": 200})
    cmp = experiments.compare(
        scenario,
        controllers=("taylor", "horizon"),
        alphas=(1.0,),
        horizons=(3,),
        horizon_d_max=(np.inf,),
        horizon_alphas=(),
        runs=10,
        objectives=("det_j", "posterior"),
        adversaries=("applied", "nominal", "smoother"),
        posterior_alphas=(20.0,),
    )
    rows = [dict(zip(experiments.COMPARE_COLUMNS, r, strict=True)) for r in cmp.rows()]
    # nominal, random, taylor, horizon det_j, horizon posterior: for each of 3 adversaries.
    assert len(rows) == 5 * 3
    assert {r["adversary"] for r in rows} == {"applied", "nominal", "smoother"}
    posterior = [r for r in rows if r["objective"] == "posterior"]
    assert len(posterior) == 3 and all(r["controller"] == "horizon" for r in posterior)
    by = {(r["controller"], r["objective"], r["adversary"]): r for r in rows}
    # Common random numbers: the same runs for every adversary (det J, chi identical).
    for key in (("taylor", "det_j"), ("horizon", "posterior")):
        assert by[(*key, "applied")]["sum_det_j"] == by[(*key, "nominal")]["sum_det_j"]
        assert by[(*key, "applied")]["chi"] == by[(*key, "smoother")]["chi"]
    # The smoother's final estimate is the filter's; its path error is the smoothed one.
    for key in (("taylor", "det_j"), ("nominal", None)):
        applied, smoother = by[(*key, "applied")], by[(*key, "smoother")]
        assert smoother["final_rmse"] == pytest.approx(applied["final_rmse"], rel=1e-9)
        assert smoother["mean_rmse"] == pytest.approx(applied["smoothed_rmse"], rel=1e-9)
    pareto = experiments.pareto_dominance(cmp)
    assert set(pareto["final_rmse"]) == {"applied", "nominal", "smoother"}


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"objectives": ("det_j", "entropy")}, "objectives[1]"),
        ({"adversaries": ("oracle",)}, "adversaries[0]"),
        ({"adversaries": ()}, "adversaries"),
        ({"posterior_alphas": (float("nan"),)}, "posterior_alphas[0]"),
    ],
)
def test_compare_rejects_unknown_objectives_and_adversaries(kwargs, field):
    with pytest.raises(ValidationError) as info:
        experiments.compare(letter_scenario(), runs=1, **kwargs)
    assert info.value.field == field


def test_watching_adversary_kinds():
    scenario = letter_scenario()
    for name in ("applied", "nominal", "none"):
        watcher = experiments.watching_adversary(scenario, name)
        assert isinstance(watcher, AdversaryFilter) and watcher.input_knowledge == name
    assert experiments.watching_adversary(scenario, "smoother").input_knowledge == "applied"
    assert type(experiments.watching_adversary(scenario, "rbpf")).__name__ == (
        "RaoBlackwellisedFilter"
    )
    assert type(experiments.watching_adversary(scenario, "bootstrap")) is ParticleFilter


def test_scenario_filter_setting_builds_the_rao_blackwellised_filter():
    from locsec.adversary import RaoBlackwellisedFilter

    scenario = letter_scenario()  # the default: Rao-Blackwellised
    assert isinstance(scenario.build_adversary(), RaoBlackwellisedFilter)
    boot = scenario.with_updates({"adversary.filter": "bootstrap"})
    assert not isinstance(boot.build_adversary(), RaoBlackwellisedFilter)
    with pytest.raises(ValidationError) as info:
        letter_scenario().with_updates({"adversary.filter": "kalman"})
    assert "adversary.filter" in str(info.value)
    with pytest.raises(ValidationError) as info:
        scenario.with_updates({"adversary.kernel": "fortran"})
    assert "adversary.kernel" in str(info.value)
