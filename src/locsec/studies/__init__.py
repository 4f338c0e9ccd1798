"""Experiments: compute only (the letter's study, one scenario, comparisons, convergence, the
mission bound).

- :mod:`.letter`: the letter's Figs. 2 and 3 (``reproduce``) and one scenario (``run``);
- :mod:`.compare`: ``locsec compare``, every controller over a grid of settings;
- :mod:`.convergence`: the particle-count convergence of Fig. 2(b);
- :mod:`.bound`: ``locsec bound``, the open-loop optimum of the adversary's posterior bound
  over the mission at each per-run deviation budget (the frontier every result is shown
  against).

They return result objects (:class:`Experiment`, :class:`Comparison`, :class:`MissionBound`);
:mod:`locsec.output.report` turns them into files. The bound's names load :mod:`.bound` on
first use (PEP 562): it imports SciPy's optimisers, which ``locsec reproduce`` does not need.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from locsec.studies.compare import (
    ADVERSARIES,
    COMPARE_COLUMNS,
    DEFAULT_ALPHAS,
    DEFAULT_CONTROLLERS,
    DEFAULT_HORIZON_ALPHAS,
    DEFAULT_HORIZON_D_MAX,
    DEFAULT_HORIZONS,
    DEFAULT_POSTERIOR_ALPHAS,
    OBJECTIVES,
    POSTERIOR_CONTROLLERS,
    Comparison,
    check_compare_grid,
    check_compare_watch,
    check_node_planning,
    check_posterior_controllers,
    check_watchers,
    compare,
    compare_options,
    compare_settings,
    compare_size,
    compare_variant,
    pareto_dominance,
    watching_adversary,
)
from locsec.studies.convergence import (
    particle_convergence,
)
from locsec.studies.letter import (
    CONVERGED_WARN,
    FIG2_ALPHAS,
    FIG2_COLUMNS,
    FIG3_ALPHAS,
    FIG3_COLUMNS,
    Experiment,
    Progress,
    convergence_warning,
    experiment_size,
    reproduce,
    run_experiment,
    safety_warning,
    scenario_roller,
    with_overrides,
)

__all__ = [
    "ADVERSARIES",
    "COMPARE_COLUMNS",
    "CONVERGED_WARN",
    "DEFAULT_ALPHAS",
    "DEFAULT_CONTROLLERS",
    "DEFAULT_DEVIATIONS",
    "DEFAULT_HORIZONS",
    "DEFAULT_HORIZON_ALPHAS",
    "DEFAULT_HORIZON_D_MAX",
    "DEFAULT_POSTERIOR_ALPHAS",
    "FIG2_ALPHAS",
    "FIG2_COLUMNS",
    "FIG3_ALPHAS",
    "FIG3_COLUMNS",
    "OBJECTIVES",
    "POSTERIOR_CONTROLLERS",
    "TARGETS",
    "BoundPoint",
    "Comparison",
    "Experiment",
    "MissionBound",
    "Progress",
    "check_compare_grid",
    "check_compare_watch",
    "check_node_planning",
    "check_posterior_controllers",
    "check_watchers",
    "compare",
    "compare_options",
    "compare_settings",
    "compare_size",
    "compare_variant",
    "convergence_warning",
    "experiment_size",
    "mission_bound",
    "pareto_dominance",
    "particle_convergence",
    "reproduce",
    "run_experiment",
    "safety_warning",
    "scenario_roller",
    "watching_adversary",
    "with_overrides",
]

#: The bound's public names, loaded with their module on first use.
_BOUND = ("DEFAULT_DEVIATIONS", "TARGETS", "BoundPoint", "MissionBound", "mission_bound")

if TYPE_CHECKING:  # what type checkers see; at run time, __getattr__ loads them
    from locsec.studies.bound import (
        DEFAULT_DEVIATIONS,
        TARGETS,
        BoundPoint,
        MissionBound,
        mission_bound,
    )


def __getattr__(name: str) -> Any:
    """Load the bound's names on first use (PEP 562)."""
    if name not in _BOUND:
        raise AttributeError(f"module 'locsec.studies' has no attribute {name!r}")
    value = getattr(importlib.import_module("locsec.studies.bound"), name)
    globals()[name] = value
    return value
