"""Experiments: tables and findings of a small run; the letter's claims and convergence (slow)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from locsec import checks
from locsec import store as io
from locsec import studies as experiments
from locsec.config.scenario import (
    letter_scenario,
    parse_scenario_data,
)
from locsec.errors import ValidationError
from locsec.output import report
from locsec.sim import metrics


@pytest.fixture(scope="module")
def small():
    return experiments.reproduce(runs=6, seed=1, particles=80)


def test_tables(small):
    rows = small.fig2_rows()
    assert len(rows) == 4 * 11
    assert rows[0][:3] == ("nominal", None, 0)
    fig3 = small.fig3_rows()
    assert [r[0] for r in fig3] == [1.0, 2.0, 3.0, 4.0, 5.0]
    for alpha, psi, chi, offset, deviation, deviation_p90, arrived in fig3:
        result = small.secrecy[alpha]
        assert psi == pytest.approx(metrics.psi(small.nominal, result))
        assert chi == pytest.approx(metrics.chi(small.nominal, result))
        # Per run, against the nominal run of the same random numbers (its twin).
        gap = np.linalg.norm(result.states[..., :2] - small.nominal.states[..., :2], axis=-1)
        assert offset == pytest.approx(np.mean(gap[:, -1]))
        assert deviation == pytest.approx(np.mean(gap.max(axis=1)))
        assert deviation_p90 == pytest.approx(np.percentile(gap.max(axis=1), 90))
        assert math.isnan(arrived)  # the letter has no mission radius: arrival is undefined


def test_written_files(small, tmp_path):
    written = report.write_experiment(small, tmp_path, figures=False)
    assert {p.name for p in written} == {
        "fig2.csv",
        "fig3.csv",
        "summary.json",
        "timing.json",
        "trajectories.csv",
        "manifest.json",
    }
    assert {p.name for p in tmp_path.iterdir()} == {p.name for p in written}
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["scenario"]["adversary"]["particles"] == 80
    assert summary["findings"]["fig3"]["alpha"] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert not list(tmp_path.glob("*.tmp"))


def test_the_fig2_rollouts_are_handed_over_before_the_other_alphas_run(small, tmp_path):
    """``early`` gets nominal, random and the Fig. 2 alphas alone, before any other alpha rolls
    out; queued in a figure pool then, those figures are the bytes drawn at the end."""
    from locsec.output.figure_pool import FigurePool

    done, seen = [0], []

    def early(partial):
        seen.append((done[0], list(partial.secrecy), partial.fig3_alphas))

    exp = experiments.run_experiment(
        small.scenario,
        (4.5,),
        (1.0, 4.5, 5.0),
        progress=lambda n: done.__setitem__(0, done[0] + n),
        early=early,
    )
    assert seen == [(3 * 6, [4.5], ())]  # after 3 rollouts of 6 runs, with no Fig. 3 yet
    assert list(exp.secrecy) == [4.5, 1.0, 5.0] and done[0] == 5 * 6
    fig2_only = experiments.Experiment(
        small.scenario, exp.nominal, exp.random, {4.5: exp.secrecy[4.5]}, (4.5,), ()
    )
    with FigurePool(workers=2) as pool:
        report.early_figures(pool)(fig2_only)
        assert pool.queued == {"fig2a", "fig2b", "error"}
        early_files = report.write_experiment(exp, tmp_path / "early", pool=pool)
    late_files = report.write_experiment(exp, tmp_path / "late", pool=FigurePool(workers=0))
    assert [p.name for p in early_files] == [p.name for p in late_files]
    for name in ("fig2a.png", "fig2b.pdf", "error.png", "fig3.png"):
        assert (tmp_path / "early" / name).read_bytes() == (tmp_path / "late" / name).read_bytes()


def test_overrides_are_validated():
    """One ValidationError naming the field (``Exception`` would also pass on a crash)."""
    with pytest.raises(ValidationError, match=r"^adversary\.particles = 0"):
        experiments.run_experiment(letter_scenario(), particles=0)


@pytest.mark.slow
def test_letter_claims_at_defaults():
    """Section IV at the defaults (100 runs, seed 0): what holds, measured (see the README)."""
    exp = experiments.reproduce()
    found = exp.findings()
    nominal = metrics.mean_det_j(exp.nominal)
    expected = [0.447, 0.447, 0.527, 0.776, 1.660, 1.000, 2.000, 0.995, 0.461, 0.335, 0.242]
    np.testing.assert_allclose(nominal, expected, atol=0.02)
    # alpha = 4.5 lowers mean det J below nominal on most steps.
    assert found["taylor_alpha_4.5"]["steps_below_nominal"] >= 7
    # psi and chi grow with alpha (Fig. 3).
    assert found["fig3"]["psi_increasing"] and found["fig3"]["chi_increasing"]
    # alpha = 1 ends above nominal, as the letter's Fig. 2(b) shows.
    det1 = metrics.mean_det_j(exp.secrecy[1.0])
    assert det1[7] > nominal[7]


def test_particle_convergence_rows_are_the_rollouts_differences():
    # Fast check of the convergence experiment against two rollouts computed here.
    from locsec.sim.rollout import rollout

    rows = experiments.particle_convergence((30, 60), runs=10, seed=3, alpha=2.0)
    assert [r["particles"] for r in rows] == [30, 60] and "max_change_det_j" not in rows[0]
    scenario = letter_scenario().with_updates({"monte_carlo.runs": 10, "monte_carlo.seed": 3})
    plant, start = scenario.build_plant(), scenario.build_start()
    ctrl = scenario.build_controller(alpha=2.0)
    runs = [
        rollout(plant, ctrl, scenario.build_adversary(plant, particles=n), start, 10, 3)
        for n in (30, 60)
    ]
    det = [metrics.mean_det_j(r) for r in runs]
    np.testing.assert_array_equal(rows[0]["mean_det_j"], det[0])
    change = np.abs(det[1] - det[0])
    sem = metrics.sem_det_j(runs[1])
    assert rows[1]["max_change_det_j"] == pytest.approx(change.max(), rel=1e-12)
    assert rows[1]["max_sem_det_j"] == pytest.approx(sem.max(), rel=1e-12)
    assert rows[1]["max_change_over_sem"] == pytest.approx((change[1:] / sem[1:]).max(), rel=1e-12)
    assert rows[1]["rmse"] == pytest.approx(metrics.adversary_rmse(runs[1]), rel=1e-12)


@pytest.mark.slow
def test_default_particle_count_has_converged():
    # The README's "Particle count": with the default Rao-Blackwellised filter, doubling N from
    # the default moves the Fig. 2(b) means by less than their MC standard error for every seed
    # of its table (0, 1, 2) at both alpha, and the default is the first such count (doubling
    # from half of it fails somewhere).
    n = letter_scenario().adversary.particles
    assert n == 2000 and letter_scenario().adversary.filter == "rbpf"
    from_half = []
    for seed in (0, 1, 2):
        for alpha in (1.0, 4.5):
            rows = experiments.particle_convergence(
                (n // 2, n, 2 * n), runs=100, seed=seed, alpha=alpha
            )
            assert rows[2]["max_change_over_sem"] < 1.0, (seed, alpha, rows[2])
            from_half.append(rows[1]["max_change_over_sem"])
    assert max(from_half) >= 1.0, from_half


@st.composite
def extreme_scenarios(draw):
    """Scenarios whose numbers sit at the corners of their bounds."""

    def corner(kind, typical):
        bound = checks.BOUNDS[kind]
        return draw(st.sampled_from([bound.lo, bound.hi, typical]))

    n = draw(st.integers(1, 3))
    nodes = [[corner("coordinate", 1.0 + k), corner("coordinate", 2.0 * k)] for k in range(n)]
    if len({tuple(q) for q in nodes}) < n:
        nodes = [[float(k), 3.0 * k] for k in range(n)]
    start = [corner("coordinate", 0.0) for _ in range(4)]
    assume(start[:2] not in nodes)  # a start on a node is refused (tests/config/test_start_on_node)
    doc = {
        "steps": draw(st.integers(1, 4)),
        "start": start,
        "network": {"nodes": nodes, "sigma": corner("sigma", 1.0)},
        "dynamics": {"dt": corner("dt", 1.0), "q": draw(st.sampled_from([0.0, 1e-4, 1e6]))},
        "adversary": {
            "particles": 16,
            "prior_std": [corner("std", 1.0)] * 4,
            "roughening": corner("std", 0.0),
            "input_knowledge": draw(st.sampled_from(["applied", "nominal", "none"])),
            "filter": draw(st.sampled_from(["rbpf", "bootstrap"])),
            "unknown_input_std": corner("std", 0.5),
        },
        "controller": {
            "name": draw(st.sampled_from(["taylor", "exact", "horizon"])),
            "alpha": corner("alpha", 1.0),
            "d_max": corner("d_max", math.inf),
        },
        "random": {"mean": [corner("input", 0.0)] * 2, "variance": [corner("variance", 0.1)] * 2},
        "monte_carlo": {"runs": 2, "self_localization_std": corner("std", 0.0)},
    }
    if doc["adversary"]["roughening"] != 0:  # roughening is a bootstrap-filter setting
        doc["adversary"]["filter"] = "bootstrap"
    if draw(st.booleans()):
        doc["nominal"] = {"schedule": [{"start": 0, "u": [corner("input", 0.5)] * 2}]}
    else:
        doc["nominal"] = {
            "kind": "waypoints",
            "waypoints": [[corner("coordinate", 5.0)] * 2],
            "arrive_by": [1],
            "gain": corner("gain", 0.3),
            "damping": corner("gain", 0.8),
            "u_max": corner("u_max", 2.0),
        }
    return doc


@settings(max_examples=30)
@given(extreme_scenarios(), st.sampled_from([0.0, 1.0, 1e6]))
def test_numbers_within_the_bounds_give_finite_results(doc, alpha):
    """Numbers at the corners of their bounds once gave NaN or infinity in the results: the bounds
    are set so that every accepted value gives finite numbers."""
    scenario = parse_scenario_data(doc)
    exp = experiments.run_experiment(scenario, None, (alpha,))
    io.check_finite_rows("fig2.csv", experiments.FIG2_COLUMNS, exp.fig2_rows())
    io.check_finite_rows("fig3.csv", experiments.FIG3_COLUMNS, exp.fig3_rows())
    io.check_finite_data("summary.json", exp.findings())
