"""Sweeps: the Cartesian product of scenario settings, each point a Monte Carlo study.

A sweep file (TOML) names a base scenario and a grid of dotted scenario fields::

    scenario = "letter"                  # the built-in scenario, or a path relative to this file
    [grid]
    "controller.alpha" = [1.0, 2.0, 3.0]
    "controller.name" = ["taylor", "horizon"]
    "monte_carlo.seed" = [0, 1]

    [set]                                # optional: fields fixed for every point
    "monte_carlo.runs" = 50

Every point runs the nominal policy and the point's controller on common random numbers and
stores, as soon as it finishes, ``points/NNNNN.npz`` (per-step arrays) and then
``points/NNNNN.json`` (the sweep's fingerprint, the point's resolved settings, the SHA-256 of the
``.npz`` and the scalar results), both written atomically. ``results.csv`` is the tidy table (one
row per point), rebuilt from the point files at the end. Started again with the same command, a
sweep verifies every stored point (:func:`verified_point`) and computes only the missing or
failing ones, so that points of other settings are never reused; a folder whose ``sweep.json``
records other settings or another locsec version is refused. A lock (``flock`` on
``sweep.lock``) keeps a second sweep out of the folder, and every write is checked to stay inside
it (:func:`locsec.store.inside`: symbolic links that lead out are refused).

Points run serially, in local processes (``workers``), or on a Dask distributed cluster
(``scheduler``: an address, or ``"local"`` for a ``LocalCluster``); every point is deterministic,
so the table is the same whichever way it runs. Local workers leave Ctrl-C to the sweep, which
cancels the pending points and kills the workers at once; they die with the sweep process
(``PR_SET_PDEATHSIG`` on Linux, and a thread that watches the parent).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import math
import os
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

import numpy as np

from locsec.checks import require_integer
from locsec.config.scenario import (
    collect_idle_settings,
    parse_scenario_data,
)
from locsec.errors import LocsecError, ValidationError
from locsec.sim import metrics
from locsec.store import (
    NAN_OK,
    atomic_path,
    check_output_folder,
    inside,
    jsonable,
    remove_stale_temporaries,
    sha256_file,
    write_csv,
    write_json,
)
from locsec.studies import scenario_roller
from locsec.studies.sweep_file import Sweep, SweepSpec, build_sweep, load_sweep
from locsec.studies.workers import stop_workers, worker_init
from locsec.version import __version__

__all__ = [
    "Sweep",
    "SweepSpec",
    "build_sweep",
    "load_sweep",
    "run_point",
    "run_sweep",
    "verified_point",
]

RESULT_COLUMNS = (
    "sum_det_j",
    "mean_det_j",
    "psi",
    "chi",
    "effort",
    "final_rmse",
    "converged_fraction",
    "effort_median",
    "effort_p90",
    "mean_rmse",
    "final_offset",
    "stuck_fraction",
    "sum_det_j_se",
    "final_rmse_se",
    "mean_rmse_se",
    "final_pcrb",
    "deviation",
    "deviation_p90",
    "final_offset_p90",
    "arrived",
    "goal_offset",
)


def _plain(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, list | tuple):
        return json.dumps(value)
    return value


#: Version of the point files' layout; files of another layout are recomputed.
POINT_FORMAT = 2
#: Arrays of ``points/NNNNN.npz``.
POINT_ARRAYS = ("mean_det_j", "sem_det_j", "mean_trajectory", "rmse", "nominal_mean_det_j")


def _as_json(value: Any) -> Any:
    """``value`` as it reads back from a JSON file (what a point file is compared with)."""
    return json.loads(json.dumps(jsonable(value)))


def _point_paths(out_dir: str | Path, index: int) -> tuple[Path, Path]:
    """The point's ``.json`` and ``.npz``, refused if they would leave the sweep folder."""
    return (
        inside(out_dir, f"points/{index:05d}.json"),
        inside(out_dir, f"points/{index:05d}.npz"),
    )


