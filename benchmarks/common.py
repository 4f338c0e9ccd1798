"""Helpers shared by the benchmarks: medians of repeated timings, peak memory, JSON output."""

from __future__ import annotations

import json
import os
import platform
import resource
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
    """Run Python ``code`` in a fresh interpreter; return its wall time and peak RSS.

    The code runs with the same interpreter and environment; the peak resident set size is the
    child's ``ru_maxrss`` (KiB on Linux).
    """
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    tic = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env=os.environ.copy())
    wall = time.perf_counter() - tic
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return {"wall_seconds": wall, "peak_rss_mib": max(peak, before) / 1024.0}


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
