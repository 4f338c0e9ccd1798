"""Experiments: the letter's Figs. 2 and 3 (``reproduce``), one scenario (``run``), convergence.

Every policy of an experiment runs on common random numbers: the same seed, so the same
disturbances, measurement noise and filter randomness for each (see :mod:`locsec.simulate`).
"""

from __future__ import annotations

import math
import platform
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from locsec import __version__, metrics
from locsec.errors import ValidationError
from locsec.io import MANIFEST, inside, output_folder, write_csv, write_json
from locsec.scenario import Scenario, letter_scenario
from locsec.simulate import Rollout, rollout

__all__ = [
    "FIG2_ALPHAS",
    "FIG3_ALPHAS",
    "Experiment",
    "particle_convergence",
    "reproduce",
    "run_experiment",
    "write_experiment",
]

FIG2_ALPHAS = (1.0, 4.5)
FIG3_ALPHAS = (1.0, 2.0, 3.0, 4.0, 5.0)
FIG2_COLUMNS = (
    "policy",
    "alpha",
    "t",
    "mean_x",
    "mean_y",
    "mean_det_j",
    "sem_det_j",
    "rmse",
    "rmse_se",
    "pcrb",
    "pcrb_se",
    "final_offset",
)
FIG3_COLUMNS = ("alpha", "psi", "chi", "final_offset")

Progress = Callable[[int], None]


@dataclass
class Experiment:
    """Rollouts of the nominal, random and secrecy policies of one scenario.

    Attributes
    ----------
    scenario : Scenario
        The resolved scenario (runs, seed and particle count as actually used).
    nominal, random : Rollout
    secrecy : dict[float, Rollout]
        The scenario's controller by alpha.
    fig2_alphas, fig3_alphas : tuple of float
    wall_seconds : float
    """

    scenario: Scenario
    nominal: Rollout
    random: Rollout
    secrecy: dict[float, Rollout]
    fig2_alphas: tuple[float, ...]
    fig3_alphas: tuple[float, ...]
    wall_seconds: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    # -- tables ----------------------------------------------------------------------------
    def fig2_rows(self) -> list[tuple[Any, ...]]:
        """Rows of ``fig2.csv``: mean trajectory, mean det J, the adversary's position RMSE and
        its posterior bound (:func:`locsec.metrics.pcrb`) per step, each with its standard
        error; ``final_offset`` (:func:`locsec.metrics.final_offset`, one value per policy) is
        repeated on each of its rows."""
        labelled = [("nominal", None, self.nominal), ("random", None, self.random)]
        name = self.scenario.controller.name
        labelled += [(name, a, self.secrecy[a]) for a in self.fig2_alphas]
        rows = []
        for label, alpha, result in labelled:
            xy = metrics.mean_trajectory(result)
            det = metrics.mean_det_j(result)
            sem = metrics.sem_det_j(result)
            rmse, rmse_se = metrics.adversary_rmse(result), metrics.rmse_se(result)
            bound, bound_se = metrics.pcrb(result), metrics.pcrb_se(result)
            offset = metrics.final_offset(result, self.nominal)
            for t in range(det.size):
                stats = (det[t], sem[t], rmse[t], rmse_se[t], bound[t], bound_se[t], offset)
                rows.append((label, alpha, t, xy[t, 0], xy[t, 1], *stats))
        return rows

    def fig3_rows(self) -> list[tuple[float, float, float, float]]:
        """Rows of ``fig3.csv``: psi, chi and the final offset for each alpha."""
        return [
            (
                a,
                metrics.psi(self.nominal, self.secrecy[a]),
                metrics.chi(self.nominal, self.secrecy[a]),
                metrics.final_offset(self.secrecy[a], self.nominal),
            )
            for a in self.fig3_alphas
        ]

    def findings(self) -> dict[str, Any]:
        """The letter's qualitative claims, measured (for ``summary.json`` and the README)."""
        nominal = metrics.mean_det_j(self.nominal)
        steps = nominal.size - 1
        out: dict[str, Any] = {
            "nominal_mean_det_j_per_step": nominal,
            "nominal_sem_det_j_per_step": metrics.sem_det_j(self.nominal),
        }

        def against_nominal(result: Rollout) -> dict[str, Any]:
            det = metrics.mean_det_j(result)
            sem = np.hypot(metrics.sem_det_j(result), metrics.sem_det_j(self.nominal))
            diff = det - nominal
            return {
                "mean_det_j_per_step": det,
                "sem_det_j_per_step": metrics.sem_det_j(result),
                "steps_below_nominal": int(np.sum(diff[1:] < 0)),
                "steps_above_nominal": int(np.sum(diff[1:] > 0)),
                "steps_significantly_below": int(np.sum(diff[1:] < -2 * sem[1:])),
                "steps_significantly_above": int(np.sum(diff[1:] > 2 * sem[1:])),
                "steps": steps,
                **metrics.summary(result, self.nominal),
            }

        out["random"] = against_nominal(self.random)
        for a, result in self.secrecy.items():
            out[f"{self.scenario.controller.name}_alpha_{a:g}"] = against_nominal(result)
        if self.fig3_alphas:
            psi = [r[1] for r in self.fig3_rows()]
            chi = [r[2] for r in self.fig3_rows()]
            out["fig3"] = {
                "alpha": list(self.fig3_alphas),
                "psi": psi,
                "chi": chi,
                "psi_increasing": bool(np.all(np.diff(psi) > 0)),
                "chi_increasing": bool(np.all(np.diff(chi) > 0)),
            }
        out["nominal"] = metrics.summary(self.nominal, self.nominal)
        out["nominal_path_length"] = metrics.nominal_path_length(self.nominal)
        out["warnings"] = self.warnings()
        return out

    def warnings(self) -> list[str]:
        """A :func:`locsec.metrics.mission_warning` for each secrecy policy that abandons the
        mission (its final offset above the documented fraction of the nominal path), and a
        :func:`convergence_warning` for those whose optimiser rarely converged."""
        name = self.scenario.controller.name
        labelled = {f"{name} α={a:g}": r for a, r in self.secrecy.items()}
        found = [
            metrics.mission_warning(labelled, None, self.nominal),
            convergence_warning(labelled),
        ]
        return [w for w in found if w is not None]


