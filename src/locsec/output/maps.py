r"""Maps of the adversary's Fisher information over the plane: the ``locsec map`` figure.

The letter's secrecy metric is ``det J(p)``, the determinant of the position FIM of one step's
measurements (eq. (3); :meth:`locsec.models.network.Network.det_fim`, for any sensor models). A map
shows it over a grid that covers the nodes, the nominal path, the keep-out zones and the
controller's mean path with a margin, on a logarithmic colour scale (it spans decades: it is 0
on the lines through two range nodes and grows without bound near a bearing node), with

- the nodes, one marker per kind of measurement (range, bearing, RSS, TDOA);
- the keep-out zones of the scenario's ``[safety]`` table (discs and convex polygons);
- the nominal path: the noise-free closed loop of the nominal policy through the plant's
  dynamics, ``x_{t+1} = step(x_t, pi(t, x_t))`` (eq. (2) without ``w``; no safety filter);
- a controller's true paths over a few Monte Carlo runs and their mean, from
  :func:`locsec.sim.rollout.rollout` (the scenario's plant, adversary and seed, like ``locsec
  run``);
- optionally a second panel with the position PCRB against time (:mod:`locsec.core.information`):
  along the nominal path, and the mean over the runs of the rollout's own per-run bound
  (:attr:`~locsec.sim.results.Rollout.pcrb`), so it costs one recursion.

Computing and drawing stay apart: :func:`map_data` returns a :class:`MapData`,
:func:`map_figure` draws it, :func:`write_map` writes the file. matplotlib is imported only
inside the drawing functions, so that the command line can check its arguments first.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.checks import as_nonneg_scalar
from locsec.control.registry import policy_label
from locsec.errors import ValidationError
from locsec.models.mission import nominal_path
from locsec.output.picture_files import METADATA, check_output_file
from locsec.store import atomic_path

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from locsec.config.scenario import Scenario
    from locsec.models.network import Network
    from locsec.models.plant import Plant
    from locsec.sim.results import Rollout

__all__ = [
    "MAP_SUFFIXES",
    "ControllerRun",
    "DetJGrid",
    "MapData",
    "Status",
    "check_output_file",
    "colour_norm",
    "controller_rollout",
    "det_j_grid",
    "draw_field",
    "draw_nodes",
    "draw_zones",
    "map_data",
    "map_figure",
    "plot_bounds",
    "resolve_scenario",
    "save_figure",
    "write_map",
]

FloatArray = NDArray[np.float64]

#: File types :func:`write_map` writes (matplotlib's savefig formats).
MAP_SUFFIXES: tuple[str, ...] = (".png", ".pdf", ".svg")
#: Monte Carlo runs of the controller's mean path by default.
DEFAULT_MAP_RUNS = 20
#: Grid points along the longer side of the map by default.
DEFAULT_RESOLUTION = 200
#: Largest grid side accepted (a 2000 x 2000 grid is 4e6 evaluations of det J).
MAX_RESOLUTION = 2000
#: The colour scale spans at most this many decades below its top (a range-only det J is exactly
#: 0 on the lines through two nodes: without a floor the scale would reach 1e-30).
DECADES = 4.0
#: Markers of the node kinds (:attr:`locsec.models.network.Network.kinds`).
NODE_MARKERS = {"range": "h", "bearing": "^", "rss": "s", "tdoa": "D"}


#: What a long map or film computation tells its caller it is doing (a command's status line):
#: called with a short phrase ("rollout: 10 of 20 runs of taylor", "det J on the grid", ...).
Status = Callable[[str], object]


def _silent(text: str) -> None:
    """The :data:`Status` of a caller that asked for none."""


# -- arguments ---------------------------------------------------------------------------------
def resolve_scenario(scenario: Any) -> Scenario:
    """A :class:`~locsec.config.scenario.Scenario` as it is, or one read from a path or a built-in
    name (``"letter"``), as ``locsec run`` reads its argument."""
    from locsec.config.scenario import Scenario, load_scenario

    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, str | os.PathLike):
        return load_scenario(scenario)
    raise ValidationError(
        "scenario", scenario, "must be a Scenario, a scenario file or the name 'letter'"
    )


def checked_count(name: str, value: Any, low: int, high: int) -> int:
    """An integer in ``[low, high]`` (no booleans, no floats)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValidationError(name, value, "must be an integer")
    if not low <= value <= high:
        raise ValidationError(name, value, f"must be in [{low}, {high}]")
    return int(value)


