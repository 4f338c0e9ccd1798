"""The whole ``locsec reproduce`` at its defaults and at N = 1e5 particles: wall time and peak RSS.

Each configuration runs in a fresh interpreter (imports included, as a user would run it),
``repeats`` times; the JSON records the median wall time and the largest peak RSS.
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np

from common import run_in_subprocess, write_results
from locsec import kernels
from locsec.scenario import letter_scenario

CODE = """
from locsec.experiments import reproduce, write_experiment
exp = reproduce(runs={runs}, seed=0, particles={particles}, kernel={kernel!r})
write_experiment(exp, {out!r})
"""


def measure(particles: int | None, repeats: int, kernel: str = "numpy") -> dict[str, float]:
    walls, peaks = [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as out:
            got = run_in_subprocess(
                CODE.format(runs=100, particles=particles, out=out, kernel=kernel)
            )
        walls.append(got["wall_seconds"])
        peaks.append(got["peak_rss_mib"])
    return {
        "particles": particles or letter_scenario().adversary.particles,
        "median_wall_seconds": float(np.median(walls)),
        "wall_seconds": walls,
        "peak_rss_mib": float(max(peaks)),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="defaults only, one repeat")
    args = parser.parse_args(argv)
    results = {"defaults": measure(None, 1 if args.quick else args.repeats)}
    if not args.quick:
        results["particles_1e5"] = measure(100_000, 1)
    if kernels.available():  # the optional compiled filter kernel (the `fast` extra)
        # Its first run compiles and caches the kernel; the medians are of warm runs.
        measure(1_000, 1, kernel="numba")
        results["numba_defaults"] = measure(None, 1 if args.quick else args.repeats, "numba")
        if not args.quick:
            results["numba_particles_1e5"] = measure(100_000, 1, "numba")
    results["targets"] = {
        "defaults_seconds": 5.0,
        "particles_1e5_seconds": 60.0,
        "particles_1e5_peak_gib": 4.0,
    }
    write_results("reproduce", results)
    return results


if __name__ == "__main__":
    import json

    print(json.dumps(main(), indent=2))
