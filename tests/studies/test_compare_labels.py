"""Compare's rows are labelled by what ran (issue 19): the controller that produced each row
says its objective, target, horizon and box, never the command line's lists."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import HORIZON_TEXT, TAYLOR_TEXT
from locsec import studies as experiments
from locsec.config.scenario import letter_scenario, parse_scenario
from locsec.errors import ValidationError
from locsec.sim import metrics
from locsec.studies import COMPARE_COLUMNS


@pytest.fixture(scope="module")
def posterior_scenario():
    return letter_scenario().with_updates(
        {
            "controller.name": "horizon",
            "controller.options": {"horizon": 3, "objective": "posterior", "target": "mean"},
            "monte_carlo.runs": 10,
            "adversary.particles": 50,
        }
    )


@pytest.fixture(scope="module")
def comparison(posterior_scenario):
    return experiments.compare(
        posterior_scenario,
        controllers=("taylor", "horizon"),
        alphas=(1.0,),
        horizons=(3,),
        horizon_d_max=(math.inf,),
        horizon_alphas=(),
        objectives=("det_j", "posterior"),
        posterior_alphas=(30.0,),
    )


def _rows(cmp):
    return [dict(zip(COMPARE_COLUMNS, r, strict=True)) for r in cmp.rows()]


def test_det_j_rows_run_det_j_although_the_scenario_says_posterior(comparison, posterior_scenario):
    rows = _rows(comparison)
    det_j = [r for r in rows if r["controller"] == "horizon" and r["objective"] == "det_j"]
    posterior = [r for r in rows if r["controller"] == "horizon" and r["objective"] == "posterior"]
    assert len(det_j) == 1 and len(posterior) == 1
    assert det_j[0]["target"] is None and posterior[0]["target"] == "mean"
    # The det_j row is the det_j controller: the same rollout as one built directly.
    sc = posterior_scenario
    plant = sc.build_plant()
    direct = experiments.scenario_roller(sc, workers=1)(
        sc.build_controller(alpha=1.0, horizon=3, objective="det_j")
    )
    assert direct.controller_options["objective"] == "det_j"
    assert det_j[0]["sum_det_j"] == pytest.approx(metrics.summary(direct)["sum_det_j"], rel=1e-12)
    result = comparison.results[("horizon", 3, math.inf, "det_j")][1.0]
    assert result.controller_options["objective"] == "det_j"
    assert plant.network.n_nodes == 3
    # Labels: the det_j row does not show the scenario's objective or target it does not read.
    assert "posterior" not in comparison.label("horizon", 3, math.inf, "det_j")
    assert "target=mean" in comparison.label("horizon", 3, math.inf, "posterior")
    # taylor has no objective option: det_j, no target.
    taylor = [r for r in rows if r["controller"] == "taylor"]
    assert taylor and all(r["objective"] == "det_j" and r["target"] is None for r in taylor)


def test_per_run_effort_columns(comparison):
    rows = _rows(comparison)
    nominal = next(r for r in rows if r["controller"] == "nominal")
    assert nominal["deviation"] == 0.0
    for r in rows:
        assert r["deviation"] >= r["final_offset"] - 1e-12 or r["deviation"] >= 0
        assert math.isnan(r["arrived"])  # the letter's scenario has no mission radius
        assert r["deviation_p90"] >= 0.0


def test_one_run_has_no_standard_error():
    sc = letter_scenario().with_updates({"monte_carlo.runs": 1, "adversary.particles": 30})
    cmp = experiments.compare(
        sc,
        controllers=("taylor",),
        alphas=(1.0,),
        horizons=(3,),
        horizon_d_max=(math.inf,),
        horizon_alphas=(),
    )
    for r in _rows(cmp):
        for key in ("final_rmse_se", "mean_rmse_se", "sum_det_j_se", "final_pcrb_se"):
            assert np.isnan(r[key]), (key, r[key])


def test_a_row_reports_the_rollouts_own_options_not_its_key(comparison):
    """A hand-built comparison whose rollout ran the posterior objective under a det_j key:
    the row says posterior (the label follows the rollout, the key is only a grouping)."""
    from dataclasses import replace

    from locsec.studies import Comparison

    key = ("horizon", 3, math.inf, "det_j")
    ran = comparison.results[("horizon", 3, math.inf, "posterior")][30.0]
    cmp = Comparison(comparison.scenario, comparison.nominal, comparison.random, {key: {30.0: ran}})
    (row,) = [r for r in _rows(cmp) if r["controller"] == "horizon"]
    assert row["objective"] == "posterior" and row["target"] == "mean"
    relabelled = replace(ran, controller_options={**ran.controller_options, "horizon": 7})
    cmp = Comparison(
        comparison.scenario, comparison.nominal, comparison.random, {key: {1.0: relabelled}}
    )
    (row,) = [r for r in _rows(cmp) if r["controller"] == "horizon"]
    assert row["horizon"] == 7


def test_compare_other_controllers_ignore_the_scenarios_options():
    """compare once passed the scenario's controller options to every controller, so "exact" of a
    horizon scenario ran with other settings than "exact" of a taylor scenario."""
    from locsec import studies as experiments

    args = (["exact"], [1.0], [2], [float("inf")])
    rows = {}
    for name, text in (("horizon", HORIZON_TEXT), ("taylor", TAYLOR_TEXT)):
        cmp = experiments.compare(parse_scenario(text), *args, horizon_alphas=())
        timed = experiments.COMPARE_COLUMNS.index("decision_us")  # a measured time
        rows[name] = [r[:timed] + r[timed + 1 :] for r in cmp.rows() if r[0] == "exact"]
        assert cmp.label("exact", None) == "exact"
    # "exact" ran with its defaults both times (NaN-aware: arrival is NaN without a mission)
    np.testing.assert_equal(rows["horizon"], rows["taylor"])


def test_compare_refuses_a_posterior_objective_no_listed_controller_has():
    """compare once skipped a posterior objective silently when no listed controller had one."""
    with pytest.raises(ValidationError) as err:
        experiments.compare(letter_scenario(), controllers=("taylor",), objectives=("posterior",))
    assert err.value.field == "objectives"
