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
            safety_warning({"nominal": self.nominal, "random": self.random, **labelled}),
        ]
        return [w for w in found if w is not None]


def with_overrides(
    scenario: Scenario,
    runs: int | None,
    seed: int | None,
    particles: int | None,
    kernel: str | None = None,
    filter: str | None = None,
) -> Scenario:
    """The scenario with its runs, seed, particle count, filter kernel and filter (``"bootstrap"``
    or ``"rbpf"``) replaced where given."""
    updates: dict[str, Any] = {}
    if filter is not None:
        updates["adversary.filter"] = filter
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
    filter: str | None = None,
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
    filter : {"bootstrap", "rbpf"}, optional
        Override the adversary's filter.
    progress : callable, optional
        Called with the number of runs finished (see :func:`experiment_size` for the total).
    """
    scenario = with_overrides(scenario, runs, seed, particles, kernel, filter)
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
    filter: str | None = None,
) -> Experiment:
    """The letter's case study: Fig. 2 (alpha 1 and 4.5) and Fig. 3 (alpha 1..5)."""
    return run_experiment(
        letter_scenario(),
        FIG2_ALPHAS,
        FIG3_ALPHAS,
        runs,
        seed,
        particles,
        progress,
        kernel,
        filter,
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
    filter: str | None = None,
) -> list[dict[str, Any]]:
    """How far the Fig. 2(b) means move when the adversary's particle count doubles.

    For each ``N`` in ``particle_counts`` (each the double of the previous), reports the largest
    change of the taylor controller's mean det J (at ``alpha``) and of the adversary RMSE from
    the previous ``N``, against the Monte Carlo standard error of the means. ``filter``
    (``"bootstrap"`` or ``"rbpf"``): the adversary's filter (default: the letter scenario's).
    """
    updates: dict[str, Any] = {"monte_carlo.runs": runs, "monte_carlo.seed": seed}
    if filter is not None:
        updates["adversary.filter"] = filter
    scenario = letter_scenario().with_updates(updates)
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
    "objective",
    "adversary",
    "smoothed_rmse",
    "smoothed_rmse_se",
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
#: Secrecy objectives (``controller.objective``): the letter's det J, or the posterior bound.
OBJECTIVES = ("det_j", "posterior")
#: Controllers that have the posterior objective (the others run only with det J).
POSTERIOR_CONTROLLERS = ("exact", "horizon")
#: Alphas of the posterior objective: its secrecy term is a position variance (m^2), not det J,
#: so its scale differs (on the letter's scenario chi reaches taylor alpha = 4.5's near 100).
DEFAULT_POSTERIOR_ALPHAS = (10.0, 30.0, 100.0, 300.0)
#: Adversaries a comparison can be watched by (:func:`watching_adversary`).
ADVERSARIES = ("applied", "nominal", "none", "smoother", "rbpf", "bootstrap")


