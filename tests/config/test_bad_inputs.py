"""Bad inputs by class (issue 9): each class is refused at the boundary with one line naming the
field, through the loader, for generated inputs."""

from __future__ import annotations

import math
import tomllib

import pytest
import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import LETTER_DOC, ROOT, letter_doc, set_path
from locsec import checks
from locsec.config.messages import key_text
from locsec.config.scenario import load_scenario, parse_scenario, parse_scenario_data
from locsec.errors import ValidationError

WAYPOINTS_DOC = tomllib.loads((ROOT / "scenarios" / "waypoints.toml").read_text())


def _problems(exc: ValidationError) -> dict[str, ValidationError]:
    return {p.field: p for p in exc.problems}


# Every float setting of a scenario: (base document, path in the file, bound kind).
FLOAT_FIELDS = [
    (LETTER_DOC, ("start", 0), "coordinate"),
    (LETTER_DOC, ("start", 3), "coordinate"),
    (LETTER_DOC, ("network", "nodes", 1, 0), "coordinate"),
    (LETTER_DOC, ("network", "sigma"), "sigma"),
    (LETTER_DOC, ("dynamics", "dt"), "dt"),
    (LETTER_DOC, ("dynamics", "q"), "q"),
    (LETTER_DOC, ("nominal", "schedule", 0, "u", 1), "input"),
    (WAYPOINTS_DOC, ("nominal", "gain"), "gain"),
    (WAYPOINTS_DOC, ("nominal", "damping"), "gain"),
    (WAYPOINTS_DOC, ("nominal", "u_max"), "u_max"),
    (WAYPOINTS_DOC, ("nominal", "waypoints", 0, 1), "coordinate"),
    (LETTER_DOC, ("adversary", "prior_std", 2), "std"),
    (LETTER_DOC, ("adversary", "unknown_input_std"), "std"),
    (LETTER_DOC, ("adversary", "ess_threshold"), "fraction"),
    (LETTER_DOC, ("adversary", "roughening"), "std"),
    (LETTER_DOC, ("controller", "alpha"), "alpha"),
    (LETTER_DOC, ("controller", "d_max"), "d_max"),
    (LETTER_DOC, ("random", "mean", 0), "input"),
    (LETTER_DOC, ("random", "variance", 1), "variance"),
    (LETTER_DOC, ("monte_carlo", "self_localization_std"), "std"),
]


INT_FIELDS = [
    (LETTER_DOC, ("steps",), "steps"),
    (LETTER_DOC, ("monte_carlo", "runs"), "runs"),
    (LETTER_DOC, ("monte_carlo", "seed"), "seed"),
    (LETTER_DOC, ("adversary", "particles"), "particles"),
    (LETTER_DOC, ("nominal", "schedule", 1, "start"), "step"),
]


def _path_text(path: tuple) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else ("." if out else "") + key_text(part)
    return out


@st.composite
def out_of_range(draw):
    base, path, kind = draw(st.sampled_from(FLOAT_FIELDS))
    bound = checks.BOUNDS[kind]
    above = draw(st.floats(1.0001, 1e300)) * max(bound.hi, 1e-300)
    below = bound.lo - draw(st.floats(1e-3, 1e300)) * max(abs(bound.lo), 1.0)
    tiny = bound.lo * draw(st.floats(0, 0.999)) if bound.lo > 0 else below
    value = draw(st.sampled_from([above, below, tiny, -above]))
    assume_out = not bound.contains(value) and math.isfinite(value)
    return base, path, value, assume_out


@settings(max_examples=150)
@given(out_of_range())
def test_large_or_tiny_numbers_are_refused_naming_the_field(case):
    """Out-of-range floats (1e300 for dt, 1e-45 for sigma) were once accepted and overflowed or
    divided by zero deep in the rollout."""
    base, path, value, is_out = case
    doc = set_path(letter_doc(base), path, value)
    if not is_out:
        return
    with pytest.raises(ValidationError) as err:
        parse_scenario_data(doc)
    assert _path_text(path) in _problems(err.value), str(err.value)
    assert "\n" not in str(err.value)


@settings(max_examples=60)
@given(st.sampled_from(INT_FIELDS), st.sampled_from([-1, 0, 10**12, 10**400, -(10**30)]))
def test_integers_out_of_range_are_refused(field, value):
    """Huge or non-positive integers were once accepted and became MemoryErrors or empty runs."""
    base, path, kind = field
    if checks.BOUNDS[kind].contains(value):
        return
    with pytest.raises(ValidationError) as err:
        parse_scenario_data(set_path(letter_doc(base), path, value))
    assert _path_text(path) in _problems(err.value), str(err.value)
    assert len(str(err.value)) < 2000


NOT_NUMBERS = st.one_of(
    st.booleans(),
    st.text(max_size=4),
    st.sampled_from(["5", "1.0", "inf", "nan", "1e300"]),
    st.lists(st.integers(0, 3), min_size=1, max_size=2),
    st.dictionaries(st.sampled_from(["a", "b"]), st.integers(), min_size=1, max_size=1),
)