def run_point(
    index: int,
    scenario_data: dict[str, Any],
    values: dict[str, Any],
    out_dir: str,
    fingerprint: str = "",
) -> dict[str, Any]:
    """Run one point and store its files atomically; returns its table row.

    A top-level function of plain arguments, so that local processes and Dask workers can run it.
    The JSON file, written last, holds the sweep's ``fingerprint``, the point's settings, the
    SHA-256 of the ``.npz`` and the row, so that a resumed sweep can verify it.
    """
    with collect_idle_settings():  # as build_sweep resolved it
        scenario = parse_scenario_data(scenario_data)
    roll = scenario_roller(scenario, workers=1)  # one thread per point: points run side by side

    nominal = roll(scenario.build_nominal())
    result = roll(scenario.build_controller())
    summary = metrics.summary(result, nominal)
    row = {
        "point": index,
        **{k: _plain(v) for k, v in values.items()},
        **{k: summary[k] for k in RESULT_COLUMNS},
    }
    json_path, npz_path = _point_paths(out_dir, index)
    with atomic_path(npz_path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(
                fh,
                mean_det_j=metrics.mean_det_j(result),
                sem_det_j=metrics.sem_det_j(result),
                mean_trajectory=metrics.mean_trajectory(result),
                rmse=metrics.adversary_rmse(result),
                nominal_mean_det_j=metrics.mean_det_j(nominal),
            )
        npz_sha256 = sha256_file(tmp)
    # The JSON is written last: its presence (and its checks) marks the point as finished.
    write_json(
        json_path,
        {
            "format": POINT_FORMAT,
            "fingerprint": fingerprint,
            "point": index,
            "values": values,
            "scenario": scenario_data,
            "npz_sha256": npz_sha256,
            "row": row,
        },
    )
    return row


def verified_point(out_dir: str | Path, sweep: Sweep, index: int) -> dict[str, Any] | None:
    """The row of point ``index`` stored in ``out_dir`` if its files check out, else None.

    Checks: the JSON loads and has this layout; it carries this sweep's fingerprint and the
    point's own settings and grid values; every result is a finite number; the ``.npz`` is the
    one written with it (SHA-256). Anything else (missing, truncated, empty, ``[]``, ``{}``,
    ``{"row": null}``, garbage values, another sweep's point) is recomputed.
    """
    json_path, npz_path = _point_paths(out_dir, index)
    try:
        data = json.loads(json_path.read_text(encoding="utf-8"))
        if not isinstance(data, dict) or data.get("format") != POINT_FORMAT:
            return None
        row = data.get("row")
        if (
            data.get("fingerprint") != sweep.fingerprint
            or data.get("point") != index
            or not isinstance(row, dict)
            or row.get("point") != index
            or data.get("scenario") != _as_json(sweep.points[index].data(exclude_none=False))
            or data.get("values") != _as_json(sweep.values[index])
        ):
            return None
        expected = _as_json({k: _plain(v) for k, v in sweep.values[index].items()})
        if any(row.get(k, object()) != v for k, v in expected.items()):
            return None
        for column in RESULT_COLUMNS:
            value = row.get(column)
            if column in NAN_OK and value == "nan":  # undefined (no mission radius), JSON text
                row[column] = math.nan  # the same cell as a freshly computed point's
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                return None
            if not math.isfinite(value):
                return None
        if sha256_file(npz_path) != data.get("npz_sha256"):
            return None
    except (OSError, ValueError, UnicodeDecodeError, RecursionError):
        return None
    return row


def finished_points(out_dir: str | Path, sweep: Sweep) -> int:
    """How many points of ``sweep`` are stored, and verified, in ``out_dir``."""
    try:
        return sum(verified_point(out_dir, sweep, k) is not None for k in range(len(sweep.points)))
    except LocsecError:
        return 0


def _finished(out: Path, sweep: Sweep) -> tuple[dict[int, dict[str, Any]], int]:
    """Rows of the points already stored and verified in ``out``, and the number of point files
    present that failed the checks (they are recomputed)."""
    done, rejected = {}, 0
    for k in range(len(sweep.points)):
        json_path, npz_path = _point_paths(out, k)
        if not (os.path.lexists(json_path) or os.path.lexists(npz_path)):
            continue
        row = verified_point(out, sweep, k)
        if row is None:
            rejected += 1
        else:
            done[k] = row
    return done, rejected


def _check_folder(out: Path, sweep: Sweep, notice: Callable[[str], None]) -> None:
    manifest = inside(out, "sweep.json")
    recorded: Any = None
    if os.path.lexists(manifest):
        try:
            recorded = json.loads(manifest.read_text(encoding="utf-8"))
        except (OSError, ValueError, UnicodeDecodeError):
            recorded = None
        if not isinstance(recorded, dict) or "fingerprint" not in recorded:
            notice(
                f"locsec: note: {manifest} was unreadable; rewritten (every point file is "
                "verified on its own)"
            )
            recorded = None
    if recorded is not None:
        if recorded.get("fingerprint") != sweep.fingerprint:
            raise LocsecError(
                f"{out} holds a sweep with other settings or another locsec version "
                f"(recorded {recorded.get('locsec_version')}, fingerprint "
                f"{recorded.get('fingerprint')}; this sweep {sweep.fingerprint}); "
                "use another --out folder"
            )
        return
    write_json(
        manifest,
        {
            "locsec_version": __version__,
            "fingerprint": sweep.fingerprint,
            "spec": sweep.spec.model_dump(),
            "points": len(sweep.points),
            "base_scenario": sweep.base.model_dump(),
        },
    )


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    """Hold ``out/sweep.lock`` (``flock``): one sweep at a time in a folder."""
    path = inside(out, "sweep.lock")
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise LocsecError(
                f"another sweep is running in {out} (it holds {path}); wait for it to finish "
                "or use another --out folder"
            ) from None
        yield
    finally:
        os.close(fd)  # releases the lock


def _prepare(out_dir: str | Path) -> Path:
    """The sweep folder and its ``points`` folder, created, inside each other, writable."""
    out = check_output_folder(out_dir, replace=False)
    try:
        out.mkdir(parents=True, exist_ok=True)
        points = inside(out, "points")
        if os.path.islink(out / "points") and not points.is_dir():
            raise LocsecError(f"{out / 'points'} is a symbolic link to a missing folder")
        points.mkdir(exist_ok=True)
    except OSError as exc:
        raise LocsecError(f"sweep folder {out_dir}: {exc.strerror or exc}") from None
    return out


def run_sweep(
    sweep: Sweep,
    out_dir: str | Path,
    workers: int = 1,
    scheduler: str | None = None,
    progress: Callable[[int], None] | None = None,
    notice: Callable[[str], None] | None = None,
) -> tuple[Path, int]:
    """Run the missing points of ``sweep`` into ``out_dir``; write ``results.csv``.

    Every stored point is verified first (see :func:`verified_point`); points that fail are
    recomputed. A lock on ``out_dir/sweep.lock`` keeps a second sweep out of the folder, and
    every file is written inside ``out_dir`` (symbolic links that lead out are refused).

    Parameters
    ----------
    sweep : Sweep
    out_dir : path
    workers : int
        Local processes (1: in this process). Ctrl-C (KeyboardInterrupt) cancels the pending
        points and stops the workers at once; the finished points are kept. Workers do not
        outlive this process.
    scheduler : str, optional
        A Dask scheduler address, or ``"local"`` to start a ``LocalCluster`` of ``workers``
        processes. Needs ``locsec[distributed]``.
    progress : callable, optional
        Called with 1 as each point finishes (and with the count already done at the start).
    notice : callable, optional
        Called with a one-line note (point files rejected and recomputed, a rewritten
        ``sweep.json``).

    Returns
    -------
    (path of results.csv, number of points computed now)

    Raises
    ------
    LocsecError
        Another sweep runs in the folder; the folder holds a sweep of other settings; a path
        leaves the folder; a worker died.
    """
    if not isinstance(sweep, Sweep):
        raise ValidationError("sweep", type(sweep).__name__, "must be a Sweep (load_sweep)")
    require_integer("workers", workers, 1)  # 0 never means "the default"
    for name, fn in (("progress", progress), ("notice", notice)):
        if fn is not None and not callable(fn):
            raise ValidationError(name, fn, "must be a callable (or None)")
    if scheduler is not None and not isinstance(scheduler, str):
        raise ValidationError("scheduler", scheduler, "must be an address, 'local' or None")
    notice = notice or (lambda line: None)
    out = _prepare(out_dir)
    with _locked(out):
        remove_stale_temporaries(out)
        remove_stale_temporaries(inside(out, "points"))
        _check_folder(out, sweep, notice)
        done, rejected = _finished(out, sweep)
        if rejected:
            notice(
                f"locsec: note: {rejected} point file(s) in {out / 'points'} were incomplete, "
                "corrupt or of other settings; they are recomputed"
            )
        todo = [k for k in range(len(sweep.points)) if k not in done]
        if progress is not None and done:
            progress(len(done))
        jobs = [
            (k, point.data(exclude_none=False), sweep.values[k], str(out), sweep.fingerprint)
            for k, point in ((k, sweep.points[k]) for k in todo)
        ]

        def finished(row: dict[str, Any]) -> None:
            done[row["point"]] = row
            if progress is not None:
                progress(1)

        if scheduler is not None:
            for row in _run_dask(jobs, scheduler, workers):
                finished(row)
        elif workers > 1 and len(jobs) > 1:
            _run_processes(jobs, workers, finished)
        else:
            for job in jobs:
                finished(run_point(*job))
        columns = ["point", *sweep.spec.grid, *RESULT_COLUMNS]
        rows = [[done[k].get(c) for c in columns] for k in range(len(sweep.points))]
        return write_csv(inside(out, "results.csv"), columns, rows), len(jobs)


def _run_processes(
    jobs: list[tuple[Any, ...]], workers: int, finished: Callable[[dict[str, Any]], None]
) -> None:
    pool = ProcessPoolExecutor(
        max_workers=min(workers, len(jobs)), initializer=worker_init, initargs=(os.getpid(),)
    )
    try:
        futures = [pool.submit(run_point, *job) for job in jobs]
        for future in as_completed(futures):
            finished(future.result())
    except BaseException as exc:
        # The pool's own thread cancels the pending points (cancelling them here races with it
        # and, in Python 3.11, makes it fail); then the workers are killed and the thread ends.
        stop_workers(pool)
        if isinstance(exc, BrokenProcessPool):
            raise LocsecError(
                "a sweep worker process died (killed, or out of memory?); the finished points "
                "are kept: run the same command to resume"
            ) from None
        raise
    pool.shutdown(wait=True)


def _run_dask(jobs: list[tuple[Any, ...]], scheduler: str, workers: int) -> Iterator[dict]:
    try:
        import dask.distributed  # noqa: F401 - only whether it is there
    except ImportError:
        raise LocsecError("--scheduler needs Dask: pip install 'locsec[distributed]'") from None
    with _quiet_dask_logs():
        yield from _dask_session(jobs, scheduler, workers)


# Loggers of this process that Dask drives: an interrupted client's pending callbacks end in
# tornado's "Exception in callback" tracebacks, which are not the user's business (the sweep's
# own one-line message says what happened and how to resume).
_DASK_LOGGERS = ("tornado", "tornado.application", "asyncio", "distributed")


@contextlib.contextmanager
def _quiet_dask_logs() -> Iterator[None]:
    saved = {name: logging.getLogger(name).level for name in _DASK_LOGGERS}
    for name in _DASK_LOGGERS:
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)
    yield
    # Restored on a normal end only: after an interrupt, the loop's last callbacks may still run
    # while the process exits.
    for name, level in saved.items():
        logging.getLogger(name).setLevel(level)


