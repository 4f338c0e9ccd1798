"""The pre-run estimates of ``locsec map`` and ``locsec bound`` against measured runs (issues 22
and 24: within 3x of time and peak memory).

What is measured
----------------
``locsec map`` of the letter scenario with its three nodes and with 30 and 300 nodes drawn
uniformly over the letter's area (``--set network.nodes=...``), at ``--resolution`` 200, 600
and 1200 (300 nodes at 1200 needs over 20 GB: not run), 20 runs of 200 particles; and of the
node-table scenario ``bearing`` (sensor models: the general Fisher engine) at 200 and 600.
``locsec bound`` of the letter and the waypoints scenarios, with the default budgets, a short
list, random starts, arrival, IPOPT, 20 and 40 steps and 30 and 300 nodes. Each case runs in a fresh
interpreter (``common.run_in_subprocess``: wall and CPU time, peak resident memory
``ru_maxrss``), as the command runs. The estimate is
computed in this process by the functions the command calls before it computes
(:func:`locsec.studies.estimate_pictures.estimate_picture`,
:func:`locsec.studies.bound_estimate.estimate_bound`);
with ``--before REV`` the map's estimate of ``src/locsec/studies/estimate.py`` at revision ``REV``
is stored beside it (``bound`` had none). Printed and stored: the ratios estimate / measured
(time against CPU and wall time, memory against peak RSS); the target is 1/3 .. 3.

The machine is shared: the 1-minute load average when each case started is stored.

Run: ``PYTHONPATH=src python benchmarks/estimate_pictures.py --before 0cd67df`` (writes
``benchmarks/results/estimate_pictures.json``; a few minutes).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from common import run_in_subprocess, write_results
from estimate_calibration import before_module, seconds_of

ROOT = Path(__file__).resolve().parents[1]
LETTER = str(ROOT / "scenarios" / "letter.toml")


def node_settings(count: int) -> list[str]:
    """``--set`` of ``count`` nodes drawn over the letter's area (seeded), unit sigma each."""
    if count == 3:
        return []
    rng = np.random.default_rng(np.random.SeedSequence(count))
    nodes = np.round(rng.uniform(-2.0, 14.0, (count, 2)), 3).tolist()
    return ["--set", f"network.nodes={nodes}", "--set", f"network.sigma={[1.0] * count}"]


def map_cases() -> list[dict[str, Any]]:
    cases = []
    for nodes in (3, 30, 300):
        for resolution in (200, 600, 1200):
            if nodes * resolution > 300 * 600:
                continue  # over 20 GB at 300 x 1200 on the broadcast path
            cases.append({"scenario": LETTER, "nodes": nodes, "resolution": resolution})
    for nodes, resolution in ((3, 200), (3, 600), (30, 600), (300, 200), (300, 600)):
        cases.append({"scenario": "bearing", "nodes": nodes, "resolution": resolution})
    return cases


def bearing_file(nodes: int, folder: str) -> str:
    """``scenarios/bearing.toml`` with ``nodes`` bearing nodes drawn over its area (its own
    three for 3), written to ``folder``."""
    text = (ROOT / "scenarios" / "bearing.toml").read_text()
    path = Path(folder) / f"bearing{nodes}.toml"
    if nodes != 3:
        rng = np.random.default_rng(np.random.SeedSequence(nodes))
        table = "".join(
            f'[[network.node]]\nposition = [{x:.3f}, {y:.3f}]\nkind = "bearing"\nsigma = 0.1\n\n'
            for x, y in rng.uniform(-2.0, 14.0, (nodes, 2))
        )
        head, rest = text.split("[[network.node]]", 1)
        text = head + table + "[dynamics]" + rest.split("[dynamics]", 1)[1]
    path.write_text(text)
    return str(path)


def bound_cases() -> list[dict[str, Any]]:
    waypoints = str(ROOT / "scenarios" / "waypoints.toml")
    return [
        {"scenario": LETTER, "options": []},
        {"scenario": LETTER, "options": ["--deviations", "2.5,10,30"]},
        {"scenario": LETTER, "options": ["--deviations", "10,30", "--starts", "8"]},
        {"scenario": LETTER, "options": ["--arrive-within", "1"]},
        {"scenario": waypoints, "options": ["--deviations", "5,20"]},
        {"scenario": waypoints, "options": ["--deviations", "5,20", "--targets", "final"]},
        {"scenario": LETTER, "options": ["--deviations", "10", "--set", "steps=20"]},
        {"scenario": LETTER, "options": ["--deviations", "10,30", "--ipopt"]},
        {"scenario": LETTER, "options": ["--deviations", "10", "--set", "steps=40"]},
        {"scenario": LETTER, "options": ["--deviations", "2.5,10", *node_settings(30)]},
        {
            "scenario": LETTER,
            "options": ["--deviations", "10", "--targets", "final", *node_settings(300)],
        },
    ]


def animate_cases() -> list[dict[str, Any]]:
    return [{"scenario": LETTER, "steps": steps} for steps in (20, 80)]


def animate_argv(case: dict[str, Any], out: str) -> list[str]:
    argv = ["animate", case["scenario"], "--particles", "100", "--out", out]
    return [*argv, "--set", f"steps={case['steps']}", "--set", 'controller.name="nominal"']


def map_argv(case: dict[str, Any], out: str) -> list[str]:
    if case["scenario"] == "bearing":
        scenario, settings = bearing_file(case["nodes"], str(Path(out).parent)), []
    else:
        scenario, settings = case["scenario"], node_settings(case["nodes"])
    argv = ["map", scenario, "--runs", "20", "--particles", "200"]
    return [*argv, "--resolution", str(case["resolution"]), "--out", out, *settings]