def checked_alpha(alpha: Any) -> float | None:
    if alpha is None:
        return None
    if isinstance(alpha, bool) or not isinstance(alpha, int | float | np.integer | np.floating):
        raise ValidationError("alpha", alpha, "must be a number")
    if not np.isfinite(alpha) or alpha < 0:
        raise ValidationError("alpha", alpha, "must be a finite number >= 0")
    return float(alpha)


# -- computing ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class DetJGrid:
    """``det J`` on a regular grid.

    Attributes
    ----------
    x : ndarray, shape (nx,)
        Cell centres along x (m).
    y : ndarray, shape (ny,)
        Cell centres along y (m).
    det_j : ndarray, shape (ny, nx)
        ``det J((x[i], y[j]))`` at ``det_j[j, i]`` (rows: y), in m^-4.
    """

    x: FloatArray
    y: FloatArray
    det_j: FloatArray

    @property
    def points(self) -> FloatArray:
        """The grid's points ``(ny, nx, 2)``."""
        gx, gy = np.meshgrid(self.x, self.y)
        return np.stack([gx, gy], axis=-1)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(left, right, bottom, top)`` of the cells, for ``imshow``."""
        dx = (self.x[-1] - self.x[0]) / max(1, self.x.size - 1)
        dy = (self.y[-1] - self.y[0]) / max(1, self.y.size - 1)
        return (
            float(self.x[0] - dx / 2),
            float(self.x[-1] + dx / 2),
            float(self.y[0] - dy / 2),
            float(self.y[-1] + dy / 2),
        )


def plot_bounds(
    points: ArrayLike, margin: float = 0.15, min_margin: float = 1.0
) -> tuple[float, float, float, float]:
    """``(xmin, xmax, ymin, ymax)`` covering ``points`` ``(..., 2)`` with a margin.

    The margin on each side is ``margin`` times the larger side of the bounding box, and at
    least ``min_margin`` metres. Non-finite points are ignored.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if pts.size == 0:
        raise ValidationError("points", [], "needs at least one finite point")
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = max(min_margin, margin * float(np.max(hi - lo)))
    return float(lo[0] - pad), float(hi[0] + pad), float(lo[1] - pad), float(hi[1] + pad)


def det_j_grid(
    network: Network,
    bounds: tuple[float, float, float, float],
    resolution: int = DEFAULT_RESOLUTION,
) -> DetJGrid:
    """``det J`` (eq. (3), :meth:`~locsec.models.network.Network.det_fim`) on a grid of square
    cells.

    Parameters
    ----------
    network : Network
        Any network (range nodes, or sensor models per node).
    bounds : (xmin, xmax, ymin, ymax)
        The area to cover (m), e.g. from :func:`plot_bounds`.
    resolution : int
        Points along the longer side (2 .. :data:`MAX_RESOLUTION`); the shorter side gets as
        many as keep the cells square (at least 2).

    Returns
    -------
    DetJGrid
    """
    resolution = checked_count("resolution", resolution, 2, MAX_RESOLUTION)
    xmin, xmax, ymin, ymax = (float(b) for b in bounds)
    if not (np.isfinite([xmin, xmax, ymin, ymax]).all() and xmin < xmax and ymin < ymax):
        raise ValidationError("bounds", bounds, "must be finite with xmin < xmax, ymin < ymax")
    span = max(xmax - xmin, ymax - ymin)
    nx = max(2, round(resolution * (xmax - xmin) / span))
    ny = max(2, round(resolution * (ymax - ymin) / span))
    x = np.linspace(xmin, xmax, nx)
    y = np.linspace(ymin, ymax, ny)
    gx, gy = np.meshgrid(x, y)
    det = network.det_fim(np.stack([gx, gy], axis=-1))  # one batched call, O(S) per point
    return DetJGrid(x, y, np.asarray(det, dtype=float))