@dataclass
class Comparison:
    """Rollouts of several controllers over an alpha grid, on common random numbers.

    Attributes
    ----------
    scenario : Scenario
    nominal, random : Rollout
    results : dict
        ``(controller, horizon, d_max, objective) -> {alpha: Rollout}`` (``horizon`` None for
        one-step controllers). The scenario's ``controller.options`` apply to the rows of its
        own controller only (:func:`compare_variant`), and :meth:`label` shows them.
    adversaries : tuple of str
        The adversaries that watched every rollout (:meth:`watch`).
    watched : dict
        ``adversary -> {"nominal": Rollout, "random": Rollout, key: {alpha: Rollout}}``: the
        rollouts with that adversary's estimates (:func:`locsec.simulate.observe`).
    """

    scenario: Scenario
    nominal: Rollout
    random: Rollout
    results: dict[tuple[str, int | None, float, str], dict[float, Rollout]]
    wall_seconds: float = 0.0
    adversaries: tuple[str, ...] = ()
    watched: dict[str, dict[Any, Any]] = field(default_factory=dict)

    def watch(self, adversaries: Sequence[str]) -> None:
        """Filter every rollout again by each adversary of ``adversaries`` (same measurements,
        same filter random numbers); the scenario's own adversary reuses the rollouts."""
        from dataclasses import replace

        from locsec.simulate import observe

        plant = self.scenario.build_plant()
        seed = self.scenario.monte_carlo.seed
        own = self.scenario.build_adversary(plant)
        for name in dict.fromkeys(adversaries):
            watcher = watching_adversary(self.scenario, name, plant)
            # The rollouts' own adversary: their estimates already are its (bit for bit).
            reuse = type(watcher) is type(own) and watcher.input_knowledge == own.input_knowledge

            def see(result: Rollout, name: str = name, watcher: Any = watcher, reuse=reuse):
                seen = result if reuse else observe(result, plant, watcher, seed)
                if name == "smoother":  # its estimates: the track smoothed after the mission
                    seen = replace(seen, estimates=seen.smoothed)
                return replace(seen, adversary=name)

            view: dict[Any, Any] = {"nominal": see(self.nominal), "random": see(self.random)}
            for key, by_alpha in self.results.items():
                view[key] = {a: see(r) for a, r in by_alpha.items()}
            self.watched[name] = view
        self.adversaries = tuple(self.watched)

    def label(
        self,
        name: str,
        horizon: int | None,
        d_max: float | None = None,
        objective: str = "det_j",
    ) -> str:
        text = name if horizon is None else f"{name} H={horizon}"
        if d_max is not None and d_max != self.scenario.controller.d_max:
            text += f" D={d_max:g}"
        if objective != "det_j":
            text += f" {objective}"
        # The scenario's controller.options apply to its own controller's rows only: shown.
        shown = {k: v for k, v in compare_options(self.scenario, name).items() if k != "horizon"}
        if shown:
            text += " " + ",".join(
                f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                for k, v in sorted(shown.items())
            )
        return text

    def rows(self) -> list[tuple[Any, ...]]:
        """Rows of ``compare.csv``: for each adversary, nominal and random first (alpha and
        horizon empty), then every setting and alpha."""
        if not self.watched:  # a hand-built comparison: its own rollouts' adversary only
            self.watched = {
                self.nominal.adversary: {
                    "nominal": self.nominal,
                    "random": self.random,
                    **self.results,
                }
            }
            self.adversaries = tuple(self.watched)
        out = []
        for adversary in self.adversaries:
            view = self.watched[adversary]
            for name, result, alpha, key in [
                ("nominal", view["nominal"], None, (None, None, None, None)),
                ("random", view["random"], None, (None, None, None, None)),
            ] + [(k[0], r, a, k) for k in self.results for a, r in view[k].items()]:
                s = metrics.summary(result, view["nominal"])
                fields = {
                    "controller": name,
                    "alpha": alpha,
                    "horizon": key[1],
                    "d_max": key[2],
                    "objective": key[3],
                    "adversary": adversary,
                    "decision_us": _decision_us(result),
                }
                out.append(tuple(fields[c] if c in fields else s.get(c) for c in COMPARE_COLUMNS))
        return out

    def warnings(self) -> list[str]:
        """Mission warnings (:func:`locsec.metrics.mission_warning`) and convergence warnings
        (:func:`convergence_warning`) of every row."""
        found = []
        for key, by_alpha in self.results.items():
            labelled = {f"{self.label(*key)} α={a:g}": r for a, r in by_alpha.items()}
            found.append(metrics.mission_warning(labelled, None, self.nominal))
            found.append(convergence_warning(labelled))
            found.append(safety_warning(labelled))
        found.append(safety_warning({"nominal": self.nominal, "random": self.random}))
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
    objectives: Sequence[str] = ("det_j",),
    adversaries: Sequence[str] = ("applied",),
    posterior_alphas: Sequence[float] = DEFAULT_POSTERIOR_ALPHAS,
    filter: str | None = None,
) -> Comparison:
    """Every controller at every alpha (the horizon controller at every horizon and box bound,
    and also at the extra ``horizon_alphas``), for each objective, watched by each adversary.

    All rollouts share the scenario's seed: common random numbers. Decisions are timed with one
    worker thread so that ``decision_us`` is the cost of one decision, not of two sharing a core.

    Every controller gets the scenario's shared settings (``alpha`` grid aside: ``d_max``,
    ``certainty_equivalent``); the scenario's ``controller.options`` apply only to the scenario's
    own controller (``controller.name``), the others run with their default options (see
    :func:`compare_variant`), and the horizon grid sets ``horizon`` explicitly.

    ``objectives``: ``"det_j"`` (the letter's) and ``"posterior"`` (the predicted posterior
    bound, for the controllers of :data:`POSTERIOR_CONTROLLERS` at the scenario's own ``d_max``
    and at ``posterior_alphas``). ``adversaries`` (:data:`ADVERSARIES`): every rollout is
    filtered again by each (:func:`locsec.simulate.observe`) on the same measurements and
    filter random numbers; the agent always plans against the scenario's adversary.
    """
    scenario = with_overrides(scenario, runs, seed, particles, kernel, filter)
    check_compare_grid(controllers, alphas, horizons, horizon_d_max, horizon_alphas)
    check_compare_watch(objectives, adversaries, posterior_alphas)
    check_posterior_controllers(objectives, controllers)
    tic = time.perf_counter()
    roll = scenario_roller(scenario, progress, workers=1)

    nominal = roll(scenario.build_nominal())
    random = roll(scenario.build_random())
    results: dict[tuple[str, int | None, float, str], dict[float, Rollout]] = {}
    for name, horizon, d_max, objective, grid in compare_settings(
        scenario,
        controllers,
        alphas,
        horizons,
        horizon_d_max,
        horizon_alphas,
        objectives,
        posterior_alphas,
    ):
        options: dict[str, Any] = {} if horizon is None else {"horizon": horizon}
        if objective != "det_j":
            options["objective"] = objective
        variant = compare_variant(scenario, name, d_max)
        results[(name, horizon, d_max, objective)] = {
            a: roll(variant.build_controller(name=name, alpha=a, **options)) for a in grid
        }
    cmp = Comparison(scenario, nominal, random, results)
    cmp.watch(adversaries)
    cmp.wall_seconds = time.perf_counter() - tic
    return cmp


