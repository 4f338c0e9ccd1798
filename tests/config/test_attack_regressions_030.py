"""Regressions of the outside attack on 0.3.0's new inputs: node tables, safety, compare's
objectives and adversaries (each case once failed: a missed problem, a silent skip, a leak)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from locsec import studies as experiments
from locsec.config.scenario import letter_scenario, parse_scenario
from locsec.errors import ValidationError

BEARING = """
[[network.node]]
position = [5.0, 3.0]
kind = "bearing"
sigma = 0.1
[[network.node]]
position = [5.0, 10.0]
kind = "bearing"
sigma = 0.1
"""


def test_every_bad_node_of_a_table_is_named():
    text = """
[[network.node]]
position = [0.0, 0.0]
sigma = -1.0
[[network.node]]
position = [9.0, 0.0]
kind = "bearing"
sigma = 5.0
"""
    with pytest.raises(ValidationError) as err:
        parse_scenario(text)
    message = str(err.value)
    assert "network.node[0].sigma" in message and "network.node[1].sigma" in message


def test_a_range_sigma_beside_a_node_table_is_an_error_even_at_its_default():
    with pytest.raises(ValidationError, match=r"network\.sigma"):
        parse_scenario("[network]\nsigma = 1\n" + BEARING)
    # The round trip of a node-table scenario does not write that sigma.
    scenario = parse_scenario(BEARING)
    assert parse_scenario(scenario.to_toml()) == scenario


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        (
            '[controller]\nname = "horizon"\n'
            'options = { horizon = 3, objective = "posterior", solver = "ipopt" }\n',
            "controller.options.solver",
        ),
    ],
)
def test_validation_finds_what_a_sensor_network_does_not_support(extra, field):
    with pytest.raises(ValidationError, match=field.replace(".", r"\.")):
        parse_scenario(BEARING + extra)


def test_compare_refuses_a_posterior_objective_no_listed_controller_has():
    with pytest.raises(ValidationError) as err:
        experiments.compare(letter_scenario(), controllers=("taylor",), objectives=("posterior",))
    assert err.value.field == "objectives"


def test_a_start_inside_a_keep_out_zone_is_refused():
    # 0.3.0 warned after the run; 0.4.0 refuses the file (no safe path starts there)
    with pytest.raises(ValidationError, match="inside keep-out zone 0"):
        letter_scenario().with_updates({"safety.keep_out": [{"center": [0.0, 0.0], "radius": 1.0}]})


def test_floating_point_warnings_of_extreme_inputs_stay_off_stderr(tmp_path):
    scenario = tmp_path / "ext.toml"
    scenario.write_text(
        "[[network.node]]\nposition = [5.0, 3.0]\nsigma = 1e-6\nexponent = 8.0\nd0 = 1e6\n"
        "[adversary]\nparticles = 100\n[monte_carlo]\nruns = 10\n"
    )
    done = subprocess.run(
        [
            *(sys.executable, "-m", "locsec", "run", str(scenario)),
            *("--out", str(tmp_path / "o"), "--no-figures", "--no-progress"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert "RuntimeWarning" not in done.stderr
    assert done.returncode in (0, 2)
    assert done.returncode == 0 or len(lines) == 1, done.stderr


@pytest.mark.parametrize(
    "argv",
    [
        ["compare", "--objective", "posterior", "--runs", "1"],
        ["reproduce", "--part", "5", "--runs", "1"],
    ],
)
def test_abbreviated_options_are_unknown_not_another_option(argv, capsys):
    from locsec.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "unrecognized arguments" in err and len(err.strip().splitlines()) == 1
