"""Figures people would rather look at (issue 22, item 5): axis limits that follow the bulk of
the runs with the runs left out counted, bands that show, a legend on every panel, colours that
stay apart, the adversary's error against time, and ``run``'s figures named for what they show.
Read back from the matplotlib objects."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import to_hex
from matplotlib.figure import Figure

from locsec import studies as experiments
from locsec.config.scenario import letter_scenario
from locsec.output import plotting, report
from locsec.sim import metrics

T, R = 10, 30
NODES = np.array([[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]])


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _legend_texts(ax: Any) -> list[str]:
    legend = ax.get_legend()
    assert legend is not None, ax.get_title()
    return [t.get_text() for t in legend.get_texts()]


def _runs(rng: np.random.Generator, drift: tuple[float, float]) -> np.ndarray:
    t = np.arange(T + 1)[None, :, None]
    return t * np.asarray(drift) + rng.normal(scale=0.2, size=(R, T + 1, 2)) * t


def test_one_run_far_away_does_not_shrink_the_others_and_is_counted() -> None:
    # scenarios/mixed.toml: one taylor run ends 5.2 km away; the others stay within 30 m.
    rng = np.random.default_rng(0)
    runs = {"nominal": _runs(rng, (2.5, 1.0)), "taylor α=1": _runs(rng, (2.5, 0.5))}
    runs["taylor α=1"][3] += np.linspace(0, 1, T + 1)[:, None] * [800.0, 5200.0]
    means = {k: v.mean(axis=0) for k, v in runs.items()}
    ax = plotting.trajectory_figure(means, NODES, runs=runs).axes[0]
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert x1 - x0 < 100 and y1 - y0 < 300  # not 5 km
    for mean in means.values():  # the mean paths (the far run pulls one by 170 m) in view
        assert (mean >= [x0, y0]).all() and (mean <= [x1, y1]).all()
    assert x0 <= NODES[:, 0].min() and x1 >= NODES[:, 0].max()  # every node in view
    assert y0 <= NODES[:, 1].min() and y1 >= NODES[:, 1].max()
    # Every run but the far one has all of its points inside.
    for label, every in runs.items():
        inside = (
            (every[..., 0] >= x0) & (every[..., 0] <= x1) & (every[..., 1] >= y0)
            & (every[..., 1] <= y1)
        ).all(axis=1)  # fmt: skip
        assert inside.sum() == R - (label == "taylor α=1"), label
    assert f"1 of {2 * R} runs leave these axes" in "\n".join(_legend_texts(ax))


def test_without_far_runs_every_point_is_shown_and_nothing_is_said() -> None:
    rng = np.random.default_rng(1)
    runs = {"nominal": _runs(rng, (2.5, 1.0))}
    nodes = np.array([[40.0, -20.0]])  # a node far from the runs stays in view
    ax = plotting.trajectory_figure({"nominal": runs["nominal"].mean(0)}, nodes, runs=runs).axes[0]
    lo, hi = np.array([ax.get_xlim(), ax.get_ylim()]).T
    pts = np.concatenate([runs["nominal"].reshape(-1, 2), nodes])
    assert (pts >= lo).all() and (pts <= hi).all()
    assert not any("leave" in t for t in _legend_texts(ax))


def test_bulk_limits_against_a_direct_computation() -> None:
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(1000, 2)) * [2.0, 1.0]
    pts[:40] = [1e4, -1e4]  # 4 % of the points far away: beyond the 1st-99th percentiles
    lo, hi = plotting.bulk_limits(pts, [[0.0, 0.0]], reach=3.0, pad=0.0)
    q1, q3 = np.quantile(pts, 0.25, axis=0), np.quantile(pts, 0.75, axis=0)
    s = (q3 - q1).max()  # x's: one scale for both axes
    want_lo = np.minimum(np.maximum(pts.min(axis=0), q1 - 3 * s), 0.0) - 1.0  # 1 m pad
    want_hi = np.maximum(np.minimum(pts.max(axis=0), q3 + 3 * s), 0.0) + 1.0
    np.testing.assert_allclose(lo, want_lo)
    np.testing.assert_allclose(hi, want_hi)
    assert plotting.runs_outside(pts[:, None], lo, hi) == 40
    # A node far out is kept in view.
    lo, hi = plotting.bulk_limits(pts, [[50.0, -30.0]], pad=0.0)
    assert hi[0] == 51.0 and lo[1] == -31.0


def test_bands_show_as_edged_fills_of_the_standard_error() -> None:
    t = np.arange(T + 1)
    curves = {"nominal": 100 + 20.0 * t, "taylor α=4.5": 90 + 10.0 * t}
    errors = {k: np.full(T + 1, 0.5) for k in curves}  # narrower than a line on this scale
    ax = plotting.det_j_figure(curves, errors, runs=R).axes[0]
    fills = [c for c in ax.collections if c.get_alpha() is not None]
    assert len(fills) == 2 and all(c.get_alpha() >= 0.25 for c in fills)
    edges = [line for line in ax.lines if line.get_label().startswith("_")]
    for label, mean in curves.items():
        for sign in (-1, 1):
            want = mean + sign * errors[label]
            assert any(np.allclose(e.get_ydata(), want) for e in edges), (label, sign)


def _comparison_rows(n: int) -> dict[str, list[dict[str, float]]]:
    rng = np.random.default_rng(3)
    return {
        f"setting {k}": [
            {
                "alpha": a,
                "deviation": float(rng.uniform(0, 10)),
                "effort": float(rng.uniform(0, 5)),
                "sum_det_j": float(rng.uniform(1, 9)),
                "final_rmse": float(rng.uniform(0.5, 1.5)),
                "final_rmse_se": 0.05,
                "arrived": 1.0,
            }
            for a in (1.0, 2.0)
        ]
        for k in range(n)
    }


def _bound() -> dict[str, Any]:
    points = [
        {"target": g, "arrive_within": w, "deviation": d, "ratio": 1 + d / 10, "bound": 1 + d}
        for g in ("final", "mean")
        for w in (None, 2.0)
        for d in (0.0, 1.0, 2.0)
    ]
    return {
        "scenario": "s",
        "targets": ["final", "mean"],
        "arrive_within": 2.0,
        "points": points,
        "nominal_final_bound": 1.0,
        "nominal_mean_bound": 1.0,
    }


def _every_figure() -> dict[str, Figure]:
    rng = np.random.default_rng(4)
    runs = {"nominal": _runs(rng, (2.5, 1.0)), "taylor α=1": _runs(rng, (2.5, 0.5))}
    curves = {k: np.linspace(0, 1, T + 1) + j for j, k in enumerate(runs)}
    rows = _comparison_rows(3)
    reference = {"nominal": rows["setting 0"][0], "random": rows["setting 1"][0]}
    return {
        "paths": plotting.trajectory_figure({k: v.mean(0) for k, v in runs.items()}, NODES),
        "det_j": plotting.det_j_figure(curves),
        "error": plotting.error_figure(curves, bound=curves),
        "tradeoff": plotting.secrecy_tradeoff_figure([1, 2, 3], [0.7, 1.1, 1.2], [2.5, 16, 20]),
        "pareto": plotting.comparison_figure(rows, reference),
        "secrecy": plotting.secrecy_figure(
            {"applied": rows, "none": rows}, {"applied": rows["setting 0"][0]}
        ),
        "bound": plotting.bound_figure(_bound()),
    }


def test_every_panel_has_a_legend() -> None:
    for name, fig in _every_figure().items():
        panels = [ax for ax in fig.axes if ax.get_visible() and ax.has_data()]
        assert panels, name
        for ax in panels:
            twin = [o for o in fig.axes if o is not ax and o.bbox.bounds == ax.bbox.bounds]
            # A twin y axis (fig3's chi) shares the legend of the axes it is drawn over.
            assert ax.get_legend() is not None or any(o.get_legend() for o in twin), name


def test_the_tradeoff_legend_names_both_axes() -> None:
    ax = plotting.secrecy_tradeoff_figure([1, 2], [0.7, 1.1], [2.5, 16]).axes[0]
    assert _legend_texts(ax) == [r"$\psi$ (left axis)", r"$\chi$ (right axis)"]


def _colours(lines: list[Any]) -> list[str]:
    return [to_hex(line.get_color()) for line in lines]


def test_sixteen_series_get_sixteen_colours() -> None:
    t = np.arange(T + 1)
    curves = {f"α={k}": 1.0 + k + 0.1 * t for k in range(16)}
    for fig in (
        plotting.det_j_figure(curves, {k: np.full(T + 1, 0.1) for k in curves}),
        plotting.error_figure(curves),
    ):
        lines = [line for line in fig.axes[0].lines if not line.get_label().startswith("_")]
        assert len(set(_colours(lines))) == 16
        assert set(_colours(lines)) <= {c.lower() for c in plotting.SERIES_COLOURS}
    rows = _comparison_rows(12)  # secrecy.png had 12 series
    fig = plotting.secrecy_figure({"applied": rows}, {"applied": rows["setting 0"][0]})
    legend = fig.axes[0].get_legend()
    handles = [h for h, t in zip(legend.legend_handles, legend.get_texts(), strict=True)
               if t.get_text().startswith("setting")]  # fmt: skip
    assert len({to_hex(h.get_color()) for h in handles}) == 12
    fig = plotting.bound_figure(_bound())
    frontier = [line for line in fig.axes[0].lines if "bound of" in line.get_label()]
    assert set(_colours(frontier)) <= {c.lower() for c in plotting.SERIES_COLOURS}
    assert len(set(_colours(frontier))) == 2


def _cielab(hexes: tuple[str, ...]) -> np.ndarray:
    """CIELAB (D65) of sRGB colours, by the CIE formulas (not matplotlib's)."""
    rgb = np.array([[int(h[i : i + 2], 16) / 255 for i in (1, 3, 5)] for h in hexes])
    lin = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    m = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
    xyz = lin @ m.T / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack([116 * f[:, 1] - 16, 500 * (f[:, 0] - f[:, 1]), 200 * (f[:, 1] - f[:, 2])], 1)


def test_the_sixteen_colours_are_far_apart() -> None:
    lab = _cielab(plotting.SERIES_COLOURS)
    gaps = np.linalg.norm(lab[:, None] - lab[None], axis=-1)[np.triu_indices(16, 1)]
    assert len(plotting.SERIES_COLOURS) == 16 and gaps.min() > 20.0  # Delta E 1976
    # Series k and k + 8 share a marker: their colours are the most different.
    pairs = np.linalg.norm(lab[:8] - lab[8:], axis=-1)
    assert pairs.min() > 50.0
    assert to_hex("black") not in {c.lower() for c in plotting.SERIES_COLOURS}  # the nominal's


@pytest.fixture(scope="module")
def small_experiment():
    return experiments.run_experiment(letter_scenario(), (2.0,), (), runs=6, particles=64)


def test_the_error_figure_is_the_rmse_and_its_bound(small_experiment, monkeypatch, tmp_path):
    exp = small_experiment
    figures: dict[str, Figure] = {}
    monkeypatch.setattr(plotting, "save", lambda fig, out, stem: figures.update({stem: fig}) or [])
    report._write_figures(exp, tmp_path, "run")
    assert set(figures) == {"paths", "det_j", "error"}
    ax = figures["error"].axes[0]
    lines = {line.get_label(): line for line in ax.lines}
    for label, result in (("nominal", exp.nominal), ("taylor α=2", exp.secrecy[2.0])):
        np.testing.assert_allclose(
            lines[f"{label}: RMSE"].get_ydata(), metrics.adversary_rmse(result)
        )
        np.testing.assert_allclose(lines[f"{label}: PCRB"].get_ydata(), metrics.pcrb(result))
        se = metrics.rmse_se(result)
        upper = metrics.adversary_rmse(result) + se
        assert any(np.allclose(e.get_ydata(), upper) for e in ax.lines), label
    assert "bands: ±1 standard error over 6 runs" in _legend_texts(ax)
    figures.clear()
    report._write_figures(exp, tmp_path, "letter")
    assert set(figures) == {"fig2a", "fig2b", "error"}


def test_run_names_its_figures_for_what_they_show(tmp_path, capsys) -> None:
    from locsec.cli import main

    out = tmp_path / "o"
    argv = ["run", "letter", "--runs", "2", "--particles", "40", "--no-progress"]
    assert main([*argv, "--out", str(out), "--alphas", "1,2"]) == 0
    capsys.readouterr()
    names = {p.name for p in out.iterdir()}
    for stem in ("paths", "det_j", "error", "tradeoff"):
        assert {f"{stem}.png", f"{stem}.pdf"} <= names, stem
    assert not any(n.startswith("fig") and n.endswith((".png", ".pdf")) for n in names)
    listed = {f["name"] for f in json.loads((out / "manifest.json").read_text())["files"]}
    assert listed == names - {"manifest.json", "timing.json"}  # timing: listed by name only


def test_write_experiment_refuses_unknown_names(small_experiment, tmp_path) -> None:
    from locsec.errors import ValidationError

    with pytest.raises(ValidationError, match="names"):
        report.write_experiment(small_experiment, Path(tmp_path) / "x", names="fig")
