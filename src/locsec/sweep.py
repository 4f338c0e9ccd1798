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
stores, as soon as it finishes, ``points/NNNNN.json`` (the resolved settings and the scalar
results) and ``points/NNNNN.npz`` (per-step arrays), both written atomically. ``results.csv`` is
the tidy table (one row per point), rebuilt from the point files at the end. Started again with
the same command, a sweep keeps every finished point and computes only the missing ones; a folder
whose ``sweep.json`` records other settings or another locsec version is refused.

Points run serially, in local processes (``workers``), or on a Dask distributed cluster
(``scheduler``: an address, or ``"local"`` for a ``LocalCluster``); every point is deterministic,
so the table is the same whichever way it runs.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pydantic
from pydantic import BaseModel, ConfigDict, Field

from locsec import __version__, metrics
from locsec.errors import LocsecError, ValidationError
from locsec.experiments import scenario_roller
from locsec.io import atomic_path, write_csv, write_json
from locsec.scenario import Scenario, letter_scenario, load_scenario, parse_scenario_data

__all__ = ["Sweep", "load_sweep", "run_point", "run_sweep"]

RESULT_COLUMNS = (
    "sum_det_j",
    "mean_det_j",
    "psi",
    "chi",
    "effort",
    "final_rmse",
    "converged_fraction",
)


class SweepSpec(BaseModel):
    """The sweep file: a base scenario, a grid of dotted fields, fields fixed for all points."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    scenario: str = "letter"
    grid: dict[str, list[Any]] = Field(default_factory=dict)
    set: dict[str, Any] = Field(default_factory=dict)


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: the base scenario and every point's resolved scenario."""

    spec: SweepSpec
    base: Scenario
    points: tuple[Scenario, ...]
    values: tuple[dict[str, Any], ...]

    @property
    def fingerprint(self) -> str:
        """Hash of everything that determines the results (the points and the locsec version)."""
        text = json.dumps([p.model_dump(mode="json") for p in self.points], sort_keys=True)
        return hashlib.sha256(f"{__version__}\n{text}".encode()).hexdigest()[:16]


def _grid_points(grid: dict[str, list[Any]]) -> Iterator[dict[str, Any]]:
    keys = list(grid)
    for combo in itertools.product(*(grid[k] for k in keys)):
        yield dict(zip(keys, combo, strict=True))


