"""The settings vocabulary (locsec.config.settings): each setting declared once, and its pydantic
field, its bounds, its README row and its "no effect" refusal derived from the declaration."""

from __future__ import annotations

import math
import re

import pytest

from conftest import docs_tables
from locsec import checks
from locsec.config import schema
from locsec.config.scenario import Scenario, letter_scenario
from locsec.config.settings import SETTINGS
from locsec.errors import ValidationError

MODELS = {
    "": Scenario,
    "dynamics": schema.DynamicsSpec,
    "nominal": schema.NominalSpec,
    "adversary": schema.AdversarySpec,
    "controller": schema.ControllerSpec,
    "random": schema.RandomSpec,
    "monte_carlo": schema.MonteCarloSpec,
    "safety": schema.SafetySpec,
    "mission": schema.MissionSpec,
}
#: The fields of those tables declared in the schema itself (sub-tables, a registry's names).
SCHEMA_FIELDS = {"nominal.schedule", "controller.name", "controller.options", "safety.keep_out"}
SCHEMA_FIELDS |= {
    name for name, info in Scenario.model_fields.items() if name in MODELS or name == "network"
}

UNICYCLE = {"dynamics.kind": "unicycle", "adversary.filter": "bootstrap"}
HEADING = {**UNICYCLE, "nominal.kind": "heading", "nominal.waypoints": [[5.0, 5.0]]}
TRACKING = {"nominal.kind": "waypoints", "nominal.waypoints": [[5.0, 5.0]]}
UNCERTAIN = {"network.position_std": 0.1}
ZONE = {"safety.keep_out": [{"center": [20.0, -20.0], "radius": 1.0}]}

#: path -> (a value other than the default, where it is left unread, where it is read).
UNREAD = {
    "nominal.waypoints": ([[5.0, 5.0]], {}, {"nominal.kind": "waypoints"}),
    "nominal.arrive_by": ([5], {}, TRACKING),
    "nominal.gain": (0.5, HEADING, TRACKING),
    "nominal.damping": (0.5, {}, TRACKING),
    "nominal.u_max": (1.5, {}, TRACKING),
    "nominal.speed": (2.0, TRACKING, HEADING),
    "nominal.heading_gain": (2.0, TRACKING, HEADING),
    "nominal.speed_gain": (0.7, {}, HEADING),
    "nominal.turn_max": (0.5, TRACKING, HEADING),
    "adversary.resampling": ("residual", {"adversary.ess_threshold": 0.0}, {}),
    "adversary.roughening": (
        0.1,
        {"adversary.filter": "bootstrap", "adversary.ess_threshold": 0.0},
        {"adversary.filter": "bootstrap"},
    ),
    "adversary.motion": ("double_integrator", {}, UNICYCLE),
    "controller.nodes": ("expected", {}, UNCERTAIN),
    "controller.node_draws": (8, UNCERTAIN, {**UNCERTAIN, "controller.nodes": "expected"}),
    "controller.worst_power": (
        4.0,
        {**UNCERTAIN, "controller.nodes": "expected"},
        {**UNCERTAIN, "controller.nodes": "worst"},
    ),
    "safety.u_norm": ("2", {}, {"safety.u_max": 3.0}),
    "safety.margin": (0.5, {}, ZONE),
    "safety.gains": ([0.3, 0.6], {}, ZONE),
    "safety.segments": (False, {}, ZONE),
    "controller.alpha_scale": ("nominal", {"controller.name": "nominal"}, {}),
    "controller.d_max": (
        0.5,
        {"controller.name": "nominal"},
        {"controller.name": "nominal", "safety.speed_max": 5.0},
    ),
    "controller.certainty_equivalent": ("own", {"controller.name": "random"}, {}),
    "safety.sides": (16, {"safety.u_max": 3.0}, {"safety.speed_max": 5.0}),
    "mission.goal": ([1.0, 1.0], {}, {"mission.arrive_within": 100.0}),
    "mission.correction_max": (1.0, {}, {"mission.arrive_within": 100.0}),
}


