"""The pre-run estimate of ``locsec run`` on large networks against measured runs (issue 24:
within 3x of the CPU time and the peak memory).

What is measured
----------------
``locsec run`` of the letter scenario with its 3 nodes and with 300, 3000 and 15000 nodes at
distinct points of a 5 m lattice over a 2 km square (``sigma = 1`` each), at a few runs and
particles, both filter kernels (the compiled one and ``adversary.kernel = "numpy"``). Each
case runs in a fresh interpreter as ``benchmarks/estimate_calibration.py`` runs its cases
(``child``): the estimate ``locsec run`` checks (:func:`locsec.studies.plan.plan_run`), the CPU
time of ``plan.run()`` and the process's peak RSS. Stored: estimate / measured for the CPU
time and the memory; the target is 1/3 .. 3.

The machine is shared: the 1-minute load average when each case started is stored.

Run: ``PYTHONPATH=src python benchmarks/estimate_nodes.py`` (writes
``benchmarks/results/estimate_nodes.json``; a few minutes).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from common import write_results

HERE = Path(__file__).resolve().parent

#: (nodes, runs, particles)
CASES = (
    (3, 20, 2000),
    (300, 20, 2000),
    (3000, 20, 2000),
    (3000, 100, 500),
    (15000, 10, 200),
    (15000, 40, 200),
)
KERNELS = ("auto", "numpy")


def scenario_text(nodes: int, runs: int, particles: int, kernel: str) -> str:
    from locsec.config.scenario import load_scenario

    updates: dict[str, Any] = {
        "monte_carlo.runs": runs,
        "adversary.particles": particles,
        "adversary.kernel": kernel,
    }
    if nodes != 3:
        # distinct points of a 5 m lattice over the square (short numbers: the file stays small)
        cells = np.random.default_rng(nodes).choice(400 * 400, nodes, replace=False)
        lattice = np.stack([cells % 400, cells // 400], axis=1) * 5.0 - 997.5  # none on the start
        updates["network.nodes"] = lattice.tolist()
        updates["network.sigma"] = [1.0] * nodes
    return load_scenario("letter").with_updates(updates).to_toml()


def measure(path: Path, runs: int, particles: int) -> dict[str, Any]:
    """:func:`estimate_calibration.child` in a fresh interpreter: the estimate ``locsec run``
    checks, and the CPU time and peak RSS of its ``plan.run()``."""
    command = [sys.executable, str(HERE / "estimate_calibration.py"), "--child", str(path)]
    command += ["taylor", str(runs), str(particles)]
    load = os.getloadavg()[0]
    done = subprocess.run(command, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1]) | {"load_average_1m": load}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--name", default="estimate_nodes", help="results/<name>.json")
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for nodes, runs, particles in CASES:
            for kernel in KERNELS:
                path = Path(folder) / f"s{nodes}_{kernel}.toml"
                path.write_text(scenario_text(nodes, runs, particles, kernel), encoding="utf-8")
                row = {"nodes": nodes, "runs": runs, "particles": particles, "kernel": kernel}
                row |= measure(path, runs, particles)
                rows.append(row)
                print(json.dumps({k: row[k] for k in ("nodes", "runs", "kernel")} | {
                    "cpu": round(row["cpu_time_ratio"], 2),
                    "memory": round(row["memory_ratio"], 2),
                }), flush=True)  # fmt: skip
    within = {
        key: sum(1 / 3 <= r[key] <= 3 for r in rows) for key in ("cpu_time_ratio", "memory_ratio")
    }
    data = {"cases": len(rows), "within_3x": within, "rows": rows}
    path = write_results(args.name, data)
    print(json.dumps(within), f"of {len(rows)}; wrote {path}")
    return data


if __name__ == "__main__":
    main()
