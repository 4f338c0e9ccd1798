"""Memory and time of ``locsec bound`` (:func:`locsec.studies.bound.mission_bound`) before it runs.

What runs (:mod:`locsec.studies.bound`, :mod:`locsec.studies.bound_solve`), per problem (a
target at a non-zero budget, with or without arrival) of a mission of ``T`` steps (``n = T - 1``
moved positions) over ``S`` nodes:

- the sweep of each swept start (the nominal path and ``starts`` random ones): passes over the
  ``n`` moved steps, each step one evaluation of the posterior bound along ``K`` candidate paths
  (``33 + 16 S`` at most: :func:`~locsec.studies.bound_solve._sweep_candidates`);
- the local solver from every start (the swept ones and the warm ones), all rows at once: its
  Newton iterations each evaluate the bound's gradient along ``R (2n + 1)`` paths (the forward
  difference Hessian, :meth:`~locsec.studies.bound_solve.Polar.hess`) and along ``R`` paths a
  few times more (its line searches);
- with ``ipopt``, one IPOPT solve per start and one more at the optimum.

Each evaluation runs the recursion over the ``T`` steps, vectorised over its paths: a fixed cost
per call and step and a cost per path and step (and node). The constants below were measured on
the 2-core development machine (``benchmarks/estimate_pictures.py``; the evaluations timed alone
by ``BoundMission.bounds`` and ``BoundMission.evaluate`` at 1 to 1000 paths, 10 to 160 steps and
3 to 300 nodes); their seconds are CPU seconds.
"""

from __future__ import annotations

from typing import Any

from locsec.memory import BASE_BYTES, Estimate

__all__ = [
    "BOUND_CALL_SECONDS",
    "BOUND_FIGURE_SECONDS",
    "BOUND_FIXED_SECONDS",
    "BOUND_GRADIENT_BYTES",
    "BOUND_GRADIENT_NODE_BYTES",
    "BOUND_GRADIENT_NODE_SECONDS",
    "BOUND_GRADIENT_SECONDS",
    "BOUND_VALUE_BYTES",
    "BOUND_VALUE_NODE_BYTES",
    "BOUND_VALUE_NODE_SECONDS",
    "BOUND_VALUE_SECONDS",
    "IPOPT_STEP2_SECONDS",
    "LINE_SEARCH_CALLS",
    "NEWTON_PER_STEP",
    "SWEEP_PASSES",
    "WARM_STARTS",
    "bound_problems",
    "estimate_bound",
]

#: CPU seconds per call and step of an evaluation of the bound, whatever its paths: 0.25 ms
#: (value) to 0.4 ms (gradient) at one path, 10 to 160 steps.
BOUND_CALL_SECONDS = 3e-4
#: CPU seconds per path and step of the bound's value (5.3 to 5.8 us at 100 to 1000 paths, 3
#: nodes) and of its gradient (7 to 7.8 us), and per path, step and node of the gradient (300
#: nodes: 69 us per path and step, 0.2 us per node beyond 3).
BOUND_VALUE_SECONDS = 5.6e-6
BOUND_GRADIENT_SECONDS = 7.8e-6
BOUND_GRADIENT_NODE_SECONDS = 2e-7
#: CPU seconds per path, step and node of the bound's value (300 nodes: 15 us per path and step).
BOUND_VALUE_NODE_SECONDS = 3.2e-8
#: Bytes per path and step of the gradient's evaluation (the recursion's matrices kept for the
#: adjoint: 780 to 870 bytes at 3 nodes), and per path, step and node (the per-node terms of the
#: measurement FIM and its derivatives: 55 kB per path and step at 300 nodes).
BOUND_GRADIENT_BYTES = 800
BOUND_GRADIENT_NODE_BYTES = 184
#: The same of the value alone (the sweep's evaluations): 275 to 340 bytes per path and step at
#: 3 nodes, 18.5 kB at 300.
BOUND_VALUE_BYTES = 300
BOUND_VALUE_NODE_BYTES = 61
#: Passes of the sweep over the moved steps, typically (at most 3; the letter's 20 problems
#: made 703 evaluations for 20 sweeps of 9 steps).
SWEEP_PASSES = 2
#: Warm starts of a typical problem besides the swept ones (the previous budget's optimum and
#: it stretched, the other target's optimum, the optimum without arrival).
WARM_STARTS = 3
#: Hessian evaluations of the local solver per moved step and problem, its augmented
#: Lagrangian rounds included (counted on the letter at 10, 20 and 40 steps: about 6, 9 and 29
#: per problem), and its other gradient evaluations per Hessian (line searches: about 3 to 5).
NEWTON_PER_STEP = 0.7
LINE_SEARCH_CALLS = 4
#: CPU seconds of one IPOPT solve per squared step (the letter at 10 and 20 steps: 0.33 s and
#: 1.2 s more for one problem of 2 starts and the solve at its optimum).
IPOPT_STEP2_SECONDS = 1.5e-3
#: CPU seconds of the command whatever its problems (the nominal bound, writing bound.json),
#: and of its figures (matplotlib imported and two figures drawn).
BOUND_FIXED_SECONDS = 0.3
BOUND_FIGURE_SECONDS = 2.0


