"""``locsec validate`` tells what the long commands would need, not only ``run`` (issue 24)."""

from __future__ import annotations

import re
from pathlib import Path

from locsec import studies as experiments
from locsec.config.scenario import load_scenario
from locsec.studies.bound_estimate import estimate_bound
from locsec.studies.plan import estimate_experiment, plan_compare

ROOT = Path(__file__).resolve().parents[2]


def test_validate_shows_the_estimates_of_run_compare_and_bound(cli):
    code, out, err = cli("validate", "letter")
    assert code == 0 and err == ""
    scenario = load_scenario("letter")
    lines = out.splitlines()
    assert len(lines) == 3
    assert f"`locsec run` needs {estimate_experiment(scenario, 3).describe()}" in lines[0]
    compare = plan_compare(scenario).estimate.describe()
    assert lines[1] == f"  `locsec compare` at its defaults: needs {compare}"
    bound = estimate_bound(scenario, experiments.DEFAULT_DEVIATIONS, None, experiments.TARGETS, 0)
    assert lines[2] == f"  `locsec bound` at its defaults: needs {bound.describe()}"


def test_validate_says_why_a_command_would_refuse_the_scenario(cli):
    code, out, _ = cli("validate", ROOT / "scenarios" / "unicycle_keep_out.toml")
    assert code == 0  # the scenario is valid: only bound does not take a robot
    assert "`locsec compare` at its defaults: needs about" in out
    assert (
        "`locsec bound` at its defaults: would be refused: dynamics.kind = 'unicycle': "
        "the mission bound is for the double integrator" in out
    )


def test_validate_names_the_commands_over_the_memory_limit(cli):
    code, out, _ = cli("validate", "letter", "--max-memory", "0.15")
    assert code == 0  # the scenario is valid; the limit refuses run (about 180 MiB) and compare
    run, compare, bound = out.splitlines()
    needs = estimate_experiment(load_scenario("letter"), 3).describe()
    assert "`locsec run` would be refused: " in run and f"needs {needs}" in run
    assert "would be refused:" in compare and re.search(r"needs about 0\.4[0-9]* GiB", compare)
    assert "more than the memory limit 154 MiB" in compare
    assert "`locsec bound` at its defaults: needs about 151 MiB" in bound
    code, out, _ = cli("validate", "letter", "--max-memory", "0.1")
    assert "use fewer starts, budgets or steps" in out.splitlines()[2]  # bound's own advice