def _nominal_bound(plant: Plant, states: FloatArray, prior_std: ArrayLike) -> FloatArray:
    """The position PCRB ``(T+1,)`` along one path ``(T+1, 4)`` (the rollout's recursion)."""
    from locsec.core.information import rollout_pcrb
    from locsec.models.dynamics import DoubleIntegrator

    if not isinstance(plant.dynamics, DoubleIntegrator):  # the recursion is eq. (2)'s
        return np.full(states.shape[0], np.nan)
    return rollout_pcrb(states[None], plant.network, plant.dynamics, np.asarray(prior_std))[0]


@dataclass(frozen=True)
class MapData:
    """Everything :func:`map_figure` draws.

    Attributes
    ----------
    name : str
        The scenario's name.
    grid : DetJGrid
    nodes : ndarray, shape (S, 2)
    kinds : tuple of str
        Each node's measurement kind.
    zones : tuple of Disc or Polygon
        The keep-out zones (:mod:`locsec.models.safety`).
    nominal : ndarray, shape (T+1, 2)
        The nominal path (:func:`locsec.models.mission.nominal_path`).
    paths : ndarray, shape (R, T+1, 2)
        The controller's true positions in each run.
    controller : str
    alpha : float
    nominal_bound : ndarray, shape (T+1,)
        Position PCRB along the nominal path (m).
    mean_bound : ndarray, shape (T+1,)
        Mean over the runs of each run's position PCRB (m).
    zone_margin : float
        The distance the agent keeps from every zone (``[safety] margin``, m).
    """

    name: str
    grid: DetJGrid
    nodes: FloatArray
    kinds: tuple[str, ...]
    zones: tuple[Any, ...]
    nominal: FloatArray
    paths: FloatArray
    controller: str
    alpha: float
    nominal_bound: FloatArray
    mean_bound: FloatArray
    zone_margin: float = 0.0

    @property
    def mean_path(self) -> FloatArray:
        """The controller's mean position at each step ``(T+1, 2)``."""
        return self.paths.mean(axis=0)

    @property
    def runs(self) -> int:
        return int(self.paths.shape[0])


class ControllerRun(NamedTuple):
    """One rollout of a controller on a scenario (:func:`controller_rollout`)."""

    scenario: Scenario
    plant: Plant
    adversary: Any
    result: Rollout
    seed: int


def controller_rollout(
    scenario: Scenario,
    controller: str | None = None,
    alpha: float | None = None,
    runs: int = DEFAULT_MAP_RUNS,
    seed: int | None = None,
    particles: int | None = None,
    status: Status | None = None,
) -> ControllerRun:
    """One :func:`~locsec.sim.rollout.rollout` of a controller on the scenario's plant, adversary,
    start and Monte Carlo settings (as ``locsec run`` rolls it out: the same runs for the same
    seed), with ``runs`` runs, and the seed and particle count replaced where given;
    ``status``: told what is being done (:data:`Status`)."""
    from locsec.sim.rollout import rollout

    if status is not None and not callable(status):
        raise ValidationError("status", status, "must be a callable (or None)")
    runs = checked_count("runs", runs, 1, 10**9)
    mc = scenario.monte_carlo
    seed = mc.seed if seed is None else checked_count("seed", seed, 0, 2**63 - 1)
    if particles is not None:
        particles = checked_count("particles", particles, 1, 10**9)
    ctrl = scenario.build_controller(name=controller, alpha=checked_alpha(alpha))
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=particles)
    tell = status or _silent
    done = [0]

    def progress(runs_done: int) -> None:
        done[0] += runs_done
        tell(f"rollout: {done[0]} of {runs} runs of {ctrl.name}")

    tell(f"rollout: 0 of {runs} runs of {ctrl.name}")
    result = rollout(
        plant,
        ctrl,
        adversary,
        scenario.build_start(),
        runs,
        seed,
        mc.self_localization_std,
        emulation=scenario.adversary.emulation,
        progress=progress,
    )
    return ControllerRun(scenario, plant, adversary, result, seed)


