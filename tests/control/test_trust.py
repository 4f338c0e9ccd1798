"""What a reviewer must be able to trust: the emulated adversary, the bound, the RII setting,
the mission warning and the effort statistics (issue 8, items 3, 6, 7, 8 and 12)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from conftest import cli_subprocess
from locsec.config.scenario import letter_scenario
from locsec.core.fisher import det_fim, det_fim_pairwise
from locsec.sim import metrics
from locsec.sim.results import Rollout
from locsec.sim.rollout import rollout


@pytest.fixture(scope="module")
def emulations():
    scenario = letter_scenario()
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=400)
    ctrl = scenario.build_controller(alpha=4.5)
    start = scenario.build_start()
    return {
        mode: rollout(plant, ctrl, adversary, start, 200, 11, emulation=mode)
        for mode in ("independent", "oracle")
    }


def test_independent_emulation_is_the_default():
    assert letter_scenario().adversary.emulation == "independent"
    scenario = letter_scenario()
    plant = scenario.build_plant()
    result = rollout(
        plant,
        scenario.build_controller(alpha=1.0),
        scenario.build_adversary(plant, particles=50),
        scenario.build_start(),
        10,
        0,
    )
    assert result.emulation == "independent"
    assert not np.array_equal(result.emulated[:, 1:], result.estimates[:, 1:])


def test_oracle_emulation_is_the_adversarys_own_state(emulations):
    oracle = emulations["oracle"]
    np.testing.assert_array_equal(oracle.emulated, oracle.estimates)


def test_independent_emulation_is_a_separate_filter_of_the_same_accuracy(emulations):
    ind = emulations["independent"]
    adv_err = ind.estimates[:, 1:, :2] - ind.states[:, 1:, :2]
    emu_err = ind.emulated[:, 1:, :2] - ind.states[:, 1:, :2]
    # Same filter, same kind of information: the same accuracy (200 runs; within 25 %).
    ratio = np.sqrt(np.mean(emu_err**2, axis=(0, 2)) / np.mean(adv_err**2, axis=(0, 2)))
    assert np.all((ratio > 0.75) & (ratio < 1.33)), ratio
    # Different noise: its errors are not the adversary's (an oracle would give 1).
    corr = np.corrcoef(adv_err[:, -3:].ravel(), emu_err[:, -3:].ravel())[0, 1]
    assert corr < 0.6, corr


def test_decisions_follow_the_emulated_estimate():
    # The taylor step of eqs. (11)-(13) from the emulated estimate, at every step.
    scenario = letter_scenario()
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=200)
    ctrl = scenario.build_controller(alpha=1.0)
    result = rollout(plant, ctrl, adversary, scenario.build_start(), 10, 2)
    from locsec.control import taylor_delta

    for t in range(plant.steps):
        x = result.emulated[:, t]
        p_pred = x[:, :2] + 2 * x[:, 2:] + result.nominal[:, t]
        np.testing.assert_allclose(
            result.deltas[:, t], taylor_delta(p_pred, plant.network.nodes, 1.0), atol=1e-12
        )


def test_independent_emulation_simulates_ranges_from_the_agents_own_estimate():
    # With a poor own estimate (2 m), the agent's simulated ranges come from the wrong place,
    # so its emulation drifts from the truth; the adversary's filter is unaffected.
    scenario = letter_scenario()
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=300)
    ctrl = scenario.build_controller(alpha=0.0)  # deltas 0: the same states for both
    runs = [
        rollout(plant, ctrl, adversary, scenario.build_start(), 200, 4, self_localization_std=s)
        for s in (0.0, 2.0)
    ]
    np.testing.assert_array_equal(runs[0].states, runs[1].states)
    np.testing.assert_array_equal(runs[0].estimates, runs[1].estimates)

    def rmse(r):
        err = r.emulated[:, 3:, :2] - r.states[:, 3:, :2]
        return np.sqrt(np.mean(err**2))

    assert rmse(runs[1]) > 1.5 * rmse(runs[0])


def test_posterior_bound_uses_the_likelihoods_information(letter_plant):
    scenario = letter_scenario()
    states = rollout(
        letter_plant,
        scenario.build_nominal(),
        scenario.build_adversary(letter_plant, particles=50),
        scenario.build_start(),
        10,
        0,
    ).states
    std = [1.0, 1.0, 0.1, 0.1]
    plain = metrics.posterior_crb(states, letter_plant.network, letter_plant.dynamics, std)
    rich = scenario.with_updates({"network.rii": 100.0}).build_network()  # sigma still 1
    overridden = metrics.posterior_crb(states, rich, letter_plant.dynamics, std)
    np.testing.assert_allclose(overridden, plain, rtol=1e-12)
    wider = scenario.with_updates({"network.sigma": 2.0}).build_network()
    assert np.all(
        metrics.posterior_crb(states, wider, letter_plant.dynamics, std)[1:, 0, 0] > plain[1:, 0, 0]
    )


@pytest.mark.parametrize("std", [[1.0, 0.0, 0.1, 0.1], [1.0, 1.0, -0.1, 0.1], [1.0, 1.0, 0.1]])
def test_posterior_bound_needs_a_positive_prior(letter_plant, std):
    with pytest.raises(ValueError, match="prior_std"):
        metrics.posterior_crb(np.zeros((2, 3, 4)), letter_plant.network, letter_plant.dynamics, std)


def test_rii_max_is_the_letters_equal_information(rng):
    sigma = [1.0, 2.0, 0.5]
    scenario = letter_scenario().with_updates({"network.rii": "max", "network.sigma": sigma})
    network = scenario.build_network()
    np.testing.assert_allclose(network.rii, [4.0, 4.0, 4.0])  # 1 / 0.5^2
    np.testing.assert_allclose(network.sigma, sigma)  # the filter's likelihood is unchanged
    points = rng.uniform(-5, 15, (50, 2))
    # eq. (3) with one lambda for every node: lambda^2 sum_{i<j} sin^2(phi_j - phi_i).
    angles = np.arctan2(
        network.nodes[:, 1] - points[:, 1, None], network.nodes[:, 0] - points[:, 0, None]
    )
    pairs = [(i, j) for i in range(3) for j in range(i + 1, 3)]
    expected = 16.0 * sum(np.sin(angles[:, j] - angles[:, i]) ** 2 for i, j in pairs)
    np.testing.assert_allclose(network.det_fim(points), expected, rtol=1e-10)
    np.testing.assert_allclose(
        det_fim(points, network.nodes, network.rii),
        det_fim_pairwise(points, network.nodes, network.rii),
        rtol=1e-10,
    )


def _result_with_deltas(deltas):
    runs, steps = deltas.shape[:2]
    states = np.zeros((runs, steps + 1, 4))
    return Rollout(
        states=states,
        nominal=np.zeros_like(deltas),
        deltas=deltas,
        estimates=states.copy(),
        det_j=np.ones((runs, steps + 1)),
        converged=np.ones((runs, steps), bool),
        decision_seconds=np.zeros((1, steps)),
        controller="x",
        alpha=1.0,
    )


def test_effort_median_and_p90_beside_the_mean():
    deltas = np.zeros((10, 2, 2))
    deltas[:, 0, 0] = np.arange(10)  # efforts 0, 1, 4, ..., 81
    deltas[9, 1, 1] = 10.0  # one outlier run: 81 + 100
    efforts = [float(sum(v * v for v in run.ravel())) for run in deltas]
    s = metrics.summary(_result_with_deltas(deltas))
    assert s["effort"] == pytest.approx(sum(efforts) / 10)
    assert s["effort_median"] == pytest.approx((16 + 25) / 2)
    ordered = sorted(efforts)
    assert s["effort_p90"] == pytest.approx(ordered[8] + 0.1 * (ordered[9] - ordered[8]))


def test_final_offset_is_the_mean_distance_from_each_runs_nominal_twin():
    nominal = _result_with_deltas(np.zeros((4, 3, 2)))
    nominal.states[:, -1, :2] = [[1.0, 1.0], [3.0, 1.0], [1.0, 3.0], [3.0, 3.0]]  # mean (2, 2)
    other = _result_with_deltas(np.zeros((4, 3, 2)))
    other.states[:, -1, :2] = [[2.0, 5.0], [6.0, 2.0], [2.0, 2.0], [-1.0, 6.0]]
    # Run by run (common random numbers), not from the mean end: (1, 4), (3, 1), (1, -1), (-4, 3).
    paired = (np.hypot(1, 4) + np.hypot(3, 1) + np.hypot(1, -1) + 5.0) / 4
    assert metrics.final_offset(other, nominal) == pytest.approx(paired)
    assert metrics.nominal_path_length(nominal) == pytest.approx(np.sqrt(8.0))
    assert metrics.mission_warning("x", other, nominal) is not None  # 3 m > 25 % of 2.83 m


def test_mission_warning_threshold():
    nominal = _result_with_deltas(np.zeros((2, 3, 2)))
    nominal.states[:, :, 0] = np.arange(4)  # a 3 m straight path
    near = _result_with_deltas(np.zeros((2, 3, 2)))
    near.states[:, -1, :2] = [3.0, 0.7]  # 0.70 m < 0.75 m = 25 % of 3 m
    far = _result_with_deltas(np.zeros((2, 3, 2)))
    far.states[:, -1, :2] = [3.0, 0.8]
    assert metrics.FINAL_OFFSET_WARNING == 0.25
    assert metrics.mission_warning("near", near, nominal) is None
    text = metrics.mission_warning("far", far, nominal)
    assert "far" in text and "arrive_within" in text


def test_run_reports_final_offset_everywhere_and_warns(tmp_path):
    out = tmp_path / "run"
    proc = cli_subprocess(
        *("run", "letter", "--alphas", "0.05,4.5", "--runs", "10", "--particles", "100"),
        *("--no-figures", "--no-progress", "--out", out),
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    # Without a mission, leaving it is a known property of the letter: one summary note on
    # stdout, not a warning.
    assert "warning" not in proc.stderr
    notes = [line for line in proc.stdout.splitlines() if "note:" in line]
    assert len(notes) == 1 and "α=4.5" in notes[0] and "arrive_within" in notes[0]
    assert "α=0.05" not in notes[0]
    with open(out / "fig2.csv") as fh:
        rows = list(csv.DictReader(fh))
    offsets = {r["policy"] + (r["alpha"] or ""): float(r["final_offset"]) for r in rows}
    summary = json.loads((out / "summary.json").read_text())
    findings = summary["findings"]
    assert findings["taylor_alpha_4.5"]["final_offset"] == pytest.approx(offsets["taylor4.5"])
    assert findings["nominal"]["final_offset"] == pytest.approx(offsets["nominal"])
    small = findings["taylor_alpha_0.05"]["final_offset"]
    assert offsets["taylor4.5"] > 0.25 * findings["nominal_path_length"] > small
    assert findings["warnings"] == [] and len(findings["notes"]) == 1
