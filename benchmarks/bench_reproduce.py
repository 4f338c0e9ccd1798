"""The whole ``locsec reproduce`` at its defaults and at N = 1e5 particles: wall time and peak RSS.

Each configuration runs in a fresh interpreter (imports included, as a user would run it:
``locsec reproduce`` writes its CSV, JSON and figures), ``repeats`` times, the configurations
interleaved so that they see the same machine load; the JSON records the median wall time, the
child's CPU time (user + system: the work, whatever the load) and the largest peak RSS.

- ``defaults``: the default (Rao-Blackwellised filter, 2000 particles, ``kernel = "auto"``:
  the compiled kernel where numba is installed);
- ``defaults_numpy``: the same with ``--kernel numpy`` (the reference kernel), side by side;
- ``bootstrap_8000``: locsec 0.2.0's default (the bootstrap filter at 8000 particles), default
  kernel;
- ``particles_1e5``: ``--particles 100000`` (default kernel; ``--repeats-1e5`` runs).

The compiled kernels are compiled and cached before the timings (one untimed run).

``--before SRC`` (another tree's ``src``, e.g. a clone of an older commit) times instead the
default ``locsec reproduce`` of this tree and of that one side by side (:mod:`speed_runs`:
interleaved, medians, the ratio, the CPU seconds of the command and its figure workers), the
same without figures, the longest silence of a run with progress on, and the ceilings (the
imports of NumPy and matplotlib alone), into ``results/reproduce_speed.json``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from typing import Any

import numpy as np

from common import run_in_subprocess, write_results
from locsec.adversary import kernels
from locsec.config.scenario import letter_scenario

CODE = """
from locsec.cli import main
main(["reproduce", "--out", {out!r}, "--no-progress", "--runs", "100", "--seed", "0"]
     + {extra!r})
"""


def run_once(particles: int | None, kernel: str | None, filter: str | None) -> dict[str, float]:
    extra: list[str] = []
    if particles is not None:
        extra += ["--particles", str(particles)]
    if kernel is not None:
        extra += ["--kernel", kernel]
    if filter is not None:
        extra += ["--filter", filter]
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "out")
        return run_in_subprocess(CODE.format(out=out, extra=extra))


def summarise(config: tuple, runs: list[dict]) -> dict[str, Any]:
    particles, kernel, filter = config
    walls = [r["wall_seconds"] for r in runs]
    cpus = [r["cpu_seconds"] for r in runs]
    return {
        "particles": particles or letter_scenario().adversary.particles,
        "filter": filter or letter_scenario().adversary.filter,
        "kernel": kernels.resolve(kernel or letter_scenario().adversary.kernel),
        "median_wall_seconds": float(np.median(walls)),
        "wall_seconds": walls,
        "median_cpu_seconds": float(np.median(cpus)),
        "cpu_seconds": cpus,
        "peak_rss_mib": float(max(r["peak_rss_mib"] for r in runs)),
        "load_average_1m": [r["load_average_1m"] for r in runs],
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--repeats-1e5", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="defaults only, one repeat")
    parser.add_argument("--before", help="another tree's src: time the defaults side by side")
    args = parser.parse_args(argv)
    if args.before:
        return before_after(args.before, args.repeats)
    repeats = 1 if args.quick else args.repeats
    configs: dict[str, tuple] = {
        "defaults": (None, None, None),
        "defaults_numpy": (None, "numpy", None),
    }
    if not args.quick:
        configs["bootstrap_8000"] = (8000, None, "bootstrap")
    run_once(100, None, None)  # compiles and caches the kernels (the first run ever)
    runs: dict[str, list[dict]] = {name: [] for name in configs}
    for _ in range(repeats):  # interleaved: every configuration sees the same load
        for name, config in configs.items():
            runs[name].append(run_once(*config))
    results: dict[str, Any] = {name: summarise(configs[name], got) for name, got in runs.items()}
    results["ratio_defaults_over_defaults_numpy"] = (
        results["defaults"]["median_wall_seconds"]
        / results["defaults_numpy"]["median_wall_seconds"]
    )
    if not args.quick:
        config = (100_000, None, None)
        results["particles_1e5"] = summarise(
            config, [run_once(*config) for _ in range(args.repeats_1e5)]
        )
    results["targets"] = {
        "defaults_seconds": 2.5,
        "particles_1e5_seconds": 60.0,
        "particles_1e5_peak_gib": 2.0,
    }
    write_results("reproduce", results)
    return results


def before_after(before: str, repeats: int) -> dict:
    """The default ``locsec reproduce`` of this tree against ``before``'s (see the module)."""
    import speed_runs

    argv = ["reproduce", "--no-progress"]
    results: dict[str, Any] = {
        "defaults": speed_runs.side_by_side(argv, before, repeats),
        "no_figures": speed_runs.side_by_side([*argv, "--no-figures"], before, repeats, 0),
        "silence_after": speed_runs.silences(speed_runs.HERE_SRC, ["reproduce"]),
        "silence_before": speed_runs.silences(before, ["reproduce"]),
        "ceilings": speed_runs.import_ceiling(speed_runs.HERE_SRC, repeats),
        "targets": {"defaults_seconds": 2.5, "longest_silence_seconds": 2.0},
    }
    write_results("reproduce_speed", results)
    return results


if __name__ == "__main__":
    import json

    print(json.dumps(main(), indent=2))