def build_sweep(spec: SweepSpec, base_dir: Path | None = None) -> Sweep:
    """Resolve and validate every point of a sweep (before anything runs)."""
    for key, values in spec.grid.items():
        if not isinstance(values, list) or not values:
            raise ValidationError(f"grid.{key}", values, "must be a non-empty list of values")
    if spec.scenario == "letter":
        base = letter_scenario()
    else:
        path = Path(spec.scenario)
        base = load_scenario(path if path.is_absolute() or base_dir is None else base_dir / path)
    try:
        base = base.with_updates(dict(spec.set))
    except ValidationError as exc:
        raise ValidationError(f"set: {exc.field}", exc.value, exc.reason) from None
    points, values = [], []
    for k, update in enumerate(_grid_points(spec.grid)):
        try:
            points.append(base.with_updates(update))
        except ValidationError as exc:
            raise ValidationError(f"grid point {k}: {exc.field}", exc.value, exc.reason) from None
        values.append(update)
    return Sweep(spec, base, tuple(points), tuple(values))


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise LocsecError(f"{path}: no such sweep file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LocsecError(f"{path}: cannot read the sweep file ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValidationError(f"{path}", "(TOML)", f"is not valid TOML: {exc}") from None
    try:
        spec = SweepSpec.model_validate(data)
    except pydantic.ValidationError as exc:
        err = exc.errors()[0]
        field = ".".join(str(p) for p in err["loc"]) or "(file)"
        raise ValidationError(f"{path}: {field}", err.get("input"), err["msg"].lower()) from None
    try:
        return build_sweep(spec, path.parent)
    except ValidationError as exc:
        raise ValidationError(f"{path}: {exc.field}", exc.value, exc.reason) from None


def _plain(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, list | tuple):
        return json.dumps(value)
    return value


def run_point(
    index: int, scenario_data: dict[str, Any], values: dict[str, Any], out_dir: str
) -> dict[str, Any]:
    """Run one point and store its files atomically; returns its table row.

    A top-level function of plain arguments, so that local processes and Dask workers can run it.
    """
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
    folder = Path(out_dir) / "points"
    with atomic_path(folder / f"{index:05d}.npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(
                fh,
                mean_det_j=metrics.mean_det_j(result),
                sem_det_j=metrics.sem_det_j(result),
                mean_trajectory=metrics.mean_trajectory(result),
                rmse=metrics.adversary_rmse(result),
                nominal_mean_det_j=metrics.mean_det_j(nominal),
            )
    # The JSON is written last: its presence marks the point as finished.
    write_json(folder / f"{index:05d}.json", {"row": row, "scenario": scenario.model_dump()})
    return row


def _finished(out: Path, n_points: int) -> dict[int, dict[str, Any]]:
    """Rows of the points already stored in ``out`` (unreadable files count as missing)."""
    done = {}
    for k in range(n_points):
        path = out / "points" / f"{k:05d}.json"
        if not path.exists() or not (out / "points" / f"{k:05d}.npz").exists():
            continue
        try:
            done[k] = json.loads(path.read_text(encoding="utf-8"))["row"]
        except (OSError, ValueError, KeyError):
            continue
    return done


def _check_folder(out: Path, sweep: Sweep) -> None:
    manifest = out / "sweep.json"
    if manifest.exists():
        try:
            recorded = json.loads(manifest.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise LocsecError(f"{manifest} is unreadable; use another --out folder") from None
        if recorded.get("fingerprint") != sweep.fingerprint:
            raise LocsecError(
                f"{out} holds a sweep with other settings or another locsec version "
                f"(recorded {recorded.get('locsec_version')}, fingerprint "
                f"{recorded.get('fingerprint')}; this sweep {sweep.fingerprint}); "
                "use another --out folder"
            )
        return
    out.mkdir(parents=True, exist_ok=True)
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


def run_sweep(
    sweep: Sweep,
    out_dir: str | Path,
    workers: int = 1,
    scheduler: str | None = None,
    progress: Callable[[int], None] | None = None,
) -> tuple[Path, int]:
    """Run the missing points of ``sweep`` into ``out_dir``; write ``results.csv``.

    Parameters
    ----------
    sweep : Sweep
    out_dir : path
    workers : int
        Local processes (1: in this process).
    scheduler : str, optional
        A Dask scheduler address, or ``"local"`` to start a ``LocalCluster`` of ``workers``
        processes. Needs ``locsec[distributed]``.
    progress : callable, optional
        Called with 1 as each point finishes (and with the count already done at the start).

    Returns
    -------
    (path of results.csv, number of points computed now)
    """
    out = Path(out_dir)
    _check_folder(out, sweep)
    done = _finished(out, len(sweep.points))
    todo = [k for k in range(len(sweep.points)) if k not in done]
    if progress is not None and done:
        progress(len(done))
    jobs = [(k, sweep.points[k].model_dump(), sweep.values[k], str(out)) for k in todo]
    if scheduler is not None:
        for row in _run_dask(jobs, scheduler, workers):
            done[row["point"]] = row
            if progress is not None:
                progress(1)
    elif workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(run_point, *job) for job in jobs]
            for future in as_completed(futures):
                row = future.result()
                done[row["point"]] = row
                if progress is not None:
                    progress(1)
    else:
        for job in jobs:
            row = run_point(*job)
            done[row["point"]] = row
            if progress is not None:
                progress(1)
    columns = ["point", *sweep.spec.grid, *RESULT_COLUMNS]
    rows = [[done[k].get(c) for c in columns] for k in range(len(sweep.points))]
    return write_csv(out / "results.csv", columns, rows), len(jobs)


def _run_dask(jobs: list[tuple[Any, ...]], scheduler: str, workers: int) -> Iterator[dict]:
    try:
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise LocsecError("--scheduler needs Dask: pip install 'locsec[distributed]'") from None
    cluster = None
    try:
        if scheduler == "local":
            cluster = LocalCluster(
                n_workers=max(1, workers),
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
            )
            client = Client(cluster)
        else:
            client = Client(scheduler, timeout="10s")
    except OSError as exc:
        raise LocsecError(f"cannot reach the Dask scheduler {scheduler!r}: {exc}") from None
    try:
        futures = [client.submit(run_point, *job, pure=False) for job in jobs]
        for future in dask_completed(futures):
            yield future.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
