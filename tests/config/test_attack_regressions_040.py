"""Regressions of the outside attack on 0.4.0's new inputs (robots, uncertain nodes, plan
constraints, maps, NetCDF): one test per root cause, each seen failing with its fix reverted."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from locsec.cli import main
from locsec.config.scenario import load_scenario, parse_scenario
from locsec.errors import ValidationError

ROOT = Path(__file__).resolve().parents[2]

MISMATCHED_ROBOT = """
steps = 8
start = [0.0, 0.0, 0.0, 1.0]
[network]
nodes = [[5.0, 4.0], [8.0, -3.0], [12.0, 5.0]]
[dynamics]
kind = "unicycle"
q = [1e-4, 1e-4, 1e-4, 1e-4]
[nominal]
kind = "heading"
waypoints = [[8.0, 1.0], [16.0, 1.0]]
arrive_by = [4, 8]
[adversary]
filter = "bootstrap"
particles = 50
motion = "double_integrator"
input_knowledge = "none"
[controller]
name = "taylor"
d_max = 0.15
[monte_carlo]
runs = 10
"""

LETTER = """
steps = 6
[network]
nodes = [[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]]
[nominal]
kind = "schedule"
schedule = [{start = 0, u = [0.5, 0.5]}]
[adversary]
particles = 100
[monte_carlo]
runs = 10
"""


def _run(argv: list[str], capsys) -> tuple[int, str]:
    code = main(argv)
    return code, capsys.readouterr().err


def test_watchers_a_robot_model_does_not_allow_are_refused(tmp_path, capsys):
    # was: a traceback (no smoothed track for a nonlinear adversary)
    argv = ["compare", str(ROOT / "scenarios/unicycle.toml"), "--controllers", "taylor"]
    argv += ["--alphas", "1", "--adversaries", "smoother", "--runs", "10", "--particles", "50"]
    code, err = _run([*argv, "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "adversaries = 'smoother'" in err and "Traceback" not in err


@pytest.mark.parametrize("command", ["compare", "map"])
def test_a_controller_named_on_the_command_line_is_checked_on_the_robot(tmp_path, capsys, command):
    # was: planned in the wrong coordinates (the scenario's own controller was checked only)
    scenario = tmp_path / "r.toml"
    scenario.write_text(MISMATCHED_ROBOT)
    option = "--controllers" if command == "compare" else "--controller"
    out = tmp_path / ("o" if command == "compare" else "m.png")
    code, err = _run([command, str(scenario), option, "expected", "--out", str(out)], capsys)
    assert code == 2 and "controller.name = 'expected'" in err


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ('[controller]\nnodes = "worst"\n', "controller.nodes"),
        ("[controller]\nnode_draws = 8\n", "controller.node_draws"),
        (
            '[controller]\nname = "horizon"\noptions = {plan_constraints = true}\n',
            "controller.options.plan_constraints",
        ),
        (
            '[controller]\nname = "horizon"\n'
            'options = {solver = "ipopt", plan_constraints = true}\n'
            "[safety]\nspeed_max = 5.0\n",
            "controller.options.plan_constraints",
        ),
        ("[safety]\n[[safety.keep_out]]\ncenter = [0.0, 0.0]\nradius = 2.0\n", "start"),
    ],
)
def test_settings_without_effect_are_refused(extra, field):
    with pytest.raises(ValidationError) as err:
        parse_scenario(LETTER + extra)
    assert any(p.field == field for p in err.value.problems), str(err.value)


@pytest.mark.parametrize(
    ("kind", "field", "value"),
    [("waypoints", "turn_max", 0.5), ("heading", "gain", 5.0), ("heading", "damping", 0.0)],
)
def test_nominal_fields_of_the_other_tracker_are_refused(kind, field, value):
    base = load_scenario(
        ROOT / "scenarios" / ("unicycle.toml" if kind == "heading" else "waypoints.toml")
    )
    with pytest.raises(ValidationError) as err:
        base.with_updates({f"nominal.{field}": value})
    assert any(p.field == f"nominal.{field}" for p in err.value.problems), str(err.value)


def test_an_out_path_naming_a_folder_is_refused(tmp_path, capsys):
    code, err = _run(["map", "letter", "--out", str(tmp_path / "t.png") + "/"], capsys)
    assert code == 2 and "names a folder" in err
    assert not (tmp_path / "t.png").exists()


def test_the_netcdf_file_names_its_only_non_finite_markers(tmp_path, capsys):
    xr = pytest.importorskip("xarray")
    scenario = tmp_path / "s.toml"
    scenario.write_text(LETTER)
    code, err = _run(
        ["run", str(scenario), "--format", "netcdf", "--no-figures", "--out", str(tmp_path / "o")],
        capsys,
    )
    assert code == 0, err
    with xr.open_dataset(tmp_path / "o" / "results.nc") as ds:
        assert "NaN" in ds["alpha"].attrs["description"]
        assert "inf" in ds["plan_clearance"].attrs["description"]
        for name, var in ds.data_vars.items():
            if name != "plan_clearance" and np.issubdtype(var.dtype, np.floating):
                assert np.all(np.isfinite(var.values)), name
