"""The figures' content, read back from the matplotlib objects (not from pixels)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse

from locsec import studies as experiments
from locsec.config.scenario import letter_scenario
from locsec.output import plotting, report

T = 10
R = 20


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _legend_texts(ax: Any) -> list[str]:
    legend = ax.get_legend()
    assert legend is not None
    return [t.get_text() for t in legend.get_texts()]


def _runs(rng: np.random.Generator, drift: tuple[float, float]) -> np.ndarray:
    steps = np.arange(T + 1)[None, :, None] * np.asarray(drift)
    return steps + rng.normal(scale=0.3, size=(R, T + 1, 2)) * np.arange(T + 1)[None, :, None]


def test_trajectory_figure_marks_start_end_and_the_spread_of_the_runs() -> None:
    rng = np.random.default_rng(0)
    runs = {"nominal": _runs(rng, (1.0, 1.0)), "taylor α=1": _runs(rng, (1.0, -0.5))}
    means = {k: v.mean(axis=0) for k, v in runs.items()}
    fig = plotting.trajectory_figure(means, [[5, 3], [5, 10]], runs=runs)
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    by_label = {line.get_label(): line for line in ax.lines}
    start, end = by_label["start (t = 0)"], by_label[f"end (t = {T})"]
    assert start.get_marker() == "s" and end.get_marker() == "X"
    np.testing.assert_allclose(np.column_stack(start.get_data()), [means["nominal"][0]])
    np.testing.assert_allclose(np.column_stack(end.get_data()), [m[-1] for m in means.values()])
    # A 1-sigma ellipse of the position at every step after the (random) start, per policy.
    ellipses = [p for p in ax.patches if isinstance(p, Ellipse)]
    assert len(ellipses) == 2 * (T + 1)
    last = ellipses[T]  # the nominal's at t = T: centred on the mean, sized by the spread
    np.testing.assert_allclose(last.center, means["nominal"][-1])
    sd = np.sqrt(np.linalg.eigvalsh(np.cov(runs["nominal"][:, -1], rowvar=False)))
    np.testing.assert_allclose(sorted([last.width, last.height]), 2 * sd)
    texts = _legend_texts(ax)
    assert {"nodes", "nominal", "taylor α=1", "start (t = 0)", f"end (t = {T})"} <= set(texts)
    assert any("1σ ellipse" in t and f"{R} runs" in t for t in texts)


def test_trajectory_figure_can_draw_the_runs_themselves() -> None:
    rng = np.random.default_rng(1)
    runs = {"nominal": _runs(rng, (1.0, 1.0))}
    fig = plotting.trajectory_figure(
        {"nominal": runs["nominal"].mean(axis=0)}, [[5, 3]], runs=runs, spread="runs"
    )
    faint = [line for line in fig.axes[0].lines if (line.get_alpha() or 1) < 0.2]
    assert len(faint) == R


def test_det_j_figure_has_its_unit_a_band_for_every_curve_and_integer_ticks() -> None:
    t = np.arange(T + 1)
    curves = {"nominal": 0.5 + 0.1 * t, "taylor α=4.5": 0.4 + 0.05 * t}
    errors = {k: np.full(T + 1, 0.02) for k in curves}
    fig = plotting.det_j_figure(curves, errors, runs=R)
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    assert "m$^{-4}$" in ax.get_ylabel() and "det" in ax.get_ylabel()
    bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert len(bands) == len(curves)  # the nominal curve has its band too
    assert f"band: ±1 standard error over {R} runs" in _legend_texts(ax)
    fig.canvas.draw()
    ticks = [x for x in ax.get_xticks() if -0.5 <= x <= T + 0.5]
    assert ticks == list(range(T + 1))
    assert all(float(x).is_integer() for x in ticks)


def test_det_j_figure_ticks_stay_integer_on_long_missions() -> None:
    fig = plotting.det_j_figure({"nominal": np.linspace(0, 1, 41)})
    fig.canvas.draw()
    ticks = fig.axes[0].get_xticks()
    assert all(float(x).is_integer() for x in ticks) and len(ticks) < 15


def test_fig3_names_the_unit_of_psi() -> None:
    fig = plotting.secrecy_tradeoff_figure([1, 2, 3], [0.7, 1.1, 1.2], [2.5, 16.0, 20.0])
    assert "m$^{-4}$" in fig.axes[0].get_ylabel()
    assert list(fig.axes[0].get_xticks()) == [1, 2, 3]


def test_pareto_labels_every_point_with_its_alpha_and_joins_none() -> None:
    curves = {
        "taylor": ([3.0, 1.0, 2.0], [9.0, 8.0, 7.0]),  # not monotone: a line would zigzag
        "horizon H=5": ([0.5, 4.0], [5.0, 2.0]),
    }
    alphas = {"taylor": [2.0, 0.5, 1.0], "horizon H=5": [0.5, 1.0]}
    points = {"nominal": (0.0, 8.9), "random": (22.0, 10.9)}
    fig = plotting.pareto_figure(curves, points, "chi (m)", alphas=alphas)
    ax = fig.axes[0]
    assert len(ax.lines) == 0  # no Line2D joins points
    texts = ax.texts
    assert len(texts) == sum(len(x) for x, _ in curves.values())
    assert sorted(t.get_text() for t in texts) == sorted(
        f"{a:g}" for v in alphas.values() for a in v
    )
    for text in texts:  # each label sits on its point
        label, xy = text.get_text(), text.get_position()  # in data units, shifted on screen
        hits = [
            (x, y)
            for name, (xs, ys) in curves.items()
            for x, y, a in zip(xs, ys, alphas[name], strict=True)
            if f"{a:g}" == label
        ]
        assert tuple(xy) in hits
    assert "m$^{-4}$" in ax.get_ylabel()
    assert {"taylor", "horizon H=5", "nominal", "random"} <= set(_legend_texts(ax))


def _capture(monkeypatch: pytest.MonkeyPatch) -> dict[str, Figure]:
    figures: dict[str, Figure] = {}

    def save(fig: Figure, out_dir: Any, stem: str) -> list[Path]:
        figures[stem] = fig
        return []

    monkeypatch.setattr(plotting, "save", save)
    return figures


def test_reproduce_figures_get_the_runs_and_the_nominal_band(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    exp = experiments.run_experiment(letter_scenario(), (1.0,), (1.0, 2.0), runs=4, particles=64)
    figures = _capture(monkeypatch)
    report._write_figures(exp, tmp_path)
    assert set(figures) == {"fig2a", "fig2b", "error", "fig3"}
    ax = figures["fig2a"].axes[0]
    assert len([p for p in ax.patches if isinstance(p, Ellipse)]) == 3 * (T + 1)
    assert any("4 runs" in t for t in _legend_texts(ax))
    ax = figures["fig2b"].axes[0]
    assert len([c for c in ax.collections if isinstance(c, PolyCollection)]) == 3
    assert "band: ±1 standard error over 4 runs" in _legend_texts(ax)


def test_comparison_figures_label_alphas_and_band_the_nominal(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    cmp = experiments.compare(
        letter_scenario(),
        controllers=("taylor", "exact"),
        alphas=(0.5, 2.0),
        horizons=(),
        runs=3,
        particles=64,
    )
    figures = _capture(monkeypatch)
    report._write_comparison_figures(cmp, tmp_path, cmp.rows())
    for ax in figures["pareto"].axes:
        assert len(ax.lines) == 0
        assert sorted(t.get_text() for t in ax.texts) == ["0.5", "0.5", "2", "2"]
    det = figures["det_j_taylor"].axes[0]
    assert len([c for c in det.collections if isinstance(c, PolyCollection)]) == 3
    assert "m$^{-4}$" in det.get_ylabel()
