"""A file with several independent mistakes is answered with every one of them, in one message,
and with nothing else (issue 24, item 2): every stage of the checks runs, a later stage skipping
only the fields an earlier one could not read (:mod:`locsec.config.stages`)."""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import LETTER_TEXT, letter_doc, set_path
from locsec.config.messages import key_text
from locsec.config.scenario import parse_scenario, parse_scenario_data
from locsec.config.stages import overlaps
from locsec.errors import ValidationError

ROOT = Path(__file__).resolve().parents[2]
BASES = {
    "letter": tomllib.loads((ROOT / "src/locsec/scenarios/letter.toml").read_text()),
    "mixed": tomllib.loads((ROOT / "scenarios/mixed.toml").read_text()),  # a node table
}


@dataclass(frozen=True)
class Mistake:
    """One mistake: the fields it sets, the fields the message must name, and the other fields
    whose values it relies on (a mistake is independent of another that sets none of them)."""

    updates: dict
    names: tuple[str, ...]
    reads: tuple[str, ...] = field(default=())

    @property
    def touches(self) -> tuple[str, ...]:
        return (*self.updates, *self.reads)


def _zone(center, radius=1.0):
    return [{"center": center, "radius": radius}]


_Q_NOT_PSD = [[1e-4, 1.0, 0, 0], [1.0, 1e-4, 0, 0], [0, 0, 1e-4, 0], [0, 0, 0, 1e-4]]

#: Mistakes valid in either base (every table but [network]).
COMMON = [
    # the top level
    Mistake({"steps": 0}, ("steps",)),
    Mistake({"start": [0.0, 0.0, 0.0]}, ("start",)),
    Mistake({"name": 3}, ("name",)),
    Mistake({"bogus": 1}, ("bogus",)),
    Mistake({"steps": 5}, ("nominal.schedule[1].start",), ("nominal.schedule",)),  # beyond T
    # [dynamics]
    Mistake({"dynamics.dt": 0.0}, ("dynamics.dt",)),
    Mistake({"dynamics.q": -1e-4}, ("dynamics.q",)),
    Mistake({"dynamics.q": _Q_NOT_PSD}, ("dynamics.q",)),
    Mistake({"dynamics.wheelbase": 1.0}, ("dynamics.wheelbase",), ("dynamics.kind",)),
    # [nominal]
    Mistake(
        {"nominal.schedule": [{"start": 1, "u": [0.5, 0.5]}]},
        ("nominal.schedule[0].start",),
        ("steps",),
    ),
    Mistake({"nominal.gain": 0.5}, ("nominal.gain",), ("nominal.kind",)),
    Mistake({"nominal.kind": "bogus"}, ("nominal.kind",), ("nominal", "dynamics.kind")),
    Mistake(  # a misspelt kind: its waypoint settings are not called unread by the schedule
        {
            "nominal.kind": "waypoint",
            "nominal.waypoints": [[10.0, 10.0]],
            "nominal.arrive_by": [8],
            "nominal.gain": 0.5,
        },
        ("nominal.kind",),
        ("nominal", "dynamics.kind", "steps"),
    ),
    # [adversary]
    Mistake({"adversary.particles": 0}, ("adversary.particles",)),
    Mistake({"adversary.prior_std": [-1.0, 1.0, 0.1, 0.1]}, ("adversary.prior_std[0]",)),
    Mistake({"adversary.filter": "kalman"}, ("adversary.filter",)),
    Mistake(
        {"adversary.roughening": 0.1, "adversary.ess_threshold": 0.0}, ("adversary.roughening",)
    ),
    # [controller]
    Mistake({"controller.alpha": -1.0}, ("controller.alpha",)),
    Mistake({"controller.d_max": -1.0}, ("controller.d_max",)),
    Mistake({"controller.options.bogus": 1}, ("controller.options.bogus",), ("controller.name",)),
    Mistake({"controller.options.horizon": 0}, ("controller.options.horizon",)),
    Mistake({"controller.worst_power": 2.0}, ("controller.worst_power",), ("controller.nodes",)),
    Mistake({"controller.name": "bogus"}, ("controller.name",), ("controller",)),
    Mistake(  # a misspelt name: its options are not called unknown to the default taylor
        {"controller.name": "horizn", "controller.options.horizon": 5},
        ("controller.name",),
        ("controller",),
    ),
    # [random]
    Mistake({"random.variance": [-1.0, 0.01]}, ("random.variance[0]",)),
    Mistake({"random.mean": [1e7, 0.0]}, ("random.mean[0]",)),
    # [monte_carlo]
    Mistake({"monte_carlo.runs": 0}, ("monte_carlo.runs",)),
    Mistake({"monte_carlo.seed": -1}, ("monte_carlo.seed",)),
    # [safety]
    Mistake({"safety.margin": 0.5}, ("safety.margin",), ("safety.keep_out",)),
    Mistake({"safety.speed_max": -1.0}, ("safety.speed_max",)),
    Mistake({"safety.sides": 2}, ("safety.sides",)),
    Mistake({"safety.keep_out": [{"center": [50.0, 50.0]}]}, ("safety.keep_out[0].radius",)),
    Mistake(  # a zone that cannot be read: its margin is not called unread
        {"safety.keep_out": [{"center": [50.0, 50.0]}], "safety.margin": 0.5},
        ("safety.keep_out[0].radius",),
    ),
    Mistake(  # a start inside a zone
        {"safety.keep_out": _zone([0.0, 0.0])}, ("start",), ("start", "safety.margin")
    ),
    # [mission]
    Mistake({"mission.arrive_within": 0.0}, ("mission.arrive_within",)),
    Mistake({"mission.goal": [1.0, 1.0]}, ("mission.goal",), ("mission.arrive_within",)),
    Mistake(  # an arrival radius that cannot be read: its goal is not called unread
        {"mission.arrive_within": 0.0, "mission.goal": [1.0, 1.0]}, ("mission.arrive_within",)
    ),
    Mistake(  # a misspelt robot: its mismatched adversary is not called unread
        {
            "dynamics.kind": "unicyle",
            "adversary.motion": "double_integrator",
            "adversary.input_knowledge": "none",
            "adversary.filter": "bootstrap",
        },
        ("dynamics.kind",),
        ("dynamics", "nominal", "adversary", "start", "controller", "safety"),
    ),
]

