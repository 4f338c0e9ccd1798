"""The longest silence of every command (issue 22: no command is silent for more than 2 s).

Each command runs once in a fresh interpreter with its progress on, its stdout and stderr read
as they come (:func:`speed_runs.silences`): the longest stretch without a byte of output, from
the start of the process to its exit, and the output that ended it. The commands are the CLI's
eight at their defaults on the letter, and the slow decisions of the optimising controllers on
the shipped scenarios (a wheeled robot's horizon plan, the expected controller over drawn node
sets), whose single decisions take seconds. Into ``results/silence.json``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

import speed_runs
from common import write_results

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"

#: (name, argv, --out path name or None).
COMMANDS: list[tuple[str, list[str], str | None]] = [
    ("reproduce", ["reproduce"], "out"),
    ("run letter", ["run", "letter"], "out"),
    (
        "run unicycle_keep_out horizon",
        ["run", str(SCENARIOS / "unicycle_keep_out.toml"), "--controller", "horizon"],
        "out",
    ),
    (
        "run uncertain_nodes expected",
        ["run", str(SCENARIOS / "uncertain_nodes.toml"), "--controller", "expected"],
        "out",
    ),
    ("compare letter --runs 5", ["compare", "letter", "--runs", "5"], "out"),
    ("sweep sweep_alpha", ["sweep", str(SCENARIOS / "sweep_alpha.toml")], "out"),
    ("bound letter", ["bound", "letter"], "out"),
    ("validate letter", ["validate", str(SCENARIOS / "letter.toml")], None),
    ("map letter", ["map", "letter"], "map.png"),
    ("animate letter", ["animate", "letter"], "film.gif"),
]


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--only", help="comma-separated names of COMMANDS to run")
    args = parser.parse_args(argv)
    wanted = set(args.only.split(",")) if args.only else None
    commands: dict[str, Any] = {}
    for name, command, out in COMMANDS:
        if wanted is None or name in wanted:
            commands[name] = speed_runs.silences(speed_runs.HERE_SRC, command, out)
            print(f"{name}: {commands[name]['longest_silence_seconds']:.2f} s", flush=True)
    longest = max(commands.items(), key=lambda kv: kv[1]["longest_silence_seconds"])
    results = {
        "commands": commands,
        "longest_silence_seconds": longest[1]["longest_silence_seconds"],
        "longest_silence_command": longest[0],
        "every_command_ok": all(c["exit_code"] == 0 for c in commands.values()),
        "cores": os.cpu_count(),
        "targets": {"longest_silence_seconds": 2.0},
    }
    write_results("silence", results)
    return results


if __name__ == "__main__":
    main()