def map_data(
    scenario: Scenario | str | os.PathLike[str],
    controller: str | None = None,
    alpha: float | None = None,
    runs: int = DEFAULT_MAP_RUNS,
    seed: int | None = None,
    particles: int | None = None,
    resolution: int = DEFAULT_RESOLUTION,
    margin: float = 0.15,
    status: Status | None = None,
) -> MapData:
    """Compute a map: ``det J`` on a grid, the nominal path and a controller's runs.

    Parameters
    ----------
    scenario : Scenario, path or "letter"
    controller : str, optional
        A controller of :data:`locsec.control.registry.CONTROLLERS` (default: the scenario's).
    alpha : float, optional
        Its secrecy parameter (default: the scenario's).
    runs : int
        Monte Carlo runs of the controller (default 20).
    seed, particles : int, optional
        Override the scenario's seed and the adversary's particle count.
    resolution : int
        Grid points along the longer side (:func:`det_j_grid`).
    margin : float
        Margin around the drawn objects, as a fraction of the larger side (>= 0).
    status : callable, optional
        Told what is being done (:data:`Status`: the rollout's runs, the grid).

    Returns
    -------
    MapData
    """
    scenario = resolve_scenario(scenario)
    resolution = checked_count("resolution", resolution, 2, MAX_RESOLUTION)
    margin = as_nonneg_scalar("margin", margin)  # a finite number >= 0
    scenario, plant, adversary, result, _ = controller_rollout(
        scenario, controller, alpha, runs, seed, particles, status
    )
    nominal = nominal_path(plant, scenario.build_start())
    paths = result.states[..., :2]
    zones = () if plant.safety is None else tuple(plant.safety.keep_out)
    bounds = plot_bounds(
        np.concatenate(
            [plant.network.nodes, nominal[:, :2], paths.mean(axis=0), *map(zone_outline, zones)]
        ),
        margin,
    )
    pcrb = result.pcrb
    mean_bound = (
        np.full(result.steps + 1, np.nan) if pcrb is None else np.asarray(pcrb).mean(axis=0)
    )
    (status or _silent)(f"det J on the grid ({resolution} points along the longer side)")
    return MapData(
        name=scenario.name,
        grid=det_j_grid(plant.network, bounds, resolution),
        nodes=np.asarray(plant.network.nodes, dtype=float),
        kinds=tuple(plant.network.kinds),
        zones=zones,
        nominal=nominal[:, :2],
        paths=paths,
        controller=result.controller,
        alpha=result.alpha,
        nominal_bound=_nominal_bound(plant, nominal, adversary.prior_std),
        mean_bound=mean_bound,
        zone_margin=0.0 if plant.safety is None else float(plant.safety.margin),
    )


def zone_outline(zone: Any) -> FloatArray:
    """Points that bound a keep-out zone ``(M, 2)`` (a disc's bounding box, a polygon's
    vertices)."""
    if hasattr(zone, "vertices"):
        return np.asarray(zone.vertices, dtype=float)
    cx, cy = zone.center
    r = zone.radius
    return np.array([[cx - r, cy - r], [cx + r, cy + r]])


# -- drawing -----------------------------------------------------------------------------------
def colour_norm(det_j: FloatArray) -> Any:
    """The logarithmic colour scale of a det J field: its top at the 99.5th percentile (the
    field grows without bound near a bearing node), at most :data:`DECADES` decades deep; a
    linear scale if the field has no positive value (one range node: rank one)."""
    from matplotlib.colors import LogNorm, Normalize

    positive = det_j[np.isfinite(det_j) & (det_j > 0)]
    if positive.size == 0:
        return Normalize(0.0, 1.0, clip=True)
    top = float(np.quantile(positive, 0.995))
    bottom = max(float(positive.min()), top * 10.0**-DECADES)
    if bottom >= top:
        bottom = top / 10.0
    return LogNorm(bottom, top, clip=True)


