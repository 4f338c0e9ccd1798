"""Figures (the only module that imports matplotlib). Each function takes plain arrays or tables
and returns a :class:`matplotlib.figure.Figure`; :func:`save` writes it as PNG and PDF."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal

import matplotlib

matplotlib.use("Agg")  # files only: no screen is needed

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Ellipse, Patch
from matplotlib.patches import Polygon as PolygonPatch
from numpy.typing import ArrayLike, NDArray

from locsec.output.figure_files import render, save, write_rendered
from locsec.output.figure_style import (
    BAND_ALPHA,
    DET_J_LABEL,
    DET_J_UNIT,
    NOMINAL_STYLE,
    SERIES_COLOURS,
    SERIES_LINES,
    SERIES_MARKERS,
    bulk_limits,
    draw_band,
    integer_ticks,
    margin_outline,
    policy_style,
    runs_outside,
    series_style,
)

FloatArray = NDArray[np.float64]

__all__ = [
    "BAND_ALPHA",
    "DET_J_LABEL",
    "DET_J_UNIT",
    "NOMINAL_STYLE",
    "SERIES_COLOURS",
    "SERIES_LINES",
    "SERIES_MARKERS",
    "bound_figure",
    "bulk_limits",
    "comparison_figure",
    "det_j_figure",
    "draw_band",
    "draw_bound_frontier",
    "draw_keep_out",
    "error_figure",
    "integer_ticks",
    "label_points",
    "margin_outline",
    "pareto_figure",
    "policy_style",
    "render",
    "runs_outside",
    "save",
    "secrecy_tradeoff_figure",
    "series_style",
    "trajectory_figure",
    "write_rendered",
]


def _sigma_ellipse(xy: FloatArray, color: object) -> Ellipse | None:
    """The 1-sigma ellipse of a cloud of points ``(R, 2)`` (None for fewer than two points)."""
    if xy.shape[0] < 2:
        return None
    cov = np.cov(xy, rowvar=False)
    eigval, eigvec = np.linalg.eigh(cov)
    eigval = np.clip(eigval, 0.0, None)
    angle = float(np.degrees(np.arctan2(eigvec[1, 1], eigvec[0, 1])))
    return Ellipse(
        (float(xy[:, 0].mean()), float(xy[:, 1].mean())),
        2.0 * float(np.sqrt(eigval[1])),
        2.0 * float(np.sqrt(eigval[0])),
        angle=angle,
        facecolor=color,
        edgecolor=color,
        alpha=0.12,
        linewidth=0.6,
    )


#: Keep-out zones: hatched light red, the margin a dashed outline around each.
_ZONE_STYLE = {"facecolor": "#f6c9c9", "edgecolor": "#c0392b", "hatch": "///", "linewidth": 1.0}
_MARGIN_STYLE = {"fill": False, "edgecolor": "#c0392b", "linestyle": "--", "linewidth": 0.9}


def draw_keep_out(ax: Axes, safety: Any) -> list[Patch]:
    """Draw the keep-out zones of ``safety`` (a :class:`locsec.models.safety.Safety`): each disc or
    convex polygon hatched light red, its margin as a dashed outline (none for margin 0).
    Returns the patches added (zones first)."""
    from locsec.models.zones import Disc  # local: plotting takes plain values otherwise

    zones: list[Patch] = []
    margins: list[Patch] = []
    margin = float(safety.margin)
    for k, zone in enumerate(safety.keep_out):
        label = "keep-out zone" if k == 0 else None
        edge = f"margin {margin:g} m" if k == 0 else None
        if isinstance(zone, Disc):
            zones.append(Circle(zone.center, zone.radius, label=label, **_ZONE_STYLE))
            if margin > 0:
                margins.append(
                    Circle(zone.center, zone.radius + margin, label=edge, **_MARGIN_STYLE)
                )
        else:
            zones.append(PolygonPatch(zone.vertices, closed=True, label=label, **_ZONE_STYLE))
            if margin > 0:
                outline = margin_outline(zone.vertices, margin)
                margins.append(PolygonPatch(outline, closed=True, label=edge, **_MARGIN_STYLE))
    for patch in (*zones, *margins):
        patch.set_zorder(1)
        ax.add_patch(patch)
    return [*zones, *margins]


def trajectory_figure(
    trajectories: Mapping[str, ArrayLike],
    nodes: ArrayLike,
    title: str = "",
    runs: Mapping[str, ArrayLike] | None = None,
    spread: Literal["ellipses", "runs"] = "ellipses",
    safety: Any = None,
) -> Figure:
    """Mean trajectories, the nodes, start and end, and the spread of the runs (Fig. 2(a)).

    Parameters
    ----------
    trajectories : mapping of str to array_like, shape (T+1, 2)
        Mean position at each step, by label.
    nodes : array_like, shape (S, 2)
    title : str
    runs : mapping of str to array_like, shape (R, T+1, 2), optional
        Every run's positions, by label (the same labels): drawn as the 1-sigma ellipse of the
        position at each step (``spread="ellipses"``) or as faint individual runs
        (``spread="runs"``).
    spread : {"ellipses", "runs"}
    safety : locsec.models.safety.Safety, optional
        The scenario's safety constraints: its keep-out zones are drawn (:func:`draw_keep_out`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = plt.subplots(figsize=(7.4, 4.8), layout="constrained")
    if safety is not None and safety.keep_out:
        draw_keep_out(ax, safety)
    nodes = np.asarray(nodes, dtype=float).reshape(-1, 2)
    ax.scatter(
        nodes[:, 0],
        nodes[:, 1],
        marker="h",
        s=140,
        color="dimgrey",
        edgecolor="black",
        label="nodes",
        zorder=4,
    )
    n_runs = 0
    for k, (label, xy) in enumerate(trajectories.items()):
        xy = np.asarray(xy, dtype=float)
        style = policy_style(label, k)
        ax.plot(xy[:, 0], xy[:, 1], label=label, zorder=3, **style)
        if runs is not None and label in runs:
            every = np.asarray(runs[label], dtype=float)
            n_runs = max(n_runs, every.shape[0])
            if spread == "runs":
                for run in every:
                    ax.plot(run[:, 0], run[:, 1], color=style["color"], alpha=0.08, lw=0.6)
            else:
                for t in range(every.shape[1]):
                    patch = _sigma_ellipse(every[:, t], style["color"])
                    if patch is not None:
                        ax.add_patch(patch)
    first = [np.asarray(xy, dtype=float) for xy in trajectories.values()]
    if first:
        start = first[0][0]
        ends = np.array([xy[-1] for xy in first])
        ax.plot(
            *start,
            linestyle="none",
            marker="s",
            markersize=9,
            color="black",
            markerfacecolor="white",
            markeredgewidth=1.5,
            label="start (t = 0)",
            zorder=5,
        )
        ax.plot(
            ends[:, 0],
            ends[:, 1],
            linestyle="none",
            marker="X",
            markersize=9,
            color="black",
            markerfacecolor="gold",
            label=f"end (t = {first[0].shape[0] - 1})",
            zorder=5,
        )
    handles, labels = ax.get_legend_handles_labels()
    if n_runs:
        what = "1σ ellipse of the position at each t" if spread == "ellipses" else "each run"
        handles.append(Patch(facecolor="grey", alpha=0.25, edgecolor="grey"))
        labels.append(f"shaded: {what}\n({n_runs} runs)")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if runs:
        # Limits that follow the bulk of the runs, every node and the means kept in view; the
        # runs that leave them are counted on the figure rather than shrinking the rest.
        bulk = [np.asarray(r, dtype=float) for k, r in runs.items() if k in trajectories]
        held = np.concatenate([nodes, *first]) if first else nodes
        lo, hi = bulk_limits(np.concatenate([r.reshape(-1, 2) for r in bulk]), held)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        outside = sum(runs_outside(r, lo, hi) for r in bulk)
        if outside:
            total = sum(r.shape[0] for r in bulk)
            handles.append(Patch(facecolor="none", edgecolor="none"))
            labels.append(
                f"{outside} of {total} runs leave these axes\n(limits: the bulk of the runs "
                "and every node)"
            )
    else:
        ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(handles, labels, fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    ax.set_title(title or "Mean trajectories")
    return fig


def det_j_figure(
    curves: Mapping[str, ArrayLike],
    errors: Mapping[str, ArrayLike] | None = None,
    title: str = "",
    runs: int | None = None,
) -> Figure:
    """Mean ``det J`` against time (Fig. 2(b)), with a band of +-1 standard error if given.

    Parameters
    ----------
    curves : mapping of str to array_like, shape (T+1,)
        Mean ``det J(p_t)`` by label.
    errors : mapping of str to array_like, shape (T+1,), optional
        Standard error of each mean (a band of +-1 around it; give one for the nominal curve too).
    title : str
    runs : int, optional
        Runs ``R`` behind the means, named in the legend's band entry.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = plt.subplots(figsize=(7.4, 3.8), layout="constrained")
    steps = 0
    banded = False
    for k, (label, values) in enumerate(curves.items()):
        values = np.asarray(values, dtype=float)
        t = np.arange(values.size)
        steps = max(steps, values.size - 1)
        style = policy_style(label, k)
        ax.plot(t, values, label=label, **style)
        if errors is not None and label in errors:
            draw_band(ax, t, values, np.asarray(errors[label], dtype=float), style["color"])
            banded = True
    handles, labels = ax.get_legend_handles_labels()
    if banded:
        handles.append(Patch(facecolor="grey", alpha=BAND_ALPHA, edgecolor="grey", lw=0.6))
        over = f"over {runs} runs" if runs else "of the mean"
        labels.append(f"band: ±1 standard error {over}")
    ax.set_xlabel("time step t")
    ax.set_ylabel(DET_J_LABEL)
    integer_ticks(ax, max(steps, 1))
    ax.grid(alpha=0.3)
    ax.legend(handles, labels, fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    ax.set_title(title or "Adversary's Fisher information")
    return fig


def error_figure(
    rmse: Mapping[str, ArrayLike],
    rmse_se: Mapping[str, ArrayLike] | None = None,
    bound: Mapping[str, ArrayLike] | None = None,
    bound_se: Mapping[str, ArrayLike] | None = None,
    title: str = "",
    runs: int | None = None,
) -> Figure:
    """The adversary's position RMSE against time, per policy, beside its posterior bound.

    Each policy is one colour (:func:`series_style`): its RMSE a solid line with a band of
    +-1 standard error, its PCRB (:func:`locsec.sim.metrics.pcrb`, the bound the filter's error
    approaches) a dotted line of the same colour with its own, lighter band. Higher is better
    for the agent.

    Parameters
    ----------
    rmse : mapping of str to array_like, shape (T+1,)
        :func:`locsec.sim.metrics.adversary_rmse` by label.
    rmse_se : mapping, optional
        Its standard error (:func:`locsec.sim.metrics.rmse_se`).
    bound, bound_se : mapping, optional
        The mean PCRB per step and its standard error, by label (labels without one: no bound).
    title : str
    runs : int, optional
        Runs ``R`` behind the means, named in the legend.
    """
    fig, ax = plt.subplots(figsize=(7.4, 3.8), layout="constrained")
    steps = 0
    for k, (label, values) in enumerate(rmse.items()):
        values = np.asarray(values, dtype=float)
        t = np.arange(values.size)
        steps = max(steps, values.size - 1)
        style = policy_style(label, k)
        style["linestyle"] = "-"
        ax.plot(t, values, label=f"{label}: RMSE", **style)
        if rmse_se is not None and label in rmse_se:
            draw_band(ax, t, values, np.asarray(rmse_se[label], dtype=float), style["color"])
        if bound is not None and label in bound:
            b = np.asarray(bound[label], dtype=float)
            ax.plot(t, b, color=style["color"], ls=":", lw=1.4, label=f"{label}: PCRB")
            if bound_se is not None and label in bound_se:
                half = np.asarray(bound_se[label], dtype=float)
                draw_band(ax, t, b, half, style["color"], alpha=0.12, edges=False)
    handles, labels = ax.get_legend_handles_labels()
    handles.append(Patch(facecolor="grey", alpha=BAND_ALPHA, edgecolor="grey", lw=0.6))
    over = f"over {runs} runs" if runs else "of the mean"
    labels.append(f"bands: ±1 standard error {over}")
    ax.set_xlabel("time step t")
    ax.set_ylabel("adversary's position error (m)")
    integer_ticks(ax, max(steps, 1))
    ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    ax.legend(handles, labels, fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    ax.set_title(title or "Adversary's error: RMSE (solid) and its posterior bound (dotted)")
    return fig


def secrecy_tradeoff_figure(
    alphas: Sequence[float], psi: Sequence[float], chi: Sequence[float]
) -> Figure:
    """psi (left axis, dashed red) and chi (right axis, solid blue) against alpha (Fig. 3)."""
    fig, ax = plt.subplots(figsize=(5.6, 3.8), layout="constrained")
    ax.plot(alphas, psi, "r--o", label=r"$\psi$")
    ax.set_xticks(list(alphas))
    ax.set_xlabel(r"secrecy parameter $\alpha$")
    ax.set_ylabel(
        r"$\psi$: largest reduction of mean $\det\,\mathbf{J}$ (" + DET_J_UNIT + ")",
        color="tab:red",
    )
    ax.tick_params(axis="y", colors="tab:red")
    right = ax.twinx()
    right.plot(alphas, chi, "b-s", label=r"$\chi$")
    right.set_ylabel(r"$\chi$: largest mean-trajectory change (m)", color="tab:blue")
    right.tick_params(axis="y", colors="tab:blue")
    ax.grid(alpha=0.3)
    # One legend for the two axes' series.
    handles = ax.get_legend_handles_labels()[0] + right.get_legend_handles_labels()[0]
    ax.legend(
        handles,
        [r"$\psi$ (left axis)", r"$\chi$ (right axis)"],
        fontsize=7,
        loc="best",
        framealpha=0.85,
    )
    ax.set_title("Effect of the secrecy parameter")
    return fig


def pareto_figure(
    curves: Mapping[str, tuple[ArrayLike, ArrayLike]],
    points: Mapping[str, tuple[float, float]],
    xlabel: str,
    ylabel: str = r"$\sum_t$ mean $\det\,\mathbf{J}$ (" + DET_J_UNIT + ")",
    ax: Axes | None = None,
    alphas: Mapping[str, Sequence[float]] | None = None,
) -> Figure:
    """Secrecy against deviation: each controller's settings as points, labelled with alpha.

    The points are not joined: the objectives are not monotone in alpha, so a line through them
    would draw a zigzag that no setting attains.

    Parameters
    ----------
    curves : mapping of str to (x, y)
        Per controller, the deviation (x) and the secrecy cost (y) of each alpha.
    points : mapping of str to (float, float)
        Reference policies (``nominal``, ``random``), drawn as single markers.
    xlabel, ylabel : str
    ax : matplotlib.axes.Axes, optional
        Draw into this axes (default: a new figure).
    alphas : mapping of str to sequence of float, optional
        Per controller, the alpha of each point, written next to it.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if ax is None:
        fig, ax = plt.subplots(figsize=(5.6, 4.4), layout="constrained")
    else:
        fig = ax.figure  # type: ignore[assignment]  # a SubFigure's axes: returned as they are
    for k, (label, (x, y)) in enumerate(curves.items()):
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        style = series_style(k)
        ax.scatter(x, y, color=style["color"], marker=style["marker"], s=18, label=label, zorder=3)
        if alphas is not None and label in alphas:
            label_points(ax, x, y, [f"{a:g}" for a in alphas[label]], style["color"], 5, 2)
    ref_markers = {"nominal": ("black", "*"), "random": ("grey", "X")}
    for label, (x, y) in points.items():
        color, marker = ref_markers.get(label, ("purple", "D"))
        ax.scatter([x], [y], color=color, marker=marker, s=90, zorder=4, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    # Beside the axes, not at matplotlib's "best" place: that search over every point and label
    # took most of the figure's drawing time, and could still cover points.
    ax.legend(
        fontsize=7,
        title="numbers: α" if alphas else None,
        title_fontsize=7,
        loc="upper left",
        bbox_to_anchor=(1.02, 1.0),
    )
    return fig


def label_points(
    ax: Axes,
    x: ArrayLike,
    y: ArrayLike,
    texts: Sequence[str],
    color: Any,
    fontsize: float,
    offset: float,
) -> None:
    """Write ``texts`` next to the points ``(x, y)``, ``offset`` points up and right.

    Plain texts shifted in display space, clipped to the axes and left out of the layout: the
    same look as ``annotate(..., textcoords="offset points")``, whose per-label layout work made
    a figure with a few hundred labels take seconds to draw.
    """
    from matplotlib.transforms import ScaledTranslation

    shift = ax.transData + ScaledTranslation(offset / 72, offset / 72, ax.figure.dpi_scale_trans)
    for xi, yi, text in zip(np.asarray(x, float), np.asarray(y, float), texts, strict=True):
        if np.isfinite(xi) and np.isfinite(yi):
            label = ax.text(xi, yi, text, fontsize=fontsize, color=color, transform=shift)
            label.set_clip_on(True)
            label.set_in_layout(False)


#: The two panels of :func:`comparison_figure`: the column of the deviation and its axis label.
PARETO_PANELS = (
    ("deviation", "per-run deviation from the nominal twin (m)"),
    ("effort", r"effort: mean $\sum_t \|\delta_t\|^2$"),
)


def comparison_figure(
    series: Mapping[str, Sequence[Mapping[str, float]]],
    references: Mapping[str, Mapping[str, float]],
) -> Figure:
    """Secrecy (``sum_det_j``) against effort per run (``deviation``, ``effort``): the
    ``compare`` figure (never against the letter's ``chi`` alone: a distance between mean
    paths, which runs that scatter keep small).

    Parameters
    ----------
    series : mapping of str to sequence of mapping
        Per controller setting (its label), one row per alpha with the keys ``alpha``,
        ``sum_det_j``, ``deviation`` and ``effort`` (the columns of ``compare.csv``).
    references : mapping of str to mapping
        The reference policies' rows (``nominal``, ``random``), without alpha.

    Returns
    -------
    matplotlib.figure.Figure
        Two panels (against the per-run deviation and against effort, symmetric-log x axes),
        each point labelled with its alpha.
    """
    fig, axes = plt.subplots(1, 2, figsize=(15.0, 5.4), layout="constrained")
    for ax, (column, xlabel) in zip(axes, PARETO_PANELS, strict=True):
        curves = {
            k: ([r[column] for r in rows], [r["sum_det_j"] for r in rows])
            for k, rows in series.items()
        }
        alphas = {k: [r["alpha"] for r in rows] for k, rows in series.items()}
        points = {k: (r[column], r["sum_det_j"]) for k, r in references.items()}
        pareto_figure(curves, points, xlabel, ax=ax, alphas=alphas)
        ax.set_xscale("symlog", linthresh=1.0)
    fig.suptitle("Secrecy against deviation (lower left is better; numbers: α)")
    return fig


def secrecy_figure(
    by_adversary: Mapping[str, Mapping[str, Sequence[Mapping[str, Any]]]],
    nominal: Mapping[str, Mapping[str, Any]],
    bound: Any = None,
    arrive: bool = False,
    arrival: float = 0.99,
) -> Figure:
    """The adversary's real error against the effort per run, beside what is possible.

    One panel per adversary: each controller setting's points (one per alpha, labelled with it)
    at x = its per-run deviation (``deviation``: the mean over runs of a run's largest distance
    from its nominal twin, m) and y = its final-position RMSE over the nominal policy's against
    the same adversary; filled where at least ``arrival`` of the runs kept the mission
    (``arrived``), hollow where they did not. Behind them, the open-loop frontier of the final
    posterior bound at each deviation budget (:func:`draw_bound_frontier`; the bound is that of an
    adversary that knows the applied inputs, so it is drawn on every panel as the same reference).

    Parameters
    ----------
    by_adversary : mapping
        ``adversary -> {setting label -> rows}``, rows with ``alpha``, ``deviation``,
        ``arrived``, ``final_rmse`` and ``final_rmse_se`` (the columns of ``compare.csv``).
    nominal : mapping
        ``adversary -> the nominal policy's row`` (the ratios' denominators).
    bound : MissionBound or dict, optional
        The frontier (:func:`locsec.studies.compare.comparison_bound`); None: none drawn.
    arrive : bool
        Draw the frontier with arrival (the scenario has a mission) instead of without.
    arrival : float
        The arrival fraction from which a point is drawn filled.
    """
    n = max(1, len(by_adversary))
    cols = min(3, n)
    rows_ = -(-n // cols)
    fig, axes = plt.subplots(
        rows_, cols, figsize=(6.4 * cols + 1.0, 4.6 * rows_), layout="constrained", squeeze=False
    )
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    for ax, (adversary, series) in zip(flat, by_adversary.items(), strict=False):
        base = nominal.get(adversary, {}).get("final_rmse")
        for k, (label, rows) in enumerate(series.items()):
            rows = sorted(rows, key=lambda r: r["deviation"])
            if not rows or not base:
                continue
            style = series_style(k)
            x = np.array([r["deviation"] for r in rows], dtype=float)
            y = np.array([r["final_rmse"] for r in rows], dtype=float) / base
            se = np.array([r.get("final_rmse_se") or 0.0 for r in rows], dtype=float) / base
            kept = np.array([not r.get("arrived", 1.0) < arrival for r in rows])  # NaN: no mission
            ax.errorbar(x, y, yerr=np.nan_to_num(se), color=style["color"], ls=style["linestyle"],
                        lw=0.8, capsize=2, label=label)  # fmt: skip
            for mask, face in ((kept, style["color"]), (~kept, "white")):
                ax.scatter(x[mask], y[mask], marker=style["marker"], s=26, zorder=4,
                           facecolors=face, edgecolors=style["color"])  # fmt: skip
            label_points(ax, x, y, [f"{r['alpha']:g}" for r in rows], style["color"], 6, 3)
        if bound is not None:
            draw_bound_frontier(ax, bound, "final", arrive=arrive)
        ax.axhline(1.0, color="k", ls="--", lw=1, label="nominal")
        ax.set_xlim(left=0.0)
        ax.set_xlabel("per-run deviation from the nominal twin (m)")
        ax.set_ylabel("final-position RMSE / nominal's")
        ax.set_title(f"adversary: {adversary}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.02, 1.0))  # not "best": slow
    fig.suptitle(
        f"Final error against each run's deviation\n(numbers: α; hollow: under {arrival:.0%} "
        "of runs arrived)",
        fontsize=9,
    )
    return fig


def _frontier(
    bound: Any, target: str, arrive: bool
) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """Budgets, ratios and bounds (m) of one frontier, and the nominal bound (m), from a
    :class:`~locsec.studies.bound.MissionBound` or its :meth:`to_json` dict."""
    data = bound if isinstance(bound, Mapping) else bound.to_json()
    if target not in data["targets"]:
        raise ValueError(f"target {target!r} was not solved (targets: {data['targets']})")
    want = data["arrive_within"] if arrive else None
    if arrive and want is None:
        raise ValueError("the bound was solved without arrival only (no arrive_within)")
    points = [p for p in data["points"] if p["target"] == target and p["arrive_within"] == want]
    points.sort(key=lambda p: p["deviation"])
    nominal = data["nominal_final_bound" if target == "final" else "nominal_mean_bound"]
    return (
        np.array([p["deviation"] for p in points], dtype=float),
        np.array([p["ratio"] for p in points], dtype=float),
        np.array([p["bound"] for p in points], dtype=float),
        float(nominal),
    )


def draw_bound_frontier(
    ax: Axes,
    bound: Any,
    target: Literal["final", "mean"] = "final",
    arrive: bool = False,
    value: Literal["ratio", "bound"] = "ratio",
    label: str | None = None,
    color: Any = "0.25",
    shade: bool = True,
) -> Any:
    """Draw the open-loop frontier of :func:`locsec.studies.mission_bound` on ``ax``.

    The line is the optimum of the adversary's posterior position bound at each per-run
    deviation budget (x: the budget in m); above it, shaded, the region no path of the mission
    reaches ("beyond reach"). Closed-loop points (a controller's final RMSE ratio against its
    per-run deviation) drawn on the same axes sit below the line or, where the adversary's
    filter does worse than its bound, above it.

    Parameters
    ----------
    ax : matplotlib Axes
    bound : MissionBound or dict
        The result, or its :meth:`~locsec.studies.MissionBound.to_json` dict (e.g.
        ``bound.json`` read back).
    target : {"final", "mean"}
        The final bound or the mean bound over ``t = 1..T``.
    arrive : bool
        The frontier with arrival (``arrive_within``) instead of the one without.
    value : {"ratio", "bound"}
        The y-axis: the ratio to the nominal path's bound, or the bound in metres.
    label, color : optional
        The line's legend label (default ``"bound, final, arrive within R m"`` or similar)
        and colour.
    shade : bool
        Shade the region beyond reach.

    Returns
    -------
    matplotlib.lines.Line2D
        The frontier line.
    """
    budgets, ratios, bounds, _ = _frontier(bound, target, arrive)
    y = ratios if value == "ratio" else bounds
    data = bound if isinstance(bound, Mapping) else bound.to_json()
    where = f"arrive within {data['arrive_within']:g} m" if arrive else "no arrival"
    if label is None:
        label = f"bound of what is possible ({target}, {where})"
    (line,) = ax.plot(budgets, y, color=color, lw=1.6, marker=".", ms=4, label=label)
    if shade:
        # Up to far above any axis limit, without widening the data limits: the region beyond
        # reach fills whatever y-range the points drawn on top of it need.
        top = np.full_like(y, 1e3 * max(1.0, float(np.max(np.abs(y)))))
        vertices = np.concatenate([np.stack([budgets, y], 1), np.stack([budgets, top], 1)[::-1]])
        ax.add_collection(
            PolyCollection(
                [vertices],
                facecolors=line.get_color(),
                alpha=0.10,
                lw=0,
                label=f"beyond reach ({where})",
            ),
            autolim=False,
        )
    return line


def bound_figure(bound: Any) -> Figure:
    """``bound.png``: the frontier of each target, without and with arrival, as ratios to the
    nominal path's bound against the per-run deviation budget (one panel per target)."""
    data = bound if isinstance(bound, Mapping) else bound.to_json()
    targets = list(data["targets"])
    fig, axes = plt.subplots(
        1,
        len(targets),
        figsize=(5.2 * len(targets) + 0.6, 4.2),
        layout="constrained",
        squeeze=False,
    )
    for ax, target in zip(axes[0], targets, strict=True):
        modes = [False] + ([True] if data["arrive_within"] is not None else [])
        for k, arrive in enumerate(modes):
            draw_bound_frontier(ax, data, target, arrive, color=series_style(k)["color"])
        ax.axhline(1.0, **NOMINAL_STYLE, lw=1, label="nominal path")
        what = "final bound b_T" if target == "final" else "mean bound over t = 1..T"
        ax.set_xlabel("per-run deviation budget max_t ||p_t - p_t^nom|| (m)")
        ax.set_ylabel(f"{what} / nominal's")
        ax.set_title(f"target: {target}")
        ax.set_xlim(left=0.0)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(
        f"{data['scenario']}: the open-loop optimum of the adversary's posterior bound "
        "(drawn prior)"
    )
    return fig
