"""Memory and time estimates of the pictures, before anything is computed: the map's ``det J``
grid (:func:`estimate_grid`), a film's frames (:func:`estimate_film`) and ``locsec map`` and
``locsec animate`` whole (:func:`estimate_picture`: their rollout as
:func:`locsec.studies.estimate.estimate_study` counts it, plus these).
"""

from __future__ import annotations

from typing import Any

from locsec.memory import BASE_BYTES, Estimate
from locsec.studies.estimate import estimate_study

__all__ = [
    "FILM_PARTICLE_BYTES",
    "FILM_PIXELS",
    "FRAME_PIXEL_BYTES",
    "FRAME_PIXEL_SECONDS",
    "GRID_BLOCK_NODE_BYTES",
    "GRID_BLOCK_NODE_SECONDS",
    "GRID_LOOP_NODES",
    "GRID_LOOP_NODE_SECONDS",
    "GRID_NODE_BLOCK",
    "GRID_POINT_BYTES",
    "GRID_POINT_SECONDS",
    "GRID_SENSOR_NODE_SECONDS",
    "PICTURE_BYTES",
    "PICTURE_SECONDS",
    "SENSOR_BLOCK_BYTES",
    "estimate_film",
    "estimate_grid",
    "estimate_picture",
]

#: Bytes per grid point of a map's ``det J`` field whatever its nodes (the grid's coordinates,
#: the stacked points, the sums per point, the field and the image drawn from it): peak RSS of
#: ``locsec map`` of the letter (3 and 30 nodes, the node-by-node path) grew by 122 and 107 bytes
#: per point from resolution 200 to 1200 (``benchmarks/estimate_pictures.py``).
GRID_POINT_BYTES = 120
#: Bytes per grid point and node of a node block of the range engine's broadcast path
#: (:func:`locsec.core.fisher.det_fim_unchecked` beyond 64 nodes, in blocks of 256 nodes: the
#: offsets, squared ranges, double angles and running sums of a block, about 8 doubles): 300
#: nodes at resolution 200 and 600, 48 and 61 bytes per point and node of the block beyond the
#: letter's peak RSS (same benchmark). Up to 64 nodes the sums run node by node over the points
#: (no such term).
GRID_BLOCK_NODE_BYTES = 64
#: Nodes per block of that path and the most nodes of the node-by-node path
#: (:mod:`locsec.core.fisher`), and the terms of one block of the sensor models' engine
#: (:func:`locsec.core.sensor_fim.sensor_fim`: positions in chunks of 2^16 point-node terms,
#: about 13 MiB of temporaries whatever the grid).
GRID_NODE_BLOCK = 256
GRID_LOOP_NODES = 64
SENSOR_BLOCK_BYTES = 16 * 2**20
#: CPU seconds per grid point whatever its nodes (the field's per-point work, its colour scale
#: and the image resampled for the figure): the letter's map went from 2.4 s to 3.2 s CPU
#: between resolution 200 and 1200 (1.4e6 more points) at 3 nodes.
GRID_POINT_SECONDS = 5.5e-7
#: CPU seconds per grid point and node: the range engine node by node (up to 64 nodes; 30
#: nodes against 3 at resolution 1200, +0.2 s for 3.9e7 point-nodes), broadcast in blocks
#: (300 nodes: +0.9 s at resolution 200 and +8.4 s at 600 over the 3 nodes' map, 1.2e7 and
#: 1.1e8 point-nodes, its temporaries' page faults included) and the sensor models' engine
#: (``det_j_grid`` of 3 to 300 bearing nodes at 200 and 600: 32 to 44 ns beyond 3 nodes).
GRID_LOOP_NODE_SECONDS = 8e-9
GRID_BLOCK_NODE_SECONDS = 7.5e-8
GRID_SENSOR_NODE_SECONDS = 4e-8
#: CPU seconds of a picture whatever its grid (importing matplotlib, drawing the figure and its
#: posterior-bound panel, saving it), and the bytes matplotlib adds to the process: the
#: letter's map at resolution 200 took 2.4 s CPU and 228 MiB peak RSS, against 0.7 s and
#: 162 MiB for its rollout alone as :func:`estimate_study` counts it.
PICTURE_SECONDS = 1.5
PICTURE_BYTES = 60 * 2**20
#: Bytes per pixel of a film's frame in flight (the canvas RGBA, its RGB copy, the palette frame,
#: the saved background and the GIF writer's previous frame and delta).
FRAME_PIXEL_BYTES = 16
#: CPU seconds per pixel of a frame (drawing its artists, blitting, the RGB copy, quantising,
#: LZW): ``locsec animate`` of the letter at its default 1100 x 560 pixels took 3.6 s and 6.5 s
#: CPU for 21 and 81 frames (``benchmarks/estimate_pictures.py``), 48 ms per frame (it was
#: 5e-7, from wall times of 550 x 280 frames on a loaded machine: 4.2x the CPU time at 81
#: frames).
FRAME_PIXEL_SECONDS = 8e-8
#: Bytes per particle and step that a film keeps (positions and weight, :class:`AnimationData`).
FILM_PARTICLE_BYTES = 24


