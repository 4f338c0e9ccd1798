"""Whole CLI commands timed from outside, this tree against another (``--before SRC``), side by
side: fresh interpreters, interleaved repeats, medians and their ratio; the longest silence of a
run with progress on; and the ceilings (the imports alone, the computing alone).

Shared by ``bench_reproduce.py --before`` and ``bench_compare.py``. Every child runs with Python's
bytecode cache on (``PYTHONDONTWRITEBYTECODE`` removed), as an installed locsec runs: without it,
each run compiles locsec's sources again (about 0.2 s of CPU).
"""

from __future__ import annotations

import json
import os
import selectors
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE_SRC = str(Path(__file__).resolve().parents[1] / "src")

CODE = """
from locsec.cli import main
raise SystemExit(main({argv!r}))
"""


def child_env(src: str) -> dict[str, str]:
    env = os.environ.copy()
    env["PYTHONPATH"] = src
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def timed(src: str, argv: list[str]) -> dict[str, Any]:
    """One run of ``locsec ARGV --out TMP`` with ``src`` first on the path: wall, CPU (the
    child and its workers: user + system), peak RSS of the largest process, the study's own
    ``timing.json`` wall (the computing) and the load average at the start."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "out")
        code = CODE.format(argv=[*argv, "--out", out])
        load = os.getloadavg()[0]
        before = os.times()
        tic = time.perf_counter()
        done = subprocess.run(
            [sys.executable, "-c", code], env=child_env(src), capture_output=True, text=True
        )
        wall = time.perf_counter() - tic
        after = os.times()
        if done.returncode != 0:
            raise RuntimeError(f"{argv} failed ({done.returncode}): {done.stderr[-2000:]}")
        computing = json.loads(Path(out, "timing.json").read_text())["wall_seconds"]
    cpu = (after.children_user - before.children_user) + (
        after.children_system - before.children_system
    )
    return {
        "wall_seconds": wall,
        "cpu_seconds": cpu,
        "computing_wall_seconds": computing,
        "load_average_1m": load,
    }


def silences(src: str, argv: list[str], out: str | None = "out") -> dict[str, Any]:
    """The longest stretch without output (stdout or stderr) of one run with progress on,
    from the start of the process to its end, and where it ended (the next output's text).
    ``out``: the name of the ``--out`` path made in a temporary folder (a results folder, or a
    file such as ``map.png``); None: no ``--out`` (``validate``)."""
    with tempfile.TemporaryDirectory() as tmp:
        where = ["--out", os.path.join(tmp, out)] if out is not None else []
        code = CODE.format(argv=[*argv, *where])
        tic = time.perf_counter()
        child = subprocess.Popen(
            [sys.executable, "-c", code],
            env=child_env(src),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        sel = selectors.DefaultSelector()
        assert child.stdout is not None and child.stderr is not None
        for stream in (child.stdout, child.stderr):
            os.set_blocking(stream.fileno(), False)
            sel.register(stream, selectors.EVENT_READ)
        last, gaps, open_streams = tic, [], 2
        while open_streams:
            for key, _ in sel.select():
                chunk = os.read(key.fileobj.fileno(), 65536)  # type: ignore[union-attr]
                now = time.perf_counter()
                if not chunk:
                    sel.unregister(key.fileobj)
                    open_streams -= 1
                    continue
                text = chunk.decode(errors="replace").strip("\r\n")[:80]
                gaps.append((now - last, text))
                last = now
        child.wait()
        gaps.append((time.perf_counter() - last, "<exit>"))
    longest = max(gaps, key=lambda g: g[0])
    first = gaps[0]
    return {
        "exit_code": child.returncode,
        "wall_seconds": time.perf_counter() - tic,
        "longest_silence_seconds": longest[0],
        "ended_by": longest[1],
        "first_output_seconds": first[0],
        "first_output": first[1],
        "load_average_1m": os.getloadavg()[0],
    }


def import_ceiling(src: str, repeats: int) -> dict[str, Any]:
    """The imports alone: ``import numpy, matplotlib.pyplot`` and ``import locsec.cli``'s
    start-up (CPU seconds of a fresh interpreter each, median of ``repeats``)."""
    out: dict[str, Any] = {}
    cases = {
        "python_only": "pass",
        "numpy_matplotlib_pyplot": "import numpy, matplotlib; matplotlib.use('Agg'); "
        "import matplotlib.pyplot",
        "numpy_numba": "import numpy, numba",
    }
    for name, code in cases.items():
        cpus, walls = [], []
        for _ in range(repeats):
            before, tic = os.times(), time.perf_counter()
            subprocess.run([sys.executable, "-c", code], env=child_env(src), check=True)
            walls.append(time.perf_counter() - tic)
            after = os.times()
            cpus.append(after.children_user - before.children_user)
        out[name] = {
            "median_cpu_seconds": float(np.median(cpus)),
            "median_wall_seconds": float(np.median(walls)),
        }
    return out


def side_by_side(
    argv: list[str], before_src: str | None, repeats: int, warmup: int = 1
) -> dict[str, Any]:
    """``argv`` with this tree (``after``) and with ``before_src`` (``before``), ``repeats``
    times each, interleaved, after ``warmup`` untimed runs of each (numba's cache filled)."""
    trees = {"after": HERE_SRC} | ({"before": before_src} if before_src else {})
    for src in trees.values():
        for _ in range(warmup):
            timed(src, argv)
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in trees}
    for _ in range(repeats):
        for name, src in trees.items():
            runs[name].append(timed(src, argv))
    result: dict[str, Any] = {"argv": argv, "repeats": repeats}
    for name, got in runs.items():
        result[name] = {
            "source": trees[name],
            "median_wall_seconds": float(np.median([r["wall_seconds"] for r in got])),
            "median_cpu_seconds": float(np.median([r["cpu_seconds"] for r in got])),
            "median_computing_wall_seconds": float(
                np.median([r["computing_wall_seconds"] for r in got])
            ),
            "runs": got,
        }
    if before_src:
        a, b = result["after"], result["before"]
        result["ratio_wall_after_over_before"] = a["median_wall_seconds"] / b["median_wall_seconds"]
        result["ratio_cpu_after_over_before"] = a["median_cpu_seconds"] / b["median_cpu_seconds"]
    return result
