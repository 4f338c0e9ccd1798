"""``locsec compare``: every controller over a grid of settings on one scenario, on common
random numbers, optionally watched by other adversaries (:func:`locsec.sim.rollout.observe`).

Computing only: :mod:`locsec.output.report` writes the table and the figures.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from locsec.checks import require_bool
from locsec.config.scenario import Scenario
from locsec.errors import ValidationError
from locsec.sim import metrics
from locsec.sim.results import Rollout
from locsec.studies.letter import (
    Progress,
    convergence_warning,
    safety_warning,
    with_overrides,
)
from locsec.studies.workers import RolloutPool, collect

if TYPE_CHECKING:
    from locsec.adversary import InputKnowledge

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
    "target",
    "deviation",
    "deviation_p90",
    "final_offset_p90",
    "arrived",
    "goal_offset",
)


DEFAULT_CONTROLLERS = ("taylor", "exact", "horizon", "expected")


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
        rollouts with that adversary's estimates (:func:`locsec.sim.rollout.observe`).
    bound : MissionBound, optional
        The open-loop optimum of the adversary's final posterior bound at each per-run deviation
        budget (:func:`locsec.studies.bound.mission_bound`, with the scenario's
        ``[mission] arrive_within`` when it has one): what any controller could reach, drawn
        behind the controllers' points. None where the bound does not apply (``bound_note``
        says why: a wheeled robot, ``[safety]`` constraints, uncertain nodes) or was not asked.
    """

    scenario: Scenario
    nominal: Rollout
    random: Rollout
    results: dict[tuple[str, int | None, float, str], dict[float, Rollout]]
    wall_seconds: float = 0.0
    adversaries: tuple[str, ...] = ()
    watched: dict[str, dict[Any, Any]] = field(default_factory=dict)
    bound: Any = None
    bound_note: str = ""

    def watch(self, adversaries: Sequence[str]) -> None:
        """Filter every rollout again by each adversary of ``adversaries`` (same measurements,
        same filter random numbers); the scenario's own adversary reuses the rollouts."""
        from dataclasses import replace

        from locsec.sim.rollout import observe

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
                    # Set for a linear motion model, the only one check_watchers lets it watch.
                    assert seen.smoothed is not None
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
        # The scenario's controller.options apply to its own controller's rows only: shown,
        # except what the row sets itself (horizon, objective) and a target it does not read.
        own = compare_options(self.scenario, name)
        skip = {"horizon", "objective"} | ({"target"} if objective != "posterior" else set())
        shown = {k: v for k, v in own.items() if k not in skip}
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
                    **_ran_with(result, key),
                    "adversary": adversary,
                    "decision_us": _decision_us(result),
                }
                out.append(tuple(fields[c] if c in fields else s.get(c) for c in COMPARE_COLUMNS))
        return out

    def notes(self) -> list[str]:
        """Without a mission radius, the rows that end far from the nominal end
        (:func:`locsec.sim.metrics.mission_warning`): a property of those settings, said once in
        the summary (with ``[mission]`` they are :meth:`warnings`)."""
        if math.isfinite(self.scenario.mission.arrive_within):
            return []
        found = [
            metrics.mission_warning(
                {f"{self.label(*key)} α={a:g}": r for a, r in by_alpha.items()}, None, self.nominal
            )
            for key, by_alpha in self.results.items()
        ]
        return [w for w in found if w is not None]

    def warnings(self) -> list[str]:
        """Mission warnings (:func:`locsec.sim.metrics.mission_warning`, with ``[mission]``),
        convergence and safety warnings of every row."""
        found = []
        missed = math.isfinite(self.scenario.mission.arrive_within)
        for key, by_alpha in self.results.items():
            labelled = {f"{self.label(*key)} α={a:g}": r for a, r in by_alpha.items()}
            if missed:
                found.append(metrics.mission_warning(labelled, None, self.nominal))
            found.append(convergence_warning(labelled))
            found.append(safety_warning(labelled))
        found.append(safety_warning({"nominal": self.nominal, "random": self.random}))
        return [w for w in found if w is not None]


