"""Results to files: the experiments' tables, summaries, figures and NetCDF (no computing).

:mod:`locsec.studies` computes (:class:`~locsec.studies.Experiment`,
:class:`~locsec.studies.Comparison`, :class:`~locsec.studies.MissionBound`); this
module turns those result objects into a
complete output folder, written atomically (:func:`locsec.store.output_folder`): the CSV
tables (views of the rollouts: ``trajectories.csv`` comes from :mod:`locsec.sim.labelled`),
``summary.json``, ``timing.json``, the figures (:mod:`locsec.output.plotting`), ``results.nc`` with
``format="netcdf"``, and ``manifest.json``.
"""

from __future__ import annotations

import math
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from locsec.config.scenario import Scenario
from locsec.errors import ValidationError
from locsec.output.figure_pool import FigureJob, FigurePool
from locsec.sim import metrics
from locsec.sim.results import Rollout
from locsec.store import MANIFEST, inside, output_folder, write_csv, write_json
from locsec.studies.compare import COMPARE_COLUMNS, Comparison, pareto_dominance
from locsec.studies.letter import FIG2_COLUMNS, FIG3_COLUMNS, Experiment
from locsec.version import __version__

if TYPE_CHECKING:  # the bound's module imports SciPy's optimisers: only when a bound is written
    from locsec.studies.bound import MissionBound

#: The figure files of an experiment, by what they show: ``"letter"`` (``reproduce``: the
#: letter's Fig. 2(a), 2(b) and 3) and ``"run"`` (``run``: named for what they show). Both write
#: ``error``: the adversary's RMSE and its PCRB against time.
FIGURE_NAMES: dict[str, dict[str, str]] = {
    "letter": {"paths": "fig2a", "det_j": "fig2b", "error": "error", "tradeoff": "fig3"},
    "run": {"paths": "paths", "det_j": "det_j", "error": "error", "tradeoff": "tradeoff"},
}


def write_experiment(
    exp: Experiment,
    out_dir: str | Path,
    figures: bool = True,
    format: str = "csv",
    origin: dict[str, str] | None = None,
    force: bool = False,
    names: str = "letter",
    pool: FigurePool | None = None,
) -> list[Path]:
    """Write ``fig2.csv``, ``fig3.csv`` (if any), ``trajectories.csv``, ``summary.json``,
    ``timing.json``, the figures, ``results.nc`` (``format="netcdf"``) and ``manifest.json`` to
    ``out_dir``, as one complete run (see :func:`locsec.store.output_folder`).

    Every file but ``timing.json`` (the wall time) is the same, bit for bit, for the same seed.
    Returns the paths of the files written (in ``out_dir``). ``origin``, ``force``: who writes
    the folder, and whether to replace another's (:func:`locsec.store.check_output_folder`).
    ``names``: the figure files' names (:data:`FIGURE_NAMES`: ``"letter"``'s ``fig2a``,
    ``fig2b``, ``fig3``, or ``"run"``'s ``paths``, ``det_j``, ``tradeoff``; ``error`` in both).
    ``pool``: draws the figures in its workers while the tables are written (default: here,
    one after the other; the same bytes).
    """
    _check_format(format)
    if names not in FIGURE_NAMES:
        raise ValidationError("names", names, f"must be one of {', '.join(FIGURE_NAMES)}")
    with output_folder(out_dir, origin=origin, force=force) as stage:
        written = _write_experiment_files(exp, stage, figures, format, names, pool)
    return _moved(written, stage, out_dir)


#: Output formats: ``csv`` (the tables) and ``netcdf`` (the tables and ``results.nc``).
FORMATS = ("csv", "netcdf")


def _check_format(format: str) -> None:
    """A known format, and for ``netcdf`` xarray at hand (before anything is staged)."""
    if format not in FORMATS:
        raise ValidationError("format", format, f"must be one of {', '.join(FORMATS)}")
    if format == "netcdf":
        from locsec.sim.dataset import require_netcdf

        require_netcdf()


def experiment_cases(exp: Experiment) -> list[tuple[str, float | None, Rollout]]:
    """``(policy, alpha, Rollout)`` of an experiment, labelled as in ``fig2.csv``: nominal and
    random (alpha None), then the scenario's controller at each alpha."""
    name = exp.scenario.controller.name
    return [("nominal", None, exp.nominal), ("random", None, exp.random)] + [
        (name, a, r) for a, r in exp.secrecy.items()
    ]