def with_overrides(
    scenario: Scenario,
    runs: int | None,
    seed: int | None,
    particles: int | None,
    kernel: str | None = None,
) -> Scenario:
    """The scenario with its runs, seed, particle count and filter kernel replaced where given."""
    updates: dict[str, Any] = {}
    if kernel is not None:
        updates["adversary.kernel"] = kernel
    if runs is not None:
        updates["monte_carlo.runs"] = runs
    if seed is not None:
        updates["monte_carlo.seed"] = seed
    if particles is not None:
        updates["adversary.particles"] = particles
    return scenario.with_updates(updates) if updates else scenario


def scenario_roller(
    scenario: Scenario, progress: Progress | None = None, workers: int | None = None
) -> Callable[[Any], Rollout]:
    """``roll(controller)``: a rollout on the scenario's plant, adversary, start and Monte Carlo
    settings. Every call uses the same seed: common random numbers across controllers."""
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant)
    start = scenario.build_start()
    mc = scenario.monte_carlo

    def roll(controller: Any) -> Rollout:
        return rollout(
            plant,
            controller,
            adversary,
            start,
            mc.runs,
            mc.seed,
            mc.self_localization_std,
            progress=progress,
            workers=workers,
            emulation=scenario.adversary.emulation,
        )

    return roll


