"""The look shared by the figures (:mod:`locsec.output.plotting`): the 16-series palette, the
policies' styles, uncertainty bands, integer time ticks and the axis limits that follow the bulk
of the runs. No pyplot here: these only style the axes they are given."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.ticker import MaxNLocator, MultipleLocator
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from matplotlib.axes import Axes

FloatArray = NDArray[np.float64]

__all__ = [
    "BAND_ALPHA",
    "DET_J_LABEL",
    "DET_J_UNIT",
    "NOMINAL_STYLE",
    "SERIES_COLOURS",
    "SERIES_LINES",
    "SERIES_MARKERS",
    "bulk_limits",
    "draw_band",
    "integer_ticks",
    "margin_outline",
    "policy_style",
    "runs_outside",
    "series_style",
]

NOMINAL_STYLE = {"color": "black", "linestyle": "--"}
#: The unit of det J: the FIM of a position in metres is in m^-2, its 2x2 determinant in m^-4.
DET_J_UNIT = r"m$^{-4}$"
DET_J_LABEL = r"mean $\det\,\mathbf{J}(\mathbf{p}_t)$ (" + DET_J_UNIT + ")"


#: Sixteen colours that stay apart: Paul Tol's "muted" set without its grey (the references'),
#: with orange, steel blue, lime, brown, magenta, lilac and amber; any two at least 22 CIELAB
#: units apart (Delta E 1976; Tol's muted and bright sets together: 7.9, two cyans). Series ``k``
#: and ``k + 8`` share their marker, so those pairs are the most different colours. Ordered so
#: that neighbours differ in hue and lightness (a figure's first series are side by side most).
SERIES_COLOURS = (
    "#332288", "#E67E22", "#44AA99", "#CC6677", "#88CCEE", "#117733", "#DDCC77", "#AA4499",
    "#999933", "#4477AA", "#882255", "#66A61E", "#8C564B", "#E7298A", "#BC80BD", "#FFB000",
)  # fmt: skip
SERIES_LINES = ("-", "--", "-.", ":")
SERIES_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")


def series_style(k: int) -> dict[str, Any]:
    """The colour, line style and marker of series ``k`` (:data:`SERIES_COLOURS`)."""
    n = len(SERIES_COLOURS)
    return {
        "color": SERIES_COLOURS[k % n],
        "linestyle": SERIES_LINES[(k // n) % len(SERIES_LINES)],
        "marker": SERIES_MARKERS[(k + k // n) % len(SERIES_MARKERS)],
    }


def policy_style(label: str, k: int) -> dict[str, Any]:
    """The nominal's black dashes, or series ``k``'s style with small markers."""
    if label == "nominal":
        return dict(NOMINAL_STYLE)
    return {**series_style(k), "markersize": 3}


def integer_ticks(ax: Axes, steps: int) -> None:
    """One tick per time step (at most about a dozen), integers only."""
    if steps <= 12:
        ax.xaxis.set_major_locator(MultipleLocator(1))
    else:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlim(-0.3, steps + 0.3)


#: Opacity of an uncertainty band's fill; its edges are drawn as thin lines of the series' colour
#: so that a band narrower than a line is still seen as a pair of lines.
BAND_ALPHA = 0.3


def draw_band(
    ax: Axes,
    t: ArrayLike,
    centre: ArrayLike,
    half: ArrayLike,
    color: Any,
    alpha: float = BAND_ALPHA,
    edges: bool = True,
) -> None:
    """A band ``centre +- half`` (NaN half-widths: no band there), filled and, with ``edges``,
    edged (a band beside another, a bound's beside its estimate's, is drawn lighter, unedged)."""
    t, centre = np.asarray(t, dtype=float), np.asarray(centre, dtype=float)
    half = np.asarray(half, dtype=float)
    fill = "0.55" if color == "black" else color
    lower, upper = centre - half, centre + half
    ax.fill_between(t, lower, upper, alpha=alpha, color=fill, lw=0)
    if edges:
        for edge in (lower, upper):
            ax.plot(t, edge, color=fill, lw=0.6, alpha=0.8)


def bulk_limits(
    points: ArrayLike, keep: ArrayLike, reach: float = 3.0, pad: float = 0.06
) -> tuple[FloatArray, FloatArray]:
    """Axis limits ``(lo, hi)`` (each shape ``(2,)``) that follow the bulk of ``points``.

    Per axis: the points' extent, cut at Tukey's "far out" fences ``q1 - reach * s`` and
    ``q3 + reach * s`` (``q1``, ``q3``: the axis's quartiles; ``s``: the larger of the two axes'
    interquartile ranges, one scale for the equal-aspect map), then widened to hold every point of
    ``keep`` (the nodes, the mean paths: always visible). Quartiles rather than the 1st and 99th
    percentiles: one far run is 1 % of the points of 100 runs but 3 % of 30, and the quartiles
    ignore it either way. Both ends are padded by ``pad`` of the span (at least 1 m).
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    pts = pts[np.isfinite(pts).all(axis=1)]
    held = np.asarray(keep, dtype=float).reshape(-1, 2)
    held = held[np.isfinite(held).all(axis=1)]
    if pts.size == 0:
        pts = held
    q1, q3 = np.percentile(pts, 25, axis=0), np.percentile(pts, 75, axis=0)
    scale = float(np.max(q3 - q1))
    lo = np.maximum(pts.min(axis=0), q1 - reach * scale)
    hi = np.minimum(pts.max(axis=0), q3 + reach * scale)
    if held.size:
        lo, hi = np.minimum(lo, held.min(axis=0)), np.maximum(hi, held.max(axis=0))
    margin = np.maximum(pad * (hi - lo), 1.0)
    return lo - margin, hi + margin


def runs_outside(runs: ArrayLike, lo: ArrayLike, hi: ArrayLike) -> int:
    """How many runs ``(R, T+1, 2)`` have a position outside the box ``[lo, hi]``."""
    xy = np.asarray(runs, dtype=float)
    out = (xy < np.asarray(lo)) | (xy > np.asarray(hi)) | ~np.isfinite(xy)
    return int(np.any(out, axis=(1, 2)).sum())


def margin_outline(vertices: ArrayLike, margin: float, points_per_vertex: int = 16) -> FloatArray:
    """The boundary ``(K, 2)`` of a convex polygon grown by ``margin``: the points at distance
    ``margin`` from it (its edges moved out along their normals, joined by arcs about the
    vertices). ``vertices`` counter-clockwise, as :class:`locsec.models.zones.Polygon` stores
    them."""
    v = np.asarray(vertices, dtype=float).reshape(-1, 2)
    edges = np.roll(v, -1, axis=0) - v
    heading = np.arctan2(-edges[:, 0], edges[:, 1])  # outward normal of each edge (ccw)
    out = []
    for k in range(len(v)):
        start, stop = heading[k - 1], heading[k]
        stop = start + np.mod(stop - start, 2 * np.pi)  # turn counter-clockwise
        angle = np.linspace(start, stop, points_per_vertex)
        out.append(v[k] + margin * np.stack([np.cos(angle), np.sin(angle)], axis=1))
    return np.concatenate(out)