def _write_cases(
    cases: list[tuple[str, float | None, Rollout]], scenario: Scenario, out: Path, format: str
) -> list[Path]:
    """``trajectories.csv`` (every run's true positions) and, for ``netcdf``, ``results.nc``
    (every rollout along a ``case`` dimension: :func:`locsec.sim.labelled.cases_to_xarray`)."""
    from locsec.sim import labelled as export

    rows = export.trajectory_rows(cases)
    written = [write_csv(inside(out, "trajectories.csv"), export.TRAJECTORY_COLUMNS, rows)]
    if format == "netcdf":
        from locsec.sim.labelled import write_netcdf

        ds = export.cases_to_xarray(cases, **export.scenario_metadata(scenario))
        written.append(write_netcdf(inside(out, "results.nc"), ds))
    return written


def _moved(written: Sequence[Path], stage: Path, out_dir: str | Path) -> list[Path]:
    """The paths of files written into ``stage`` once swapped in as ``out_dir``."""
    out = Path(out_dir).resolve()
    stage = stage.resolve()
    return [out / Path(p).resolve().relative_to(stage) for p in written] + [out / MANIFEST]


def _write_experiment_files(
    exp: Experiment,
    out: Path,
    figures: bool,
    format: str = "csv",
    names: str = "letter",
    pool: FigurePool | None = None,
) -> list[Path]:
    if figures and pool is not None:  # first: the workers draw them while tables are written
        # (those not queued already: early_figures queues the Fig. 2 ones during the run)
        pool.submit([j for j in experiment_figures(exp, names) if j.stem not in pool.queued])
    written = [write_csv(inside(out, "fig2.csv"), FIG2_COLUMNS, exp.fig2_rows())]
    if exp.fig3_alphas:
        written.append(write_csv(inside(out, "fig3.csv"), FIG3_COLUMNS, exp.fig3_rows()))
    written += _write_cases(experiment_cases(exp), exp.scenario, out, format)
    summary = {
        "locsec_version": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scenario": exp.scenario.model_dump(),
        "seed": exp.scenario.monte_carlo.seed,
        "runs": exp.scenario.monte_carlo.runs,
        "particles": exp.scenario.adversary.particles,
        # the kernel the filter ran with ("auto" resolved): the compiled one agrees to rounding
        "filter_kernel": exp.scenario.build_adversary().kernel,
        "fig2_alphas": list(exp.fig2_alphas),
        "fig3_alphas": list(exp.fig3_alphas),
        "findings": exp.findings(),
        **exp.extra,
    }
    written.append(write_json(inside(out, "summary.json"), summary))
    written.append(write_json(inside(out, "timing.json"), {"wall_seconds": exp.wall_seconds}))
    if figures:
        written += pool.write(out) if pool is not None else _write_figures(exp, out, names)
    return written


def _draw(jobs: Sequence[FigureJob], out: Path) -> list[Path]:
    """Draw and write ``jobs`` here, one after the other (:func:`plotting.save`)."""
    from locsec.output import plotting  # matplotlib only when figures are wanted

    paths = []
    for job in jobs:
        fig = getattr(plotting, job.builder)(*job.args, **dict(job.kwargs))
        paths += plotting.save(fig, out, job.stem)
    return paths


def _write_figures(exp: Experiment, out: Path, names: str = "letter") -> list[Path]:
    return _draw(experiment_figures(exp, names), out)


def early_figures(pool: FigurePool | None, names: str = "letter") -> Any:
    """The ``early`` callback of :func:`locsec.studies.letter.run_experiment` that queues the
    Fig. 2 figures in ``pool``'s workers while the other alphas roll out (None: no workers, or
    no pool; :func:`write_experiment` then draws them with the rest)."""
    if pool is None or not pool.parallel:
        return None

    def queue(partial: Experiment) -> None:
        pool.submit(experiment_figures(partial, names))

    return queue