#: The range form's [network] (the letter).
RANGE = [
    Mistake({"network.sigma": -1.0}, ("network.sigma",)),
    Mistake({"network.nodes": [[5.0, 3.0], [5.0, 3.0], [10.0, 10.0]]}, ("network.nodes[1]",)),
    Mistake({"network.rii": -1.0}, ("network.rii",)),
    Mistake({"network.position_std": -1.0}, ("network.position_std",)),
    Mistake({"network.bogus": 1}, ("network.bogus",)),
    Mistake(  # node planning without uncertain nodes
        {"controller.nodes": "expected"},
        ("controller.nodes",),
        ("network", "controller.worst_power", "controller.node_draws"),
    ),
]

#: A node table's [network] (mixed.toml: range, bearing, RSS and a TDOA group of 3, 4).
TABLE = [
    Mistake({"network.node[0].sigma": 0.0}, ("network.node[0].sigma",)),
    Mistake({"network.node[0].d0": 1e7}, ("network.node[0].d0",)),
    Mistake({"network.node[0].exponent": 9.0}, ("network.node[0].exponent",), ("network.node[0]",)),
    Mistake({"network.node[1].sigma": 2.0}, ("network.node[1].sigma",), ("network.node[1].kind",)),
    Mistake({"network.node[1].d0": 2.0}, ("network.node[1].d0",), ("network.node[1].kind",)),
    Mistake({"network.node[2].sigma_db": -1.0}, ("network.node[2].sigma_db",)),
    Mistake({"network.node[2].p0_dbm": 1e4}, ("network.node[2].p0_dbm",)),
    Mistake(
        {"network.node[2].position": [5.0, 3.0]},
        ("network.node[2].position",),
        ("network.node[0].position",),
    ),
    Mistake(  # the TDOA group's reference moved to a bearing node: both members named
        {"network.node[3].reference": 1, "network.node[4].reference": 1},
        ("network.node[3].reference", "network.node[4].reference"),
        ("network.node[1].kind", "network.node[3]", "network.node[4]"),
    ),
    Mistake({"network.sigma": 1.0}, ("network.sigma",)),
    Mistake(  # candidates and a std on one node (and nothing about uncertain nodes besides)
        {"network.node[1].candidates": [[5.0, 11.0]], "network.node[1].position_std": 0.5},
        ("network.node[1].candidates",),
    ),
]

