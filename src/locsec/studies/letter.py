"""The letter's Monte Carlo study (Figs. 2 and 3, ``reproduce``) and one scenario's (``run``).

Every policy of an experiment runs on common random numbers: the same seed, so the same
disturbances, measurement noise and filter randomness for each (see :mod:`locsec.sim.rollout`).
Computing only: :mod:`locsec.output.report` writes the results.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from locsec.config.scenario import Scenario, letter_scenario
from locsec.errors import ValidationError
from locsec.sim import metrics
from locsec.sim.results import Rollout
from locsec.sim.rollout import rollout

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
    "deviation",
    "deviation_p90",
    "arrived",
)


FIG3_COLUMNS = ("alpha", "psi", "chi", "final_offset", "deviation", "deviation_p90", "arrived")


Progress = Callable[[int], None]

#: ``run`` and ``compare`` warn when a controller's optimiser converged in fewer decisions.
CONVERGED_WARN = 0.99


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
        its posterior bound (:func:`locsec.sim.metrics.pcrb`) per step, each with its standard
        error; the per-run effort of the policy (``final_offset``, ``deviation`` and its 90th
        percentile, against each run's nominal twin, and the fraction ``arrived``;
        :func:`locsec.sim.metrics.summary`), one value per policy, is repeated on each of its
        rows."""
        labelled: list[tuple[str, float | None, Rollout]] = [
            ("nominal", None, self.nominal),
            ("random", None, self.random),
        ]
        name = self.scenario.controller.name
        labelled += [(name, a, self.secrecy[a]) for a in self.fig2_alphas]
        rows = []
        for label, alpha, result in labelled:
            xy = metrics.mean_trajectory(result)
            det = metrics.mean_det_j(result)
            sem = metrics.sem_det_j(result)
            rmse, rmse_se = metrics.adversary_rmse(result), metrics.rmse_se(result)
            bound, bound_se = metrics.pcrb(result), metrics.pcrb_se(result)
            effort = _effort(result, self.nominal)
            for t in range(det.size):
                stats = (det[t], sem[t], rmse[t], rmse_se[t], bound[t], bound_se[t], *effort)
                rows.append((label, alpha, t, xy[t, 0], xy[t, 1], *stats))
        return rows

    def fig3_rows(self) -> list[tuple[float, ...]]:
        """Rows of ``fig3.csv``: psi, chi (the letter's: of the mean paths) and the per-run
        effort (final offset, deviation and its 90th percentile, arrival) for each alpha."""
        return [
            (
                a,
                metrics.psi(self.nominal, self.secrecy[a]),
                metrics.chi(self.nominal, self.secrecy[a]),
                *_effort(self.secrecy[a], self.nominal),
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
        out["notes"] = self.notes()
        return out

    def _labelled(self) -> dict[str, Rollout]:
        name = self.scenario.controller.name
        return {f"{name} α={a:g}": r for a, r in self.secrecy.items()}

    def notes(self) -> list[str]:
        """Known properties, said once in the summary: without a mission radius
        (``arrive_within = inf``, the letter's scenario), the secrecy policies whose final offset
        is above the documented fraction of the nominal path (the letter's controller leaves
        the mission where none is asked: a property of the letter, not an alarm)."""
        if math.isfinite(self.scenario.mission.arrive_within):
            return []
        note = metrics.mission_warning(self._labelled(), None, self.nominal)
        return [] if note is None else [note]

    def warnings(self) -> list[str]:
        """A :func:`locsec.sim.metrics.mission_warning` for each secrecy policy that ends far
        from the nominal end although the scenario asks arrival (with ``[mission]``; without
        one it is a :meth:`notes` line), and a :func:`convergence_warning` for those whose
        optimiser rarely converged."""
        labelled = self._labelled()
        missed = math.isfinite(self.scenario.mission.arrive_within)
        found = [
            metrics.mission_warning(labelled, None, self.nominal) if missed else None,
            convergence_warning(labelled),
            safety_warning({"nominal": self.nominal, "random": self.random, **labelled}),
        ]
        return [w for w in found if w is not None]


def _effort(result: Rollout, nominal: Rollout) -> tuple[float, float, float, float]:
    """``(final_offset, deviation, deviation_p90, arrived)`` of ``result``, run by run against
    its nominal twin (:func:`locsec.sim.metrics.summary`)."""
    s = metrics.summary(result, nominal)
    return s["final_offset"], s["deviation"], s["deviation_p90"], s["arrived"]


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

    named = {"scenario": scenario.name, "scenario_toml": scenario.to_toml()}

    def roll(controller: Any) -> Rollout:
        result = rollout(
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
        return replace(result, provenance=result.provenance | named)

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
    early: Callable[[Experiment], None] | None = None,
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
    kernel : {"auto", "numpy", "numba"}, optional
        Override the adversary filter's kernel.
    filter : {"bootstrap", "rbpf"}, optional
        Override the adversary's filter.
    progress : callable, optional
        Called with the number of runs finished (see :func:`experiment_size` for the total).
    early : callable, optional
        Called with the experiment of the Fig. 2 rollouts alone (nominal, random and the Fig. 2
        alphas; no Fig. 3) as soon as they are done, before the other alphas: their figures
        can be drawn meanwhile.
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
    secrecy = {a: roll(scenario.build_controller(alpha=a)) for a in dict.fromkeys(fig2)}
    if early is not None:
        early(Experiment(scenario, nominal, random, dict(secrecy), fig2, ()))
    for a in dict.fromkeys(fig3):
        if a not in secrecy:
            secrecy[a] = roll(scenario.build_controller(alpha=a))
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


def safety_warning(labelled: Mapping[str, Rollout]) -> str | None:
    """A warning naming the rollouts whose safety constraints could not all hold at some
    decision, that took a decision in an unsafe state (``Rollout.unsafe_state``), or whose
    true path entered a keep-out zone (None: all safe, or no constraints)."""
    bad = []
    for label, result in labelled.items():
        if result.infeasible is None:
            continue
        # Over the segments between samples where recorded (they include the samples).
        clearance = (
            result.segment_clearance
            if result.segment_clearance is not None
            else result.zone_clearance
        )
        entries = (
            int(np.sum(clearance.min(axis=1) < 0))
            if clearance is not None and clearance.size
            else 0
        )
        infeasible = float(result.infeasible.mean())
        unsafe = 0.0 if result.unsafe_state is None else float(result.unsafe_state.mean())
        # A decision the look-ahead replaced is the filter at work, not a failure: named only
        # beside one (and only where it happened, so the text is otherwise unchanged).
        ahead = 0.0 if result.looked_ahead is None else float(result.looked_ahead.mean())
        replaced = f", {ahead:.1%} replaced by the look-ahead" if ahead > 0 else ""
        if entries or infeasible > 0 or unsafe > 0:
            bad.append(
                f"{label} ({infeasible:.1%} of decisions infeasible, {unsafe:.1%} taken in an "
                f"unsafe state{replaced}, {entries} of {result.runs} runs inside a keep-out zone)"
            )
    if not bad:
        return None
    return (
        "the safety constraints did not hold everywhere: "
        + ", ".join(bad)
        + "; a start inside a zone, a speed or input limit below the nominal's, a box d_max "
        "too small to brake, or a disturbance larger than safety.margin can cause it (see "
        "infeasible_fraction, unsafe_state_fraction, segment_entries in the results)"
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