def experiment_figures(exp: Experiment, names: str = "letter") -> list[FigureJob]:
    """The figures of an experiment, as jobs for a :class:`FigurePool` (plain arrays: the
    means, bands and every run's path, computed here)."""
    stem = FIGURE_NAMES[names]
    name = exp.scenario.controller.name
    labelled = {"nominal": exp.nominal, "random": exp.random}
    labelled |= {f"{name} α={a:g}": exp.secrecy[a] for a in exp.fig2_alphas}
    nodes = exp.scenario.build_network().nodes
    with_bound = {k: r for k, r in labelled.items() if r.pcrb is not None}
    jobs = [
        FigureJob(
            stem["paths"],
            "trajectory_figure",
            ({k: metrics.mean_trajectory(r) for k, r in labelled.items()}, nodes),
            {
                "runs": {k: r.states[:, :, :2] for k, r in labelled.items()},
                "safety": exp.scenario.build_safety(),
            },
        ),
        FigureJob(
            stem["det_j"],
            "det_j_figure",
            (
                {k: metrics.mean_det_j(r) for k, r in labelled.items()},
                {k: metrics.sem_det_j(r) for k, r in labelled.items()},
            ),
            {"runs": exp.nominal.runs},
        ),
        FigureJob(
            stem["error"],
            "error_figure",
            (
                {k: metrics.adversary_rmse(r) for k, r in labelled.items()},
                {k: metrics.rmse_se(r) for k, r in labelled.items()},
                {k: metrics.pcrb(r) for k, r in with_bound.items()},
                {k: metrics.pcrb_se(r) for k, r in with_bound.items()},
            ),
            {"runs": exp.nominal.runs},
        ),
    ]
    if exp.fig3_alphas:
        rows = exp.fig3_rows()
        jobs.append(
            FigureJob(
                stem["tradeoff"],
                "secrecy_tradeoff_figure",
                ([r[0] for r in rows], [r[1] for r in rows], [r[2] for r in rows]),
            )
        )
    return jobs


def write_comparison(
    cmp: Comparison,
    out_dir: str | Path,
    figures: bool = True,
    format: str = "csv",
    origin: dict[str, str] | None = None,
    force: bool = False,
    pool: FigurePool | None = None,
) -> list[Path]:
    """Write ``compare.csv``, ``compare.json``, ``trajectories.csv``, ``timing.json``,
    ``pareto.png``, det J figures, ``results.nc`` (``format="netcdf"``) and ``manifest.json`` to
    ``out_dir``, as one complete run (see :func:`locsec.store.output_folder`). Returns the
    paths of the files written (in ``out_dir``).

    ``trajectories.csv`` and ``results.nc`` hold the rollouts as the agent flew them, with the
    scenario's own adversary's estimates (the other adversaries' rows are in ``compare.csv``).
    ``pool``: as in :func:`write_experiment`.
    """
    _check_format(format)
    with output_folder(out_dir, origin=origin, force=force) as stage:
        written = _write_comparison_files(cmp, stage, figures, format, pool)
    return _moved(written, stage, out_dir)


def comparison_cases(cmp: Comparison) -> list[tuple[str, float | None, Rollout]]:
    """``(policy, alpha, Rollout)`` of a comparison: nominal and random (alpha None), then each
    setting labelled by :meth:`Comparison.label` at each alpha."""
    cases: list[tuple[str, float | None, Rollout]] = [
        ("nominal", None, cmp.nominal),
        ("random", None, cmp.random),
    ]
    for key, by_alpha in cmp.results.items():
        cases += [(cmp.label(*key), a, r) for a, r in by_alpha.items()]
    return cases


def _write_comparison_files(
    cmp: Comparison,
    out: Path,
    figures: bool,
    format: str = "csv",
    pool: FigurePool | None = None,
) -> list[Path]:
    rows = cmp.rows()
    if figures and pool is not None:  # first: the workers draw them while tables are written
        pool.submit(comparison_figures(cmp, rows))
    written = [write_csv(inside(out, "compare.csv"), COMPARE_COLUMNS, rows)]
    written += _write_cases(comparison_cases(cmp), cmp.scenario, out, format)
    written.append(
        write_json(
            inside(out, "compare.json"),
            {
                "locsec_version": __version__,
                "scenario": cmp.scenario.model_dump(),
                "rows": [dict(zip(COMPARE_COLUMNS, r, strict=True)) for r in rows],
                "pareto": pareto_dominance(cmp),
            },
        )
    )
    if cmp.bound is not None:  # the frontier the controllers are drawn against
        written.append(
            write_json(
                inside(out, "bound.json"),
                {"locsec_version": __version__, **cmp.bound.to_json()},
            )
        )
    written.append(write_json(inside(out, "timing.json"), {"wall_seconds": cmp.wall_seconds}))
    if figures:
        written += (
            pool.write(out) if pool is not None else _write_comparison_figures(cmp, out, rows)
        )
    return written