CATALOGUE = {"letter": COMMON + RANGE, "mixed": COMMON + TABLE}


def _apply(data: dict, updates: dict) -> None:
    for path, value in updates.items():
        node = data
        *parents, leaf = path.split(".")
        for part in parents:
            if "[" in part:
                name, index = part[:-1].split("[")
                node = node[name][int(index)]
            else:
                node = node.setdefault(part, {})
        node[leaf] = value


def _named(base: str, mistakes: list[Mistake]) -> list[str]:
    data = copy.deepcopy(BASES[base])
    for mistake in mistakes:
        _apply(data, mistake.updates)
    with pytest.raises(ValidationError) as info:
        parse_scenario_data(data)
    return [p.field for p in info.value.problems]


def _independent(mistakes: list[Mistake]) -> bool:
    return all(
        not any(overlaps(a, b) for a in m.touches for b in n.touches)
        for i, m in enumerate(mistakes)
        for n in mistakes[i + 1 :]
    )


def test_the_bases_are_valid():
    for data in BASES.values():
        parse_scenario_data(copy.deepcopy(data))


@pytest.mark.parametrize(
    ("base", "mistake"),
    [(base, m) for base, ms in CATALOGUE.items() for m in ms],
    ids=lambda x: x if isinstance(x, str) else ",".join(x.updates),
)
def test_each_mistake_alone_is_refused_naming_its_fields(base, mistake):
    assert sorted(_named(base, [mistake])) == sorted(mistake.names)


@st.composite
def _mistakes(draw):
    base = draw(st.sampled_from(sorted(CATALOGUE)))
    k = draw(st.integers(2, 5))
    chosen: list[Mistake] = []
    for m in draw(st.permutations(CATALOGUE[base])):
        if len(chosen) == k:
            break
        if _independent([*chosen, m]):
            chosen.append(m)
    return base, chosen


@settings(max_examples=100)
@given(_mistakes())
def test_k_independent_mistakes_are_all_named_and_nothing_else(case):
    base, mistakes = case
    named = _named(base, mistakes)
    expected = {f for m in mistakes for f in m.names}
    assert expected <= set(named), f"missing {expected - set(named)}"
    assert set(named) <= expected, f"false extras {set(named) - expected}"


def test_the_known_hidden_cases_are_named_together():
    # The cases: a bad alpha hid a negative q, a start in a zone, a schedule beyond
    # the mission; a bad sigma hid an unknown controller option.
    letter = {m.names[0]: m for m in CATALOGUE["letter"]}
    cases = [
        ["controller.alpha", "dynamics.q", "nominal.schedule[1].start"],
        ["network.sigma", "controller.options.bogus"],
        ["controller.alpha", "network.nodes[1]"],
        ["dynamics.dt", "start"],  # a start in a zone needs no dynamics to be refused
        ["safety.speed_max", "start"],  # nor a readable speed limit
    ]
    for fields in cases:
        assert sorted(_named("letter", [letter[f] for f in fields])) == sorted(fields)


def test_a_failed_uncertainty_is_not_called_known_nodes():
    # Candidates on one node, which also has a std: the refusal of the pair, and no claim that
    # "no node has position_std or candidates" for the node planning.
    data = copy.deepcopy(BASES["mixed"])
    _apply(
        data,
        {
            "network.node[1].candidates": [[5.0, 11.0]],
            "network.node[1].position_std": 0.5,
            "controller.nodes": "expected",
        },
    )
    with pytest.raises(ValidationError) as info:
        parse_scenario_data(data)
    assert [p.field for p in info.value.problems] == ["network.node[1].candidates"]


@pytest.mark.parametrize(
    ("updates", "message"),
    [
        # values echoed as the file wrote them, not as validated (4, not 4.0; -4, not a matrix)
        ({"start": [4, 0, 0]}, "start = [4, 0, 0]: must have 4 entries"),
        ({"dynamics.q": -4}, "dynamics.q = -4: has a negative variance"),
        ({"network.nodes": [[5, 3], [5, 3], [10, 10]]}, "network.nodes[1] = [5, 3]: duplicates"),
        # an empty node table is the table the user wrote
        ({"network": {"node": []}}, "network.node = []: needs at least one node"),
        # a list's least length is "at least"
        (
            {"network": {"node": [{"position": [1, 1], "sigma": 1.0, "candidates": []}]}},
            "network.node[0].candidates = []: must have at least 1 entry",
        ),
    ],
)
def test_messages_say_what_the_file_wrote(updates, message):
    data = copy.deepcopy(BASES["letter"])
    _apply(data, updates)
    with pytest.raises(ValidationError) as info:
        parse_scenario_data(data)
    assert str(info.value).startswith(message), str(info.value)