def estimate_grid(points: int, nodes: int, what: str, plain: bool = True) -> Estimate:
    """Memory and time of the ``det J`` field on ``points`` grid points over ``nodes`` nodes
    (:func:`locsec.output.maps.det_j_grid`) and of its image.

    ``plain``: a range-only network (:attr:`locsec.models.network.Network.plain`), whose engine
    sums node by node over the points up to :data:`GRID_LOOP_NODES` nodes (and from 2048
    points) and otherwise broadcasts over blocks of :data:`GRID_NODE_BLOCK` nodes; the sensor
    models' engine works in blocks of a fixed size (:data:`SENSOR_BLOCK_BYTES`). Every point
    costs :data:`GRID_POINT_BYTES` and :data:`GRID_POINT_SECONDS`, every point and node the
    engine's seconds.
    """
    points, nodes = int(points), int(nodes)
    memory = BASE_BYTES + points * GRID_POINT_BYTES
    if not plain:
        memory += SENSOR_BLOCK_BYTES
        per_node = GRID_SENSOR_NODE_SECONDS
    elif nodes <= GRID_LOOP_NODES and points >= 2048:
        per_node = GRID_LOOP_NODE_SECONDS
    else:
        memory += points * min(nodes, GRID_NODE_BLOCK) * GRID_BLOCK_NODE_BYTES
        per_node = GRID_BLOCK_NODE_SECONDS
    seconds = points * (GRID_POINT_SECONDS + nodes * per_node)
    return Estimate(memory, 0, f"{what} ({points} grid points x {nodes} nodes)", seconds)


def estimate_film(steps: int, particles: int, pixels: int, what: str) -> Estimate:
    """Memory and time of a film of ``steps + 1`` frames of ``pixels`` pixels: the frames are
    streamed (:mod:`locsec.output.gif`), so only the particles of every step grow with them."""
    frames = int(steps) + 1
    memory = BASE_BYTES + frames * int(particles) * FILM_PARTICLE_BYTES
    memory += int(pixels) * FRAME_PIXEL_BYTES
    return Estimate(
        memory,
        0,
        f"{what} ({frames} frames x {pixels} pixels)",
        frames * int(pixels) * FRAME_PIXEL_SECONDS,
    )


#: Pixels of a film's frame at the default 100 dpi (11 x 5.6 inches).
FILM_PIXELS = 1100 * 560


def estimate_picture(
    scenario: Any,
    command: str,
    runs: int,
    particles: int,
    resolution: int,
    what: str,
    pixels: int = FILM_PIXELS,
    controller: str | None = None,
) -> Estimate:
    """Memory and time of ``locsec map`` (``command = "map"``) or ``animate``: the rollout of
    ``runs`` runs with the scenario's controller (:func:`estimate_study`), the ``det J`` grid of
    up to ``resolution^2`` points over the nodes (:func:`estimate_grid`) and, for a film, its
    ``T + 1`` frames of ``pixels`` pixels (:func:`estimate_film`), the largest part counted on
    top of the rollout's."""
    study = estimate_study(
        scenario.with_updates(
            {"monte_carlo.runs": int(runs), "adversary.particles": int(particles)}
        ),
        1,
        [(controller or scenario.controller.name, {})],
        what,
    )
    network = scenario.build_network()
    grid = estimate_grid(int(resolution) ** 2, network.n_nodes, what, network.plain)
    parts = [grid]
    if command == "animate":
        parts.append(estimate_film(scenario.steps, particles, pixels, what))
    memory = study.memory + PICTURE_BYTES + sum(p.memory - BASE_BYTES for p in parts)
    labels = [study.what] + [p.what.removeprefix(what).strip(" ()") for p in parts]
    seconds = study.step_seconds + PICTURE_SECONDS + sum(p.step_seconds for p in parts)
    return Estimate(memory, study.particle_steps, f"{labels[0]} ({'; '.join(labels[1:])})", seconds)
