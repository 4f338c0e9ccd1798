"""The commands that compute studies: ``reproduce``, ``run``, ``compare``, ``sweep``, ``bound``
and ``validate``; each checks its inputs and outputs first, computes, writes and reports."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from locsec.cli.common import (
    check_format,
    check_out,
    extreme_input_named,
    figure_pool,
    out_folder,
    progress_bar,
    safe_name,
    warn,
    writing,
)
from locsec.cli.signals import Signals, say

__all__ = [
    "bound_command",
    "bound_estimate",
    "command_scenario",
    "compare_command",
    "reproduce_command",
    "run_command",
    "sweep_command",
    "validate_command",
]


def origin(
    command: str, scenario: str, settings: Sequence[tuple[str, Any]] | None = None
) -> dict[str, str]:
    """What writes a results folder: the command and its scenario's source (``letter``, or the
    scenario file's absolute path, and the command line's ``--set`` fields, which change the
    scenario), recorded in its manifest (:func:`locsec.store.output_folder`): a run with other
    ``--set`` fields does not replace the folder without ``--force``."""
    import json

    source = scenario if scenario == "letter" else str(Path(scenario).expanduser().resolve())
    if settings:
        given = " ".join(f"{f}={json.dumps(v, default=str)}" for f, v in settings)
        source += f" with --set {given}"
    return {"command": command, "source": source}


def command_scenario(args: argparse.Namespace, path: str | None = None) -> Any:
    """The scenario a command reads (``args.scenario``, or the file ``path``), with the command
    line's ``--controller`` and every ``--set`` applied to the file's settings as written and
    validated once (:func:`locsec.cli.overrides.scenario_with_settings`), then ``--alpha``
    (where the command has them)."""
    from locsec.cli.overrides import refuse_unwatched, scenario_with_settings

    settings = getattr(args, "settings", None)
    scenario, notes = scenario_with_settings(
        path or args.scenario, settings, getattr(args, "controller", None)
    )
    if getattr(args, "command", None) != "validate":  # validate checks it as a file would
        refuse_unwatched(scenario, settings, getattr(args, "adversaries", None) or ())
    warn(notes)
    return with_controller(scenario, None, getattr(args, "alpha", None))


def with_controller(scenario: Any, name: str | None, alpha: float | None) -> Any:
    """``run --controller NAME --alpha A``: the scenario's controller and its alpha replaced
    (another controller: without the file's ``controller.options``, which are its own)."""
    from locsec.control.registry import NO_ALPHA, check_controller_name
    from locsec.errors import ValidationError

    updates: dict[str, Any] = {}
    if name is not None:
        check_controller_name(name, "--controller")
        if name != scenario.controller.name:
            updates |= {"controller.name": name, "controller.options": {}}
    if alpha is not None:
        if scenario.controller.name in NO_ALPHA:
            raise ValidationError(
                "--alpha",
                alpha,
                f"has no effect on the {scenario.controller.name} controller (no secrecy "
                "parameter)",
            )
        updates["controller.alpha"] = alpha
    return scenario.with_updates(updates) if updates else scenario


def probe_plugins(scenario: Any, controllers: Sequence[Any]) -> None:
    """One decision of every plugin controller before the study starts
    (:func:`locsec.control.registry.probe_controller`)."""
    from locsec.control.registry import PluginController, probe_controller

    plugins = [c for c in controllers if isinstance(c, PluginController)]
    if plugins:
        plant, start = scenario.build_plant(), scenario.build_start()
        for controller in plugins:
            probe_controller(controller, plant, start)


def recorded_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The command line's ``--set`` as ``{field: value}`` (JSON), for ``summary.json``."""
    import json

    pairs = getattr(args, "settings", None) or ()
    return {field: json.loads(json.dumps(value, default=str)) for field, value in pairs}


def reproduce_command(args: argparse.Namespace) -> int:
    made = origin("reproduce", "letter", args.settings)
    check_out(args.out, origin=made, force=args.force)  # first: before the slow imports
    check_format(args.format)
    with figure_pool(not args.no_figures) as pool:  # its workers import matplotlib meanwhile
        return _reproduce(args, made, pool)


def _reproduce(args: argparse.Namespace, made: dict[str, str], pool: Any) -> int:
    from locsec import studies as experiments
    from locsec.output import report
    from locsec.studies.plan import plan_run

    scenario = command_scenario(args, "letter")
    plan = plan_run(
        scenario,
        experiments.FIG2_ALPHAS,
        experiments.FIG3_ALPHAS,
        **_overrides(args),
        what=f"reproduce {scenario.name}",
    )
    with extreme_input_named(plan.scenario):
        early = report.early_figures(pool if not args.no_figures else None)
        with progress_bar(plan.total_runs, not args.no_progress, "reproduce") as bar:
            exp = plan.run(progress=bar.update, early=early)
        if args.settings:  # beside the resolved scenario in summary.json
            exp.extra["set"] = recorded_settings(args)
        with writing(not args.no_progress, "reproduce", not args.no_figures, pool):
            written = report.write_experiment(
                exp,
                args.out,
                figures=not args.no_figures,
                format=args.format,
                origin=made,
                force=args.force,
                pool=pool,
            )
    report_experiment(exp, written)
    return 0


def run_command(args: argparse.Namespace) -> int:
    made = origin("run", args.scenario, args.settings)
    if args.out is not None:
        check_out(args.out, origin=made, force=args.force)  # first: before the slow imports
    with figure_pool(not args.no_figures) as pool:  # its workers import matplotlib meanwhile
        return _run(args, made, pool)


def _run(args: argparse.Namespace, made: dict[str, str], pool: Any) -> int:
    from locsec.output import report
    from locsec.studies.plan import plan_run

    scenario = command_scenario(args)
    # Named after the file, not the scenario's name: a copy of letter.toml keeps name = "letter"
    # and would land on reproduce's results/letter.
    stem = "letter" if args.scenario == "letter" else Path(args.scenario).stem
    out = out_folder(args, safe_name(stem))
    check_out(out, origin=made, force=args.force)
    check_format(args.format)
    plan = plan_run(
        scenario, None, args.alphas or (), **_overrides(args), what=f"run {scenario.name}"
    )
    probe_plugins(plan.scenario, list(plan.controllers.values()))
    with extreme_input_named(plan.scenario):
        early = report.early_figures(pool if not args.no_figures else None, "run")
        with progress_bar(plan.total_runs, not args.no_progress, scenario.name) as bar:
            exp = plan.run(progress=bar.update, early=early)
        if args.settings:  # beside the resolved scenario in summary.json
            exp.extra["set"] = recorded_settings(args)
        with writing(not args.no_progress, scenario.name, not args.no_figures, pool):
            written = report.write_experiment(
                exp,
                out,
                figures=not args.no_figures,
                format=args.format,
                origin=made,
                force=args.force,
                names="run",  # figures named for what they show; reproduce keeps the letter's
                pool=pool,
            )
    report_experiment(exp, written)
    return 0


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The runs, seed, particles, kernel and filter given on the command line (None: not)."""
    keys = ("runs", "seed", "particles", "kernel", "filter")
    return {key: getattr(args, key) for key in keys}


def compare_command(args: argparse.Namespace) -> int:
    made = origin("compare", args.scenario, args.settings)
    if args.out is not None:
        check_out(args.out, origin=made, force=args.force)  # first: before the slow imports
    with figure_pool(not args.no_figures) as pool:  # its workers import matplotlib meanwhile
        return _compare(args, made, pool)


def _compare(args: argparse.Namespace, made: dict[str, str], pool: Any) -> int:
    from locsec.control.registry import CONTROLLERS
    from locsec.output import report
    from locsec.studies.plan import plan_compare

    scenario = command_scenario(args)
    out = out_folder(args, f"compare-{safe_name(scenario.name)}")
    check_out(out, origin=made, force=args.force)
    check_format(args.format)
    plan = plan_compare(
        scenario,
        args.controllers,
        args.alphas,
        args.horizons,
        args.horizon_d_max,
        args.runs,
        args.seed,
        args.particles,
        args.kernel,
        horizon_alphas=args.horizon_alphas,
        objectives=args.objectives,
        adversaries=args.adversaries,
        posterior_alphas=args.posterior_alphas,
        filter=args.filter,
    )
    probe_plugins(
        plan.scenario,
        [
            plan.scenario.build_controller(name=name, alpha=plan.alphas[0])
            for name in plan.controllers
            if name not in CONTROLLERS
        ],
    )
    with extreme_input_named(plan.scenario):
        with progress_bar(plan.total_runs, not args.no_progress, "compare") as bar:
            cmp = plan.run(progress=bar.update)
        with writing(not args.no_progress, "compare", not args.no_figures, pool):
            written = report.write_comparison(
                cmp, out, figures=not args.no_figures, format=args.format, origin=made,
                force=args.force, pool=pool,
            )  # fmt: skip
    runs = plan.scenario.monte_carlo.runs
    print(f"{scenario.name}: {runs} runs, {cmp.wall_seconds:.1f} s")
    print_compare_summary(cmp, written)
    warn(cmp.warnings())
    return 0


#: At most this many settings are listed on the console (the rest: compare.csv).
SUMMARY_SETTINGS = 30


def print_compare_summary(cmp: Any, written: list[Path]) -> None:
    """A short console summary of a comparison (at most about 40 lines): one line per setting
    and adversary, at the row with the largest final RMSE, with its per-run deviation and end
    offset (what that secrecy cost); every row is in ``compare.csv``."""
    from locsec import studies as experiments
    from locsec.sim.metrics import FINAL_OFFSET_WARNING

    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for row in cmp.rows():
        c = dict(zip(experiments.COMPARE_COLUMNS, row, strict=True))
        label = cmp.label(c["controller"], c["horizon"], c["d_max"], c["objective"] or "det_j")
        groups.setdefault((label, c["adversary"]), []).append(c)
    mission = math.isfinite(cmp.scenario.mission.arrive_within)
    print(
        f"  {'setting':26s} {'adversary':>9s} {'alphas':>9s} {'at alpha':>8s} {'rmse_T':>7s} "
        f"{'x nom':>6s} {'dev/run':>7s} {'offset_T':>8s}" + (f" {'arrived':>7s}" if mission else "")
    )
    nominal = {a: g[0]["final_rmse"] for (label, a), g in groups.items() if label == "nominal"}
    for k, ((label, adversary), rows) in enumerate(groups.items()):
        if k == SUMMARY_SETTINGS:
            print(f"  ... {len(groups) - k} more settings: every row is in compare.csv")
            break
        top = max(rows, key=lambda c: c["final_rmse"])
        alphas = [c["alpha"] for c in rows if c["alpha"] is not None]
        span = f"{min(alphas):g}-{max(alphas):g}" if len(alphas) > 1 else ""
        at = "" if top["alpha"] is None else f"{top['alpha']:g}"
        base = nominal.get(adversary)
        ratio = f"{top['final_rmse'] / base:6.2f}" if base else f"{'':6s}"
        arrived = f" {top['arrived']:7.0%}" if mission else ""
        print(
            f"  {label[:26]:26s} {adversary:>9s} {span:>9s} {at:>8s} {top['final_rmse']:7.3f} "
            f"{ratio} {top['deviation']:7.2f} {top['final_offset']:8.2f}{arrived}"
        )
    print(f"  wrote {len(written)} files to {Path(written[0]).parent} (every row: compare.csv)")
    notes = cmp.notes()
    if notes:
        print(
            f"  note: without a mission radius, {len(notes)} setting(s) end over "
            f"{FINAL_OFFSET_WARNING:.0%} of the nominal path from its end at some alpha (see "
            "final_offset in compare.csv; [mission] arrive_within requires arrival)"
        )


def sweep_command(args: argparse.Namespace) -> int:
    out = out_folder(args, f"sweep-{safe_name(Path(args.sweep).stem)}")
    check_out(out, replace=False)  # first (resumed in place, not replaced)
    from locsec.cli.overrides import sweep_settings
    from locsec.studies.sweep import finished_points, load_sweep, run_sweep

    fixed = sweep_settings(args.settings)
    if args.runs is not None:
        fixed["monte_carlo.runs"] = args.runs
    sweep = load_sweep(args.sweep, fixed)
    with progress_bar(len(sweep.points), not args.no_progress, "sweep") as bar:
        bar.unit = "point"
        try:
            table, computed = run_sweep(
                sweep, out, args.workers, args.scheduler, bar.update, notice=say
            )
        except KeyboardInterrupt:
            bar.close()
            try:
                kept = f"{finished_points(out, sweep)} of {len(sweep.points)} points are"
            except Exception:  # the folder as the interrupt left it: say what is sure
                kept = "the points finished are"
            say(
                f"locsec: interrupted: {kept} finished and kept in {out}; "
                "run the same command to resume"
            )
            return Signals.code()
    print(
        f"{args.sweep}: {len(sweep.points)} points ({computed} computed now, "
        f"{len(sweep.points) - computed} already done); table {table}"
    )
    return 0


#: Scenario fields the open-loop bound never reads (no Monte Carlo runs, no particle filter, no
#: controller: its plans are the optimiser's own; of the adversary only ``prior_std``).
BOUND_UNREAD = (
    "monte_carlo.",
    "controller.",
    "random.",
    *(f"adversary.{k}" for k in ("particles", "filter", "kernel", "resampling")),
    *(f"adversary.{k}" for k in ("roughening", "ess_threshold")),
    *(f"adversary.{k}" for k in ("input_knowledge", "unknown_input_std", "emulation", "motion")),
    *(f"adversary.{k}" for k in ("prior_mean", "prior_center")),
)


def _bound_unread(args: argparse.Namespace) -> None:
    """``bound``'s options and ``--set`` fields it would not read, refused (issue 24, item 5)."""
    from locsec.errors import ValidationError

    if args.seed is not None and not args.starts:
        raise ValidationError("--seed", args.seed, "has no effect without --starts")
    from locsec.cli.overrides import setting_leaves

    for given, value in args.settings or ():
        for field in setting_leaves(given, value):  # an inline table: the fields it names
            if any(field == u or field.startswith(u) for u in BOUND_UNREAD):
                raise ValidationError(
                    f"--set {field}",
                    value,
                    "has no effect on bound (an open-loop optimum: no runs, filter or controller)",
                )


def bound_estimate(args: argparse.Namespace, scenario: Any = None) -> Any:
    """The memory and time of ``locsec bound`` with these options
    (:func:`locsec.studies.bound_estimate.estimate_bound`), before it computes."""
    from locsec import studies as experiments
    from locsec.studies.bound_estimate import estimate_bound

    scenario = scenario if scenario is not None else command_scenario(args)
    return estimate_bound(
        scenario,
        experiments.DEFAULT_DEVIATIONS if args.deviations is None else args.deviations,
        args.arrive_within,
        args.targets or experiments.TARGETS,
        args.starts,
        ipopt=args.ipopt,
        figures=not args.no_figures,
        what=f"bound {scenario.name}",
    )


def bound_command(args: argparse.Namespace) -> int:
    _bound_unread(args)
    made = origin("bound", args.scenario, args.settings)
    if args.out is not None:
        check_out(args.out, origin=made, force=args.force)  # first: before the slow imports
    from locsec import studies as experiments
    from locsec.memory import check_memory
    from locsec.output import report
    from locsec.studies.bound import bound_tasks, check_bound_scenario

    scenario = command_scenario(args)
    check_bound_scenario(scenario)  # zones, robots, uncertain nodes: refused before the bar
    out = out_folder(args, f"bound-{safe_name(scenario.name)}")
    check_out(out, origin=made, force=args.force)
    # refused before anything is computed
    check_memory(bound_estimate(args, scenario), advice="fewer starts, budgets or steps")
    if args.ipopt:
        from locsec.control.nlp import casadi_module

        casadi_module()  # a missing CasADi fails now, not after the first frontier
    deviations = experiments.DEFAULT_DEVIATIONS if args.deviations is None else args.deviations
    targets = args.targets or experiments.TARGETS
    tasks = bound_tasks(deviations, args.arrive_within, targets, args.ipopt)
    with extreme_input_named(scenario):
        with progress_bar(tasks, not args.no_progress, f"bound {scenario.name}") as bar:
            bar.unit = "problem"
            result = experiments.mission_bound(
                scenario,
                deviations,
                arrive_within=args.arrive_within,
                targets=targets,
                starts=args.starts,
                seed=0 if args.seed is None else args.seed,
                ipopt=args.ipopt,
                progress=bar.update,
            )
        with writing(not args.no_progress, f"bound {scenario.name}", not args.no_figures):
            written = report.write_bound(
                result, scenario, out, figures=not args.no_figures, origin=made, force=args.force
            )
    print(
        f"{scenario.name}: {len(result.points)} problems, {result.wall_seconds:.1f} s, "
        f"nominal bound final {result.nominal_final:.3f} m, mean {result.nominal_mean:.3f} m"
    )
    modes = [None] if result.arrive_within is None else [None, result.arrive_within]
    header = "  deviation (m)"
    for target in result.targets:
        for mode in modes:
            header += f" {target + ('' if mode is None else f' R={mode:g}'):>13s}"
    print(header)
    for d in result.deviations:
        line = f"  {d:13g}"
        for target in result.targets:
            for mode in modes:
                (p,) = [
                    q
                    for q in result.points
                    if q.target == target and q.arrive_within == mode and q.deviation == d
                ]
                line += f" {'x' + format(p.ratio, '.3f') + ('' if p.converged else '*'):>13s}"
        print(line)
    if not result.converged:
        print("  *: not converged (KKT residual above the tolerance; see bound.json)")
    if result.ipopt and result.ipopt_agreement() is not None:
        print(
            "  IPOPT from the same starts: largest relative difference "
            f"{result.ipopt_agreement():.2e}; started at these optima: "
            f"{result.ipopt_confirmation():.2e}"
        )
    print(f"  wrote {len(written)} files to {Path(written[0]).parent}")
    return 0


def validate_command(args: argparse.Namespace) -> int:
    from locsec.studies.plan import estimate_experiment

    scenario = command_scenario(args)
    # nominal, random and the scenario's controller
    run = cost_text(lambda: estimate_experiment(scenario, 3))
    print(
        f"{args.scenario}{' with ' + str(len(args.settings)) + ' --set' if args.settings else ''}"
        f": OK ({scenario.name}: {len(scenario.network.nodes)} nodes, "
        f"{scenario.steps} steps, controller {scenario.controller.name}, "
        f"{scenario.monte_carlo.runs} runs; `locsec run` {run})"
    )
    for command, cost in default_costs(scenario):
        print(f"  `locsec {command}` at its defaults: {cost}")
    return 0


def cost_text(estimate: Callable[[], Any], advice: str = "fewer runs, steps or particles") -> str:
    """``"needs about ..."`` of an estimate that passes the memory limit, or ``"would be
    refused: ..."`` with the reason (over the limit, with the command's ``advice``, or a setting
    the command does not take)."""
    from locsec.errors import LocsecError
    from locsec.memory import check_memory

    try:
        return f"needs {check_memory(estimate(), advice=advice).describe()}"
    except LocsecError as exc:
        return f"would be refused: {exc}"


def default_costs(scenario: Any) -> list[tuple[str, str]]:
    """What ``compare`` and ``bound`` at their defaults would need on ``scenario`` (their own
    pre-run estimates, :func:`locsec.studies.plan.plan_compare` and
    :func:`locsec.studies.bound_estimate.estimate_bound`), or why they would refuse it: so that
    ``validate`` tells the cost of the long commands too, not only ``run``'s."""
    from locsec import studies as experiments
    from locsec.studies.bound import check_bound_scenario
    from locsec.studies.bound_estimate import estimate_bound
    from locsec.studies.plan import plan_compare

    def bound() -> Any:
        check_bound_scenario(scenario)
        return estimate_bound(
            scenario, experiments.DEFAULT_DEVIATIONS, None, experiments.TARGETS, 0,
            what=f"bound {scenario.name}",
        )  # fmt: skip

    return [
        ("compare", cost_text(lambda: plan_compare(scenario).estimate)),
        ("bound", cost_text(bound, advice="fewer starts, budgets or steps")),
    ]


def report_experiment(exp: Any, written: Sequence[Path]) -> None:
    from locsec.sim import metrics

    name = exp.scenario.controller.name
    print(
        f"{exp.scenario.name}: {exp.scenario.monte_carlo.runs} runs, "
        f"{exp.scenario.adversary.particles} particles, seed {exp.scenario.monte_carlo.seed}, "
        f"{exp.wall_seconds:.2f} s"
    )
    print(
        f"  sum_t mean det J: nominal {metrics.mean_det_j(exp.nominal).sum():.3f}, "
        f"random {metrics.mean_det_j(exp.random).sum():.3f}, "
        + ", ".join(
            f"{name} α={a:g} {metrics.mean_det_j(r).sum():.3f}" for a, r in exp.secrecy.items()
        )
    )
    radius = exp.scenario.mission.arrive_within
    for alpha, psi_value, chi_value, offset, deviation, _, arrived in exp.fig3_rows():
        # Without a mission every run "arrives" (the radius is infinite): say where it ends.
        kept = f", arrived {arrived:.0%} (within {radius:g} m)" if math.isfinite(radius) else ""
        print(
            f"  α={alpha:g}: psi {psi_value:.3f}, chi {chi_value:.3f} m; per run: deviation "
            f"{deviation:.3f} m, end offset {offset:.3f} m{kept}"
        )
    folder = Path(written[0]).parent if written else Path(".")
    print(f"  wrote {len(written)} files to {folder}")
    for note in exp.notes():  # the letter's controller leaving the mission: known, not an alarm
        print(f"  note: {note}")
    warn(exp.warnings())