def test_every_bad_node_of_a_table_is_named():
    """0.3.0 stopped at the first bad node of a ``[[network.node]]`` table; every one is named."""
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


def test_nodes_that_differ_from_the_table_are_named_beside_the_tables_problems():
    """``nodes`` against the table's positions was a problem of the whole ``[network]``: the
    table's bad sigma and repeated position went unnamed until it was fixed."""
    text = """
[network]
nodes = [[1.0, 2.0], [3.0, 4.0]]
[[network.node]]
position = [5.0, 5.0]
sigma = -1.0
[[network.node]]
position = [5.0, 5.0]
sigma = 1.0
"""
    with pytest.raises(ValidationError) as err:
        parse_scenario(text)
    fields = [p.field for p in err.value.problems]
    assert fields == ["network.nodes", "network.node[0].sigma", "network.node[1].position"]
    assert "differ from the positions of [[network.node]]" in str(err.value)
    # The same positions in both: no problem of nodes.
    same = text.replace("[[1.0, 2.0], [3.0, 4.0]]", "[[5.0, 5.0], [5.0, 5.0]]")
    with pytest.raises(ValidationError) as err:
        parse_scenario(same)
    assert err.value.problems[0].field == "network.node[0].sigma"


def _refused(extra: str) -> list[ValidationError]:
    with pytest.raises(ValidationError) as err:
        parse_scenario(LETTER_TEXT + extra)
    return err.value.problems


def test_a_bad_option_type_is_said_once_and_not_as_a_traceback():
    """A bad option type was once a ValueError from float('abc'), and one bad belief was said
    twice."""
    problems = _refused(
        '[controller]\nname = "horizon"\noptions = {terminal_goal = [1.0, 0.0], '
        'terminal_radius = "abc", belief = 3}\n'
    )
    described = [p.describe() for p in problems]
    assert len(described) == len(set(described)) == 2, described
    assert {p.field for p in problems} == {
        "controller.options.terminal_radius",
        "controller.options.belief",
    }


def _problems(exc: ValidationError) -> dict[str, ValidationError]:
    return {p.field: p for p in exc.problems}


def _path_text(path: tuple) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else ("." if out else "") + key_text(part)
    return out


MISTAKES = [
    (("network", "sigma"), -1.0),
    (("dynamics", "dt"), 1e300),
    (("controller", "alpha"), True),
    (("adversary", "particles"), 0),
    (("random", "mean", 0), "x"),
    (("monte_carlo", "seed"), -3),
    (("start", 1), 1e200),
    (("network", "d max"), 0.5),
    (("float",), 3.0),
    (("monte_carlo", "self-localization"), 1),
]


@settings(max_examples=40)
@given(st.sets(st.integers(0, len(MISTAKES) - 1), min_size=2, max_size=len(MISTAKES)))
def test_every_problem_of_a_file_is_listed_on_one_line(chosen):
    """A file with several mistakes once reported only the first (pydantic stopped per table)."""
    doc = letter_doc()
    for k in chosen:
        set_path(doc, *MISTAKES[k])
    with pytest.raises(ValidationError) as err:
        parse_scenario_data(doc)
    message = str(err.value)
    assert "\n" not in message and "more problem" not in message
    for k in chosen:
        assert _path_text(MISTAKES[k][0]) in _problems(err.value), message