def run_experiment(
    scenario: Scenario,
    fig2_alphas: Sequence[float] | None = None,
    fig3_alphas: Sequence[float] = (),
    runs: int | None = None,
    seed: int | None = None,
    particles: int | None = None,
    progress: Progress | None = None,
    kernel: str | None = None,
) -> Experiment:
    """Roll out nominal, random and the scenario's controller at each alpha, on common numbers.

    Parameters
    ----------
    scenario : Scenario
    fig2_alphas : sequence of float, optional
        Alphas whose time series are reported (default: the scenario's alpha).
    fig3_alphas : sequence of float
        Alphas of the psi/chi trade-off (none: no Fig. 3).
    runs, seed, particles : int, optional
        Override the scenario's Monte Carlo runs, seed and particle count.
    kernel : {"numpy", "numba"}, optional
        Override the adversary filter's kernel.
    progress : callable, optional
        Called with the number of runs finished (see :func:`experiment_size` for the total).
    """
    scenario = with_overrides(scenario, runs, seed, particles, kernel)
    fig2 = tuple(float(a) for a in (fig2_alphas or (scenario.controller.alpha,)))
    fig3 = tuple(float(a) for a in fig3_alphas)
    for k, a in enumerate((*fig2, *fig3)):
        if not np.isfinite(a) or a < 0:
            raise ValidationError(f"alphas[{k}]", a, "must be a finite number >= 0")
    tic = time.perf_counter()
    roll = scenario_roller(scenario, progress)

    nominal = roll(scenario.build_nominal())
    random = roll(scenario.build_random())
    secrecy = {a: roll(scenario.build_controller(alpha=a)) for a in dict.fromkeys((*fig2, *fig3))}
    return Experiment(
        scenario, nominal, random, secrecy, fig2, fig3, wall_seconds=time.perf_counter() - tic
    )


def experiment_size(
    scenario: Scenario,
    fig2_alphas: Sequence[float] | None,
    fig3_alphas: Sequence[float],
    runs: int | None = None,
) -> int:
    """Total runs an experiment rolls out (for a progress bar)."""
    alphas = set(fig2_alphas or (scenario.controller.alpha,)) | set(fig3_alphas)
    return (2 + len(alphas)) * (runs or scenario.monte_carlo.runs)


def reproduce(
    runs: int = 100,
    seed: int = 0,
    particles: int | None = None,
    progress: Progress | None = None,
    kernel: str | None = None,
) -> Experiment:
    """The letter's case study: Fig. 2 (alpha 1 and 4.5) and Fig. 3 (alpha 1..5)."""
    return run_experiment(
        letter_scenario(), FIG2_ALPHAS, FIG3_ALPHAS, runs, seed, particles, progress, kernel
    )


def write_experiment(exp: Experiment, out_dir: str | Path, figures: bool = True) -> list[Path]:
    """Write ``fig2.csv``, ``fig3.csv`` (if any), ``summary.json``, ``timing.json``, the figures
    and ``manifest.json`` to ``out_dir``, as one complete run (see :func:`locsec.io.output_folder`).

    Every file but ``timing.json`` (the wall time) is the same, bit for bit, for the same seed.
    Returns the paths of the files written (in ``out_dir``).
    """
    with output_folder(out_dir) as stage:
        written = _write_experiment_files(exp, stage, figures)
    return _moved(written, stage, out_dir)


def _moved(written: Sequence[Path], stage: Path, out_dir: str | Path) -> list[Path]:
    """The paths of files written into ``stage`` once swapped in as ``out_dir``."""
    out = Path(out_dir).resolve()
    stage = stage.resolve()
    return [out / Path(p).resolve().relative_to(stage) for p in written] + [out / MANIFEST]


def _write_experiment_files(exp: Experiment, out: Path, figures: bool) -> list[Path]:
    written = [write_csv(inside(out, "fig2.csv"), FIG2_COLUMNS, exp.fig2_rows())]
    if exp.fig3_alphas:
        written.append(write_csv(inside(out, "fig3.csv"), FIG3_COLUMNS, exp.fig3_rows()))
    summary = {
        "locsec_version": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scenario": exp.scenario.model_dump(),
        "seed": exp.scenario.monte_carlo.seed,
        "runs": exp.scenario.monte_carlo.runs,
        "particles": exp.scenario.adversary.particles,
        "fig2_alphas": list(exp.fig2_alphas),
        "fig3_alphas": list(exp.fig3_alphas),
        "findings": exp.findings(),
        **exp.extra,
    }
    written.append(write_json(inside(out, "summary.json"), summary))
    written.append(write_json(inside(out, "timing.json"), {"wall_seconds": exp.wall_seconds}))
    if figures:
        written += _write_figures(exp, out)
    return written


