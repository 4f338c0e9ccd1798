"""Regressions of the second outside attack on 0.4.0 (safety settings, NetCDF, maps): one test per
root cause, each seen failing with its fix reverted."""

from __future__ import annotations

import pytest

from locsec.errors import ValidationError
from locsec.scenario import parse_scenario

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


def _problems(extra: str) -> list[ValidationError]:
    with pytest.raises(ValidationError) as err:
        parse_scenario(LETTER + extra)
    return err.value.problems


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ("[safety]\nmargin = 0.3\n", "safety.margin"),
        ("[safety]\nspeed_max = 3.0\ngains = [0.3, 0.3]\n", "safety.gains"),
        ("[safety]\nspeed_max = 3.0\nu_norm = '2'\n", "safety.u_norm"),
        ("[safety]\nu_max = 2.0\nsides = 12\n", "safety.sides"),
    ],
)
def test_safety_settings_no_constraint_reads_are_refused(extra, field):
    # was: accepted and ignored (a margin with no zone, polygon sides with no 2-norm limit)
    problems = _problems(extra)
    assert [p.field for p in problems] == [field], problems
    assert "has no effect" in problems[0].reason


@pytest.mark.parametrize(
    "extra",
    [
        "[safety]\nu_max = 2.0\nu_norm = '2'\nsides = 12\n",
        "[safety]\nspeed_max = 3.0\nsides = 12\n",
        "[safety]\nmargin = 0.3\ngains = [0.3, 0.3]\n[[safety.keep_out]]\ncenter = [5.0, 5.0]\n"
        "radius = 1.0\n",
    ],
)
def test_safety_settings_that_are_read_are_accepted(extra):
    assert parse_scenario(LETTER + extra).safety is not None


@pytest.mark.parametrize(
    ("zone", "margin", "refused"),
    [
        ("center = [1.2, 0.0]\nradius = 1.0", 0.5, True),  # 0.2 m away, margin 0.5
        ("center = [1.2, 0.0]\nradius = 1.0", 0.1, False),
        ("vertices = [[0.3, -1.0], [2.0, -1.0], [2.0, 1.0], [0.3, 1.0]]", 0.5, True),
    ],
)
def test_a_start_within_the_margin_is_refused(zone, margin, refused):
    # was: accepted; the barrier's guarantee needs h(p_0) = sd(p_0) - margin >= 0
    extra = f"[safety]\nmargin = {margin}\n[[safety.keep_out]]\n{zone}\n"
    if not refused:
        parse_scenario(LETTER + extra)
        return
    problems = _problems(extra)
    assert [p.field for p in problems] == ["start"]
    assert "within safety.margin" in problems[0].reason
