"""The fit of :data:`locsec.studies.estimate.NODE_UNIT_SECONDS` (the objective's node terms).

For every planning case of a calibration file (default
``results/estimate_subset_100x1000.json``: scenario, controller, 100 runs x 1000 particles and
its measured wall time), the plan's estimate is split into its node terms (the estimate minus the
estimate with ``NODE_UNIT_SECONDS = 0``) and the rest; the factor ``f`` on the node terms that
minimises the sum of squared log ratios ``log((rest + f node) / measured)`` over the cases is
printed with the constant it gives and each case's ratio before and after. Nothing is run but
the estimates: the measurements are the file's.

Run: ``PYTHONPATH=src python benchmarks/fit_node_units.py``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from estimate_calibration import ROOT, seconds_of
from locsec.config.scenario import load_scenario
from locsec.studies import estimate
from locsec.studies.plan import plan_run


def split(scenario_name: str, controller: str, runs: int, particles: int) -> tuple[float, float]:
    """``(rest, node)``: the case's estimated seconds without and of its node terms."""
    scenario = load_scenario(ROOT / "scenarios" / f"{scenario_name}.toml")
    if controller != scenario.controller.name:
        scenario = scenario.with_updates({"controller.name": controller})
    full = seconds_of(plan_run(scenario, runs=runs, particles=particles).estimate)
    kept = estimate.NODE_UNIT_SECONDS
    try:
        estimate.NODE_UNIT_SECONDS = 0.0
        rest = seconds_of(plan_run(scenario, runs=runs, particles=particles).estimate)
    finally:
        estimate.NODE_UNIT_SECONDS = kept
    return rest, full - rest


def main(argv: list[str] | None = None) -> dict[str, object]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--cases", default=str(Path(__file__).parent / "results/estimate_subset_100x1000.json")
    )
    args = parser.parse_args(argv)
    stored = json.loads(Path(args.cases).read_text())["cases"]
    cases = [c for c in stored if "measured_seconds" in c]
    parts = [
        (split(c["scenario"], c["controller"], c["runs"], c["particles"]), c["measured_seconds"])
        for c in cases
    ]

    def cost(f: float) -> float:
        return sum(math.log((rest + f * node) / measured) ** 2 for (rest, node), measured in parts)

    factor = min((k / 1000 for k in range(10, 3001)), key=cost)
    fitted = estimate.NODE_UNIT_SECONDS * factor
    for c, ((rest, node), measured) in zip(cases, parts, strict=True):
        print(
            f"{c['scenario']:<18} {c['controller']:<9} measured {measured:7.1f} s  ratio now "
            f"{(rest + node) / measured:5.2f}  at the fit {(rest + factor * node) / measured:5.2f}"
        )
    print(f"factor {factor:.3f} on {estimate.NODE_UNIT_SECONDS:.3g}: {fitted:.3g} s per unit")
    return {"factor": factor, "node_unit_seconds": fitted}


if __name__ == "__main__":
    main()
