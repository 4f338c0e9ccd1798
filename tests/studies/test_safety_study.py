"""The safety study's logic (docs/safety_study.py) and the keep-out zones in the figures."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import SimpleNamespace

import matplotlib.pyplot as plt
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.patches import Circle
from matplotlib.patches import Polygon as PolygonPatch

from locsec import studies as experiments
from locsec.config.scenario import load_scenario
from locsec.models.safety import Safety
from locsec.models.zones import Disc, Polygon
from locsec.output import plotting, report

ROOT = Path(__file__).resolve().parents[2]


def _study():
    spec = importlib.util.spec_from_file_location("safety_study", ROOT / "docs/safety_study.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


study = _study()


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


# -- entry counts and the margin search -------------------------------------------------------
def test_entry_counts_count_runs_not_zones_and_the_band_includes_entries():
    clearance = np.array(
        [
            [0.5, 2.0],  # clear of both
            [-0.1, -0.3],  # inside both: one run
            [0.05, 3.0],  # in the band of the first
            [0.1, 0.2],  # exactly at the margin: not in the band
            [1.0, -0.01],  # inside the second
        ]
    )
    got = study.entry_counts(clearance, 0.1)
    assert got == {"runs": 5, "entries": 2, "in_band": 3, "min_clearance": -0.3}


@settings(max_examples=60)
@given(
    st.lists(
        st.lists(st.floats(-2, 2, allow_nan=False), min_size=2, max_size=2),
        min_size=1,
        max_size=30,
    ),
    st.floats(0, 1),
)
def test_entry_counts_match_a_loop_over_runs(rows, margin):
    entries = sum(any(c < 0 for c in row) for row in rows)
    band = sum(any(c < margin for c in row) for row in rows)
    got = study.entry_counts(np.array(rows), margin)
    assert (got["entries"], got["in_band"]) == (entries, band)
    assert got["min_clearance"] == min(min(row) for row in rows)


def test_smallest_safe_margin_on_a_grid():
    grid = [0.0, 0.02, 0.05, 0.1, 0.2]
    assert study.smallest_safe_margin(grid, [5, 3, 0, 0, 0]) == {
        "margin": 0.05,
        "from_on": 0.05,
        "at_smallest": False,
    }
    # Entries again at a larger margin: the first zero, and where zeros hold from on.
    assert study.smallest_safe_margin(grid, [5, 0, 1, 0, 0]) == {
        "margin": 0.02,
        "from_on": 0.1,
        "at_smallest": False,
    }
    # The grid's smallest already suffices; the order of the grid does not matter.
    assert study.smallest_safe_margin([0.2, 0.0, 0.1], [0, 0, 0]) == {
        "margin": 0.0,
        "from_on": 0.0,
        "at_smallest": True,
    }
    assert study.smallest_safe_margin([0.1, 0.0], [2, 4]) == {
        "margin": None,
        "from_on": None,
        "at_smallest": False,
    }
    with pytest.raises(ValueError):
        study.smallest_safe_margin([0.1], [1, 2])


@settings(max_examples=60)
@given(st.lists(st.integers(0, 3), min_size=1, max_size=8))
def test_smallest_safe_margin_against_brute_force(counts):
    grid = [0.05 * k for k in range(len(counts))]
    got = study.smallest_safe_margin(grid[::-1], counts[::-1])
    zeros = [m for m, n in zip(grid, counts, strict=True) if n == 0]
    assert got["margin"] == (min(zeros) if zeros else None)
    holds = [m for k, m in enumerate(grid) if all(n == 0 for n in counts[k:])]
    assert got["from_on"] == (min(holds) if holds else None)


def test_paired_differences_against_a_direct_computation():
    rng = np.random.default_rng(1)
    runs, steps = 40, 5

    def fake(shift: float) -> SimpleNamespace:
        states = rng.normal(size=(runs, steps + 1, 4))
        estimates = states + shift * rng.normal(size=states.shape)
        return SimpleNamespace(
            det_j=rng.gamma(2.0, size=(runs, steps + 1)), states=states, estimates=estimates
        )

    a, b = fake(0.5), fake(0.8)
    got = study.paired_differences(a, b)
    sums = a.det_j.sum(axis=1) - b.det_j.sum(axis=1)
    assert got["sum_det_j"] == pytest.approx(sums.mean())
    assert got["sum_det_j_se"] == pytest.approx(np.std(sums, ddof=1) / np.sqrt(runs))
    ea = np.linalg.norm(a.estimates[:, -1, :2] - a.states[:, -1, :2], axis=1)
    eb = np.linalg.norm(b.estimates[:, -1, :2] - b.states[:, -1, :2], axis=1)
    rmse_a, rmse_b = np.sqrt(np.mean(ea**2)), np.sqrt(np.mean(eb**2))
    assert got["final_rmse"] == pytest.approx(rmse_a - rmse_b)
    # The delta-method SE against the jackknife of the RMSE difference.
    leave = np.array(
        [
            np.sqrt(np.mean(np.delete(ea, k) ** 2)) - np.sqrt(np.mean(np.delete(eb, k) ** 2))
            for k in range(runs)
        ]
    )
    jack = np.sqrt((runs - 1) / runs * np.sum((leave - leave.mean()) ** 2))
    assert got["final_rmse_se"] == pytest.approx(jack, rel=0.1)


# -- the stored results and their rendering -------------------------------------------------
def _stored() -> dict:
    path = study.RESULTS / "safety.json"
    if not path.exists():
        pytest.skip("docs/results/safety.json not written yet (python docs/safety_study.py)")
    return json.loads(path.read_text(encoding="utf-8"))


def test_stored_results_are_consistent_and_rendered_from_the_numbers():
    data = _stored()
    s = data["settings"]
    assert s["margins"] == sorted(s["margins"])
    for row in data["margins"]:
        counts = [c["entries"] for c in row["grid"]]
        assert [c["margin"] for c in row["grid"]] == s["margins"]
        assert study.smallest_safe_margin(s["margins"], counts)["margin"] == row["margin"]
        assert all(c["in_band"] >= c["entries"] for c in row["grid"])
    for e in data["entries"].values():
        assert e["in_band"] >= e["entries"] and (e["entries"] > 0) == (e["min_clearance"] < 0)
    text = study.render_safety(data)
    first = next(iter(data["entries"]))
    data["entries"][first]["min_clearance"] += 0.001
    assert study.render_safety(data) != text
    data["secrecy"][first]["with"]["sum_det_j"] += 0.01
    assert study.render_safety(data) != study.render_safety(_stored())


# -- the zones in the figures -----------------------------------------------------------------
def _patches(fig) -> list:
    return list(fig.axes[0].patches)


def test_trajectory_figure_draws_a_hatched_disc_and_its_dashed_margin():
    safety = Safety((Disc((5.0, 5.0), 1.0),), margin=0.25)
    xy = np.stack([np.linspace(0, 10, 11)] * 2, axis=1)
    fig = plotting.trajectory_figure({"nominal": xy}, [[0, 1], [3, 4]], safety=safety)
    circles = [p for p in _patches(fig) if isinstance(p, Circle)]
    zone = [c for c in circles if c.get_hatch()]
    margin = [c for c in circles if not c.get_hatch()]
    assert len(zone) == 1 and len(margin) == 1
    assert zone[0].center == (5.0, 5.0) and zone[0].radius == 1.0
    assert zone[0].get_fill()
    assert margin[0].radius == pytest.approx(1.25) and not margin[0].get_fill()
    assert margin[0].get_linestyle() == "--"
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert "keep-out zone" in labels and "margin 0.25 m" in labels
    # Without safety (or without zones) nothing is drawn.
    bare = plotting.trajectory_figure({"nominal": xy}, [[0, 1]], safety=Safety(speed_max=2.0))
    assert not [p for p in _patches(bare) if isinstance(p, Circle | PolygonPatch)]


def test_trajectory_figure_draws_a_polygon_and_its_grown_outline():
    square = Polygon(np.array([[2.0, 2.0], [4.0, 2.0], [4.0, 3.0], [2.0, 3.0]]))
    safety = Safety((square,), margin=0.3)
    xy = np.zeros((3, 2))
    fig = plotting.trajectory_figure({"nominal": xy}, [[0, 1]], safety=safety)
    polys = [p for p in _patches(fig) if isinstance(p, PolygonPatch)]
    zone = [p for p in polys if p.get_hatch()]
    outline = [p for p in polys if not p.get_hatch()]
    assert len(zone) == 1 and len(outline) == 1
    np.testing.assert_allclose(zone[0].get_xy()[:4], square.vertices)
    # Every outline point is at distance margin from the polygon (its signed distance).
    pts = outline[0].get_xy()
    np.testing.assert_allclose(square.signed_distance(pts), 0.3, atol=1e-12)
    assert outline[0].get_linestyle() == "--"


@settings(max_examples=30)
@given(st.integers(3, 9), st.floats(0.01, 2.0), st.integers(0, 10_000))
def test_margin_outline_is_at_the_margin_and_closes_around(n, margin, seed):
    rng = np.random.default_rng(seed)
    angle = np.sort(rng.uniform(0, 2 * np.pi, n))
    if np.min(np.diff(np.r_[angle, angle[0] + 2 * np.pi])) < 0.05:
        return  # nearly repeated vertices
    poly = Polygon(np.stack([np.cos(angle), 2 * np.sin(angle)], axis=1))
    pts = plotting.margin_outline(poly.vertices, margin)
    np.testing.assert_allclose(poly.signed_distance(pts), margin, atol=1e-9)
    # It goes once around: the winding of the outline about the polygon's centroid is 1.
    rel = pts - poly.vertices.mean(axis=0)
    turn = np.diff(np.unwrap(np.arctan2(rel[:, 1], rel[:, 0])))
    assert (np.sum(turn) + np.arctan2(*_cross_dot(rel[-1], rel[0]))) == pytest.approx(2 * np.pi)


def _cross_dot(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    return float(a[0] * b[1] - a[1] * b[0]), float(a @ b)


def test_run_figures_of_the_keep_out_scenario_show_the_zone(monkeypatch, tmp_path):
    scenario = load_scenario(ROOT / "scenarios/keep_out.toml")
    exp = experiments.run_experiment(scenario, runs=2, particles=20)
    seen = {}
    real = plotting.trajectory_figure

    def spy(*args, **kwargs):
        fig = real(*args, **kwargs)
        seen["fig"] = fig
        return fig

    monkeypatch.setattr(plotting, "trajectory_figure", spy)
    report._write_figures(exp, tmp_path)
    zones = [p for p in seen["fig"].axes[0].patches if isinstance(p, Circle) and p.get_hatch()]
    assert [(z.center, z.radius) for z in zones] == [((5.0, 5.0), 1.0)]