def _ran_with(result: Rollout, key: tuple[Any, ...]) -> dict[str, Any]:
    """A row's ``horizon``, ``d_max``, ``objective`` and ``target``, read from the controller
    that produced it (:attr:`Rollout.controller_options`), never from the request; empty for
    the nominal and random rows."""
    if key[0] is None:
        return {"horizon": None, "d_max": None, "objective": None, "target": None}
    ran = result.controller_options
    return {
        "horizon": None if key[1] is None else ran.get("horizon", key[1]),
        "d_max": ran.get("d_max", key[2]),
        "objective": ran.get("objective", "det_j"),
        "target": ran.get("target"),
    }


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
    bound: bool = True,
    workers: int | None = None,
) -> Comparison:
    """Every controller at every alpha (the horizon controller at every horizon and box bound,
    and also at the extra ``horizon_alphas``), for each objective, watched by each adversary.

    All rollouts share the scenario's seed: common random numbers. Each rollout runs in one
    thread (of one process per core) so that ``decision_us`` is the cost of one decision, not of
    two sharing a core.

    Every controller gets the scenario's shared settings (``alpha`` grid aside: ``d_max``,
    ``certainty_equivalent``); the scenario's ``controller.options`` apply only to the scenario's
    own controller (``controller.name``), the others run with their default options (see
    :func:`compare_variant`), and the horizon grid sets ``horizon`` explicitly.

    ``objectives``: ``"det_j"`` (the letter's) and ``"posterior"`` (the predicted posterior
    bound, for the controllers of :data:`POSTERIOR_CONTROLLERS` at the scenario's own ``d_max``
    and at ``posterior_alphas``). ``adversaries`` (:data:`ADVERSARIES`): every rollout is
    filtered again by each (:func:`locsec.sim.rollout.observe`) on the same measurements and
    filter random numbers; the agent always plans against the scenario's adversary.
    ``bound``: also solve the open-loop frontier the controllers are drawn against
    (:func:`comparison_bound`, a few seconds). ``workers``: processes that roll the rows out
    side by side (default :func:`locsec.studies.workers.default_workers`, 2 on a machine of 2
    cores; 1: one after the other, here); the results do not depend on it.
    """
    if not isinstance(scenario, Scenario):
        raise ValidationError("scenario", type(scenario).__name__, "must be a locsec Scenario")
    require_bool("bound", bound)
    scenario = with_overrides(scenario, runs, seed, particles, kernel, filter)
    check_compare_grid(controllers, alphas, horizons, horizon_d_max, horizon_alphas)
    check_compare_watch(objectives, adversaries, posterior_alphas)
    check_posterior_controllers(objectives, controllers)
    check_node_planning(scenario, objectives)
    check_watchers(scenario, adversaries)
    tic = time.perf_counter()
    rows: list[tuple[tuple[str, int | None, float, str], float, Any]] = []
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
        if name in POSTERIOR_CONTROLLERS:
            # Explicit for every row, det_j too: the scenario's own options must not turn a
            # det_j row into a posterior one (the row is labelled by what it ran).
            options["objective"] = objective
        variant = compare_variant(scenario, name, d_max)
        key = (name, horizon, d_max, objective)
        rows += [(key, a, variant.build_controller(name=name, alpha=a, **options)) for a in grid]
    # Side by side in worker processes (the same results: every rollout on the scenario's seed),
    # the slowest rows first so that no worker is left with one at the end; the bound is
    # solved here meanwhile.
    with RolloutPool(scenario, progress, workers) as pool:
        order = sorted(range(len(rows)), key=lambda k: -_row_weight(rows[k][0]))
        started = {k: pool.submit(rows[k][2]) for k in order}
        nominal = pool.submit(scenario.build_nominal())
        random = pool.submit(scenario.build_random())
        found = comparison_bound(scenario) if bound else (None, "")
        results: dict[tuple[str, int | None, float, str], dict[float, Rollout]] = {}
        for k, (key, a, _) in enumerate(rows):
            results.setdefault(key, {})[a] = collect(started[k])
        cmp = Comparison(scenario, collect(nominal), collect(random), results)
    cmp.watch(adversaries)
    if bound:
        cmp.bound, cmp.bound_note = found
    cmp.wall_seconds = time.perf_counter() - tic
    return cmp