def _write_figures(exp: Experiment, out: Path) -> list[Path]:
    from locsec import plotting  # matplotlib only when figures are wanted

    name = exp.scenario.controller.name
    labelled = {"nominal": exp.nominal, "random": exp.random}
    labelled |= {f"{name} α={a:g}": exp.secrecy[a] for a in exp.fig2_alphas}
    nodes = exp.scenario.build_network().nodes
    paths = plotting.save(
        plotting.trajectory_figure(
            {k: metrics.mean_trajectory(r) for k, r in labelled.items()},
            nodes,
            runs={k: r.states[:, :, :2] for k, r in labelled.items()},
        ),
        out,
        "fig2a",
    )
    paths += plotting.save(
        plotting.det_j_figure(
            {k: metrics.mean_det_j(r) for k, r in labelled.items()},
            {k: metrics.sem_det_j(r) for k, r in labelled.items()},
            runs=exp.nominal.runs,
        ),
        out,
        "fig2b",
    )
    if exp.fig3_alphas:
        rows = exp.fig3_rows()
        paths += plotting.save(
            plotting.secrecy_tradeoff_figure(
                [r[0] for r in rows], [r[1] for r in rows], [r[2] for r in rows]
            ),
            out,
            "fig3",
        )
    return paths


def particle_convergence(
    particle_counts: Sequence[int] = (250, 500, 1000, 2000, 4000),
    runs: int = 100,
    seed: int = 0,
    alpha: float = 4.5,
) -> list[dict[str, Any]]:
    """How far the Fig. 2(b) means move when the adversary's particle count doubles.

    For each ``N`` in ``particle_counts`` (each the double of the previous), reports the largest
    change of the taylor controller's mean det J (at ``alpha``) and of the adversary RMSE from
    the previous ``N``, against the Monte Carlo standard error of the means.
    """
    scenario = letter_scenario().with_updates({"monte_carlo.runs": runs, "monte_carlo.seed": seed})
    plant = scenario.build_plant()
    start = scenario.build_start()
    controller = scenario.build_controller(alpha=alpha)
    out: list[dict[str, Any]] = []
    previous = None
    for n in particle_counts:
        adversary = scenario.build_adversary(plant, particles=n)
        result = rollout(plant, controller, adversary, start, runs, seed)
        det = metrics.mean_det_j(result)
        row: dict[str, Any] = {
            "particles": n,
            "mean_det_j": det,
            "rmse": metrics.adversary_rmse(result),
        }
        if previous is not None:
            row["max_change_det_j"] = float(np.max(np.abs(det - previous[0])))
            row["max_sem_det_j"] = float(np.max(metrics.sem_det_j(result)))
            row["max_change_over_sem"] = float(
                np.max(np.abs(det - previous[0])[1:] / metrics.sem_det_j(result)[1:])
            )
        previous = (det,)
        out.append(row)
    return out


# -- compare: every controller over an alpha grid ------------------------------------------------
COMPARE_COLUMNS = (
    "controller",
    "alpha",
    "horizon",
    "sum_det_j",
    "mean_det_j",
    "psi",
    "chi",
    "effort",
    "final_rmse",
    "decision_us",
    "d_max",
    "effort_median",
    "effort_p90",
    "mean_rmse",
    "final_offset",
    "converged_fraction",
    "stuck_fraction",
    "sum_det_j_se",
    "final_rmse_se",
    "mean_rmse_se",
    "final_pcrb",
    "final_pcrb_se",
    "mean_pcrb",
)
DEFAULT_CONTROLLERS = ("taylor", "exact", "horizon", "expected")
#: ``run`` and ``compare`` warn when a controller's optimiser converged in fewer decisions.
CONVERGED_WARN = 0.99
DEFAULT_ALPHAS = (0.1, 0.2, 0.3, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0)
DEFAULT_HORIZONS = (5, 10)
#: Alphas the horizon controller is run at besides ``alphas``: it weighs det J over H positions,
#: so its deviation at a given alpha is larger than taylor's, and these small alphas give the
#: frontier points of small chi (taylor's chi is about 0.4 m at alpha = 0.1 on the letter's).
DEFAULT_HORIZON_ALPHAS = (0.005, 0.01, 0.02, 0.05)
#: Box bounds D tried for the horizon controller (the scenario's own D is used for the others).
DEFAULT_HORIZON_D_MAX = (np.inf, 0.5, 0.3)


