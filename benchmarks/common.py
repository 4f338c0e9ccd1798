"""Helpers shared by the benchmarks: medians of repeated timings, peak memory, JSON output."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def median_seconds(fn: Callable[[], Any], repeats: int = 5, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        tic = time.perf_counter()
        fn()
        times.append(time.perf_counter() - tic)
    return float(np.median(times))


def run_in_subprocess(code: str) -> dict[str, Any]:
    """Run Python ``code`` in a fresh interpreter; return its wall time, CPU time, peak RSS and
    the load average when it started.

    The code runs with the same interpreter and environment. The child's own resource use is
    read by ``os.wait4``: its user plus system CPU time and its peak resident set size
    (``ru_maxrss``, KiB on Linux).
    """
    load = os.getloadavg()[0]
    tic = time.perf_counter()
    child = subprocess.Popen([sys.executable, "-c", code], env=os.environ.copy())
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - tic
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode != 0:
        raise subprocess.CalledProcessError(child.returncode, child.args)
    return {
        "wall_seconds": wall,
        "cpu_seconds": usage.ru_utime + usage.ru_stime,
        "peak_rss_mib": usage.ru_maxrss / 1024.0,
        "load_average_1m": load,
    }


def machine() -> dict[str, Any]:
    """Facts about the machine and libraries, stored beside every measurement."""
    info: dict[str, Any] = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    try:
        import locsec

        info["locsec"] = locsec.__version__
    except ImportError:  # pragma: no cover
        pass
    return info


def write_results(name: str, data: dict[str, Any], out: Path | None = None) -> Path:
    """Write ``data`` (with machine facts) to ``results/<name>.json`` atomically."""
    out = out or RESULTS / f"{name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"machine": machine(), **data}, indent=2, default=float) + "\n")
    tmp.replace(out)
    return out
