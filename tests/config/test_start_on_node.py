"""A start exactly on a node is refused, naming ``start`` and the node (the brief's "an agent
exactly on a node"): the range of eq. (1) is 0 there and carries no bearing. A start next to a
node, or a run that passes over one later, stays allowed (the information stays finite)."""

from __future__ import annotations

import pytest

from conftest import LETTER_TEXT
from locsec.config.scenario import parse_scenario
from locsec.errors import ValidationError

TABLE = """
steps = 6
start = [{x}, {y}, 0.0, 0.0]
[[network.node]]
position = [5.0, 3.0]
sigma = 1.0
[[network.node]]
position = [5.0, 10.0]
sigma = 1.0
[[network.node]]
position = [-7.5e5, 1.0]
sigma = 1.0
[nominal]
kind = "schedule"
schedule = [{{start = 0, u = [0.5, 0.5]}}]
[adversary]
particles = 100
"""


def _problems(text: str) -> list[ValidationError]:
    try:
        parse_scenario(text).check()
    except ValidationError as exc:
        return list(exc.problems)
    return []


@pytest.mark.parametrize(("node", "x", "y"), [(0, 5.0, 3.0), (1, 5.0, 10.0), (2, -7.5e5, 1.0)])
def test_a_start_on_a_node_is_refused_naming_the_node(node, x, y):
    problems = _problems(TABLE.format(x=x, y=y))
    assert [p.field for p in problems] == ["start"]
    assert f"network node {node} at" in problems[0].reason


@pytest.mark.parametrize("offset", [1e-5, 1e-3, 1.0])
def test_a_start_beside_a_node_is_allowed(offset):
    # (the layout spans 7.5e5 m: its coincidence radius, 1e-12 of its scale 2**20, is 1e-6 m)
    assert _problems(TABLE.format(x=5.0 + offset, y=3.0)) == []


def test_a_start_on_a_node_is_named_with_the_file_s_other_mistakes(cli, tmp_path):
    path = tmp_path / "s.toml"
    text = LETTER_TEXT.replace("steps = 6", "steps = 6\nstart = [5.0, 10.0, 1.0, 0.0]")
    path.write_text(text.replace("particles = 100", "particles = -3"))
    code, out, err = cli("validate", path)
    assert code == 2 and out == ""
    assert err.count("\n") == 1
    assert "adversary.particles = -3" in err and "start = [5.0, 10.0, 1.0, 0.0]: is on" in err


def test_a_robot_start_on_a_node_is_refused():
    robot = '[dynamics]\nkind = "unicycle"\n[nominal]'
    text = TABLE.format(x=5.0, y=10.0).replace("[nominal]", robot)
    text = text.replace("start = [5.0, 10.0, 0.0, 0.0]", "start = [5.0, 10.0, 0.3, 1.0]")
    assert [p.field for p in _problems(text)] == ["start"]