@settings(max_examples=150)
@given(st.sampled_from(FLOAT_FIELDS + INT_FIELDS), NOT_NUMBERS)
def test_booleans_and_strings_are_not_numbers(field, junk):
    """``true`` was once read as 1 and numeric strings as numbers (Python's bool is an int)."""
    base, path, _ = field
    if isinstance(junk, list) and path[-1] in ("sigma", "q"):  # a list is allowed there
        return
    with pytest.raises(ValidationError) as err:
        parse_scenario_data(set_path(letter_doc(base), path, junk))
    problem = _problems(err.value).get(_path_text(path))
    assert problem is not None, str(err.value)
    assert "must be a number" in problem.reason or "must be an integer" in problem.reason


@settings(max_examples=100)
@given(
    st.sampled_from(["", "network", "controller", "adversary", "monte_carlo"]),
    st.text(min_size=1, max_size=12).filter(lambda k: "\x00" not in k),
)
def test_unknown_keys_are_named_as_written_with_their_path(table, key):
    """An unknown key was once named without its table path, or as pydantic's alias."""
    from locsec.config.scenario import Scenario

    doc = letter_doc()
    known = doc if not table else doc[table]
    model = Scenario if not table else Scenario.model_fields[table].annotation
    fields = set(model.model_fields) | {f.alias for f in model.model_fields.values() if f.alias}
    if key in known or key in fields or key in ("name", "description"):
        return  # a real field (e.g. network.rii), not an unknown key
    known[key] = 1.0
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):
        return
    with pytest.raises(ValidationError) as err:
        parse_scenario(text)
    expected = (f"{table}." if table else "") + key_text(key)
    assert expected in _problems(err.value), str(err.value)
    assert "not a known field" in _problems(err.value)[expected].reason
    assert "\n" not in str(err.value) and "\r" not in str(err.value)


@settings(max_examples=25)
@given(
    st.integers(33, 4000),
    st.sampled_from([("[", "]"), ("{a = ", "}"), ("[{b = ", "}]")]),
)
def test_deep_nesting_is_one_error(depth, brackets):
    """Deeply nested arrays once hit Python's recursion limit inside the TOML parser (a
    traceback)."""
    opening, closing = brackets
    text = "x = " + opening * depth + "1" + closing * depth + "\n"
    with pytest.raises(ValidationError) as err:
        parse_scenario(text)
    assert err.value.field == "(file)" and "\n" not in str(err.value)


def test_deep_table_headers_are_one_error():
    """A header 3000 keys deep is valid TOML (tomllib reads it) but nests the document 3000
    tables deep, past what the recursive checks walk: one error naming the depth, no
    RecursionError."""
    text = "[" + ".".join(["a"] * 3000) + "]\nx = 1\n"
    with pytest.raises(ValidationError, match="levels deep"):
        parse_scenario(text)


WAYPOINT_MINIMAL = (
    "[network]\nnodes = [[5.0, 3.0]]\n[nominal]\nkind = 'waypoints'\n"
    "waypoints = [[1.0, 1.0]]\narrive_by = [5]\n"
)


MEANING = [  # files that would run with something other than what they say
    ("[network]\nnodes = [[5.0, 3.0]]\n[nominal]\nkind = 'schedule'\n", "nominal.schedule"),
    ("[network]\nnodes = [[5.0, 3.0]]\n[nominal]\n", "nominal.schedule"),
    (
        "[network]\nnodes = [[5.0, 3.0]]\n[nominal]\nschedule = [{start = 0, u = [1, 1]}]\n"
        "waypoints = [[1.0, 2.0]]\n",
        "nominal.waypoints",
    ),
    (
        "[network]\nnodes = [[5.0, 3.0]]\n[nominal]\nschedule = [{start = 0, u = [1, 1]}]\n"
        "gain = 2.0\n",
        "nominal.gain",
    ),
    (
        WAYPOINT_MINIMAL.replace("arrive_by = [5]", "arrive_by = [11]"),
        "nominal.arrive_by[0]",
    ),
    (WAYPOINT_MINIMAL + "u_max = 0.0\n", "nominal.u_max"),
    (WAYPOINT_MINIMAL + "schedule = [{start = 0, u = [1, 1]}]\n", "nominal.schedule"),
    ("[network]\nnodes = [[5.0, 3.0]]\n[controller]\nhorizon = 5\n", "controller.horizon"),
    (
        "[network]\nnodes = [[5.0, 3.0]]\n[controller]\nname = 'horizon'\n"
        "options = {horizon = true}\n",
        "controller.options.horizon",
    ),
    (
        "[network]\nnodes = [[5.0, 3.0]]\n[controller]\nname = 'horizon'\n"
        "options = {speed_max = 1e300}\n",
        "controller.options.speed_max",
    ),
    (
        "[network]\nnodes = [[5.0, 3.0]]\n[controller]\noptions = {colour = 1}\n",
        "controller.options.colour",
    ),
]


@pytest.mark.parametrize(("text", "field"), MEANING)
def test_files_mean_what_they_say(text, field):
    """Files that would run with something other than what they say (a table in the wrong place, a
    setting of another kind) were once accepted."""
    with pytest.raises(ValidationError) as err:
        parse_scenario(text)
    assert field in _problems(err.value), str(err.value)
    if field == "controller.horizon":
        assert "controller.options" in str(err.value)


def test_builtin_and_example_scenarios_still_validate():
    """The tightened checks must still accept every shipped scenario."""
    for path in ["letter", *sorted((ROOT / "scenarios").glob("*.toml"))]:
        if "sweep" in str(path):
            continue
        load_scenario(path)
    parse_scenario(WAYPOINT_MINIMAL)
