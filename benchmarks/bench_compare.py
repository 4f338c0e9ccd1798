"""``locsec compare letter --runs 5`` timed from outside, this tree against ``--before SRC``
side by side (:mod:`speed_runs`: fresh interpreters, interleaved repeats, medians, ratios; the
study's own computing time from its ``timing.json``), the same without figures, and the longest
silence of a run with progress on, and the default ``locsec compare letter`` (100 runs, every
controller; one run, ``--no-default-run`` skips it); into ``results/compare_speed.json``.
Targets (issue 22), on an idle 2-core machine: at most 20 s for ``--runs 5`` and 4 min for the
default.
"""

from __future__ import annotations

import argparse
from typing import Any

import speed_runs
from common import write_results


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--before", help="another tree's src, timed side by side")
    parser.add_argument("--no-default-run", action="store_true", help="skip the default compare")
    args = parser.parse_args(argv)
    command = ["compare", "letter", "--runs", "5", "--no-progress"]
    for src in [speed_runs.HERE_SRC] + ([args.before] if args.before else []):
        speed_runs.timed(src, ["compare", "letter", "--runs", "1", "--no-figures"])  # numba cache
    results: dict[str, Any] = {
        "runs_5": speed_runs.side_by_side(command, args.before, args.repeats, warmup=0),
        "runs_5_no_figures": speed_runs.side_by_side([*command, "--no-figures"], args.before, 1, 0),
        "silence_after": speed_runs.silences(
            speed_runs.HERE_SRC, ["compare", "letter", "--runs", "5"]
        ),
        "targets": {
            "runs_5_seconds": 20.0,
            "default_seconds": 240.0,
            "longest_silence_seconds": 2.0,
        },
    }
    if not args.no_default_run:
        results["default"] = speed_runs.timed(speed_runs.HERE_SRC, ["compare", "letter"])
    write_results("compare_speed", results)
    return results


if __name__ == "__main__":
    import json

    print(json.dumps(main(), indent=2, default=float))
