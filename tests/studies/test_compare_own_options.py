"""The scenario's own ``controller.options`` are refused by a comparison none of whose rows
is of that controller (issue 24, item 5: settings nothing reads are refused on every path).
Root cause guarded: compare built its rows from the command line's controllers and dropped
the file's options unread."""

from __future__ import annotations

import pytest

from locsec.config.scenario import letter_scenario
from locsec.errors import ValidationError
from locsec.studies.plan import plan_compare

OWN = letter_scenario().with_updates(
    {
        "controller.name": "horizon",
        "controller.options": {"horizon": 4, "max_iter": 7},
        "monte_carlo.runs": 2,
        "adversary.particles": 20,
    }
)


@pytest.mark.parametrize("controllers", [["taylor"], ["taylor", "exact"]])
def test_own_options_without_their_controller_are_refused(controllers):
    with pytest.raises(ValidationError) as info:
        plan_compare(OWN, controllers=controllers, alphas=[1.0])
    assert info.value.field == "controller.options"
    assert info.value.kind == "no_effect" and "'horizon'" in info.value.reason


def test_own_options_with_their_controller_are_read():
    plan = plan_compare(OWN, controllers=["taylor", "horizon"], alphas=[1.0], horizons=[4])
    assert "horizon" in plan.controllers


def test_a_scenario_without_options_compares_any_controllers():
    plain = OWN.with_updates({"controller.options": {}})
    assert plan_compare(plain, controllers=["taylor"], alphas=[1.0]).controllers == ("taylor",)