@pytest.mark.parametrize(
    ("text", "fields"),
    [
        (  # a non-PSD q beside a bad node: q was said twice (as floats and as written)
            "[dynamics]\nq = [[1,0,0,0],[0,1,0,0],[0,0,1,3],[0,0,3,1]]\n"
            "[[network.node]]\nposition = [5.0, 3.0]\nsigma = -1.0\n"
            "[[network.node]]\nposition = [5.0, 10.0]\nsigma = 1.0\n",
            ["network.node[0].sigma", "dynamics.q"],
        ),
        (  # a NaN sigma the schema refused was then also called missing
            "[[network.node]]\nposition = [5.0, 3.0]\nsigma = -1.0\n"
            '[[network.node]]\nposition = [12.0, 1.0]\nkind = "tdoa"\nsigma = 1.0\nreference = 1\n'
            '[[network.node]]\nposition = [14.0, 4.0]\nkind = "tdoa"\nsigma = nan\nreference = 1\n',
            ["network.node[2].sigma", "network.node[0].sigma"],
        ),
    ],
)
def test_each_problem_is_said_once_and_no_removed_field_is_called_missing(text, fields):
    """Root causes guarded: as_written kept each group's first problem with its others, so
    collect listed the others twice; a field the schema refused, removed to read the rest, was
    then reported missing by the node table's own check."""
    head = "steps = 3\n[nominal]\nschedule = [{ start = 0, u = [0.5, 0.5] }]\n"
    with pytest.raises(ValidationError) as info:
        parse_scenario_data(tomllib.loads(head + text))
    assert [p.field for p in info.value.problems] == fields


#: Ways a keep-out zone can be refused by the schema (its entry is removed alone), and the
#: field each is named by.
_BAD_ZONES = {
    "negative radius": ({"center": [0.0, 0.0], "radius": -1.0}, "radius"),
    "no radius": ({"center": [0.0, 0.0]}, "radius"),
    "bends inwards": (
        {"vertices": [[0.0, 0.0], [2.0, 0.0], [0.5, 0.5], [0.0, 2.0]]},
        "vertices",
    ),
}


@settings(max_examples=60, deadline=None)
@given(
    st.integers(2, 6).flatmap(
        lambda n: st.tuples(
            st.just(n),
            st.integers(0, n - 1),
            st.lists(st.sampled_from([None, *sorted(_BAD_ZONES)]), min_size=n, max_size=n),
            st.booleans(),
            st.booleans(),
        )
    )
)
def test_a_bad_zone_hides_no_other_zone_from_the_start_checks(case):
    """A start inside zone ``s`` (or moving into it) is refused naming zone ``s`` by its
    number in the file, whichever other zones are refused (each named by its own number),
    and with a refused margin too (inside a zone, or moving into it, needs no margin)."""
    _, s, kinds, moving, bad_margin = case
    kinds[s] = None
    zones = []
    for k, kind in enumerate(kinds):
        if kind is None:
            zones.append({"center": [30.0 + 10.0 * k, 30.0], "radius": 1.0})
        else:
            bad = copy.deepcopy(_BAD_ZONES[kind][0])
            for key in ("center", "vertices"):  # far from the start and the other zones
                if key in bad:
                    shift = np.array([30.0 + 10.0 * k, 60.0])
                    bad[key] = (np.asarray(bad[key]) + shift).tolist()
            zones.append(bad)
    data = copy.deepcopy(BASES["letter"])
    centre = zones[s]["center"]
    # moving: two metres short of the centre, at 2 m/s towards it (p_1 inside, dt = 1)
    data["start"] = [centre[0] - 2.0, centre[1], 2.0, 0.0] if moving else [*centre, 0.0, 0.0]
    data["safety"] = {"keep_out": zones} | ({"margin": -0.1} if bad_margin else {})
    with pytest.raises(ValidationError) as info:
        parse_scenario_data(data)
    problems = {p.field: p for p in info.value.problems}
    expected = {
        f"safety.keep_out[{k}].{_BAD_ZONES[kind][1]}"
        for k, kind in enumerate(kinds)
        if kind is not None
    } | ({"safety.margin"} if bad_margin else set())
    assert set(problems) == expected | {"start"}, str(info.value)
    assert f"keep-out zone {s} (safety.keep_out[{s}])" in problems["start"].reason


def test_a_refused_margin_is_not_replaced_by_the_default_in_the_start_checks():
    """0.05 m from a zone with a refused margin: the start checks take the margin 0 (what
    every margin needs), not the default 0.1 m, so the start is not called within it."""
    data = copy.deepcopy(BASES["letter"])
    data["safety"] = {"margin": -0.1, "keep_out": [{"center": [0.0, 1.05], "radius": 1.0}]}
    for start in ([0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.5, 0.0]):  # at rest, and moving along
        data["start"] = start
        with pytest.raises(ValidationError) as info:
            parse_scenario_data(data)
        assert [p.field for p in info.value.problems] == ["safety.margin"], str(info.value)
