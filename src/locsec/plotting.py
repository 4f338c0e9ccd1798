"""Figures (the only module that imports matplotlib). Each function takes plain arrays or tables
and returns a :class:`matplotlib.figure.Figure`; :func:`save` writes it as PNG and PDF."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no screen is needed

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

__all__ = ["det_j_figure", "pareto_figure", "save", "secrecy_tradeoff_figure", "trajectory_figure"]

_NOMINAL_STYLE = {"color": "black", "linestyle": "--"}


def _style(label: str, k: int) -> dict[str, object]:
    if label == "nominal":
        return dict(_NOMINAL_STYLE)
    return {"color": f"C{k}", "linestyle": "-", "marker": "o", "markersize": 3}


def trajectory_figure(
    trajectories: Mapping[str, ArrayLike], nodes: ArrayLike, title: str = ""
) -> Figure:
    """Mean trajectories in the xy-plane and the nodes (Fig. 2(a)).

    ``trajectories`` maps a label to an array ``(T+1, 2)``.
    """
    fig, ax = plt.subplots(figsize=(5.2, 4.4), layout="constrained")
    nodes = np.asarray(nodes)
    ax.scatter(
        nodes[:, 0], nodes[:, 1], marker="h", s=140, color="tab:red", label="nodes", zorder=3
    )
    for k, (label, xy) in enumerate(trajectories.items()):
        xy = np.asarray(xy)
        ax.plot(xy[:, 0], xy[:, 1], label=label, **_style(label, k))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or "Mean trajectories")
    return fig


def det_j_figure(
    curves: Mapping[str, ArrayLike],
    errors: Mapping[str, ArrayLike] | None = None,
    title: str = "",
) -> Figure:
    """Mean ``det J`` against time (Fig. 2(b)), with a band of +-1 standard error if given."""
    fig, ax = plt.subplots(figsize=(5.2, 3.6), layout="constrained")
    for k, (label, values) in enumerate(curves.items()):
        values = np.asarray(values)
        t = np.arange(values.size)
        ax.plot(t, values, label=label, **_style(label, k))
        if errors is not None and label in errors:
            err = np.asarray(errors[label])
            ax.fill_between(
                t, values - err, values + err, alpha=0.15, color=_style(label, k)["color"]
            )
    ax.set_xlabel("t (s)")
    ax.set_ylabel(r"mean $\det\,\mathbf{J}(\mathbf{p}_t)$")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or "Adversary's Fisher information")
    return fig


def secrecy_tradeoff_figure(
    alphas: Sequence[float], psi: Sequence[float], chi: Sequence[float]
) -> Figure:
    """psi (left axis, dashed red) and chi (right axis, solid blue) against alpha (Fig. 3)."""
    fig, ax = plt.subplots(figsize=(5.2, 3.6), layout="constrained")
    ax.plot(alphas, psi, "r--o", label=r"$\psi$")
    ax.set_xlabel(r"secrecy parameter $\alpha$")
    ax.set_ylabel(r"$\psi$: largest reduction of mean $\det\,\mathbf{J}$", color="tab:red")
    ax.tick_params(axis="y", colors="tab:red")
    right = ax.twinx()
    right.plot(alphas, chi, "b-s", label=r"$\chi$")
    right.set_ylabel(r"$\chi$: largest mean-trajectory change (m)", color="tab:blue")
    right.tick_params(axis="y", colors="tab:blue")
    ax.grid(alpha=0.3)
    ax.set_title("Effect of the secrecy parameter")
    return fig


def pareto_figure(
    curves: Mapping[str, tuple[ArrayLike, ArrayLike]],
    points: Mapping[str, tuple[float, float]],
    xlabel: str,
    ylabel: str = r"$\sum_t$ mean $\det\,\mathbf{J}$",
    ax: plt.Axes | None = None,
) -> Figure:
    """Secrecy against deviation: one curve per controller, reference policies as points."""
    if ax is None:
        fig, ax = plt.subplots(figsize=(5.2, 4.0), layout="constrained")
    else:
        fig = ax.figure
    for k, (label, (x, y)) in enumerate(curves.items()):
        order = np.argsort(np.asarray(x))
        ax.plot(
            np.asarray(x)[order],
            np.asarray(y)[order],
            "-o",
            color=f"C{k}",
            label=label,
            markersize=4,
        )
    markers = {"nominal": ("black", "*"), "random": ("grey", "X")}
    for label, (x, y) in points.items():
        color, marker = markers.get(label, ("purple", "D"))
        ax.scatter([x], [y], color=color, marker=marker, s=90, zorder=4, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def save(fig: Figure, out_dir: str | Path, stem: str) -> list[Path]:
    """Write ``stem.png`` and ``stem.pdf`` into ``out_dir`` atomically and close the figure."""
    from locsec.io import atomic_path, inside  # local: io imports nothing from here

    paths = []
    for ext in ("png", "pdf"):
        target = inside(out_dir, f"{stem}.{ext}")
        with atomic_path(target) as tmp:
            fig.savefig(tmp, dpi=150, format=ext)
        paths.append(target)
    plt.close(fig)
    return paths