@dataclass
class Comparison:
    """Rollouts of several controllers over an alpha grid, on common random numbers.

    Attributes
    ----------
    scenario : Scenario
    nominal, random : Rollout
    results : dict
        ``(controller, horizon, d_max) -> {alpha: Rollout}`` (``horizon`` None for one-step
        controllers). The scenario's ``controller.options`` apply to the rows of its own
        controller only (:func:`compare_variant`), and :meth:`label` shows them.
    """

    scenario: Scenario
    nominal: Rollout
    random: Rollout
    results: dict[tuple[str, int | None, float], dict[float, Rollout]]
    wall_seconds: float = 0.0

    def label(self, name: str, horizon: int | None, d_max: float | None = None) -> str:
        text = name if horizon is None else f"{name} H={horizon}"
        if d_max is not None and d_max != self.scenario.controller.d_max:
            text += f" D={d_max:g}"
        # The scenario's controller.options apply to its own controller's rows only: shown.
        shown = {k: v for k, v in compare_options(self.scenario, name).items() if k != "horizon"}
        if shown:
            text += " " + ",".join(
                f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                for k, v in sorted(shown.items())
            )
        return text

    def rows(self) -> list[tuple[Any, ...]]:
        """Rows of ``compare.csv`` (nominal and random first, alpha and horizon empty)."""
        out = []
        for name, result, alpha, horizon, d_max in [
            ("nominal", self.nominal, None, None, None),
            ("random", self.random, None, None, None),
        ] + [
            (n, r, a, h, d)
            for (n, h, d), by_alpha in self.results.items()
            for a, r in by_alpha.items()
        ]:
            s = metrics.summary(result, self.nominal)
            fields = {"controller": name, "alpha": alpha, "horizon": horizon, "d_max": d_max}
            fields["decision_us"] = _decision_us(result)
            out.append(tuple(fields[c] if c in fields else s[c] for c in COMPARE_COLUMNS))
        return out

    def warnings(self) -> list[str]:
        """Mission warnings (:func:`locsec.metrics.mission_warning`) and convergence warnings
        (:func:`convergence_warning`) of every row."""
        found = []
        for (n, h, d), by_alpha in self.results.items():
            labelled = {f"{self.label(n, h, d)} α={a:g}": r for a, r in by_alpha.items()}
            found.append(metrics.mission_warning(labelled, None, self.nominal))
            found.append(convergence_warning(labelled))
        return [w for w in found if w is not None]


def _decision_us(result: Rollout) -> float:
    """Median wall time of one control decision per agent, in microseconds."""
    per_chunk_runs = result.runs / result.decision_seconds.shape[0]
    return float(np.median(result.decision_seconds) / per_chunk_runs * 1e6)


