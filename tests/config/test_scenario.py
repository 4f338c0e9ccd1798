"""Scenario files: the built-in letter scenario, round trips, and one clear error per mistake."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import LETTER_TEXT, TAYLOR_TEXT
from locsec import checks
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
    # (not on the default start, the origin: a start on a node is refused)
    node = st.tuples(finite, finite).filter(lambda q: abs(q[0]) + abs(q[1]) > 1e-6)
    nodes = draw(st.lists(node, min_size=n, max_size=n, unique=True))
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


@pytest.mark.parametrize(
    "q",
    [
        "[[1.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]",
        "[[1.0, 0.0], [0.0, 1.0, 0.0, 0.0]]",
        "[1.0, 2.0]",
        "[1.0, [1.0, 1.0, 1.0, 1.0], 1.0, 1.0]",
    ],
)
def test_ragged_or_misshaped_q_is_refused_by_the_model(q):
    """A ragged or misshaped ``dynamics.q`` once passed the schema and failed in NumPy when the
    plant was built; the model refuses it naming ``dynamics.q``."""
    from locsec.config.scenario import parse_scenario

    with pytest.raises(ValidationError, match=r"dynamics\.q"):
        parse_scenario(TAYLOR_TEXT + f"\n[dynamics]\nq = {q}\n")


@pytest.mark.parametrize("q", ["2.0", "[1, 2, 3, 4]", "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]"])
def test_well_shaped_q_is_accepted(q):
    """The shapes ``dynamics.q`` allows (scalar, diagonal, full) stay accepted after the
    ragged-``q``
    fix."""
    from locsec.config.scenario import parse_scenario

    parse_scenario(TAYLOR_TEXT + f"\n[dynamics]\nq = {q}\n")


def test_scenario_file_with_a_byte_order_mark_is_accepted(tmp_path):
    """A UTF-8 file with a byte order mark (as some editors save) was once refused by the TOML
    parser."""
    from locsec.config.scenario import load_scenario

    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + TAYLOR_TEXT.encode())
    assert load_scenario(path).name == "t"


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ("\n[controller]\nalpha = 2.0\n", "controller: is given twice"),
        ("", "controller.alpha: is given twice"),
    ],
)
def test_key_given_twice_is_named(tmp_path, extra, field):
    """A key or table given twice was once a raw TOML decoder message without the field's path."""
    from locsec.config.scenario import load_scenario

    path = tmp_path / "twice.toml"
    text = (
        TAYLOR_TEXT + extra
        if extra
        else TAYLOR_TEXT.replace("alpha = 1.0", "alpha = 1.0\nalpha = 2.0")
    )
    path.write_text(text)
    with pytest.raises(ValidationError, match=field):
        load_scenario(path)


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


def test_a_range_sigma_beside_a_node_table_is_an_error_even_at_its_default():
    """``network.sigma`` beside a node table was once silently ignored when equal to its default
    (the check compared with the default, not with what the file wrote)."""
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
    """Options a bearing network cannot use (the IPOPT solver of the posterior objective) were once
    found only at run time; validation names them."""
    with pytest.raises(ValidationError, match=field.replace(".", r"\.")):
        parse_scenario(BEARING + extra)


def test_a_start_inside_a_keep_out_zone_is_refused():
    """0.3.0 warned after the run that the start was inside a keep-out zone; no safe path starts
    there, so the file is refused."""
    with pytest.raises(ValidationError, match="inside keep-out zone 0"):
        letter_scenario().with_updates({"safety.keep_out": [{"center": [0.0, 0.0], "radius": 1.0}]})


def _refused(extra: str) -> list[ValidationError]:
    with pytest.raises(ValidationError) as err:
        parse_scenario(LETTER_TEXT + extra)
    return err.value.problems


@pytest.mark.parametrize(
    ("zone", "margin", "refused"),
    [
        ("center = [1.2, 0.0]\nradius = 1.0", 0.5, True),  # 0.2 m away, margin 0.5
        ("center = [1.2, 0.0]\nradius = 1.0", 0.1, False),
        ("vertices = [[0.3, -1.0], [2.0, -1.0], [2.0, 1.0], [0.3, 1.0]]", 0.5, True),
    ],
)
def test_a_start_within_the_margin_is_refused(zone, margin, refused):
    """A start within ``safety.margin`` of a zone was once accepted; the barrier's guarantee needs
    h(p_0) = sd(p_0) - margin >= 0."""
    extra = f"[safety]\nmargin = {margin}\n[[safety.keep_out]]\n{zone}\n"
    if not refused:
        parse_scenario(LETTER_TEXT + extra)
        return
    problems = _refused(extra)
    assert [p.field for p in problems] == ["start"]
    assert "within safety.margin" in problems[0].reason


def test_api_arguments_of_the_scenario_are_checked():
    """Bad arguments to ``with_updates``, ``load_scenario`` and ``build_controller`` once failed
    with
    AttributeError or TypeError from deep inside."""
    from locsec.config.scenario import letter_scenario, load_scenario

    scenario = letter_scenario()
    for updates in ({3: 1.0}, {"a..b": 1.0}, [("steps", 3)]):
        with pytest.raises(ValidationError) as err:
            scenario.with_updates(updates)
        assert err.value.field == "updates"
    with pytest.raises(ValidationError) as err:
        load_scenario({"steps": 3})
    assert err.value.field == "path"
    with pytest.raises(ValidationError) as err:
        scenario.build_controller(name="horizon", samples=8)
    assert err.value.field == "controller.options.samples"


def test_another_controller_does_not_inherit_the_files_options():
    """``map --controller horizon`` on an "expected" file with samples = 32 was once refused
    (the file controller's options were given to the other controller)."""
    scenario = parse_scenario(
        LETTER_TEXT + '[controller]\nname = "expected"\noptions = {samples = 32}\n'
    )
    assert scenario.build_controller().samples == 32
    horizon = scenario.build_controller(name="horizon")
    assert horizon.samples == type(horizon)().samples and horizon.horizon == 5


def test_files_that_are_not_regular_or_too_large(tmp_path):
    """A FIFO or /dev/zero was once read forever, a huge file into memory, Latin-1 bytes as a
    UnicodeDecodeError, and a sweep file as a scenario with unknown keys."""
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * checks.MAX_FILE_BYTES + "\n")
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b"name = '\xe9'\n")
    cases = {
        fifo: "not a regular file",
        Path("/dev/zero"): "not a regular file",
        tmp_path: "is a folder",
        big: "more than the limit",
        latin: "not UTF-8",
        tmp_path / "missing.toml": "no such scenario file",
        ROOT / "scenarios" / "sweep_alpha.toml": "is a sweep file",
    }
    for path, words in cases.items():
        with pytest.raises(LocsecError, match=words):
            load_scenario(path)
    from locsec.studies.sweep import load_sweep

    with pytest.raises(LocsecError, match="is a scenario file"):
        load_sweep(ROOT / "scenarios" / "letter.toml")
    with pytest.raises(LocsecError, match="not a regular file"):
        load_sweep(fifo)


def test_with_updates_names_every_problem_of_its_fields():
    """An outside attack: a field that cannot be assigned (no such list element) hid the other
    fields' problems."""
    from locsec.config.scenario import letter_scenario

    with pytest.raises(ValidationError) as info:
        letter_scenario().with_updates(
            {"safety.keep_out[3].radius": 1.0, "network.bogus": 1, "controller.alpha": -1}
        )
    fields = [p.field for p in info.value.problems]
    assert fields == ["safety.keep_out[3].radius", "network.bogus", "controller.alpha"], fields