def _row_weight(key: tuple[str, int | None, float, str]) -> float:
    """A row's rough cost, to start the slow ones first: the planning window's length."""
    name, horizon, _, objective = key
    window = horizon or (1 if name in ("exact", "expected") else 0)
    return window * (3.0 if objective != "det_j" else 1.0)


def comparison_bound(scenario: Scenario) -> tuple[Any, str]:
    """The open-loop frontier a comparison is drawn against: the final posterior bound at each
    per-run deviation budget (with the scenario's mission radius when it has one), or None and
    the reason where the bound does not apply to the scenario."""
    from locsec.studies.bound import mission_bound

    mission = scenario.mission.arrive_within
    try:
        found = mission_bound(
            scenario, arrive_within=None if math.isinf(mission) else mission, targets=("final",)
        )
    except ValidationError as exc:
        return None, f"no bound: {exc}"
    return found, ""


def check_compare_grid(
    controllers: Sequence[str],
    alphas: Sequence[float],
    horizons: Sequence[int],
    horizon_d_max: Sequence[float],
    horizon_alphas: Sequence[float],
) -> None:
    """Raise :class:`~locsec.errors.ValidationError` for a bad comparison grid."""
    from locsec.control.registry import check_controller_name

    _listed("controllers", controllers, str, empty=False)
    _listed("alphas", alphas, float, empty=False)
    _listed("horizons", horizons, int)
    _listed("horizon_d_max", horizon_d_max, float)
    _listed("horizon_alphas", horizon_alphas, float)
    for k, name in enumerate(controllers):
        check_controller_name(name, f"controllers[{k}]")  # built in, or a plugin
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


def _listed(name: str, values: Any, kind: type, empty: bool = True) -> None:
    """``values`` is a list or tuple (not a string, not one number) of ``kind`` entries (numbers
    for ``float``, never booleans), with at least one entry unless ``empty``."""
    if isinstance(values, str | bytes) or not isinstance(values, Sequence | np.ndarray):
        raise ValidationError(name, values, "must be a list (or tuple) of values")
    if not empty and len(values) == 0:
        raise ValidationError(name, list(values), "needs at least one entry")
    number = (int, float, np.integer, np.floating) if kind is float else (int, np.integer)
    for k, value in enumerate(values):
        bad = isinstance(value, bool | np.bool_) or not isinstance(
            value, str if kind is str else number
        )
        if bad:
            what = {str: "a name", int: "an integer", float: "a number"}[kind]
            raise ValidationError(f"{name}[{k}]", value, f"must be {what}")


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
    _listed("posterior_alphas", posterior_alphas, float)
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


def check_watchers(scenario: Scenario, adversaries: Sequence[str]) -> None:
    """The watchers a wheeled robot's true motion model allows: not the RTS smoother nor the
    Rao-Blackwellised filter (both are for the double integrator's linear velocity part)."""
    if scenario.dynamics.kind == "double_integrator" or scenario.adversary.motion != "true":
        return
    for name in ("smoother", "rbpf"):
        if name in adversaries:
            raise ValidationError(
                "adversaries",
                name,
                f"needs the double integrator's motion model; with dynamics.kind = "
                f"{scenario.dynamics.kind!r} and adversary.motion = 'true' watch with "
                "applied, nominal, none or bootstrap",
            )


def check_node_planning(scenario: Scenario, objectives: Sequence[str]) -> None:
    """The posterior objective plans with one node set: not with ``controller.nodes`` set to
    ``"expected"`` or ``"worst"`` on a scenario with uncertain nodes
    (:mod:`locsec.models.uncertain`)."""
    if "posterior" not in objectives or scenario.controller.nodes == "nominal":
        return
    if scenario.build_node_uncertainty() is None:
        return
    raise ValidationError(
        "objectives",
        "posterior",
        f"plans with one node set; controller.nodes = {scenario.controller.nodes!r} plans "
        "against node draws with the det_j objective only (set controller.nodes = 'nominal')",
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
        return replace(base, input_knowledge=cast("InputKnowledge", name))  # one of those three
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
        kernel=base.kernel,
        **({} if name == "rbpf" else {"roughening": base.roughening}),
    )