def _problems(updates: dict) -> list[ValidationError]:
    try:
        letter_scenario().with_updates(updates)
    except ValidationError as exc:
        return list(exc.problems)
    return []


def test_every_field_of_a_declared_table_is_declared_once():
    for table, model in MODELS.items():
        fields = {f"{table}.{name}".lstrip(".") for name in model.model_fields}
        declared = {p for p, s in SETTINGS.items() if s.table == table}
        assert fields - SCHEMA_FIELDS == declared, table


@pytest.mark.parametrize("path", sorted(SETTINGS))
def test_the_field_is_the_declaration(path):
    setting = SETTINGS[path]
    info = MODELS[setting.table].model_fields[setting.name]
    assert info.description == setting.doc
    assert info.get_default(call_default_factory=True) == setting.default_value()


@pytest.mark.parametrize("path", sorted(p for p, s in SETTINGS.items() if s.number or s.integer))
def test_the_declared_bound_is_enforced_naming_the_setting(path):
    setting = SETTINGS[path]
    bound = checks.BOUNDS[setting.number or setting.integer]
    over = bound.hi * 2 if bound.hi > 0 else bound.hi + 1
    if setting.integer:
        over, words = int(over), f"must be an integer {bound.describe()}"
    else:
        words = f"must be {bound.describe()}"
    refused = {p.field: p for p in _problems({path: over})}
    assert refused[path].reason == words and refused[path].kind == "value"
    assert all(p.reason != words for p in _problems({path: bound.hi}) if p.field == path)


@pytest.mark.parametrize("path", sorted(p for p, s in SETTINGS.items() if s.choices))
def test_a_value_outside_the_declared_choices_is_refused(path):
    refused = {p.field: p for p in _problems({path: "no such choice"})}
    for choice in SETTINGS[path].choices:
        assert repr(choice) in refused[path].reason


def test_every_setting_read_only_sometimes_has_an_example():
    assert set(UNREAD) == {p for p, s in SETTINGS.items() if s.unread is not None}


@pytest.mark.parametrize("path", sorted(UNREAD))
def test_a_setting_is_refused_where_unread_and_accepted_where_read(path):
    value, unread, read = UNREAD[path]
    idle = [p for p in _problems({**unread, path: value}) if p.field == path]
    assert [p.kind for p in idle] == ["no_effect"]
    assert idle[0].reason == SETTINGS[path].unread.reason_for(_facts({**unread, path: value}))
    assert not [p for p in _problems({**read, path: value}) if p.kind == "no_effect"]


def _facts(updates: dict):
    from locsec.config.settings import Facts

    data = letter_scenario().model_dump(exclude_none=True)
    for key, value in updates.items():
        node = data
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return Facts(Scenario.model_validate(data), uncertain_nodes="network.position_std" in updates)


def _markdown(doc: str) -> str:
    return re.sub(r":\w+:`~?([^`]+)`", r"`\1`", doc).replace("``", "`").replace("|", "\\|")


def test_the_readme_option_tables_show_the_declared_doc_lines():
    tables = docs_tables.scenario_tables()
    for setting in SETTINGS.values():
        row = f"| `{setting.name}` | "
        lines = [line for line in tables.splitlines() if line.startswith(row)]
        assert any(line.endswith(f" | {_markdown(setting.doc)} |") for line in lines), setting.path


def test_an_infinite_default_is_only_declared_where_inf_is_allowed():
    for setting in SETTINGS.values():
        if isinstance(setting.default, float) and math.isinf(setting.default):
            assert checks.BOUNDS[setting.number].inf_ok, setting.path


@pytest.mark.parametrize("bad", [0, -3, True, 2.0, "4"])
def test_a_positive_integer_is_required_in_the_vocabulary_words(bad):
    with pytest.raises(ValidationError, match=r"^n = .*: must be a positive integer$"):
        checks.require_positive_integer("n", bad)
    checks.require_positive_integer("n", 1)


def test_an_unvalidated_copy_with_no_steps_is_refused_when_built():
    copy = letter_scenario().model_copy(update={"steps": 0})
    with pytest.raises(ValidationError, match=r"^steps = 0: must be a positive integer$"):
        copy.build_plant()
