"""Peak memory of ``locsec animate`` against the number of frames (issue 24).

What is measured
----------------
The letter scenario with ``steps`` set to 100 and to 2000 (101 and 2001 frames), the nominal
controller, 100 particles, a 16-point background and 50-dpi frames (550 x 280 pixels), written as
a GIF by :func:`locsec.output.animation.animate`. Each case runs in a fresh interpreter and
reports its own peak resident memory (``resource.getrusage(RUSAGE_SELF).ru_maxrss``) twice:
after :func:`locsec.output.animation.animation_data` (the rollout and the particles of every
step, ``24 N (T+1)`` bytes: 4.8 MB at 2000 steps) and at the end. ``streamed`` is the writer of
today (each frame goes to the file as it is drawn); ``held`` is what 0.4.0 did (every frame
quantised into a list, then Pillow's ``save_all``), for the side-by-side ratio. Target: the
streamed peak does not grow with the frames beyond the particles' arrays (the ratio of the
2000- to the 100-frame peak near 1), while the held one grows by about a frame's bytes per frame.

Run: ``PYTHONPATH=src python benchmarks/animation_memory.py`` (writes
``benchmarks/results/animation_memory.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from common import write_results

DPI = 50


def child(steps: int, mode: str, out: str) -> dict[str, Any]:
    """One case in this process: its peak RSS (MiB) after the data and at the end."""
    import resource

    from locsec.config.scenario import letter_scenario
    from locsec.output import animation

    scenario = letter_scenario().with_updates({"steps": steps})
    tic = time.perf_counter()
    data = animation.animation_data(scenario, controller="nominal", particles=100, resolution=16)
    after_data = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    if mode == "streamed":
        animation.animate(data, out, fps=10, dpi=DPI)
    else:  # 0.4.0: every frame held, then one save
        import matplotlib.pyplot as plt

        film = animation.animation_figure(data)
        images = list(animation._palette(list(animation.frames(film, data.steps, DPI))))
        images[0].save(
            out, format="GIF", save_all=True, append_images=images[1:], duration=100, loop=0
        )
        plt.close(film.figure)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {
        "steps": steps,
        "frames": steps + 1,
        "mode": mode,
        "peak_rss_after_data_mib": after_data,
        "peak_rss_mib": peak,
        "file_bytes": os.path.getsize(out),
        "seconds": time.perf_counter() - tic,
    }


def run_case(steps: int, mode: str, folder: Path) -> dict[str, Any]:
    out = folder / f"{mode}_{steps}.gif"
    done = subprocess.run(
        [sys.executable, __file__, "--child", str(steps), mode, str(out)],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--child", nargs=3, metavar=("STEPS", "MODE", "OUT"))
    parser.add_argument("--steps", type=int, nargs="+", default=[100, 2000])
    parser.add_argument("--no-held", action="store_true", help="skip the 0.4.0 comparison")
    args = parser.parse_args()
    if args.child:
        steps, mode, out = args.child
        print(json.dumps(child(int(steps), mode, out)))
        return
    modes = ["streamed"] if args.no_held else ["streamed", "held"]
    cases = []
    with tempfile.TemporaryDirectory() as tmp:
        for steps in args.steps:
            for mode in modes:
                case = run_case(steps, mode, Path(tmp))
                print(json.dumps(case), flush=True)
                cases.append(case)
        same = {
            steps: (Path(tmp) / f"streamed_{steps}.gif").read_bytes()
            == (Path(tmp) / f"held_{steps}.gif").read_bytes()
            for steps in args.steps
            if not args.no_held
        }
    peaks = {(c["mode"], c["steps"]): c["peak_rss_mib"] for c in cases}
    low, high = min(args.steps), max(args.steps)
    ratios = {m: peaks[(m, high)] / peaks[(m, low)] for m in modes}
    print("peak RSS ratio", high, "/", low, "frames:", ratios, "same bytes:", same)
    write_results(
        "animation_memory",
        {
            "cases": cases,
            "peak_ratio_most_to_fewest_frames": ratios,
            "streamed_equals_held_bytes": {str(k): v for k, v in same.items()},
            "load_average_1min": os.getloadavg()[0],
        },
    )


if __name__ == "__main__":
    main()
