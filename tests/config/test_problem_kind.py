"""The kind of a problem (``ValidationError.kind``): a bad value, a setting that has no effect, or
two settings in conflict; a sweep tells the idle settings by the kind, never by the wording."""

from __future__ import annotations

import pytest

from locsec.config.messages import field_prefix
from locsec.config.scenario import collect_idle_settings, is_idle, letter_scenario
from locsec.errors import ValidationError

#: Settings of the letter's scenario that another setting leaves unread, and the field refused.
NO_EFFECT = [
    ({"controller.nodes": "expected"}, "controller.nodes"),
    ({"controller.node_draws": 8}, "controller.node_draws"),
    ({"controller.worst_power": 4.0}, "controller.worst_power"),
    (
        {"controller.name": "horizon", "controller.options": {"plan_constraints": True}},
        "controller.options.plan_constraints",
    ),
    (
        {
            "adversary.filter": "bootstrap",
            "adversary.ess_threshold": 0.0,
            "adversary.roughening": 0.1,
        },
        "adversary.roughening",
    ),
    ({"adversary.ess_threshold": 0.0, "adversary.resampling": "residual"}, "adversary.resampling"),
    ({"safety.margin": 0.5}, "safety.margin"),
    ({"safety.gains": [0.3, 0.6]}, "safety.gains"),
    ({"safety.u_norm": "2"}, "safety.u_norm"),
    ({"safety.sides": 16}, "safety.sides"),
    ({"mission.goal": [1.0, 1.0]}, "mission.goal"),
    ({"mission.correction_max": 1.0}, "mission.correction_max"),
    ({"adversary.motion": "double_integrator"}, "adversary.motion"),
    ({"nominal.gain": 0.5}, "nominal.gain"),
    (
        {"controller.name": "horizon", "controller.options": {"samples": 8}},
        "controller.options.samples",
    ),
]

CONFLICT = [
    (
        {"mission.arrive_within": 5.0, "controller.name": "horizon",
         "controller.options": {"terminal_radius": 1.0}},
        "controller.options.terminal_radius",
    ),
    (
        {"safety.keep_out": [{"center": [20.0, 20.0], "radius": 1.0}], "controller.name": "horizon",
         "controller.options": {"plan_constraints": True, "solver": "ipopt"}},
        "controller.options.plan_constraints",
    ),
]  # fmt: skip


def _refusal(updates: dict) -> ValidationError:
    with pytest.raises(ValidationError) as caught:
        letter_scenario().with_updates(updates)
    return caught.value


@pytest.mark.parametrize(("updates", "field"), NO_EFFECT)
def test_a_setting_without_effect_is_refused_as_no_effect(updates, field):
    problems = {p.field: p for p in _refusal(updates).problems}
    assert problems[field].kind == "no_effect"
    assert "has no effect" in problems[field].reason  # the wording is kept as it was


@pytest.mark.parametrize(("updates", "field"), NO_EFFECT)
def test_a_sweep_collects_a_setting_without_effect(updates, field):
    with collect_idle_settings() as found:
        letter_scenario().with_updates(updates)  # not refused: collected
    assert field in {p.field for p in found}
    assert all(p.kind == "no_effect" for p in found)


@pytest.mark.parametrize(("updates", "field"), CONFLICT)
def test_two_settings_that_contradict_are_a_conflict_and_refused_in_a_sweep(updates, field):
    problems = {p.field: p for p in _refusal(updates).problems}
    assert problems[field].kind == "conflict"
    with pytest.raises(ValidationError), collect_idle_settings():
        letter_scenario().with_updates(updates)


def test_a_bad_value_is_a_value_problem():
    problems = _refusal({"network.sigma": -1.0, "monte_carlo.runs": 0}).problems
    assert [p.kind for p in problems] == ["value", "value"]


def test_idle_is_told_by_the_kind_not_by_the_words():
    assert not is_idle(ValidationError("x", 1, "has no effect here"))
    assert is_idle(ValidationError("x", 1, "is read by nothing", kind="no_effect"))
    assert not is_idle(ValidationError("x", 1, "is read by nothing", kind="conflict"))


def test_the_kind_survives_prefixing_renaming_and_collecting():
    idle = ValidationError("a", 1, "r", kind="no_effect")
    clash = ValidationError("b", 2, "s", kind="conflict")
    assert idle.prefixed("file: ").kind == "no_effect"
    assert idle.renamed("c").kind == "no_effect"
    both = ValidationError.collect([idle, clash])
    assert [p.kind for p in both.problems] == ["no_effect", "conflict"]
    assert [p.kind for p in both.prefixed("f: ").problems] == ["no_effect", "conflict"]
    with pytest.raises(ValidationError) as caught, field_prefix("table"):
        raise both
    assert [(p.field, p.kind) for p in caught.value.problems] == [
        ("table.a", "no_effect"),
        ("table.b", "conflict"),
    ]


def test_an_unknown_kind_is_refused():
    with pytest.raises(ValueError, match="kind must be one of"):
        ValidationError("x", 1, "r", kind="idle")  # type: ignore[arg-type]
