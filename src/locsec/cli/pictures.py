"""The commands that draw: ``map`` (det J over the plane and the paths) and ``animate`` (one
run as a film)."""

from __future__ import annotations

import argparse
from typing import Any

from locsec.cli.common import activity, check_stdout, extreme_input_named

__all__ = ["animate_command", "map_command"]


#: ``--set`` fields a picture never reads: the random policy is drawn only as its controller,
#: and a map rolls out its own ``--runs`` (a film, the scenario's runs up to ``--run``).
PICTURE_UNREAD = {
    "map": {"random.": "map draws no random policy", "monte_carlo.runs": "map rolls out --runs"},
    "animate": {"random.": "animate draws no random policy"},
}


def _picture_unread(args: argparse.Namespace, controller: str) -> None:
    """``--set`` fields of :data:`PICTURE_UNREAD`, refused naming the field (issue 24, item 5);
    ``random.*`` is read where the picture's ``controller`` is the random one."""
    from locsec.cli.overrides import setting_leaves
    from locsec.errors import ValidationError

    unread = dict(PICTURE_UNREAD[args.command])
    if controller == "random":
        unread.pop("random.")
    for given, value in args.settings or ():
        for field in setting_leaves(given, value):  # an inline table: the fields it names
            for prefix, why in unread.items():
                if field == prefix or field.startswith(prefix):
                    raise ValidationError(f"--set {field}", value, f"has no effect ({why})")


def _picture_scenario(args: argparse.Namespace, runs: int | None) -> Any:
    """The scenario of ``map``/``animate``, its controller (and ``--run``) checked and the
    memory of a rollout of ``runs`` runs estimated, before anything is computed (``--seed`` and
    ``--particles`` are passed to the rollout as they are). ``runs=None``: the blocks of 10 runs
    up to ``--run`` (what :func:`locsec.output.animation.animation_data` rolls out)."""
    from locsec import memory
    from locsec.cli.common import warn
    from locsec.cli.overrides import refuse_unwatched, scenario_with_settings
    from locsec.control.registry import NO_ALPHA, check_controller_name
    from locsec.core.streams import RUN_BLOCK
    from locsec.errors import ValidationError
    from locsec.studies import estimate_pictures

    # --controller as run applies it: the file's options of another controller dropped (said)
    scenario, notes = scenario_with_settings(args.scenario, args.settings, args.controller)
    refuse_unwatched(scenario, args.settings)
    _picture_unread(args, args.controller or scenario.controller.name)
    warn(notes)
    if runs is None:
        total = scenario.monte_carlo.runs
        if args.run >= total:
            raise ValidationError(
                "--run", args.run, f"must be in 0..{total - 1} (the scenario's {total} runs)"
            )
        runs = min(total, (args.run // RUN_BLOCK + 1) * RUN_BLOCK)
    if args.controller is not None:
        check_controller_name(args.controller, "--controller")  # built in, or a plugin
    name = args.controller or scenario.controller.name
    if args.alpha is not None and name in NO_ALPHA:
        raise ValidationError(
            "--alpha", args.alpha, f"has no effect on the {name} controller (no secrecy parameter)"
        )
    scenario.build_controller(name=args.controller, alpha=args.alpha)
    what = f"{args.command} {scenario.name}"
    particles = args.particles or scenario.adversary.particles
    memory.check_memory(
        estimate_pictures.estimate_picture(
            scenario,
            args.command,
            runs,
            particles,
            args.resolution,
            what,
            controller=args.controller,
        ),
        advice="a lower --resolution, fewer runs, steps, particles or nodes",
    )
    return scenario


def map_command(args: argparse.Namespace) -> int:
    import time

    from locsec.output.maps import MAP_SUFFIXES, check_output_file

    # first: a bad --out fails before the slow imports
    check_output_file(args.out, MAP_SUFFIXES, force=args.force)
    check_stdout()
    tic = time.perf_counter()
    scenario = _picture_scenario(args, args.runs)
    from locsec.output.maps import write_map

    with (
        extreme_input_named(scenario),
        activity(not args.no_progress, f"{args.command} {scenario.name}") as status,
    ):
        path = write_map(
            scenario,
            args.out,
            args.controller,
            args.alpha,
            args.runs,
            args.seed,
            args.particles,
            resolution=args.resolution,
            bound=not args.no_bound,
            force=args.force,
            status=status,
        )
    print(
        f"{scenario.name}: wrote {path} ({_policy_label(scenario, args)}, {args.runs} runs, "
        f"{time.perf_counter() - tic:.1f} s)"
    )
    return 0


def animate_command(args: argparse.Namespace) -> int:
    import time

    from locsec.output.animation import ANIMATION_SUFFIXES, check_writer
    from locsec.output.maps import check_output_file

    check_output_file(args.out, ANIMATION_SUFFIXES, force=args.force)  # first, before the imports
    check_writer(args.out)  # an .mp4 without ffmpeg fails now, not after the rollout
    check_stdout()
    tic = time.perf_counter()
    scenario = _picture_scenario(args, None)
    from locsec.output.animation import animate

    with (
        extreme_input_named(scenario),
        activity(not args.no_progress, f"{args.command} {scenario.name}") as status,
    ):
        path = animate(
            scenario,
            args.out,
            args.controller,
            args.alpha,
            args.run,
            args.fps,
            args.seed,
            args.particles,
            resolution=args.resolution,
            force=args.force,
            status=status,
        )
    print(
        f"{scenario.name}: wrote {path} ({scenario.steps + 1} frames of run {args.run}, "
        f"{_policy_label(scenario, args)}, {time.perf_counter() - tic:.1f} s)"
    )
    return 0


def _policy_label(scenario: Any, args: argparse.Namespace) -> str:
    """``"taylor α=4.5"``, or the bare name of a controller without a secrecy parameter."""
    from locsec.control.registry import policy_label

    alpha = scenario.controller.alpha if args.alpha is None else args.alpha
    return policy_label(args.controller or scenario.controller.name, alpha)