def check_compare_grid(
    controllers: Sequence[str],
    alphas: Sequence[float],
    horizons: Sequence[int],
    horizon_d_max: Sequence[float],
    horizon_alphas: Sequence[float],
) -> None:
    """Raise :class:`~locsec.errors.ValidationError` for a bad comparison grid."""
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
    for k, d in enumerate(horizon_d_max):
        if np.isnan(d) or d <= 0:
            raise ValidationError(f"d_max[{k}]", d, "must be > 0 (inf for none)")


def check_compare_watch(
    objectives: Sequence[str], adversaries: Sequence[str], posterior_alphas: Sequence[float]
) -> None:
    """Raise :class:`~locsec.errors.ValidationError` for unknown objectives or adversaries."""
    for field_name, values, known in (
        ("objectives", objectives, OBJECTIVES),
        ("adversaries", adversaries, ADVERSARIES),
    ):
        if not values:
            raise ValidationError(field_name, list(values), "needs at least one entry")
        for k, value in enumerate(values):
            if value not in known:
                raise ValidationError(
                    f"{field_name}[{k}]", value, f"must be one of {', '.join(known)}"
                )
    for k, a in enumerate(posterior_alphas):
        if not np.isfinite(a) or a < 0:
            raise ValidationError(f"posterior_alphas[{k}]", a, "must be a finite number >= 0")


def check_posterior_controllers(objectives: Sequence[str], controllers: Sequence[str]) -> None:
    """The posterior objective needs a controller that has it (:data:`POSTERIOR_CONTROLLERS`):
    without one, the comparison would have no posterior row at all."""
    if "posterior" in objectives and not any(c in POSTERIOR_CONTROLLERS for c in controllers):
        raise ValidationError(
            "objectives",
            "posterior",
            f"needs one of the controllers {', '.join(POSTERIOR_CONTROLLERS)} (the others have "
            "only det_j); add one with --controllers",
        )


def compare_settings(
    scenario: Scenario,
    controllers: Sequence[str],
    alphas: Sequence[float],
    horizons: Sequence[int],
    horizon_d_max: Sequence[float],
    horizon_alphas: Sequence[float],
    objectives: Sequence[str] = ("det_j",),
    posterior_alphas: Sequence[float] = DEFAULT_POSTERIOR_ALPHAS,
) -> list[tuple[str, int | None, float, str, list[float]]]:
    """The comparison's settings ``(controller, horizon, d_max, objective, alphas)``."""
    own_d = scenario.controller.d_max
    out: list[tuple[str, int | None, float, str, list[float]]] = []
    for objective in dict.fromkeys(objectives):
        for name in controllers:
            if objective == "det_j":
                settings = (
                    [(int(h), float(d)) for h in horizons for d in horizon_d_max]
                    if name == "horizon"
                    else [(None, own_d)]
                )
                grid = _alpha_grid(name, alphas, horizon_alphas)
            elif name in POSTERIOR_CONTROLLERS:
                settings = (
                    [(int(h), own_d) for h in horizons] if name == "horizon" else [(None, own_d)]
                )
                grid = sorted({float(a) for a in posterior_alphas})
            else:
                continue
            out += [(name, h, d, objective, grid) for h, d in settings]
    return out


def watching_adversary(scenario: Scenario, name: str, plant: Any = None) -> Any:
    """The filter of adversary ``name`` (:data:`ADVERSARIES`), built from the scenario's own.

    ``applied``, ``nominal``, ``none``: the scenario's filter with that input knowledge;
    ``smoother``: the applied one, whose track is then smoothed (its estimates are the
    RTS-smoothed means); ``rbpf``, ``bootstrap``: the Rao-Blackwellised or the bootstrap filter
    with the applied inputs and the scenario's other settings.
    """
    from dataclasses import replace

    from locsec.adversary import ParticleFilter, RaoBlackwellisedFilter

    base = scenario.build_adversary(plant)
    if name in ("applied", "nominal", "none"):
        return replace(base, input_knowledge=name)
    if name == "smoother":
        return replace(base, input_knowledge="applied")
    kind = RaoBlackwellisedFilter if name == "rbpf" else ParticleFilter
    return kind(
        base.dynamics,
        base.network,
        n_particles=base.n_particles,
        prior_mean=base.prior_mean,
        prior_std=base.prior_std,
        prior_center=base.prior_center,
        input_knowledge="applied",
        resampling=base.resampling,
        ess_threshold=base.ess_threshold,
        **({} if name == "rbpf" else {"roughening": base.roughening, "kernel": base.kernel}),
    )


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