def draw_field(ax: Axes, grid: DetJGrid) -> Any:
    """``det J`` as an image on a log scale; returns the image (for a colour bar)."""
    shown = np.where(np.isfinite(grid.det_j), grid.det_j, 0.0)
    return ax.imshow(
        shown,
        origin="lower",
        extent=grid.extent,
        norm=colour_norm(shown),
        cmap="viridis",
        interpolation="nearest",
        aspect="equal",
        zorder=0,
    )


def draw_nodes(ax: Axes, nodes: FloatArray, kinds: Sequence[str]) -> list[Any]:
    """The nodes, one marker per kind of measurement (labelled for the legend); returns the
    artists, one per kind."""
    kinds_arr = np.asarray(kinds)
    artists = []
    for kind in dict.fromkeys(kinds):
        at = nodes[kinds_arr == kind]
        artist = ax.scatter(
            at[:, 0],
            at[:, 1],
            marker=NODE_MARKERS.get(kind, "o"),
            s=120,
            color="white",
            edgecolor="black",
            linewidth=1.2,
            label=f"{kind} node{'s' if len(at) > 1 else ''}",
            zorder=6,
        )
        artists.append(artist)
    return artists


def draw_zones(ax: Axes, zones: Sequence[Any], margin: float = 0.0) -> list[Any]:
    """The keep-out zones, discs and convex polygons, with their margin as a dashed outline:
    :func:`locsec.output.plotting.draw_keep_out` (the trajectory figure's style). Returns the
    patches."""
    if not zones:
        return []
    from locsec.models.safety import Safety
    from locsec.output.plotting import draw_keep_out

    return draw_keep_out(ax, Safety(tuple(zones), margin=margin))


def _draw_map_axes(ax: Axes, data: MapData) -> Any:
    image = draw_field(ax, data.grid)
    draw_zones(ax, data.zones, data.zone_margin)
    for run in data.paths:
        ax.plot(run[:, 0], run[:, 1], color="tab:orange", alpha=0.25, lw=0.6, zorder=3)
    ax.plot(
        data.nominal[:, 0],
        data.nominal[:, 1],
        color="black",
        linestyle="--",
        marker="o",
        markersize=3,
        label="nominal (noise-free)",
        zorder=4,
    )
    mean = data.mean_path
    ax.plot(
        mean[:, 0],
        mean[:, 1],
        color="tab:orange",
        marker="o",
        markersize=3.5,
        lw=1.8,
        label=f"{policy_label(data.controller, data.alpha)}: mean of {data.runs} runs",
        zorder=5,
    )
    ax.plot(
        *data.nominal[0],
        linestyle="none",
        marker="s",
        markersize=8,
        color="black",
        markerfacecolor="white",
        label="start",
        zorder=7,
    )
    draw_nodes(ax, data.nodes, data.kinds)
    left, right, bottom, top = data.grid.extent
    ax.set_xlim(left, right)
    ax.set_ylim(bottom, top)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return image


