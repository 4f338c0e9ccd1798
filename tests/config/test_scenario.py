"""Scenario files: the built-in letter scenario, round trips, and one clear error per mistake."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

from locsec.config.scenario import Scenario, letter_scenario, load_scenario, parse_scenario
from locsec.errors import LocsecError, ValidationError

ROOT = Path(__file__).resolve().parents[2]

MINIMAL = "[network]\nnodes = [[5.0, 3.0], [5.0, 10.0]]\n"


def test_letter_file_is_the_builtin_scenario():
    assert load_scenario(ROOT / "scenarios" / "letter.toml") == letter_scenario()
    assert load_scenario("letter") == letter_scenario()


def test_letter_scenario_is_section_iv(letter):
    np.testing.assert_array_equal(letter.build_network().nodes, [[5, 3], [5, 10], [10, 10]])
    np.testing.assert_array_equal(letter.build_network().sigma, 1.0)
    np.testing.assert_allclose(letter.build_dynamics().q, 1e-4 * np.eye(4))
    policy = letter.build_policy()
    assert [policy.input_at(t).tolist() for t in (0, 5, 6, 9)] == [
        [0.5, 0.5],
        [0.5, 0.5],
        [0.9, -1.8],
        [0.9, -1.8],
    ]
    assert letter.steps == 10 and letter.monte_carlo.runs == 100
    assert letter.controller.d_max == np.inf
    assert letter.random.mean == (-0.5, 0.0) and letter.random.variance == (0.25, 0.01)


def test_round_trip(letter):
    assert parse_scenario(letter.to_toml()) == letter


def test_minimal_file_gets_defaults():
    s = parse_scenario(MINIMAL)
    assert s.adversary.particles == 2000 and s.adversary.filter == "rbpf"
    assert s.controller.name == "taylor"


def test_with_updates_validates(letter):
    assert letter.with_updates({"controller.alpha": 2.0}).controller.alpha == 2.0
    with pytest.raises(ValidationError, match=r"controller\.alpha"):
        letter.with_updates({"controller.alpha": -2.0})


# One row per mistake a user makes: (TOML text, field named in the message).
BAD = [
    ("steps = 3\n", "network"),  # missing table
    ("[network]\n", "network.nodes"),  # missing field
    (MINIMAL + "colour = 1\n", "network.colour"),  # unknown field
    (MINIMAL + "sigma = 'one'\n", "network.sigma"),  # wrong type
    (MINIMAL + "sigma = nan\n", "network.sigma"),  # NaN
    (MINIMAL + "sigma = [1.0, inf]\n", "network.sigma[1]"),  # infinite
    (MINIMAL + "sigma = [1.0, -1.0]\n", "network.sigma[1]"),  # negative variance
    (MINIMAL + "sigma = 0.0\n", "network.sigma"),  # zero variance
    ("[network]\nnodes = []\n", "network.nodes"),  # zero nodes
    ("[network]\nnodes = [[1.0, 2.0], [1.0, 2.0]]\n", "network.nodes[1]"),  # duplicated node
    ("[network]\nnodes = [[1.0, nan]]\n", "network.nodes[0][1]"),
    (MINIMAL + "[dynamics]\nq = [1e-4, 1e-4, -1e-4, 1e-4]\n", "dynamics.q"),  # Q not PSD
    (MINIMAL + "[dynamics]\nq = -1.0\n", "dynamics.q"),
    (MINIMAL + "[dynamics]\ndt = 0.0\n", "dynamics.dt"),  # non-positive period
    (MINIMAL + "[dynamics]\ndt = -1.0\n", "dynamics.dt"),
    (MINIMAL + "[monte_carlo]\nruns = 0\n", "monte_carlo.runs"),  # zero runs
    (MINIMAL + "[monte_carlo]\nruns = 2.5\n", "monte_carlo.runs"),
    (MINIMAL + "[monte_carlo]\nseed = -3\n", "monte_carlo.seed"),
    (MINIMAL + "[adversary]\nparticles = 0\n", "adversary.particles"),  # zero particles
    (MINIMAL + "[adversary]\nprior_std = [1.0, 1.0, -0.1, 0.1]\n", "adversary.prior_std[2]"),
    (MINIMAL + "[adversary]\ninput_knowledge = 'telepathy'\n", "adversary.input_knowledge"),
    (MINIMAL + "[controller]\nalpha = -1.0\n", "controller.alpha"),  # alpha < 0
    (MINIMAL + "[controller]\nd_max = nan\n", "controller.d_max"),
    (MINIMAL + "[controller]\nname = 'magic'\n", "controller.name"),  # unknown controller
    (
        MINIMAL + "[nominal]\nschedule = [{start = 2, u = [0.5, 0.5]}]\n",
        "nominal.schedule[0].start",
    ),  # schedule does not cover the horizon
    (
        MINIMAL + "[nominal]\nschedule = [{start = 0, u = [0.5, 0.5]}, {start = 20, u = [0, 0]}]\n",
        "nominal.schedule[1].start",
    ),
    (MINIMAL + "[nominal]\nkind = 'waypoints'\n", "nominal.waypoints"),
    ("steps = 0\n" + MINIMAL, "steps"),
    ("start = [0.0, 0.0]\n" + MINIMAL, "start"),
    (MINIMAL + "sigma = []\n", "network.sigma"),
    (MINIMAL + "sigma = [1.0, 1.0, 1.0]\n", "network.sigma"),
    ("[network\nnodes = 1\n", "(file)"),  # not TOML
]


@pytest.mark.parametrize(("text", "field"), BAD)
def test_bad_files_name_the_field(text, field):
    with pytest.raises(ValidationError) as err:
        parse_scenario(text)
    assert err.value.field == field, str(err.value)
    assert str(err.value).startswith(field)
    assert "\n" not in str(err.value)


def test_missing_file():
    with pytest.raises(LocsecError, match="no such scenario file"):
        load_scenario("/nonexistent/scenario.toml")


def test_file_errors_carry_the_path(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(MINIMAL + "[controller]\nalpha = -1.0\n")
    with pytest.raises(ValidationError, match=r"bad\.toml: controller\.alpha = -1\.0"):
        load_scenario(path)


# -- properties -----------------------------------------------------------------------------
finite = st.floats(-50, 50, allow_nan=False, allow_infinity=False)


@st.composite
def scenarios(draw):
    n = draw(st.integers(1, 6))
    nodes = draw(st.lists(st.tuples(finite, finite), min_size=n, max_size=n, unique=True))
    data = {
        "name": draw(st.text("abc_-", min_size=1, max_size=8)),
        "steps": draw(st.integers(1, 20)),
        "network": {"nodes": [list(q) for q in nodes], "sigma": draw(st.floats(0.01, 10))},
        "nominal": {"schedule": [{"start": 0, "u": [draw(finite), draw(finite)]}]},
        "controller": {
            "alpha": draw(st.floats(0, 10)),
            "d_max": draw(st.one_of(st.just(float("inf")), st.floats(0, 5))),
        },
        "adversary": {"particles": draw(st.integers(1, 5000))},
        "monte_carlo": {"runs": draw(st.integers(1, 500)), "seed": draw(st.integers(0, 2**31))},
    }
    return data


@settings(max_examples=60)
@given(scenarios())
def test_written_and_read_back_is_the_same(data):
    s = parse_scenario(tomli_w.dumps(data))
    assert parse_scenario(s.to_toml()) == s


@settings(max_examples=300)
@given(st.binary(max_size=300))
def test_fuzz_random_bytes(blob):
    try:
        parse_scenario(blob.decode("utf-8", errors="replace"))
    except ValidationError:
        pass


LETTER_DATA = tomllib.loads((ROOT / "scenarios" / "letter.toml").read_text())
JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 5),
    st.floats(allow_nan=True),
    st.text(max_size=5),
    st.lists(st.floats(), max_size=3),
)


@settings(max_examples=300)
@given(
    st.sampled_from(sorted(k for k, v in LETTER_DATA.items() if isinstance(v, dict))),
    st.data(),
    JUNK,
)
def test_fuzz_near_valid_files(table, data, junk):
    doc = {k: (dict(v) if isinstance(v, dict) else v) for k, v in LETTER_DATA.items()}
    key = data.draw(st.sampled_from([*sorted(doc[table]), "unknown_field"]))
    if junk is None:
        doc[table].pop(key, None)
    else:
        doc[table][key] = junk
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):
        return
    try:
        result = parse_scenario(text)
    except ValidationError:
        return
    assert isinstance(result, Scenario)


@pytest.mark.parametrize(("text", "field"), BAD)
def test_bad_files_through_the_cli(tmp_path, text, field, capsys):
    from locsec.cli import main

    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"locsec: error: {path}: {field}")
    assert err.count("\n") == 1 and "Traceback" not in err
