"""The whole ``locsec reproduce`` at its defaults and at N = 1e5 particles: wall time and peak RSS.

Each configuration runs in a fresh interpreter (imports included, as a user would run it),
``repeats`` times, the configurations interleaved so that they see the same machine load; the
JSON records the median wall time and the largest peak RSS. ``defaults`` is the default
(Rao-Blackwellised filter, 2000 particles); ``bootstrap_8000`` is locsec 0.2.0's default (the
bootstrap filter at 8000 particles), measured side by side; ``numba_bootstrap_8000`` the
bootstrap filter with the compiled kernel.
"""

from __future__ import annotations

import argparse
import tempfile
from typing import Any

import numpy as np

from common import run_in_subprocess, write_results
from locsec import kernels
from locsec.scenario import letter_scenario

CODE = """
from locsec.experiments import reproduce
from locsec.report import write_experiment
exp = reproduce(runs={runs}, seed=0, particles={particles}, kernel={kernel!r}, filter={filter!r})
write_experiment(exp, {out!r})
"""


def run_once(particles: int | None, kernel: str, filter: str | None) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as out:
        code = CODE.format(runs=100, particles=particles, out=out, kernel=kernel, filter=filter)
        return run_in_subprocess(code)


def summarise(particles: int | None, filter: str | None, runs: list[dict]) -> dict[str, Any]:
    walls = [r["wall_seconds"] for r in runs]
    return {
        "particles": particles or letter_scenario().adversary.particles,
        "filter": filter or letter_scenario().adversary.filter,
        "median_wall_seconds": float(np.median(walls)),
        "wall_seconds": walls,
        "peak_rss_mib": float(max(r["peak_rss_mib"] for r in runs)),
    }


def measure(
    particles: int | None, repeats: int, kernel: str = "numpy", filter: str | None = None
) -> dict[str, Any]:
    return summarise(
        particles, filter, [run_once(particles, kernel, filter) for _ in range(repeats)]
    )


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="defaults only, one repeat")
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else args.repeats
    configs = {"defaults": (None, "numpy", None), "bootstrap_8000": (8000, "numpy", "bootstrap")}
    if kernels.available():  # the optional compiled filter kernel (the `fast` extra)
        # Its first run compiles and caches the kernel; the medians are of warm runs.
        run_once(1_000, "numba", "bootstrap")
        configs["numba_bootstrap_8000"] = (8000, "numba", "bootstrap")
    runs: dict[str, list[dict]] = {name: [] for name in configs}
    for _ in range(repeats):  # interleaved: every configuration sees the same load
        for name, (particles, kernel, filter) in configs.items():
            runs[name].append(run_once(particles, kernel, filter))
    results: dict[str, Any] = {
        name: summarise(configs[name][0], configs[name][2], got) for name, got in runs.items()
    }
    results["ratio_defaults_over_bootstrap_8000"] = (
        results["defaults"]["median_wall_seconds"]
        / results["bootstrap_8000"]["median_wall_seconds"]
    )
    if not args.quick:
        results["particles_1e5"] = measure(100_000, 1)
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
