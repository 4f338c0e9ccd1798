"""Wall time of ``locsec map`` and ``locsec animate`` on the letter scenario.

What is measured
----------------
- ``map``: the letter's map (det J on a 200-point grid, the nominal path, the scenario's
  controller over 20 Monte Carlo runs, the PCRB panel) written as a 150-dpi PNG, by
  :func:`locsec.output.maps.write_map` in one process (``in_process``: imports done, the median of
  ``repeats`` calls after one warm-up), with its parts (``map_data``: rollout and grid;
  ``figure_and_png``: drawing and writing); and by the command ``locsec map letter --out ...``
  in a fresh interpreter (``cli``: imports included, what a user waits for). Target: the
  figure written in under 3 s.
- ``animate``: the letter's run 0 as a GIF with one frame per step (11 frames, 1100 x 560),
  by :func:`locsec.output.animation.animate` in one process (with its parts: ``animation_data``, the
  rollout of one block of 10 runs and the re-filtering that keeps the particles; and
  ``frames_and_gif``) and by ``locsec animate letter --out ...`` in a fresh interpreter.
  Target: under 20 s on the machine's 2 cores.

The machine is shared: the 1-minute load average is stored beside the times (a load of 6 on 2
cores makes every time about three times longer than on an idle machine).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from common import median_seconds, write_results

MAP_TARGET_SECONDS = 3.0
ANIMATE_TARGET_SECONDS = 20.0


def cli_seconds(argv: list[str], repeats: int) -> list[float]:
    """Wall times of ``python -m locsec ARGV`` in fresh interpreters."""
    times = []
    for _ in range(repeats):
        tic = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "locsec", *argv],
            check=True,
            stdout=subprocess.DEVNULL,
            env=os.environ.copy(),
        )
        times.append(time.perf_counter() - tic)
    return times


def measure_map(folder: Path, repeats: int) -> dict[str, Any]:
    from locsec.output.maps import map_data, map_figure, save_figure, write_map

    out = folder / "map.png"
    in_process = median_seconds(lambda: write_map("letter", out), repeats)
    data = median_seconds(lambda: map_data("letter"), repeats)
    prepared = map_data("letter")
    drawing = median_seconds(lambda: save_figure(map_figure(prepared), out), repeats)
    cli = cli_seconds(["map", "letter", "--out", str(out)], repeats)
    return {
        "in_process_median_seconds": in_process,
        "map_data_median_seconds": data,
        "figure_and_png_median_seconds": drawing,
        "cli_seconds": cli,
        "cli_median_seconds": float(np.median(cli)),
        "target_seconds": MAP_TARGET_SECONDS,
        "meets_target_in_process": bool(in_process <= MAP_TARGET_SECONDS),
        "meets_target_cli": bool(np.median(cli) <= MAP_TARGET_SECONDS),
        "png_bytes": out.stat().st_size,
    }


def measure_animate(folder: Path, repeats: int) -> dict[str, Any]:
    from PIL import Image

    from locsec.output.animation import animate, animation_data

    out = folder / "run.gif"
    in_process = median_seconds(lambda: animate("letter", out), repeats)
    data = median_seconds(lambda: animation_data("letter"), repeats)
    prepared = animation_data("letter")
    writing = median_seconds(lambda: animate(prepared, out), repeats)
    cli = cli_seconds(["animate", "letter", "--out", str(out)], repeats)
    with Image.open(out) as im:
        frames, size = im.n_frames, list(im.size)
    return {
        "in_process_median_seconds": in_process,
        "animation_data_median_seconds": data,
        "frames_and_gif_median_seconds": writing,
        "cli_seconds": cli,
        "cli_median_seconds": float(np.median(cli)),
        "frames": frames,
        "frame_size": size,
        "particles": prepared.particles.shape[1],
        "target_seconds": ANIMATE_TARGET_SECONDS,
        "meets_target_in_process": bool(in_process <= ANIMATE_TARGET_SECONDS),
        "meets_target_cli": bool(np.median(cli) <= ANIMATE_TARGET_SECONDS),
        "gif_bytes": out.stat().st_size,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="one repeat")
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else args.repeats
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        map_row = measure_map(folder, repeats)
        print(
            f"map letter: {map_row['in_process_median_seconds']:.2f} s in process "
            f"(data {map_row['map_data_median_seconds']:.2f} s, figure and PNG "
            f"{map_row['figure_and_png_median_seconds']:.2f} s), "
            f"{map_row['cli_median_seconds']:.2f} s by the command (target {MAP_TARGET_SECONDS} s)"
        )
        anim_row = measure_animate(folder, repeats)
        print(
            f"animate letter: {anim_row['in_process_median_seconds']:.2f} s in process "
            f"(data {anim_row['animation_data_median_seconds']:.2f} s, frames and GIF "
            f"{anim_row['frames_and_gif_median_seconds']:.2f} s), "
            f"{anim_row['cli_median_seconds']:.2f} s by the command, {anim_row['frames']} frames "
            f"(target {ANIMATE_TARGET_SECONDS} s)"
        )
    out = {
        "scenario": "letter",
        "repeats": repeats,
        "load_average_1min_before": load_before,
        "load_average_1min_after": os.getloadavg()[0],
        "map": map_row,
        "animate": anim_row,
    }
    if not args.no_write:
        print(write_results("animate", out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