def bound_problems(deviations: Any, arrive_within: float | None, targets: Any) -> int:
    """Problems the local solver solves: each target at each non-zero budget, with and (with
    ``arrive_within``) without arrival; a zero budget's answer is the nominal path."""
    budgets = {float(d) for d in deviations if float(d) > 0}
    modes = 1 if arrive_within is None else 2
    return len(budgets) * modes * len(set(targets))


def estimate_bound(
    scenario: Any,
    deviations: Any,
    arrive_within: float | None,
    targets: Any,
    starts: int,
    ipopt: bool = False,
    figures: bool = True,
    what: str = "this bound",
) -> Estimate:
    """Memory and CPU time of :func:`locsec.studies.bound.mission_bound` (module docstring).

    Parameters
    ----------
    scenario : Scenario
        Its steps ``T`` and nodes ``S``.
    deviations, arrive_within, targets, starts, ipopt
        As :func:`~locsec.studies.bound.mission_bound` takes them.
    figures : bool
        Whether the command draws its figures.
    what : str
        What is estimated, for messages.

    Returns
    -------
    Estimate
        Its memory: the largest evaluation (the Hessian's, ``R (2n + 1)`` paths of ``T``
        steps); its seconds: the sweeps, the local solves and IPOPT's.
    """
    steps, nodes = int(scenario.steps), len(scenario.network.nodes)
    moved = max(1, steps - 1)
    problems = bound_problems(deviations, arrive_within, targets)
    swept = 1 + int(starts)
    rows = swept + WARM_STARTS
    candidates = 33 + 16 * nodes
    hessian_paths = rows * (2 * moved + 1)
    per_path = BOUND_GRADIENT_SECONDS + nodes * BOUND_GRADIENT_NODE_SECONDS
    per_candidate = BOUND_VALUE_SECONDS + nodes * BOUND_VALUE_NODE_SECONDS
    sweep = swept * SWEEP_PASSES * moved * steps * (BOUND_CALL_SECONDS + candidates * per_candidate)
    hessians = NEWTON_PER_STEP * moved
    solve = hessians * steps * (BOUND_CALL_SECONDS + hessian_paths * per_path)
    solve += hessians * LINE_SEARCH_CALLS * steps * (BOUND_CALL_SECONDS + rows * per_path)
    seconds = BOUND_FIXED_SECONDS + problems * (sweep + solve)
    if ipopt:
        seconds += problems * (rows + 1) * IPOPT_STEP2_SECONDS * steps * steps
    if figures:
        seconds += BOUND_FIGURE_SECONDS
    gradient = hessian_paths * (BOUND_GRADIENT_BYTES + nodes * BOUND_GRADIENT_NODE_BYTES)
    value = candidates * (BOUND_VALUE_BYTES + nodes * BOUND_VALUE_NODE_BYTES)
    memory = BASE_BYTES + max(gradient, value) * steps
    label = (
        f"{what} ({problems} problems x {rows} starts, {steps} steps, {nodes} nodes: "
        f"{hessian_paths} paths per Hessian)"
    )
    return Estimate(memory, 0, label, seconds)
