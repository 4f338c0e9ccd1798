r"""One Monte Carlo run as a film: the ``locsec animate`` command.

Each frame is one step ``t = 0 .. T`` of one run ``K``: the agent's true path so far against the
nominal path, the nodes and keep-out zones over the ``det J`` field (computed once, as in
:mod:`locsec.output.maps`), the adversary's particle cloud (each particle's opacity follows its
weight) and its estimate, and a side panel with ``det J(p_t)`` and the adversary's position
error ``||p^_t - p_t||`` against time (with the run's position PCRB), a marker moving along.

No second simulator: the run comes from :func:`locsec.sim.rollout.rollout` on the scenario's
plant, adversary and seed (as ``locsec run``; only the blocks of 10 runs up to ``K`` are
rolled out, and they are the same as in the full study: each block has its own random
streams). The rollout keeps the adversary's estimates but not its particles, so the recorded
measurements are filtered again by :func:`locsec.sim.rollout.filter_beliefs` with the same filter
and streams, which gives back the rollout's beliefs bit for bit; the particles of run ``K`` are
kept at every step.

The frames are drawn by blitting (:func:`frames`: the field, the axes and the colour bar once,
the moving artists per frame). Each frame goes to the file as it is drawn (memory does not grow
with the frames): GIF files through :class:`locsec.output.gif.GifStream` (Pillow's encoder, one
palette for every frame: no flicker), MP4 files by ffmpeg through matplotlib's
``FFMpegWriter`` (the ffmpeg on the ``PATH``, else the one of ``imageio-ffmpeg`` if that is
installed; without either, a clear error before anything is computed).
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from locsec.control.registry import policy_label
from locsec.errors import LocsecError, ValidationError
from locsec.models.mission import nominal_path
from locsec.output.gif import GifStream
from locsec.output.maps import (
    DetJGrid,
    Status,
    check_output_file,
    checked_alpha,
    checked_count,
    controller_rollout,
    det_j_grid,
    draw_field,
    draw_nodes,
    draw_zones,
    plot_bounds,
    resolve_scenario,
    save_figure,
    zone_outline,
)
from locsec.output.picture_files import MARK
from locsec.store import atomic_path

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from locsec.config.scenario import Scenario

__all__ = [
    "ANIMATION_SUFFIXES",
    "AnimationData",
    "Film",
    "animate",
    "animation_data",
    "animation_figure",
    "check_writer",
    "frames",
    "write_frame",
]

FloatArray = NDArray[np.float64]

#: File types :func:`animate` writes.
ANIMATION_SUFFIXES: tuple[str, ...] = (".gif", ".mp4")
#: Frames per second by default.
DEFAULT_FPS = 2
#: Grid points along the longer side of the background by default (a coarser grid than the
#: map's: the field is drawn under the cloud at a smaller size).
DEFAULT_ANIMATION_RESOLUTION = 120
#: At most this many particles are drawn per frame (the heaviest, in a fixed order).
MAX_DRAWN_PARTICLES = 4000
#: The particles' colour (visible on the dark and the bright end of the colour map).
PARTICLE_COLOUR = "#ff3cd2"


@dataclass(frozen=True)
class AnimationData:
    """One run, step by step: everything :func:`animation_figure` draws.

    Attributes
    ----------
    name : str
        The scenario's name.
    run : int
        The run ``K`` of the scenario's Monte Carlo study.
    controller : str
    alpha : float
    grid : DetJGrid
        ``det J`` over the drawn area.
    nodes : ndarray, shape (S, 2)
        The run's nodes (its true nodes when the scenario's nodes are uncertain).
    kinds : tuple of str
    zones : tuple of Disc or Polygon
    nominal : ndarray, shape (T+1, 2)
        The nominal path (:func:`locsec.models.mission.nominal_path`).
    positions : ndarray, shape (T+1, 2)
        The run's true positions.
    estimates : ndarray, shape (T+1, 4)
        The adversary's state estimate after each step's measurement (``t = 0``: its prior
        mean; position first), equal to the rollout's ``estimates[K]``.
    particles : ndarray, shape (T+1, N, 2)
        The adversary's particle positions at each step.
    weights : ndarray, shape (T+1, N)
        Their normalised weights.
    det_j : ndarray, shape (T+1,)
        ``det J`` at the true position (the rollout's ``det_j[K]``).
    nominal_det_j : ndarray, shape (T+1,)
        ``det J`` along the nominal path.
    pcrb : ndarray, shape (T+1,)
        The run's position PCRB (NaN where the rollout has none).
    zone_margin : float
        The distance the agent keeps from every zone (``[safety] margin``, m).
    """

    name: str
    run: int
    controller: str
    alpha: float
    grid: DetJGrid
    nodes: FloatArray
    kinds: tuple[str, ...]
    zones: tuple[Any, ...]
    nominal: FloatArray
    positions: FloatArray
    estimates: FloatArray
    particles: FloatArray
    weights: FloatArray
    det_j: FloatArray
    nominal_det_j: FloatArray
    pcrb: FloatArray
    zone_margin: float = 0.0

    @property
    def steps(self) -> int:
        """Control steps ``T`` (frames: ``T + 1``)."""
        return int(self.positions.shape[0] - 1)

    @property
    def error(self) -> FloatArray:
        """The adversary's position error ``||p^_t - p_t||`` ``(T+1,)`` (m)."""
        gap = self.estimates[:, :2] - self.positions
        return np.hypot(gap[:, 0], gap[:, 1])


def animation_data(
    scenario: Scenario | str | os.PathLike[str],
    controller: str | None = None,
    alpha: float | None = None,
    run: int = 0,
    seed: int | None = None,
    particles: int | None = None,
    resolution: int = DEFAULT_ANIMATION_RESOLUTION,
    status: Status | None = None,
) -> AnimationData:
    """Roll out run ``run`` of a controller and filter its measurements again, keeping the
    adversary's particles at every step.

    Parameters
    ----------
    scenario : Scenario, path or "letter"
    controller : str, optional
        A controller of :data:`locsec.control.registry.CONTROLLERS` (default: the scenario's).
    alpha : float, optional
        Its secrecy parameter (default: the scenario's).
    run : int
        Which run of the scenario's Monte Carlo study (``0 .. runs - 1``).
    seed, particles : int, optional
        Override the scenario's seed and the adversary's particle count.
    resolution : int
        Grid points of the ``det J`` background along its longer side.
    status : callable, optional
        Told what is being done (:data:`locsec.output.maps.Status`).

    Returns
    -------
    AnimationData
    """
    from locsec.core.streams import RUN_BLOCK
    from locsec.sim.rollout import filter_beliefs

    scenario = resolve_scenario(scenario)
    total = scenario.monte_carlo.runs
    if isinstance(run, bool) or not isinstance(run, int | np.integer):
        raise ValidationError("run", run, "must be an integer")
    if not 0 <= run < total:
        raise ValidationError(
            "run", run, f"must be in 0..{total - 1} (the scenario's {total} Monte Carlo runs)"
        )
    resolution = checked_count("resolution", resolution, 2, 2000)
    # The blocks up to run K: the same random streams as the scenario's own study.
    needed = min(total, (int(run) // RUN_BLOCK + 1) * RUN_BLOCK)
    scenario, plant, adversary, result, seed_used = controller_rollout(
        scenario, controller, checked_alpha(alpha), needed, seed, particles, status
    )
    tell = status or (lambda text: None)
    tell(f"the adversary's particles of run {run}")
    steps = result.steps
    n = adversary.n_particles
    cloud = np.empty((steps + 1, n, 2))
    log_w = np.empty((steps + 1, n))
    estimates = np.empty((steps + 1, result.estimates.shape[-1]))
    for t, belief in enumerate(filter_beliefs(result, adversary, seed_used)):
        cloud[t] = belief.particles[run, :, :2]
        log_w[t] = belief.log_weights[run]
        estimates[t] = adversary.moments(belief, covariance=False)[0][run]
    weights = np.exp(log_w - log_w.max(axis=1, keepdims=True))
    weights /= weights.sum(axis=1, keepdims=True)
    positions = result.states[run, :, :2]
    # With uncertain nodes (locsec.models.uncertain): the nodes the adversary of this run measures
    # with.
    network = (
        plant.network
        if result.true_nodes is None
        else dataclasses.replace(plant.network, nodes=result.true_nodes[run])
    )
    nominal = nominal_path(plant, scenario.build_start())[:, :2]
    zones = () if plant.safety is None else tuple(plant.safety.keep_out)
    bounds = plot_bounds(
        np.concatenate(
            [network.nodes, nominal, positions, estimates[:, :2], *map(zone_outline, zones)]
        )
    )
    pcrb = np.full(steps + 1, np.nan) if result.pcrb is None else result.pcrb[run]
    tell(f"det J on the grid ({resolution} points along the longer side)")
    return AnimationData(
        name=scenario.name,
        run=int(run),
        controller=result.controller,
        alpha=result.alpha,
        grid=det_j_grid(network, bounds, resolution),
        nodes=np.asarray(network.nodes, dtype=float),
        kinds=tuple(plant.network.kinds),
        zones=zones,
        nominal=nominal,
        positions=positions,
        estimates=estimates,
        particles=cloud,
        weights=weights,
        det_j=result.det_j[run],
        nominal_det_j=network.det_fim(nominal),
        pcrb=np.asarray(pcrb, dtype=float),
        zone_margin=0.0 if plant.safety is None else float(plant.safety.margin),
    )


def _drawn(weights: FloatArray) -> NDArray[np.intp]:
    """The particles drawn: all of them, or the :data:`MAX_DRAWN_PARTICLES` heaviest."""
    if weights.size <= MAX_DRAWN_PARTICLES:
        return np.arange(weights.size)
    return np.sort(np.argsort(-weights, kind="stable")[:MAX_DRAWN_PARTICLES])


class Film(NamedTuple):
    """The animation's figure and what moves in it (:func:`animation_figure`).

    Attributes
    ----------
    figure : matplotlib.figure.Figure
        Drawn at step 0.
    show : callable
        ``show(t)`` for ``t = 0 .. T`` moves every artist of ``moving`` to step ``t`` in place
        (the field, the nominal path and the axes stay).
    moving : tuple of matplotlib artists
        The artists ``show`` changes (and the ones drawn above them): a writer draws the rest
        once and only these per frame.
    """

    figure: Figure
    show: Callable[[int], None]
    moving: tuple[Any, ...]


def animation_figure(data: AnimationData) -> Film:
    """The animation's figure: the map on the left, det J and the error on the right.

    Parameters
    ----------
    data : AnimationData

    Returns
    -------
    Film
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgba

    from locsec.output.plotting import DET_J_UNIT

    fig = plt.figure(figsize=(11.0, 5.6), layout="constrained")
    grid_spec = fig.add_gridspec(2, 2, width_ratios=[2.0, 1.0])
    ax = fig.add_subplot(grid_spec[:, 0])
    top = fig.add_subplot(grid_spec[0, 1])
    bottom = fig.add_subplot(grid_spec[1, 1], sharex=top)

    image = draw_field(ax, data.grid)
    fig.colorbar(
        image, ax=ax, shrink=0.8, label=r"$\det\,\mathbf{J}(\mathbf{p})$ (" + DET_J_UNIT + ")"
    )
    draw_zones(ax, data.zones, data.zone_margin)
    ax.plot(
        data.nominal[:, 0],
        data.nominal[:, 1],
        color="black",
        linestyle="--",
        marker="o",
        markersize=3,
        label="nominal (noise-free)",
        zorder=3,
    )
    nodes = draw_nodes(ax, data.nodes, data.kinds)
    cloud = ax.scatter(
        data.particles[0, :1, 0],
        data.particles[0, :1, 1],
        s=4,
        color=PARTICLE_COLOUR,
        linewidths=0,
        label="adversary's particles (opacity: weight)",
        zorder=4,
    )
    (path,) = ax.plot([], [], color="tab:orange", lw=2.0, marker="o", ms=3.5, zorder=5)
    (agent,) = ax.plot(
        [],
        [],
        linestyle="none",
        marker="o",
        ms=9,
        color="tab:orange",
        markeredgecolor="black",
        label=f"agent ({policy_label(data.controller, data.alpha)})",
        zorder=7,
    )
    (estimate,) = ax.plot(
        [],
        [],
        linestyle="none",
        marker="X",
        ms=10,
        color="red",
        markeredgecolor="white",
        label="adversary's estimate",
        zorder=8,
    )
    (gap,) = ax.plot([], [], color="red", lw=1.0, linestyle=":", zorder=6)
    left, right, low, high = data.grid.extent
    ax.set_xlim(left, right)
    ax.set_ylim(low, high)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    legend = ax.legend(fontsize=7, loc="lower left", framealpha=0.85, markerscale=0.8)
    legend.set_zorder(10)
    title = ax.set_title(" ")

    t_axis = np.arange(data.steps + 1)
    top.plot(t_axis, data.nominal_det_j, "k--", lw=1.0, label="nominal path")
    top.plot(t_axis, data.det_j, "-", color="tab:orange", lw=1.2, label="this run")
    (det_marker,) = top.plot([], [], "o", color="tab:orange", ms=8, markeredgecolor="black")
    top.set_ylabel(r"$\det\,\mathbf{J}(\mathbf{p}_t)$ (" + DET_J_UNIT + ")")
    top.grid(alpha=0.3)
    top.legend(fontsize=7)
    top.tick_params(labelbottom=False)
    error = data.error
    bottom.plot(t_axis, error, "-", color="red", lw=1.2, label="adversary's error")
    if np.isfinite(data.pcrb).any():
        bottom.plot(t_axis, data.pcrb, "k:", lw=1.0, label="position PCRB")
    (err_marker,) = bottom.plot([], [], "X", color="red", ms=9, markeredgecolor="black")
    bottom.set_xlabel("time step t")
    bottom.set_ylabel("position error (m)")
    bottom.set_ylim(bottom=0.0)
    bottom.grid(alpha=0.3)
    bottom.legend(fontsize=7)
    base = np.array(to_rgba(PARTICLE_COLOUR))

    def show(t: int) -> None:
        keep = _drawn(data.weights[t])
        w = data.weights[t, keep]
        colours = np.tile(base, (keep.size, 1))
        colours[:, 3] = 0.15 + 0.85 * w / w.max()  # opacity follows the weight
        cloud.set_offsets(data.particles[t, keep])
        # (an (N, 4) RGBA array, which matplotlib's stubs do not list; set_facecolors: its alias)
        cloud.set_facecolor(colours)  # type: ignore[arg-type]
        path.set_data(data.positions[: t + 1, 0], data.positions[: t + 1, 1])
        agent.set_data(data.positions[t : t + 1, 0], data.positions[t : t + 1, 1])
        estimate.set_data(data.estimates[t : t + 1, 0], data.estimates[t : t + 1, 1])
        gap.set_data(
            [data.positions[t, 0], data.estimates[t, 0]],
            [data.positions[t, 1], data.estimates[t, 1]],
        )
        det_marker.set_data([t], [data.det_j[t]])
        err_marker.set_data([t], [error[t]])
        title.set_text(
            f"{data.name}, run {data.run}: t = {t} of {data.steps}, "
            f"error {error[t]:.2f} m, det J {data.det_j[t]:.3g}"
        )

    show(0)
    moving = (cloud, path, agent, estimate, gap, *nodes, legend, det_marker, err_marker, title)
    return Film(fig, show, moving)


def frames(film: Film, steps: int, dpi: int = 100) -> Iterator[Any]:
    """The frames ``t = 0 .. steps`` of ``film`` as RGB ``PIL.Image`` images.

    The figure is laid out and drawn once without the moving artists; each frame restores that
    picture and draws only ``film.moving`` over it, in their z-order (blitting: a frame costs
    a few artists, not the axes, ticks and colour bar again).
    """
    from PIL import Image

    fig = film.figure
    fig.set_dpi(dpi)
    # The backend's canvas, Agg-based (copy_from_bbox, buffer_rgba: not FigureCanvasBase's)
    canvas: Any = fig.canvas
    canvas.draw()  # the layout, at step 0
    fig.set_layout_engine("none")
    moving = sorted(film.moving, key=lambda a: a.get_zorder())
    for artist in moving:
        artist.set_animated(True)
    try:
        canvas.draw()
        background = canvas.copy_from_bbox(fig.bbox)
        size = canvas.get_width_height(physical=True)
        for t in range(steps + 1):
            film.show(t)
            canvas.restore_region(background)
            for artist in moving:
                fig.draw_artist(artist)
            rgba = np.asarray(canvas.buffer_rgba())
            yield Image.frombuffer("RGBA", size, rgba.tobytes(), "raw", "RGBA", 0, 1).convert("RGB")
    finally:
        for artist in moving:
            artist.set_animated(False)


def _palette(images: Iterable[Any]) -> Iterator[Any]:
    """The frames in one 256-colour palette, that of the first frame (fast octree, no
    dithering), one at a time: the colours do not flicker from frame to frame, and the GIF
    writer does not quantise every frame again (most of its time otherwise)."""
    from PIL import Image

    first = None
    for im in images:
        if first is None:
            first = im.quantize(256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
            yield first
        else:
            yield im.quantize(palette=first, dither=Image.Dither.NONE)


def check_writer(target: str | os.PathLike[str]) -> str:
    """The matplotlib movie writer for ``target``'s extension: ``"pillow"`` for GIF,
    ``"ffmpeg"`` for MP4.

    Raises
    ------
    LocsecError
        For MP4 when no ffmpeg is found (neither on the ``PATH`` nor from ``imageio-ffmpeg``),
        naming what to install.
    """
    suffix = Path(os.fspath(target)).suffix.lower()
    if suffix not in ANIMATION_SUFFIXES:
        raise ValidationError(
            "out", os.fspath(target), f"must be a file ending in {', '.join(ANIMATION_SUFFIXES)}"
        )
    if suffix == ".gif":
        return "pillow"
    if _ffmpeg_path() is None:
        raise LocsecError(
            "writing .mp4 needs ffmpeg, which is not installed: install ffmpeg (e.g. "
            "`apt-get install ffmpeg`) or `pip install imageio-ffmpeg`, or write a .gif"
        )
    return "ffmpeg"


def _ffmpeg_path() -> str | None:
    """ffmpeg: matplotlib's setting if it names a program found, else imageio-ffmpeg's."""
    import matplotlib

    found = shutil.which(matplotlib.rcParams["animation.ffmpeg_path"])
    if found:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    try:
        return str(imageio_ffmpeg.get_ffmpeg_exe())
    except RuntimeError:  # the package without its binary
        return None


def _ended(code: int) -> str:
    """How a child process ended: ``exit code 1`` or ``signal SIGXFSZ``."""
    import signal

    if code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"exit code {code}"


def _movie_writer(fps: int) -> Any:
    """matplotlib's ffmpeg writer (H.264 in an MP4 container) fed the blitted frames."""
    from matplotlib import animation

    program = _ffmpeg_path()
    if program is None:  # pragma: no cover (check_writer came first)
        raise LocsecError("writing .mp4 needs ffmpeg")

    class _FFMpeg(animation.FFMpegWriter):
        """The ffmpeg found (matplotlib's global settings unchanged), fed frames drawn by
        :func:`frames` (blitted) instead of drawing the whole figure for every frame."""

        @classmethod
        def bin_path(cls) -> str:
            return str(program)

        def write_image(self, image: Any) -> None:
            rgba = image.convert("RGBA")
            if rgba.size != tuple(self.frame_size):  # rounding of inches x dpi
                rgba = rgba.resize(tuple(self.frame_size))
            self._proc.stdin.write(rgba.tobytes())  # type: ignore[attr-defined]  # MovieWriter's pipe

    return _FFMpeg(
        fps=fps,
        codec="libx264",
        extra_args=["-pix_fmt", "yuv420p", "-f", "mp4"],
        metadata={"comment": MARK},  # locsec's mark (locsec.output.picture_files)
    )


def animate(
    scenario: Scenario | str | os.PathLike[str] | AnimationData,
    out: str | os.PathLike[str],
    controller: str | None = None,
    alpha: float | None = None,
    run: int = 0,
    fps: int = DEFAULT_FPS,
    seed: int | None = None,
    particles: int | None = None,
    resolution: int = DEFAULT_ANIMATION_RESOLUTION,
    dpi: int = 100,
    force: bool = False,
    status: Status | None = None,
) -> Path:
    """Write the film of one run (one frame per step ``t = 0 .. T``) to ``out``.

    Parameters
    ----------
    scenario : Scenario, path, "letter" or AnimationData
        What to film; an :class:`AnimationData` is drawn as it is (``controller``, ``alpha``,
        ``run``, ``seed``, ``particles`` and ``resolution`` are then ignored).
    out : path
        ``.gif`` (Pillow) or ``.mp4`` (ffmpeg).
    controller, alpha, run, seed, particles, resolution
        As in :func:`animation_data`.
    fps : int
        Frames per second (1 .. 60).
    dpi : int
        Resolution of the frames (the figure is 11 x 5.6 inches).
    force : bool
        Replace a file locsec did not write (:mod:`locsec.output.picture_files`).
    status : callable, optional
        Told what is being done (:data:`locsec.output.maps.Status`: the rollout, each frame).

    Returns
    -------
    Path
        The written file.
    """
    target = check_output_file(out, ANIMATION_SUFFIXES, "out", force)
    kind = check_writer(target)
    fps = checked_count("fps", fps, 1, 60)
    dpi = checked_count("dpi", dpi, 10, 600)
    data = (
        scenario
        if isinstance(scenario, AnimationData)
        else animation_data(
            scenario, controller, alpha, run, seed, particles, resolution, status=status
        )
    )
    tell = status or (lambda text: None)
    import matplotlib.pyplot as plt

    film = animation_figure(data)
    try:
        with atomic_path(target, keep_suffix=True) as tmp:
            if kind == "pillow":
                # one frame at a time, from the drawing to the file: memory does not grow
                # with the frames (locsec.output.gif)
                with open(tmp, "wb") as fh:
                    stream = GifStream(fh, duration=round(1000 / fps), loop=0, comment=MARK)
                    for t, image in enumerate(_palette(frames(film, data.steps, dpi))):
                        tell(f"frame {t + 1} of {data.steps + 1}")
                        stream.append(image)
                    stream.close()
            else:
                writer = _movie_writer(fps)
                try:
                    # setup first: it may round the figure's size to even pixels (H.264)
                    with writer.saving(film.figure, str(tmp), dpi):
                        for t, image in enumerate(frames(film, data.steps, dpi)):
                            tell(f"frame {t + 1} of {data.steps + 1}")
                            writer.write_image(image)
                except subprocess.CalledProcessError as exc:  # ffmpeg died (a full disk, say)
                    raise LocsecError(
                        f"cannot write to {target}: ffmpeg failed ({_ended(exc.returncode)}; a "
                        "full disk or a file size limit?)"
                    ) from None
    finally:
        plt.close(film.figure)
    return target


def write_frame(
    data: AnimationData,
    t: int,
    out: str | os.PathLike[str],
    dpi: int = 100,
    force: bool = False,
) -> Path:
    """Write frame ``t`` of the film as a still image (.png, .pdf or .svg); ``force``: replace
    a file locsec did not write."""
    from locsec.output.maps import MAP_SUFFIXES

    target = check_output_file(out, MAP_SUFFIXES, "out", force)
    t = checked_count("t", t, 0, data.steps)
    film = animation_figure(data)
    film.show(t)
    return save_figure(film.figure, target, checked_count("dpi", dpi, 10, 600))