def map_figure(
    scenario: Scenario | str | os.PathLike[str] | MapData,
    controller: str | None = None,
    alpha: float | None = None,
    runs: int = DEFAULT_MAP_RUNS,
    seed: int | None = None,
    particles: int | None = None,
    resolution: int = DEFAULT_RESOLUTION,
    bound: bool = True,
    status: Status | None = None,
) -> Figure:
    """The map figure: ``det J`` over the plane with the nodes, zones and paths.

    Parameters
    ----------
    scenario : Scenario, path, "letter" or MapData
        What to draw; a :class:`MapData` is drawn as it is (the other arguments but ``bound``
        are then ignored), anything else goes through :func:`map_data` first.
    controller, alpha, runs, seed, particles, resolution
        As in :func:`map_data`.
    bound : bool
        Add a panel with the position PCRB against time (nominal path and the controller's
        runs).
    status : callable, optional
        Told what is being done (:data:`Status`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from locsec.output.plotting import DET_J_UNIT

    data = (
        scenario
        if isinstance(scenario, MapData)
        else map_data(scenario, controller, alpha, runs, seed, particles, resolution, status=status)
    )
    (status or _silent)("drawing the map")
    import matplotlib.pyplot as plt
    from mpl_toolkits.axes_grid1 import make_axes_locatable

    # A fixed layout (fractions of the figure) and a colour bar that follows the map's
    # aspect-ratio box: a constrained layout would cost a third of the drawing time.
    if bound:
        fig = plt.figure(figsize=(11.0, 5.2))
        ax = fig.add_axes((0.065, 0.1, 0.54, 0.82))
        side = fig.add_axes((0.75, 0.1, 0.235, 0.82))
    else:
        fig = plt.figure(figsize=(7.8, 5.2))
        ax = fig.add_axes((0.09, 0.1, 0.76, 0.82))
    image = _draw_map_axes(ax, data)
    cax = make_axes_locatable(ax).append_axes("right", size="3%", pad=0.12)
    bar = fig.colorbar(image, cax=cax)
    bar.set_label(r"$\det\,\mathbf{J}(\mathbf{p})$ (" + DET_J_UNIT + ")", labelpad=2)
    ax.legend(fontsize=7, loc="best", framealpha=0.85)
    ax.set_title(f"{data.name}: the adversary's information over the plane")
    if bound:
        t = np.arange(data.nominal_bound.size)
        side.plot(t, data.nominal_bound, "k--o", ms=3, label="nominal path")
        side.plot(
            t,
            data.mean_bound,
            "-o",
            color="tab:orange",
            ms=3,
            label=f"{policy_label(data.controller, data.alpha)} (mean of {data.runs})",
        )
        side.set_xlabel("time step t")
        side.set_ylabel("position PCRB (m)")
        side.set_title("Posterior bound (PCRB)")
        side.grid(alpha=0.3)
        side.legend(fontsize=7)
    return fig


def save_figure(fig: Figure, target: Path, dpi: int = 150) -> Path:
    """Write ``fig`` to ``target`` atomically (format from its extension) and close it."""
    import matplotlib
    import matplotlib.pyplot as plt

    suffix = target.suffix.lower()
    try:
        # The SVG writer's ids (clip paths) are salted at random unless the salt is fixed.
        with (
            atomic_path(target, keep_suffix=True) as tmp,
            matplotlib.rc_context({"svg.hashsalt": "locsec"}),
        ):
            fig.savefig(tmp, dpi=dpi, format=suffix[1:], metadata=METADATA.get(suffix))
    finally:
        plt.close(fig)
    return target


def write_map(
    scenario: Scenario | str | os.PathLike[str],
    out: str | os.PathLike[str],
    controller: str | None = None,
    alpha: float | None = None,
    runs: int = DEFAULT_MAP_RUNS,
    seed: int | None = None,
    particles: int | None = None,
    resolution: int = DEFAULT_RESOLUTION,
    bound: bool = True,
    dpi: int = 150,
    force: bool = False,
    status: Status | None = None,
) -> Path:
    """Compute the map of ``scenario`` and write it to ``out`` (.png, .pdf or .svg).

    Arguments as in :func:`map_figure`; ``dpi`` for PNG; ``force``: replace a file locsec did
    not write (:func:`locsec.output.picture_files.check_output_file`). Returns the written path.
    """
    target = check_output_file(out, MAP_SUFFIXES, "out", force)
    dpi = checked_count("dpi", dpi, 10, 1200)
    fig = map_figure(
        scenario, controller, alpha, runs, seed, particles, resolution, bound, status=status
    )
    (status or _silent)(f"writing {target.name}")
    return save_figure(fig, target, dpi)