def _dask_session(
    jobs: list[tuple[Any, ...]],
    scheduler: str,
    workers: int,
) -> Iterator[dict]:
    from dask.distributed import Client, LocalCluster  # present: _run_dask checked
    from dask.distributed import as_completed as dask_completed

    cluster = None
    try:
        if scheduler == "local":
            cluster = LocalCluster(
                n_workers=max(1, workers),
                threads_per_worker=1,
                processes=True,
                # Any free port, silently: None still means 8787 here, and a taken 8787 (another
                # cluster, a notebook) would put dask's "port in use" warning on our stderr.
                dashboard_address=":0",
                # Workers' warnings (e.g. tasks cancelled by Ctrl-C) would reach our stderr.
                silence_logs=logging.CRITICAL,
            )
            client = Client(cluster)
        else:
            client = (
                Client(scheduler_file=scheduler, timeout="10s")
                if Path(scheduler).is_file()  # a scheduler file (the CLI checked the format)
                else Client(scheduler, timeout="10s")
            )
    except Exception as exc:  # OSError, TimeoutError, dask's own asserts and ValueErrors
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise LocsecError(f"cannot reach the Dask scheduler {scheduler!r}: {reason}") from None
    try:
        futures = [client.submit(run_point, *job, pure=False) for job in jobs]
        for future in dask_completed(futures):
            yield future.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
