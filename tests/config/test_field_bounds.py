"""One bound per field, the same in the check and in its message (issue 24, item 8): a value just
outside a declared bound is refused with a message quoting exactly that interval, and a value on
the bound is accepted; a sweep over a node table's field works or names its own grid field."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import pytest

from locsec.checks import BOUNDS, NODE_BOUNDS, Bound
from locsec.config.scenario import parse_scenario_data
from locsec.config.settings import SETTINGS
from locsec.errors import ValidationError
from locsec.studies.sweep import SweepSpec, build_sweep

ROOT = Path(__file__).resolve().parents[2]
LETTER = tomllib.loads((ROOT / "src/locsec/scenarios/letter.toml").read_text())
MIXED = tomllib.loads((ROOT / "scenarios/mixed.toml").read_text())
#: A node of each kind in mixed.toml.
NODE_OF_KIND = {"range": 0, "bearing": 1, "rss": 2, "tdoa": 3}


def _outside(bound: Bound, integer: bool) -> list:
    """A value just below and one just above the bound (those that exist)."""
    if integer:
        return [int(bound.lo) - 1, int(bound.hi) + 1]
    below = bound.lo if bound.open_lo else bound.lo - max(abs(bound.lo) * 1e-6, 1e-12)
    return [below, bound.hi + max(abs(bound.hi) * 1e-6, 1e-12)]


def _inside(bound: Bound, integer: bool) -> list:
    low = bound.lo + (max(abs(bound.lo) * 1e-6, 1e-12) if bound.open_lo else 0.0)
    return [int(bound.lo), int(bound.hi)] if integer else [low, bound.hi]


def _set(data: dict, path: str, value) -> dict:
    data = copy.deepcopy(data)
    node = data
    *parents, leaf = path.split(".")
    for part in parents:
        if "[" in part:
            name, index = part[:-1].split("[")
            node = node[name][int(index)]
        else:
            node = node.setdefault(part, {})
    node[leaf] = value
    return data


def _problems_of(data: dict, path: str) -> list[ValidationError]:
    try:
        parse_scenario_data(data)
    except ValidationError as exc:
        return [p for p in exc.problems if p.field == path]
    return []


def _bounded_settings():
    for setting in SETTINGS.values():
        kind = setting.number or setting.integer
        if kind is not None:
            yield setting.path, BOUNDS[kind], setting.integer is not None, LETTER
    for kind, bounds in NODE_BOUNDS.items():
        for name, bound in bounds.items():
            path = f"network.node[{NODE_OF_KIND[kind]}].{name}"
            yield path, bound, False, MIXED
    # the range form's network (declared in the schema)
    for name, kind in (("sigma", "sigma"), ("rii", "rii"), ("position_std", "position_std")):
        yield f"network.{name}", BOUNDS[kind], False, LETTER


CASES = list(_bounded_settings())


@pytest.mark.parametrize(("path", "bound", "integer", "base"), CASES, ids=[c[0] for c in CASES])
def test_a_value_just_outside_the_bound_quotes_exactly_that_bound(path, bound, integer, base):
    word = "an integer " if integer else ""
    for value in _outside(bound, integer):
        problems = _problems_of(_set(base, path, value), path)
        assert problems, (path, value)
        reasons = [p.reason for p in problems]
        assert all(r.startswith(f"must be {word}{bound.describe()}") for r in reasons), reasons
        assert not any("must be in" in r.split(bound.describe(), 1)[1] for r in reasons), reasons


@pytest.mark.parametrize(("path", "bound", "integer", "base"), CASES, ids=[c[0] for c in CASES])
def test_a_value_on_the_bound_is_not_refused_for_its_bound(path, bound, integer, base):
    for value in _inside(bound, integer):
        if math.isinf(value):
            continue
        reasons = [p.reason for p in _problems_of(_set(base, path, value), path)]
        assert not any(r.startswith("must be") for r in reasons), (path, value, reasons)


def test_the_node_table_bounds_are_within_the_sensor_models():
    # The file's bound is the one checked: the model's own (wider or equal) is never reached.
    from locsec.core import sensing

    for kind, bounds in NODE_BOUNDS.items():
        model = sensing.KINDS[kind]
        args = {
            "range": {"sigma": 1.0},
            "bearing": {"sigma": 0.1},
            "rss": {"sigma_db": 4.0, "exponent": 3.0},
            "tdoa": {"sigma": 0.5, "reference": 0},
        }[kind]
        for name, bound in bounds.items():
            for value in _inside(bound, False):
                model(**{**args, name: value})  # accepted by the model too


def test_a_sweep_over_a_node_table_field_works(tmp_path):
    scenario = tmp_path / "mixed.toml"
    scenario.write_text((ROOT / "scenarios/mixed.toml").read_text())
    spec = SweepSpec(scenario=str(scenario), grid={"network.node[0].sigma": [0.5, 1.0]})
    sweep = build_sweep(spec)
    assert [p.network.node[0].sigma for p in sweep.points] == [0.5, 1.0]


def test_a_sweep_over_a_node_table_field_names_its_grid_field(tmp_path):
    scenario = tmp_path / "mixed.toml"
    scenario.write_text((ROOT / "scenarios/mixed.toml").read_text())
    for grid, where in (
        ({"network.node[0].d0": [1.0, 1e7]}, "grid.network.node[0].d0[1]"),
        ({"network.node[9].sigma": [1.0]}, "grid.network.node[9].sigma"),
        ({"network.node[0].bogus": [1.0]}, "grid.network.node[0].bogus"),
    ):
        with pytest.raises(ValidationError) as info:
            build_sweep(SweepSpec(scenario=str(scenario), grid=grid))
        assert info.value.field.startswith(where), (grid, str(info.value))


def test_the_sides_bound_is_the_safety_models():
    from locsec.models.safety import MAX_SIDES

    assert BOUNDS["sides"].hi == MAX_SIDES


@pytest.mark.parametrize("field", ["safety.gains", "network.sigma", "controller.alpha"])
def test_nan_is_named_as_nan_everywhere(field):
    """An outside attack: a NaN HO-CBF gain was told "must be in (0, 1]" where every other
    number says it is NaN."""
    from locsec.config.scenario import load_scenario

    base = load_scenario(ROOT / "scenarios" / "keep_out.toml")
    value = [float("nan"), 0.5] if field == "safety.gains" else float("nan")
    with pytest.raises(ValidationError, match="must be a number, not nan"):
        base.with_updates({field: value})