def _write_comparison_figures(
    cmp: Comparison, out: Path, rows: list[tuple[Any, ...]]
) -> list[Path]:
    return _draw(comparison_figures(cmp, rows), out)


def comparison_figures(cmp: Comparison, rows: list[tuple[Any, ...]]) -> list[FigureJob]:
    """The figures of a comparison (``pareto``, ``secrecy``, one ``det_j_*`` per setting), as
    jobs for a :class:`FigurePool`; ``rows``: :meth:`Comparison.rows`."""
    columns = [dict(zip(COMPARE_COLUMNS, r, strict=True)) for r in rows]

    def series_of(adversary: str) -> dict[str, list[dict[str, Any]]]:
        return {
            cmp.label(*key): [
                c
                for c in columns
                if c["adversary"] == adversary
                and (c["controller"], c["horizon"], c["d_max"], c["objective"]) == key
            ]
            for key in cmp.results
        }

    first = cmp.adversaries[0]
    references = {
        c["controller"]: c
        for c in columns
        if c["controller"] in ("nominal", "random") and c["adversary"] == first
    }
    by_adversary = {a: series_of(a) for a in cmp.adversaries}
    nominal_rows = {c["adversary"]: c for c in columns if c["controller"] == "nominal"}
    arrive = math.isfinite(cmp.scenario.mission.arrive_within)
    bound = None if cmp.bound is None else cmp.bound.to_json()  # plain values for a worker
    jobs = [
        FigureJob("pareto", "comparison_figure", (series_of(first), references)),
        FigureJob(
            "secrecy", "secrecy_figure", (by_adversary, nominal_rows, bound), {"arrive": arrive}
        ),
    ]
    for key, by_alpha in cmp.results.items():
        label = cmp.label(*key)
        curves = {"nominal": metrics.mean_det_j(cmp.nominal)}
        curves |= {f"α={a:g}": metrics.mean_det_j(r) for a, r in by_alpha.items()}
        errors = {"nominal": metrics.sem_det_j(cmp.nominal)}
        errors |= {f"α={a:g}": metrics.sem_det_j(r) for a, r in by_alpha.items()}
        stem = "det_j_" + label.replace(" ", "").replace("=", "")
        jobs.append(
            FigureJob(
                stem,
                "det_j_figure",
                (curves, errors),
                {"title": f"{label}: mean det J", "runs": cmp.nominal.runs},
            )
        )
    return jobs


def write_bound(
    result: MissionBound,
    scenario: Scenario,
    out_dir: str | Path,
    figures: bool = True,
    origin: dict[str, str] | None = None,
    force: bool = False,
) -> list[Path]:
    """Write ``bound.json`` (:meth:`MissionBound.to_json`, the scenario and the versions),
    ``timing.json``, ``bound.png``/``bound.pdf`` (the frontiers, :func:`plotting.bound_figure`)
    and ``manifest.json`` to ``out_dir``, as one complete run
    (:func:`locsec.store.output_folder`).

    Every file but ``timing.json`` is the same, bit for bit, for the same arguments.
    """
    with output_folder(out_dir, origin=origin, force=force) as stage:
        data = {
            "locsec_version": __version__,
            "scenario_file": scenario.model_dump(),
            **result.to_json(),
        }
        written = [write_json(inside(stage, "bound.json"), data)]
        written.append(
            write_json(inside(stage, "timing.json"), {"wall_seconds": result.wall_seconds})
        )
        if figures:
            from locsec.output import plotting

            written += plotting.save(plotting.bound_figure(result), stage, "bound")
    return _moved(written, stage, out_dir)