def bound_argv(case: dict[str, Any], out: str) -> list[str]:
    return ["bound", case["scenario"], "--out", out, "--no-figures", *case["options"]]


def map_estimate(argv: list[str], module: Any) -> Any:
    """The estimate of ``locsec map`` or ``animate``, as it computes it (``cli.pictures``), by
    ``module``."""
    from locsec.cli.overrides import apply_settings
    from locsec.cli.parser import build_parser
    from locsec.config.scenario import load_scenario
    from locsec.core.streams import RUN_BLOCK

    args = build_parser().parse_args(argv)
    scenario = apply_settings(load_scenario(args.scenario), args.settings)
    runs = args.runs if args.command == "map" else RUN_BLOCK  # run 0: its block of 10 runs
    what = f"{args.command} {scenario.name}"
    return module.estimate_picture(
        scenario, args.command, runs, args.particles, args.resolution, what
    )


def bound_estimate(argv: list[str]) -> Any:
    """The bound's estimate, as ``locsec bound`` computes it (``cli.commands``)."""
    from locsec.cli.commands import bound_estimate as estimate
    from locsec.cli.parser import build_parser

    return estimate(build_parser().parse_args(argv))


def measure(argv: list[str]) -> dict[str, Any]:
    code = f"import sys; from locsec.cli.program import main; sys.exit(main({argv!r}))"
    return run_in_subprocess(code)


def row(kind: str, case: dict[str, Any], est: Any, got: dict[str, Any]) -> dict[str, Any]:
    seconds = seconds_of(est)
    peak = got["peak_rss_mib"] * 2**20
    return {
        "command": kind,
        **{k: v for k, v in case.items() if k != "scenario"},
        "scenario": Path(case["scenario"]).stem,
        "estimate": est.describe(),
        "estimate_seconds": seconds,
        "estimate_bytes": est.memory,
        "measured_wall_seconds": got["wall_seconds"],
        "measured_cpu_seconds": got["cpu_seconds"],
        "measured_peak_bytes": peak,
        "time_ratio": seconds / got["wall_seconds"],
        "cpu_time_ratio": seconds / got["cpu_seconds"],
        "memory_ratio": est.memory / peak,
        "load_average_1min": got["load_average_1m"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--before", default=None, help="git revision of the estimate to compare")
    parser.add_argument("--only", choices=("map", "animate", "bound"), default=None)
    parser.add_argument("--name", default="estimate_pictures", help="results/<name>.json")
    args = parser.parse_args()
    from locsec.studies import estimate_pictures as estimate

    old = before_module(args.before) if args.before else None
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        jobs = []
        if args.only in (None, "map"):
            jobs += [("map", c, map_argv(c, f"{tmp}/m{k}.png")) for k, c in enumerate(map_cases())]
        if args.only in (None, "animate"):
            jobs += [
                ("animate", c, animate_argv(c, f"{tmp}/a{k}.gif"))
                for k, c in enumerate(animate_cases())
            ]
        if args.only in (None, "bound"):
            jobs += [
                ("bound", c, bound_argv(c, f"{tmp}/b{k}")) for k, c in enumerate(bound_cases())
            ]
        for kind, case, argv in jobs:
            est = bound_estimate(argv) if kind == "bound" else map_estimate(argv, estimate)
            got = measure(argv)
            out = row(kind, case, est, got)
            if old is not None and kind != "bound":
                before = map_estimate(argv, old)
                out["estimate_seconds_before"] = seconds_of(before)
                out["estimate_bytes_before"] = before.memory
                out["cpu_time_ratio_before"] = seconds_of(before) / got["cpu_seconds"]
                out["memory_ratio_before"] = before.memory / out["measured_peak_bytes"]
            rows.append(out)
            print(line_of(out), flush=True)
    within = {
        key: sum(1 / 3 <= r[key] <= 3 for r in rows)
        for key in ("time_ratio", "cpu_time_ratio", "memory_ratio")
    }
    summary = {"within_3x": within, "cases": len(rows)}
    if old is not None:
        summary["within_3x_before"] = {
            key: sum(1 / 3 <= r[key] <= 3 for r in rows if key in r)
            for key in ("cpu_time_ratio_before", "memory_ratio_before")
        }
    print(json.dumps(summary))
    write_results(
        args.name,
        {"before": args.before, **summary, "rows": rows, "load_average_1min": os.getloadavg()[0]},
    )


def line_of(r: dict[str, Any]) -> str:
    what = f"{r['command']:5s} {r['scenario']:9s}"
    if r["command"] == "map":
        what += f" {r['nodes']:4d} nodes x {r['resolution']:4d}"
    elif r["command"] == "animate":
        what += f" {r['steps'] + 1:5d} frames{'':13s}"
    else:
        options = " ".join(o if len(o) < 30 else "(a list)" for o in r["options"])
        what += f" {options:28s}"
    text = (
        f"{what}  time {r['time_ratio']:5.2f} cpu {r['cpu_time_ratio']:5.2f} "
        f"({r['estimate_seconds']:6.1f} s est / {r['measured_cpu_seconds']:6.1f} s cpu, "
        f"{r['measured_wall_seconds']:6.1f} s wall)  memory {r['memory_ratio']:5.2f} "
        f"({r['estimate_bytes'] / 2**20:7.0f} / {r['measured_peak_bytes'] / 2**20:7.0f} MiB)"
    )
    if "memory_ratio_before" in r:
        text += (
            f"  before: cpu {r['cpu_time_ratio_before']:5.2f} mem {r['memory_ratio_before']:5.2f}"
        )
    return text + f"  load {r['load_average_1min']:.1f}"


if __name__ == "__main__":
    main()