def compare_options(scenario: Scenario, name: str) -> dict[str, Any]:
    """The options controller ``name`` runs with in a comparison: the scenario's
    ``controller.options`` for the scenario's own controller, none (the defaults) for others."""
    return dict(scenario.controller.options) if name == scenario.controller.name else {}


#: The comparison variants built so far: ``id(scenario) -> (scenario, {key: variant})`` for
#: the last :data:`_VARIANT_SCENARIOS` scenarios. Each entry holds its scenario, so that its id
#: is not reused while it is cached; scenarios are frozen, so a variant stays what it was.
_VARIANTS: dict[int, tuple[Scenario, dict[tuple[float, str], Scenario]]] = {}
_VARIANT_SCENARIOS = 8


def compare_variant(scenario: Scenario, name: str, d_max: float) -> Scenario:
    """The scenario whose controller ``name`` runs at box bound ``d_max`` in a comparison:
    the shared settings kept, ``controller.options`` only if ``name`` is the scenario's own
    controller (:func:`compare_options`), so no controller is given another's options.

    Validated once (:meth:`~locsec.config.scenario.Scenario.with_updates`), then reused: the
    plan (:func:`locsec.studies.plan.plan_compare`) builds every variant, and :func:`compare`
    runs the same ones on the plan's scenario without validating them again; a variant that
    changes nothing is the scenario itself.
    """
    options = compare_options(scenario, name)
    own = scenario.controller
    if d_max == own.d_max and options == dict(own.options):
        return scenario  # the updates change nothing: the scenario is its own variant
    key = (float(d_max), repr(options))
    entry = _VARIANTS.get(id(scenario))
    if entry is None or entry[0] is not scenario:
        entry = (scenario, {})
    found = entry[1].get(key)
    if found is None:
        found = scenario.with_updates({"controller.d_max": d_max, "controller.options": options})
        entry[1][key] = found
    _VARIANTS.pop(id(scenario), None)  # most recent last
    _VARIANTS[id(scenario)] = entry
    while len(_VARIANTS) > _VARIANT_SCENARIOS:
        del _VARIANTS[next(iter(_VARIANTS))]
    return found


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


def pareto_dominance(cmp: Comparison, reference: str = "taylor") -> dict[str, Any]:
    """For each ``reference`` alpha: the rows with a lower ``sum_det_j`` at no larger per-run
    deviation and no lower arrival, and the rows that leave the adversary a larger final error at
    no larger per-run deviation and no lower arrival (the real error), against each adversary.

    Effort is per run (``deviation``: the mean over runs of a run's largest distance from its
    nominal twin, :func:`locsec.sim.metrics.deviation_per_run`), never the letter's ``chi`` (a
    distance between *mean* paths, which runs that scatter keep small): a setting "dominates"
    only if each of its runs deviates no more, and it keeps the mission as often.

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

    def no_more_effort(o: dict[str, Any], r: dict[str, Any]) -> bool:
        # ``arrived`` is NaN without a mission radius: then only the deviation counts.
        return o["deviation"] <= r["deviation"] and not o["arrived"] < r["arrived"]

    def frontier(adversary: str, better: Callable[[dict, dict], bool], key: str, sign: float):
        mine = [r for r in rows if r["adversary"] == adversary]
        ref = [r for r in mine if r["controller"] == reference]
        others = [r for r in mine if r["controller"] not in (reference, "nominal", "random")]
        out: dict[str, Any] = {}
        for r in ref:
            found = sorted(
                (o for o in others if better(o, r) and no_more_effort(o, r)),
                key=lambda o: sign * o[key],
            )
            out[f"{reference} α={r['alpha']:g}"] = {
                key: r[key],
                "deviation": r["deviation"],
                "arrived": r["arrived"],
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
