"""Plans of the studies: every setting checked once, before anything is computed.

:func:`plan_run` and :func:`plan_compare` apply the overrides (runs, seed, particles, filter,
kernel) to a scenario and validate the result once, build every controller the study will run
(so a bad option fails now, not after the first hour of rollouts), check the options that would
have no effect, and estimate the memory and time against the memory limit
(:func:`locsec.memory.check_memory`). The plan they return runs the study on that scenario as it
is (:meth:`RunPlan.run`, :meth:`ComparePlan.run`): nothing is validated again.

The "no effect" checks name the ``locsec`` options they come from (``--alphas``,
``--horizons``, ...): they tell a user of the command that an option they gave is idle.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from locsec import memory
from locsec.control.registry import NO_ALPHA, check_controller_name
from locsec.errors import ValidationError
from locsec.memory import Estimate
from locsec.studies.compare import (
    DEFAULT_ALPHAS,
    DEFAULT_CONTROLLERS,
    DEFAULT_HORIZON_ALPHAS,
    DEFAULT_HORIZON_D_MAX,
    DEFAULT_HORIZONS,
    DEFAULT_POSTERIOR_ALPHAS,
    Comparison,
    check_node_planning,
    check_posterior_controllers,
    check_watchers,
    compare,
    compare_settings,
    compare_size,
    compare_variant,
)
from locsec.studies.estimate import estimate_study
from locsec.studies.letter import (
    Experiment,
    Progress,
    experiment_size,
    run_experiment,
    with_overrides,
)
from locsec.studies.workers import default_workers

if TYPE_CHECKING:
    from locsec.config.scenario import Scenario
    from locsec.control.base import Controller

__all__ = ["ComparePlan", "RunPlan", "estimate_experiment", "plan_compare", "plan_run"]


def estimate_experiment(
    scenario: Scenario,
    rollouts: int,
    what: str = "this run",
    controlled: Sequence[tuple[str, Mapping[str, Any]]] | None = None,
) -> Estimate:
    """Memory and time of ``rollouts`` rollouts of the scenario's Monte Carlo settings, kept in
    memory together, ``controlled`` of them by the controllers named (default: all but the
    nominal and random ones by the scenario's; :func:`locsec.studies.estimate.estimate_study`)."""
    if controlled is None:
        controlled = [(scenario.controller.name, {})] * max(0, rollouts - 2)
    return estimate_study(scenario, rollouts, controlled, what)


@dataclass(frozen=True)
class RunPlan:
    """A checked experiment (:func:`locsec.studies.letter.run_experiment`).

    Attributes
    ----------
    scenario : Scenario
        The scenario with the overrides applied, validated once.
    fig2_alphas : tuple of float or None
        Alphas whose time series are reported (None: the scenario's alpha).
    fig3_alphas : tuple of float
        Alphas of the psi/chi trade-off (empty: no Fig. 3).
    controllers : mapping of float to Controller
        The scenario's secrecy controller at each alpha the experiment runs, built here so that
        a bad setting fails before anything runs (:meth:`run` rolls out controllers built
        from the same settings).
    estimate : Estimate
        Its memory and time (within the memory limit when the plan was made).
    """

    scenario: Scenario
    fig2_alphas: tuple[float, ...] | None
    fig3_alphas: tuple[float, ...]
    controllers: Mapping[float, Controller]
    estimate: Estimate

    @property
    def total_runs(self) -> int:
        """Runs the experiment rolls out (for a progress bar)."""
        return experiment_size(self.scenario, self.fig2_alphas, self.fig3_alphas)

    def run(
        self, progress: Progress | None = None, early: Callable[[Experiment], None] | None = None
    ) -> Experiment:
        """Roll the experiment out on the planned scenario (no override, no validation);
        ``early``: as in :func:`~locsec.studies.letter.run_experiment`."""
        return run_experiment(
            self.scenario, self.fig2_alphas, self.fig3_alphas, progress=progress, early=early
        )


def plan_run(
    scenario: Scenario,
    fig2_alphas: Sequence[float] | None = None,
    fig3_alphas: Sequence[float] = (),
    runs: int | None = None,
    seed: int | None = None,
    particles: int | None = None,
    kernel: str | None = None,
    filter: str | None = None,
    what: str | None = None,
) -> RunPlan:
    """Check an experiment before it starts: the overrides, every controller, the memory.

    Parameters
    ----------
    scenario : Scenario
    fig2_alphas, fig3_alphas
        As in :func:`locsec.studies.letter.run_experiment`.
    runs, seed, particles, kernel, filter : optional
        Override the scenario's settings (:func:`locsec.studies.letter.with_overrides`).
    what : str, optional
        What is planned, for the memory message (default ``"run <name>"``).

    Returns
    -------
    RunPlan

    Raises
    ------
    ValidationError
        A bad override or controller setting, or ``fig3_alphas`` (``--alphas``) given to a
        controller without a secrecy parameter.
    LocsecError
        The estimate is above the memory limit (:func:`locsec.memory.check_memory`).
    """
    resolved = with_overrides(scenario, runs, seed, particles, kernel, filter)
    fig3 = tuple(fig3_alphas)
    if fig3 and resolved.controller.name in NO_ALPHA:
        raise ValidationError(
            "--alphas",
            list(fig3),
            f"has no effect: the scenario's controller is {resolved.controller.name!r}, which "
            "has no secrecy parameter",
        )
    fig2 = None if fig2_alphas is None else tuple(fig2_alphas)
    alphas = dict.fromkeys((*(fig2 or (resolved.controller.alpha,)), *fig3))
    controllers = {a: resolved.build_controller(alpha=float(a)) for a in alphas}
    what = f"run {resolved.name}" if what is None else what
    estimate = estimate_experiment(resolved, 2 + len(alphas), what)
    memory.check_memory(estimate, advice=advice_for(estimate))
    return RunPlan(resolved, fig2, fig3, controllers, estimate)


def advice_for(estimate: Any) -> str:
    """What to use fewer of when ``estimate`` is refused: the planning window first where a
    controller plans one (its Hessians dominate), else runs, steps or particles."""
    windows = [int(w) for w in re.findall(r"window (\d+) x", estimate.what)]
    if any(w > 1 for w in windows):
        return "a shorter horizon (controller.options.horizon), or fewer runs, steps or particles"
    return "fewer runs, steps or particles"


@dataclass(frozen=True)
class ComparePlan:
    """A checked comparison (:func:`locsec.studies.compare.compare`), every default resolved.

    Attributes
    ----------
    scenario : Scenario
        The scenario with the overrides applied, validated once.
    controllers, alphas, horizons, horizon_d_max, horizon_alphas, objectives, adversaries,
    posterior_alphas
        The comparison's grid (as :func:`~locsec.studies.compare.compare` takes it).
    estimate : Estimate
        Its memory and time (within the memory limit when the plan was made).
    """

    scenario: Scenario
    controllers: tuple[str, ...]
    alphas: tuple[float, ...]
    horizons: tuple[int, ...]
    horizon_d_max: tuple[float, ...]
    horizon_alphas: tuple[float, ...]
    objectives: tuple[str, ...]
    adversaries: tuple[str, ...]
    posterior_alphas: tuple[float, ...]
    estimate: Estimate

    @property
    def total_runs(self) -> int:
        """Runs the comparison rolls out (for a progress bar)."""
        return compare_size(
            self.controllers,
            self.alphas,
            self.horizons,
            self.scenario.monte_carlo.runs,
            self.horizon_d_max,
            self.horizon_alphas,
            self.objectives,
            self.posterior_alphas,
        )

    def run(self, progress: Progress | None = None) -> Comparison:
        """Run the comparison on the planned scenario (no override)."""
        return compare(
            self.scenario,
            self.controllers,
            self.alphas,
            self.horizons,
            self.horizon_d_max,
            progress=progress,
            horizon_alphas=self.horizon_alphas,
            objectives=self.objectives,
            adversaries=self.adversaries,
            posterior_alphas=self.posterior_alphas,
        )


def _idle_options(
    controllers: Sequence[str], objectives: Sequence[str] | None, given: Mapping[str, Any]
) -> None:
    """Options of the horizon rows, or of the posterior objective, with nothing to act on."""
    posterior = "posterior" in (objectives or ())
    det_j = "det_j" in (objectives or ("det_j",))  # the only rows --alphas etc. shape
    no_det_j_horizon = "horizon" not in controllers or not det_j
    for option, idle, why in (
        ("--alphas", not det_j, "no det_j objective (--objectives)"),
        ("--horizons", "horizon" not in controllers, "no horizon controller"),
        ("--horizon-d-max", no_det_j_horizon, "no horizon controller with the det_j objective"),
        ("--horizon-alphas", no_det_j_horizon, "no horizon controller with the det_j objective"),
        ("--posterior-alphas", not posterior, "no --objectives posterior"),
    ):
        value = given[option]
        if value is not None and idle:
            raise ValidationError(option, list(value), f"has no effect: {why} in this comparison")


def _check_own_options_read(scenario: Scenario, names: Sequence[str]) -> None:
    """Refuse the scenario's own ``controller.options`` when no row of the comparison is of
    its controller: they apply to that controller's rows only, so nothing would read them."""
    own = scenario.controller
    if own.options and own.name not in names:
        raise ValidationError(
            "controller.options",
            dict(own.options),
            f"has no effect in this comparison: they are options of the scenario's controller "
            f"{own.name!r}, which is not among its rows ({', '.join(names)}); add it to "
            "--controllers or remove the options",
            kind="no_effect",
        )


def _check_alpha_read(scenario: Scenario, k: int, name: str) -> None:
    """Refuse a compare row of controller ``name`` whose alphas nothing reads (by the declared
    "read only when" conditions of ``controller.alpha``): its rows would repeat the reference
    rows every comparison has."""
    from locsec.config.settings import Facts, study_conditions

    ctrl = scenario.controller.model_copy(update={"name": name})
    facts = Facts(scenario.model_copy(update={"controller": ctrl}))
    for condition in study_conditions("controller.alpha"):
        if not condition.read(facts):
            raise ValidationError(
                f"--controllers[{k}]",
                name,
                f"is not a row to compare: controller.alpha {condition.reason_for(facts)}",
                kind="no_effect",
            )


def plan_compare(
    scenario: Scenario,
    controllers: Sequence[str] | None = None,
    alphas: Sequence[float] | None = None,
    horizons: Sequence[int] | None = None,
    horizon_d_max: Sequence[float] | None = None,
    runs: int | None = None,
    seed: int | None = None,
    particles: int | None = None,
    kernel: str | None = None,
    horizon_alphas: Sequence[float] | None = None,
    objectives: Sequence[str] | None = None,
    adversaries: Sequence[str] | None = None,
    posterior_alphas: Sequence[float] | None = None,
    filter: str | None = None,
) -> ComparePlan:
    """Check a comparison before it starts: the options, every controller setting, the memory.

    Parameters
    ----------
    scenario : Scenario
    controllers, alphas, horizons, horizon_d_max, horizon_alphas, objectives, posterior_alphas
        As in :func:`locsec.studies.compare.compare`; None: not given (the defaults of
        :mod:`locsec.studies.compare`). A value given with nothing to act on (``horizons``
        without a horizon controller, ...) is an error.
    adversaries : sequence of str, optional
        The watching adversaries (default: the scenario's ``adversary.input_knowledge``).
    runs, seed, particles, kernel, filter : optional
        Override the scenario's settings (:func:`locsec.studies.letter.with_overrides`).

    Returns
    -------
    ComparePlan

    Raises
    ------
    ValidationError
        An idle option, an unknown controller, a bad controller setting, or a combination the
        comparison cannot run (:func:`~locsec.studies.compare.check_posterior_controllers`,
        :func:`~locsec.studies.compare.check_node_planning`,
        :func:`~locsec.studies.compare.check_watchers`).
    LocsecError
        The estimate is above the memory limit (:func:`locsec.memory.check_memory`).
    """
    names = tuple(controllers or DEFAULT_CONTROLLERS)
    grid = tuple(alphas or DEFAULT_ALPHAS)
    lengths = tuple(horizons or DEFAULT_HORIZONS)
    d_maxes = tuple(horizon_d_max or DEFAULT_HORIZON_D_MAX)
    extra = tuple(DEFAULT_HORIZON_ALPHAS if horizon_alphas is None else horizon_alphas)
    goals = tuple(objectives or ("det_j",))
    posterior = tuple(DEFAULT_POSTERIOR_ALPHAS if posterior_alphas is None else posterior_alphas)
    resolved = with_overrides(scenario, runs, seed, particles, kernel, filter)
    watchers = tuple(adversaries or (resolved.adversary.input_knowledge,))
    given = {
        "--alphas": alphas,
        "--horizons": horizons,
        "--horizon-d-max": horizon_d_max,
        "--horizon-alphas": horizon_alphas,
        "--posterior-alphas": posterior_alphas,
    }
    _idle_options(names, objectives, given)
    _check_own_options_read(resolved, names)
    for k, name in enumerate(names):
        check_controller_name(name, f"--controllers[{k}]")  # built in, or a plugin
        _check_alpha_read(resolved, k, name)
        for d_max in d_maxes if name == "horizon" else (resolved.controller.d_max,):
            variant = compare_variant(resolved, name, d_max)
            for horizon in lengths if name == "horizon" else (None,):
                options: dict[str, Any] = {} if horizon is None else {"horizon": horizon}
                variant.build_controller(name=name, alpha=float(grid[0]), **options)
    check_posterior_controllers(goals, names)
    check_node_planning(resolved, goals)
    check_watchers(resolved, adversaries or ())
    controlled: list[tuple[str, Mapping[str, Any]]] = []
    for name, horizon, d_max, objective, alpha_grid in compare_settings(
        resolved, names, grid, lengths, d_maxes, (), goals, posterior
    ):
        controlled += [(name, {} if horizon is None else {"horizon": horizon})] * len(alpha_grid)
        if objective != "det_j":
            options = {"objective": objective, **({} if horizon is None else {"horizon": horizon})}
            compare_variant(resolved, name, d_max).build_controller(
                name=name, alpha=alpha_grid[0], **options
            )
    total = compare_size(
        names, grid, lengths, resolved.monte_carlo.runs, d_maxes, extra, goals, posterior
    )
    estimate = estimate_study(
        resolved,
        total // resolved.monte_carlo.runs,
        controlled,
        f"compare {resolved.name}",
        processes=default_workers(),  # the rows' processes (compare's default)
    )
    memory.check_memory(estimate, advice=advice_for(estimate))
    return ComparePlan(
        resolved, names, grid, lengths, d_maxes, extra, goals, watchers, posterior, estimate
    )