def safety_warning(labelled: Mapping[str, Rollout]) -> str | None:
    """A warning naming the rollouts whose safety constraints could not all hold at some
    decision, or whose true path entered a keep-out zone (None: all safe, or no constraints)."""
    bad = []
    for label, result in labelled.items():
        if result.infeasible is None:
            continue
        entries = (
            int(np.sum(result.zone_clearance.min(axis=1) < 0))
            if result.zone_clearance is not None and result.zone_clearance.size
            else 0
        )
        infeasible = float(result.infeasible.mean())
        if entries or infeasible > 0:
            bad.append(
                f"{label} ({infeasible:.1%} of decisions infeasible, {entries} of "
                f"{result.runs} runs inside a keep-out zone)"
            )
    if not bad:
        return None
    return (
        "the safety constraints did not hold everywhere: "
        + ", ".join(bad)
        + "; a start inside a zone, a speed or input limit below the nominal's, or a box d_max "
        "too small to brake can cause it (see infeasible_fraction, zone_entries in the results)"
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
    objectives: Sequence[str] = ("det_j",),
    posterior_alphas: Sequence[float] = DEFAULT_POSTERIOR_ALPHAS,
) -> int:
    """Total runs a comparison rolls out (for a progress bar)."""
    settings = 0
    for objective in dict.fromkeys(objectives):
        for c in controllers:
            if objective == "det_j":
                per = len(horizons) * len(horizon_d_max) if c == "horizon" else 1
                settings += per * len(_alpha_grid(c, alphas, horizon_alphas))
            elif c in POSTERIOR_CONTROLLERS:
                per = len(horizons) if c == "horizon" else 1
                settings += per * len({float(a) for a in posterior_alphas})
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
    """For each ``reference`` alpha: the rows with a lower ``sum_det_j`` at no larger ``chi``
    (the letter's measure), and the rows that leave the adversary a larger final error at no
    larger ``chi`` (the real error), against each adversary.

    ``det_j``: each ``reference`` row (rows of the first adversary) lists every dominating
    setting (``dominated_by``) and the dominating row with the lowest ``sum_det_j`` in full
    (``best``; None when no row dominates). ``final_rmse``: per adversary, the same with a
    larger ``final_rmse`` (``best``: the largest).
    """
    rows = [dict(zip(COMPARE_COLUMNS, r, strict=True)) for r in cmp.rows()]

    def named(o: dict[str, Any]) -> str:
        return cmp.label(o["controller"], o["horizon"], o["d_max"], o["objective"]) + (
            f" α={o['alpha']:g}"
        )

    def frontier(adversary: str, better: Callable[[dict, dict], bool], key: str, sign: float):
        mine = [r for r in rows if r["adversary"] == adversary]
        ref = [r for r in mine if r["controller"] == reference]
        others = [r for r in mine if r["controller"] not in (reference, "nominal", "random")]
        out: dict[str, Any] = {}
        for r in ref:
            found = sorted(
                (o for o in others if better(o, r) and o["chi"] <= r["chi"]),
                key=lambda o: sign * o[key],
            )
            out[f"{reference} α={r['alpha']:g}"] = {
                key: r[key],
                "chi": r["chi"],
                "dominated_by": [named(o) for o in found],
                "best": found[0] if found else None,
            }
        return out

    first = cmp.adversaries[0] if cmp.adversaries else rows[0]["adversary"]
    out = frontier(first, lambda o, r: o["sum_det_j"] < r["sum_det_j"], "sum_det_j", 1.0)
    out["final_rmse"] = {
        adversary: frontier(
            adversary, lambda o, r: o["final_rmse"] > r["final_rmse"], "final_rmse", -1.0
        )
        for adversary in dict.fromkeys(r["adversary"] for r in rows)
    }
    return out


def _write_comparison_figures(
    cmp: Comparison, out: Path, rows: list[tuple[Any, ...]]
) -> list[Path]:
    from locsec import plotting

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
    fig = plotting.comparison_figure(series_of(first), references)
    paths = plotting.save(fig, out, "pareto")
    by_adversary = {a: series_of(a) for a in cmp.adversaries}
    nominal_rows = {c["adversary"]: c for c in columns if c["controller"] == "nominal"}
    paths += plotting.save(plotting.secrecy_figure(by_adversary, nominal_rows), out, "secrecy")
    for key, by_alpha in cmp.results.items():
        label = cmp.label(*key)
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