def compare(
    scenario: Scenario,
    controllers: Sequence[str] = DEFAULT_CONTROLLERS,
    alphas: Sequence[float] = DEFAULT_ALPHAS,
    horizons: Sequence[int] = DEFAULT_HORIZONS,
    horizon_d_max: Sequence[float] = DEFAULT_HORIZON_D_MAX,
    runs: int | None = None,
    seed: int | None = None,
    particles: int | None = None,
    progress: Progress | None = None,
    kernel: str | None = None,
    horizon_alphas: Sequence[float] = DEFAULT_HORIZON_ALPHAS,
) -> Comparison:
    """Every controller at every alpha (the horizon controller at every horizon and box bound,
    and also at the extra ``horizon_alphas``).

    All rollouts share the scenario's seed: common random numbers. Decisions are timed with one
    worker thread so that ``decision_us`` is the cost of one decision, not of two sharing a core.

    Every controller gets the scenario's shared settings (``alpha`` grid aside: ``d_max``,
    ``certainty_equivalent``); the scenario's ``controller.options`` apply only to the scenario's
    own controller (``controller.name``), the others run with their default options (see
    :func:`compare_variant`), and the horizon grid sets ``horizon`` explicitly.
    """
    scenario = with_overrides(scenario, runs, seed, particles, kernel)
    from locsec.control.registry import CONTROLLERS

    for k, name in enumerate(controllers):
        if name not in CONTROLLERS:
            raise ValidationError(
                f"controllers[{k}]",
                name,
                f"unknown controller; choose one of {sorted(CONTROLLERS)}",
            )
    for field_name, values in (("alphas", alphas), ("horizon_alphas", horizon_alphas)):
        for k, a in enumerate(values):
            if not np.isfinite(a) or a < 0:
                raise ValidationError(f"{field_name}[{k}]", a, "must be a finite number >= 0")
    for k, h in enumerate(horizons):
        if int(h) != h or h < 1:
            raise ValidationError(f"horizons[{k}]", h, "must be a positive integer")
    tic = time.perf_counter()
    roll = scenario_roller(scenario, progress, workers=1)

    nominal = roll(scenario.build_nominal())
    random = roll(scenario.build_random())
    for k, d in enumerate(horizon_d_max):
        if np.isnan(d) or d <= 0:
            raise ValidationError(f"d_max[{k}]", d, "must be > 0 (inf for none)")
    results: dict[tuple[str, int | None, float], dict[float, Rollout]] = {}
    own_d = scenario.controller.d_max
    for name in controllers:
        settings = (
            [(int(h), float(d)) for h in horizons for d in horizon_d_max]
            if name == "horizon"
            else [(None, own_d)]
        )
        grid = _alpha_grid(name, alphas, horizon_alphas)
        for horizon, d_max in settings:
            options = {} if horizon is None else {"horizon": horizon}
            variant = compare_variant(scenario, name, d_max)
            results[(name, horizon, d_max)] = {
                a: roll(variant.build_controller(name=name, alpha=a, **options)) for a in grid
            }
    return Comparison(scenario, nominal, random, results, time.perf_counter() - tic)


def compare_options(scenario: Scenario, name: str) -> dict[str, Any]:
    """The options controller ``name`` runs with in a comparison: the scenario's
    ``controller.options`` for the scenario's own controller, none (the defaults) for others."""
    return dict(scenario.controller.options) if name == scenario.controller.name else {}


def compare_variant(scenario: Scenario, name: str, d_max: float) -> Scenario:
    """The scenario whose controller ``name`` runs at box bound ``d_max`` in a comparison:
    the shared settings kept, ``controller.options`` only if ``name`` is the scenario's own
    controller (:func:`compare_options`), so no controller is given another's options."""
    return scenario.with_updates(
        {"controller.d_max": d_max, "controller.options": compare_options(scenario, name)}
    )


def convergence_warning(labelled: Mapping[str, Rollout]) -> str | None:
    """A warning naming the rollouts whose optimiser converged in under 99 % of decisions."""
    low = []
    for label, result in labelled.items():
        fraction = float(np.mean(result.converged))
        if math.isfinite(fraction) and fraction < CONVERGED_WARN:
            low.append(f"{label} ({fraction:.0%})")
    if not low:
        return None
    return (
        f"the optimiser converged in under {CONVERGED_WARN:.0%} of the decisions of "
        + ", ".join(low)
        + ": the constraints may be infeasible (d_max, terminal_radius, speed_max) or "
        "controller.options.max_iter too small; see converged_fraction in the results"
    )


def _alpha_grid(name: str, alphas: Sequence[float], horizon_alphas: Sequence[float]) -> list[float]:
    """The alphas controller ``name`` runs at in a comparison (sorted, without repeats)."""
    extra = horizon_alphas if name == "horizon" else ()
    return sorted({float(a) for a in (*alphas, *extra)})


