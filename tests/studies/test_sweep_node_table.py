"""Sweeps of a scenario with a node table (``[[network.node]]``): every point runs, and a
rerun computes nothing (issue 24, item 8). Root cause of the failure this guards: a point was
sent to its worker as the scenario's full ``model_dump``, which carries the range form's
default ``network.sigma`` beside the table, and the worker refused it at the first point
(``Scenario.data`` is now the one copy every path makes)."""

from __future__ import annotations

import csv

import pytest

from conftest import ROOT
from locsec.studies.sweep import load_sweep, run_sweep

SWEEP = """
scenario = "{scenario}"
[set]
"monte_carlo.runs" = 2
"adversary.particles" = 30
"steps" = 8
[grid]
"{field}" = [0.5, 1.0]
"""


@pytest.mark.parametrize("scenario", ["bearing", "rss", "mixed"])
@pytest.mark.parametrize("field", ["controller.alpha", "network.node[0].sigma"])
def test_a_node_table_scenario_sweeps_and_resumes(tmp_path, scenario, field):
    if scenario == "rss" and field.endswith("sigma"):
        field = "network.node[0].sigma_db"
    spec = tmp_path / "sweep.toml"
    spec.write_text(SWEEP.format(scenario=ROOT / "scenarios" / f"{scenario}.toml", field=field))
    sweep = load_sweep(spec)
    table, computed = run_sweep(sweep, tmp_path / "out")
    assert computed == 2
    with open(table, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r[field]) for r in rows] == [0.5, 1.0]
    assert run_sweep(load_sweep(spec), tmp_path / "out")[1] == 0  # verified, not recomputed


def test_every_copy_of_a_node_table_scenario_parses_back():
    from locsec.config.scenario import load_scenario, parse_scenario, parse_scenario_data

    scenario = load_scenario(ROOT / "scenarios" / "mixed.toml")
    assert parse_scenario_data(scenario.data(exclude_none=False)) == scenario
    assert parse_scenario_data(scenario.data()) == scenario
    assert parse_scenario(scenario.to_toml()) == scenario


def test_other_node_tables_replace_the_old_positions(tmp_path):
    """An outside attack: a [set] of other node tables over a node-table base was refused
    ("nodes differ from the positions of [[network.node]]": the copy carried the old derived
    positions), where `run --set network.node=[...]` accepted it."""
    from locsec.config.scenario import load_scenario

    base = load_scenario(ROOT / "scenarios" / "bearing.toml")
    tables = [
        {"position": [5.0, 3.0], "kind": "range", "sigma": 1.0},
        {"position": [6.0, 10.0], "kind": "range", "sigma": 1.0},
    ]
    moved = base.with_updates({"network.node": tables})
    assert moved.network.nodes == [(5.0, 3.0), (6.0, 10.0)]
    spec = tmp_path / "sweep.toml"
    spec.write_text(
        f'scenario = "{ROOT / "scenarios" / "bearing.toml"}"\n'
        "[[set.network.node]]\nposition = [5.0, 3.0]\nsigma = 1.0\n"
        "[[set.network.node]]\nposition = [6.0, 10.0]\nsigma = 1.0\n"
        '[grid]\n"network.node[1].sigma" = [1.0, 2.0]\n'
    )
    points = load_sweep(spec).points
    assert [p.network.nodes for p in points] == [[(5.0, 3.0), (6.0, 10.0)]] * 2
