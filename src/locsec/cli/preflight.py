"""The checks of an experiment before it starts: every option, every controller, the memory."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

__all__ = ["Context", "estimate_experiment", "preflight", "preflight_compare"]


class Context:
    """The scenario of the running command, to name the likely culprit of a non-finite result."""

    scenario: Any = None


def estimate_experiment(scenario: Any, rollouts: int, what: str = "this run") -> Any:
    from locsec.studies import estimate

    return estimate.estimate_rollouts(
        rollouts,
        scenario.monte_carlo.runs,
        scenario.steps,
        scenario.adversary.particles,
        len(scenario.network.nodes),
        what=what,
    )


def preflight(
    scenario: Any, args: argparse.Namespace, fig2: Sequence[float] | None, fig3: Sequence[float]
) -> None:
    """Check every option and the memory estimate of an experiment before anything starts."""
    from locsec import memory
    from locsec import studies as experiments
    from locsec.control.registry import NO_ALPHA
    from locsec.errors import ValidationError

    resolved = experiments.with_overrides(
        scenario, args.runs, args.seed, args.particles, args.kernel, args.filter
    )
    if fig3 and resolved.controller.name in NO_ALPHA:
        raise ValidationError(
            "--alphas",
            list(fig3),
            f"has no effect: the scenario's controller is {resolved.controller.name!r}, which "
            "has no secrecy parameter",
        )
    alphas = dict.fromkeys((*(fig2 or (resolved.controller.alpha,)), *fig3))
    for alpha in alphas:
        resolved.build_controller(alpha=float(alpha))
    Context.scenario = resolved
    memory.check_memory(
        estimate_experiment(resolved, 2 + len(alphas), f"{args.command} {resolved.name}")
    )


def preflight_compare(
    scenario: Any,
    args: argparse.Namespace,
    controllers: Sequence[str],
    alphas: Sequence[float],
    horizons: Sequence[int],
    d_maxes: Sequence[float],
) -> None:
    """Check every controller setting and the memory estimate of a comparison up front."""
    from locsec import memory
    from locsec import studies as experiments
    from locsec.control.registry import CONTROLLERS
    from locsec.errors import ValidationError

    resolved = experiments.with_overrides(
        scenario, args.runs, args.seed, args.particles, args.kernel, args.filter
    )
    # Options of the horizon rows, or of the posterior objective, with nothing to act on.
    posterior = "posterior" in (args.objectives or ())
    det_j = "det_j" in (args.objectives or ("det_j",))  # the only rows --alphas etc. shape
    no_det_j_horizon = "horizon" not in controllers or not det_j
    for option, value, idle, why in (
        ("--alphas", args.alphas, not det_j, "no det_j objective (--objectives)"),
        ("--horizons", args.horizons, "horizon" not in controllers, "no horizon controller"),
        (
            "--horizon-d-max",
            args.horizon_d_max,
            no_det_j_horizon,
            "no horizon controller with the det_j objective",
        ),
        (
            "--horizon-alphas",
            args.horizon_alphas,
            no_det_j_horizon,
            "no horizon controller with the det_j objective",
        ),
        ("--posterior-alphas", args.posterior_alphas, not posterior, "no --objectives posterior"),
    ):
        if value is not None and idle:
            raise ValidationError(option, list(value), f"has no effect: {why} in this comparison")
    for k, name in enumerate(controllers):
        if name not in CONTROLLERS:
            choices = sorted(CONTROLLERS)
            raise ValidationError(
                f"--controllers[{k}]", name, f"unknown controller; choose one of {choices}"
            )
        for d_max in d_maxes if name == "horizon" else (resolved.controller.d_max,):
            variant = experiments.compare_variant(resolved, name, d_max)
            for horizon in horizons if name == "horizon" else (None,):
                options = {} if horizon is None else {"horizon": horizon}
                variant.build_controller(name=name, alpha=float(alphas[0]), **options)
    objectives = args.objectives or ("det_j",)
    posterior = args.posterior_alphas or experiments.DEFAULT_POSTERIOR_ALPHAS
    experiments.check_posterior_controllers(objectives, controllers)
    experiments.check_node_planning(resolved, objectives)
    experiments.check_watchers(resolved, args.adversaries or ())
    for name, horizon, d_max, objective, grid in experiments.compare_settings(
        resolved, controllers, alphas, horizons, d_maxes, (), objectives, posterior
    ):
        if objective != "det_j":
            options = {"objective": objective} | ({} if horizon is None else {"horizon": horizon})
            experiments.compare_variant(resolved, name, d_max).build_controller(
                name=name, alpha=grid[0], **options
            )
    Context.scenario = resolved
    runs = resolved.monte_carlo.runs
    extra = (
        experiments.DEFAULT_HORIZON_ALPHAS if args.horizon_alphas is None else args.horizon_alphas
    )
    total = (
        experiments.compare_size(
            controllers, alphas, horizons, runs, d_maxes, extra, objectives, posterior
        )
        // runs
    )
    memory.check_memory(estimate_experiment(resolved, total, f"compare {resolved.name}"))