def compare_size(
    controllers: Sequence[str],
    alphas: Sequence[float],
    horizons: Sequence[int],
    runs: int,
    horizon_d_max: Sequence[float] = DEFAULT_HORIZON_D_MAX,
    horizon_alphas: Sequence[float] = DEFAULT_HORIZON_ALPHAS,
) -> int:
    """Total runs a comparison rolls out (for a progress bar)."""
    per = len(horizons) * len(horizon_d_max)
    settings = sum(
        (per if c == "horizon" else 1) * len(_alpha_grid(c, alphas, horizon_alphas))
        for c in controllers
    )
    return (2 + settings) * runs


def write_comparison(cmp: Comparison, out_dir: str | Path, figures: bool = True) -> list[Path]:
    """Write ``compare.csv``, ``compare.json``, ``timing.json``, ``pareto.png``, det J figures
    and ``manifest.json`` to ``out_dir``, as one complete run (see
    :func:`locsec.io.output_folder`). Returns the paths of the files written (in ``out_dir``).
    """
    with output_folder(out_dir) as stage:
        written = _write_comparison_files(cmp, stage, figures)
    return _moved(written, stage, out_dir)


def _write_comparison_files(cmp: Comparison, out: Path, figures: bool) -> list[Path]:
    rows = cmp.rows()
    written = [write_csv(inside(out, "compare.csv"), COMPARE_COLUMNS, rows)]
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
    written.append(write_json(inside(out, "timing.json"), {"wall_seconds": cmp.wall_seconds}))
    if figures:
        written += _write_comparison_figures(cmp, out, rows)
    return written


def pareto_dominance(cmp: Comparison, reference: str = "taylor") -> dict[str, Any]:
    """For each ``reference`` alpha: the rows with a lower ``sum_det_j`` at no larger ``chi``.

    Each entry lists every dominating setting (``dominated_by``) and the dominating row with
    the lowest ``sum_det_j`` in full (``best``; None when no row dominates).
    """
    rows = [dict(zip(COMPARE_COLUMNS, r, strict=True)) for r in cmp.rows()]
    ref = [r for r in rows if r["controller"] == reference]
    others = [r for r in rows if r["controller"] not in (reference, "nominal", "random")]
    out: dict[str, Any] = {}
    for r in ref:
        better = sorted(
            (o for o in others if o["sum_det_j"] < r["sum_det_j"] and o["chi"] <= r["chi"]),
            key=lambda o: o["sum_det_j"],
        )
        out[f"{reference} α={r['alpha']:g}"] = {
            "sum_det_j": r["sum_det_j"],
            "chi": r["chi"],
            "dominated_by": [
                cmp.label(o["controller"], o["horizon"], o["d_max"]) + f" α={o['alpha']:g}"
                for o in better
            ],
            "best": better[0] if better else None,
        }
    return out


def _write_comparison_figures(
    cmp: Comparison, out: Path, rows: list[tuple[Any, ...]]
) -> list[Path]:
    from locsec import plotting

    columns = [dict(zip(COMPARE_COLUMNS, r, strict=True)) for r in rows]
    series = {
        cmp.label(name, horizon, d_max): [
            c
            for c in columns
            if c["controller"] == name and c["horizon"] == horizon and c["d_max"] == d_max
        ]
        for name, horizon, d_max in cmp.results
    }
    references = {c["controller"]: c for c in columns if c["controller"] in ("nominal", "random")}
    fig = plotting.comparison_figure(series, references)
    paths = plotting.save(fig, out, "pareto")
    for (name, horizon, d_max), by_alpha in cmp.results.items():
        label = cmp.label(name, horizon, d_max)
        curves = {"nominal": metrics.mean_det_j(cmp.nominal)}
        curves |= {f"α={a:g}": metrics.mean_det_j(r) for a, r in by_alpha.items()}
        errors = {"nominal": metrics.sem_det_j(cmp.nominal)}
        errors |= {f"α={a:g}": metrics.sem_det_j(r) for a, r in by_alpha.items()}
        stem = "det_j_" + label.replace(" ", "").replace("=", "")
        paths += plotting.save(
            plotting.det_j_figure(
                curves, errors, title=f"{label}: mean det J", runs=cmp.nominal.runs
            ),
            out,
            stem,
        )
    return paths
