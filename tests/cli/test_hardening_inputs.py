"""Bad inputs by class (issue 9): each class is refused at the boundary with one line naming the
field, through the loader (generated inputs) and through the CLI in real subprocesses."""

from __future__ import annotations

import copy
import math
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from locsec import checks, memory
from locsec import store as io
from locsec import studies as experiments
from locsec.config.messages import key_text
from locsec.config.scenario import load_scenario, parse_scenario, parse_scenario_data
from locsec.errors import LocsecError, ValidationError
from locsec.output import report
from locsec.studies import estimate

ROOT = Path(__file__).resolve().parents[2]
LETTER = tomllib.loads((ROOT / "scenarios" / "letter.toml").read_text())
WAYPOINTS = tomllib.loads((ROOT / "scenarios" / "waypoints.toml").read_text())


def fast(examples: int) -> settings:
    return settings(
        max_examples=examples, deadline=None, suppress_health_check=[HealthCheck.too_slow]
    )


def _doc(base: dict = LETTER) -> dict:
    return copy.deepcopy(base)


def _set(doc: dict, path: tuple, value: object) -> dict:
    """Set ``doc[path]`` (keys and list indices), creating tables on the way."""
    node = doc
    for part in path[:-1]:
        node = node.setdefault(part, {}) if isinstance(part, str) else node[part]
    node[path[-1]] = value
    return doc


def _problems(exc: ValidationError) -> dict[str, ValidationError]:
    return {p.field: p for p in exc.problems}


# Every float setting of a scenario: (base document, path in the file, bound kind).
FLOAT_FIELDS = [
    (LETTER, ("start", 0), "coordinate"),
    (LETTER, ("start", 3), "coordinate"),
    (LETTER, ("network", "nodes", 1, 0), "coordinate"),
    (LETTER, ("network", "sigma"), "sigma"),
    (LETTER, ("dynamics", "dt"), "dt"),
    (LETTER, ("dynamics", "q"), "q"),
    (LETTER, ("nominal", "schedule", 0, "u", 1), "input"),
    (WAYPOINTS, ("nominal", "gain"), "gain"),
    (WAYPOINTS, ("nominal", "damping"), "gain"),
    (WAYPOINTS, ("nominal", "u_max"), "u_max"),
    (WAYPOINTS, ("nominal", "waypoints", 0, 1), "coordinate"),
    (LETTER, ("adversary", "prior_std", 2), "std"),
    (LETTER, ("adversary", "unknown_input_std"), "std"),
    (LETTER, ("adversary", "ess_threshold"), "fraction"),
    (LETTER, ("adversary", "roughening"), "std"),
    (LETTER, ("controller", "alpha"), "alpha"),
    (LETTER, ("controller", "d_max"), "d_max"),
    (LETTER, ("random", "mean", 0), "input"),
    (LETTER, ("random", "variance", 1), "variance"),
    (LETTER, ("monte_carlo", "self_localization_std"), "std"),
]
INT_FIELDS = [
    (LETTER, ("steps",), "steps"),
    (LETTER, ("monte_carlo", "runs"), "runs"),
    (LETTER, ("monte_carlo", "seed"), "seed"),
    (LETTER, ("adversary", "particles"), "particles"),
    (LETTER, ("nominal", "schedule", 1, "start"), "step"),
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


@fast(150)
@given(out_of_range())
def test_large_or_tiny_numbers_are_refused_naming_the_field(case):
    base, path, value, is_out = case
    doc = _set(_doc(base), path, value)
    if not is_out:
        return
    with pytest.raises(ValidationError) as err:
        parse_scenario_data(doc)
    assert _path_text(path) in _problems(err.value), str(err.value)
    assert "\n" not in str(err.value)


@fast(60)
@given(st.sampled_from(INT_FIELDS), st.sampled_from([-1, 0, 10**12, 10**400, -(10**30)]))
def test_integers_out_of_range_are_refused(field, value):
    base, path, kind = field
    if checks.BOUNDS[kind].contains(value):
        return
    with pytest.raises(ValidationError) as err:
        parse_scenario_data(_set(_doc(base), path, value))
    assert _path_text(path) in _problems(err.value), str(err.value)
    assert len(str(err.value)) < 2000


NOT_NUMBERS = st.one_of(
    st.booleans(),
    st.text(max_size=4),
    st.sampled_from(["5", "1.0", "inf", "nan", "1e300"]),
    st.lists(st.integers(0, 3), min_size=1, max_size=2),
    st.dictionaries(st.sampled_from(["a", "b"]), st.integers(), min_size=1, max_size=1),
)


@fast(150)
@given(st.sampled_from(FLOAT_FIELDS + INT_FIELDS), NOT_NUMBERS)
def test_booleans_and_strings_are_not_numbers(field, junk):
    base, path, _ = field
    if isinstance(junk, list) and path[-1] in ("sigma", "q"):  # a list is allowed there
        return
    with pytest.raises(ValidationError) as err:
        parse_scenario_data(_set(_doc(base), path, junk))
    problem = _problems(err.value).get(_path_text(path))
    assert problem is not None, str(err.value)
    assert "must be a number" in problem.reason or "must be an integer" in problem.reason


@fast(100)
@given(
    st.sampled_from(["", "network", "controller", "adversary", "monte_carlo"]),
    st.text(min_size=1, max_size=12).filter(lambda k: "\x00" not in k),
)
def test_unknown_keys_are_named_as_written_with_their_path(table, key):
    from locsec.config.scenario import Scenario

    doc = _doc()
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


@fast(25)
@given(
    st.integers(33, 4000),
    st.sampled_from([("[", "]"), ("{a = ", "}"), ("[{b = ", "}]")]),
)
def test_deep_nesting_is_one_error(depth, brackets):
    opening, closing = brackets
    text = "x = " + opening * depth + "1" + closing * depth + "\n"
    with pytest.raises(ValidationError) as err:
        parse_scenario(text)
    assert err.value.field == "(file)" and "\n" not in str(err.value)


def test_deep_table_headers_are_one_error():
    text = "[" + ".".join(["a"] * 3000) + "]\nx = 1\n"
    with pytest.raises(ValidationError, match="levels deep"):
        parse_scenario(text)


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


@fast(40)
@given(st.sets(st.integers(0, len(MISTAKES) - 1), min_size=2, max_size=len(MISTAKES)))
def test_every_problem_of_a_file_is_listed_on_one_line(chosen):
    doc = _doc()
    for k in chosen:
        _set(doc, *MISTAKES[k])
    with pytest.raises(ValidationError) as err:
        parse_scenario_data(doc)
    message = str(err.value)
    assert "\n" not in message and "more problem" not in message
    for k in chosen:
        assert _path_text(MISTAKES[k][0]) in _problems(err.value), message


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
    with pytest.raises(ValidationError) as err:
        parse_scenario(text)
    assert field in _problems(err.value), str(err.value)
    if field == "controller.horizon":
        assert "controller.options" in str(err.value)


def test_builtin_and_example_scenarios_still_validate():
    for path in ["letter", *sorted((ROOT / "scenarios").glob("*.toml"))]:
        if "sweep" in str(path):
            continue
        load_scenario(path)
    parse_scenario(WAYPOINT_MINIMAL)


# -- files that are not small regular scenario files ---------------------------------------------
def test_files_that_are_not_regular_or_too_large(tmp_path):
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


def test_sweep_points_are_counted_before_they_are_built(tmp_path):
    from locsec.studies.sweep import load_sweep

    sweep = tmp_path / "huge.toml"
    grid = {
        "controller.alpha": [float(k) for k in range(100)],
        "monte_carlo.seed": list(range(100)),
        "adversary.particles": list(range(1, 101)),
    }
    sweep.write_text(tomli_w.dumps({"scenario": "letter", "grid": grid}))
    with pytest.raises(ValidationError, match=r"makes 1000000 points"):
        load_sweep(sweep)


# -- the scheduler address ------------------------------------------------------------------------
GOOD_SCHEDULERS = ["local", "127.0.0.1:8786", "tcp://scheduler:8786", "tls://a.b.c:1", "[::1]:8786"]
BAD_SCHEDULERS = ["", "tcp://", "tcp://:::", "host", "host:0", "host:99999", "http://h:1", "a b:1"]


@fast(200)
@given(st.one_of(st.text(max_size=30), st.sampled_from(GOOD_SCHEDULERS + BAD_SCHEDULERS)))
def test_scheduler_addresses_are_checked_before_connecting(text):
    import argparse

    from locsec.cli.options import scheduler

    try:
        value = scheduler(text)
    except argparse.ArgumentTypeError as exc:
        assert text not in GOOD_SCHEDULERS
        assert "\n" not in str(exc).replace(repr(text), "")
        return
    assert text not in BAD_SCHEDULERS
    assert value == text
    assert value == "local" or os.path.isfile(value) or re.search(r":\d{1,5}/?$", value)


# -- memory and work estimates ---------------------------------------------------------------
@fast(60)
@given(
    st.integers(1, 10**9),
    st.integers(1, 10**5),
    st.integers(1, 10**9),
    st.integers(1, 1000),
)
def test_memory_estimate_grows_with_the_request(runs, steps, particles, nodes):
    small = estimate.estimate_rollouts(3, runs, steps, particles, nodes)
    for bigger in (
        estimate.estimate_rollouts(3, runs * 2, steps, particles, nodes),
        estimate.estimate_rollouts(3, runs, steps * 2, particles, nodes),
        estimate.estimate_rollouts(3, runs, steps, particles, nodes * 2),
    ):
        assert bigger.memory >= small.memory
    assert estimate.estimate_rollouts(3, runs, steps, particles * 2, nodes).particle_steps > (
        small.particle_steps
    )
    # More particles may mean smaller chunks (simulate's particle budget), but never less than
    # one block of runs with all its particles, nor than the stored rollouts.
    block = min(runs, 10)
    assert small.memory >= block * particles * memory.PARTICLE_BYTES
    assert small.memory >= 3 * runs * (steps + 1) * estimate.RUN_STEP_BYTES


def test_memory_limit_refuses_and_can_be_raised():
    huge = estimate.estimate_rollouts(7, 10**9, 10, 8000, 3, what="run letter")
    with pytest.raises(LocsecError, match=r"run letter needs about .* GiB .* memory limit"):
        memory.check_memory(huge)
    small = estimate.estimate_rollouts(3, 10, 10, 100, 3)
    memory.check_memory(small)
    try:
        memory.set_memory_limit(1e-6)
        with pytest.raises(LocsecError, match="--max-memory"):
            memory.check_memory(small)
        memory.set_memory_limit(1e9)
        memory.check_memory(huge)
    finally:
        memory.set_memory_limit(None)


def test_memory_estimate_is_not_too_low():
    """The estimate is at least the arrays a rollout really keeps (measured)."""
    scenario = parse_scenario_data(_set(_doc(), ("monte_carlo", "runs"), 40))
    exp = experiments.run_experiment(scenario, None, (), particles=200)
    stored = sum(
        sum(getattr(r, a).nbytes for a in ("states", "nominal", "deltas", "estimates", "det_j"))
        for r in (exp.nominal, exp.random, *exp.secrecy.values())
    )
    guess = estimate.estimate_rollouts(3, 40, scenario.steps, 200, 3)
    assert guess.memory - memory.BASE_BYTES >= stored


# -- the last line: no NaN or infinity in a results file ------------------------------------------
NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf, np.float64("nan"), np.float32("inf")])
JSONISH = st.recursive(
    st.one_of(st.floats(-1e6, 1e6), st.integers(), st.text(max_size=3), st.none()),
    lambda inner: st.one_of(
        st.lists(inner, max_size=3), st.dictionaries(st.sampled_from("abc"), inner, max_size=3)
    ),
    max_leaves=12,
)


@fast(100)
@given(JSONISH, NON_FINITE, st.sampled_from(["psi", "mean_det_j", "x"]))
def test_results_with_nan_or_inf_are_never_written(tmp_path_factory, data, bad, key):
    folder = tmp_path_factory.mktemp("out")
    io.write_json(folder / "ok.json", {"data": data, "d_max": math.inf})
    with pytest.raises(io.NonFiniteResult, match=key):
        io.write_json(folder / "bad.json", {"data": data, key: [1.0, bad]})
    with pytest.raises(io.NonFiniteResult, match=key):
        io.write_csv(folder / "bad.csv", ["alpha", key], [[1.0, 2.0], [None, bad]])
    assert not (folder / "bad.json").exists() and not (folder / "bad.csv").exists()
    io.write_csv(folder / "ok.csv", ["alpha", "d_max"], [[None, math.inf]])


def test_an_experiment_with_nan_writes_no_folder(tmp_path):
    exp = experiments.run_experiment(
        parse_scenario_data(_set(_doc(), ("monte_carlo", "runs"), 10)), None, (), particles=50
    )
    exp.nominal.det_j[3, 4] = math.nan
    with pytest.raises(io.NonFiniteResult, match=r"summary\.json|fig2\.csv"):
        report.write_experiment(exp, tmp_path / "out", figures=False)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


@st.composite
def extreme_scenarios(draw):
    """Scenarios whose numbers sit at the corners of their bounds."""

    def corner(kind, typical):
        bound = checks.BOUNDS[kind]
        return draw(st.sampled_from([bound.lo, bound.hi, typical]))

    n = draw(st.integers(1, 3))
    nodes = [[corner("coordinate", 1.0 + k), corner("coordinate", 2.0 * k)] for k in range(n)]
    if len({tuple(q) for q in nodes}) < n:
        nodes = [[float(k), 3.0 * k] for k in range(n)]
    doc = {
        "steps": draw(st.integers(1, 4)),
        "start": [corner("coordinate", 0.0) for _ in range(4)],
        "network": {"nodes": nodes, "sigma": corner("sigma", 1.0)},
        "dynamics": {"dt": corner("dt", 1.0), "q": draw(st.sampled_from([0.0, 1e-4, 1e6]))},
        "adversary": {
            "particles": 16,
            "prior_std": [corner("std", 1.0)] * 4,
            "roughening": corner("std", 0.0),
            "input_knowledge": draw(st.sampled_from(["applied", "nominal", "none"])),
            "filter": draw(st.sampled_from(["rbpf", "bootstrap"])),
            "unknown_input_std": corner("std", 0.5),
        },
        "controller": {
            "name": draw(st.sampled_from(["taylor", "exact", "horizon"])),
            "alpha": corner("alpha", 1.0),
            "d_max": corner("d_max", math.inf),
        },
        "random": {"mean": [corner("input", 0.0)] * 2, "variance": [corner("variance", 0.1)] * 2},
        "monte_carlo": {"runs": 2, "self_localization_std": corner("std", 0.0)},
    }
    if doc["adversary"]["roughening"] != 0:  # roughening is a bootstrap-filter setting
        doc["adversary"]["filter"] = "bootstrap"
    if draw(st.booleans()):
        doc["nominal"] = {"schedule": [{"start": 0, "u": [corner("input", 0.5)] * 2}]}
    else:
        doc["nominal"] = {
            "kind": "waypoints",
            "waypoints": [[corner("coordinate", 5.0)] * 2],
            "arrive_by": [1],
            "gain": corner("gain", 0.3),
            "damping": corner("gain", 0.8),
            "u_max": corner("u_max", 2.0),
        }
    return doc


@fast(30)
@given(extreme_scenarios(), st.sampled_from([0.0, 1.0, 1e6]))
def test_numbers_within_the_bounds_give_finite_results(doc, alpha):
    scenario = parse_scenario_data(doc)
    exp = experiments.run_experiment(scenario, None, (alpha,))
    io.check_finite_rows("fig2.csv", experiments.FIG2_COLUMNS, exp.fig2_rows())
    io.check_finite_rows("fig3.csv", experiments.FIG3_COLUMNS, exp.fig3_rows())
    io.check_finite_data("summary.json", exp.findings())


# -- the README ------------------------------------------------------------------------------------
def test_readme_lists_the_limits_of_the_code():
    assert checks.readme_table() in (ROOT / "docs/reference.md").read_text(encoding="utf-8")


def test_readme_synopsis_lists_every_option_of_the_help():
    from locsec.cli.parser import build_parser

    page = (ROOT / "docs/guide/cli.md").read_text(encoding="utf-8")
    section = page.split("# Command line", 1)[1].split("```text", 1)[1].split("```", 1)[0]
    lines: dict[str, str] = {}
    current = ""
    for line in section.splitlines():
        words = line.split()
        if words[:1] == ["locsec"]:
            current = words[1] if len(words) > 1 and not words[1].startswith("[") else ""
        lines[current] = lines.get(current, "") + " " + line
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    commands = {"": parser, **sub.choices}
    for name, command in commands.items():
        shown = {
            opt
            for action in command._actions
            for opt in action.option_strings
            if opt.startswith("--") and opt != "--help"
        }
        listed = set(re.findall(r"--[a-z][a-z-]*", lines.get(name, "")))
        assert shown <= listed, (name, shown - listed)
        assert listed <= shown, (name, listed - shown)


# -- the CLI in real subprocesses --------------------------------------------------------------
def _write(folder: Path, name: str, text: str) -> str:
    path = folder / name
    path.write_text(text)
    return str(path)


def test_cli_bad_inputs_one_line_exit_2(tmp_path):
    minimal = "[network]\nnodes = [[5.0, 3.0], [5.0, 10.0]]\n"
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    huge_grid = tomli_w.dumps(
        {"scenario": "letter", "grid": {"controller.alpha": list(range(1000)), "a.b": [1] * 1000}}
    )
    cases = [  # (argv, words the one line must contain)
        (
            ["validate", _write(tmp_path, "a.toml", minimal + "[controller]\nalpha = 1e300\n")],
            "controller.alpha = 1e+300",
        ),
        (
            ["validate", _write(tmp_path, "b.toml", minimal + "[dynamics]\ndt = 1e300\n")],
            "dynamics.dt",
        ),
        (["validate", _write(tmp_path, "c.toml", minimal + "sigma = 1e-45\n")], "network.sigma"),
        (
            ["validate", _write(tmp_path, "d.toml", "start = [1e200, 0, 0, 0]\n" + minimal)],
            "start[0]",
        ),
        (
            ["validate", _write(tmp_path, "e.toml", minimal + '"d max" = 0.5\nfloat = 3.0\n')],
            'network."d max"',
        ),
        (["validate", _write(tmp_path, "f.toml", minimal + "sigma = true\n")], "not a boolean"),
        (
            ["validate", _write(tmp_path, "g.toml", "x = " + "[" * 3000 + "]" * 3000 + "\n")],
            "levels deep",
        ),
        (["validate", str(fifo)], "not a regular file"),
        (["validate", "/dev/zero"], "not a regular file"),
        (["validate", str(ROOT / "scenarios" / "sweep_alpha.toml")], "is a sweep file"),
        (["run", "letter", "--alphas", "1e300", "--no-progress"], "--alphas[0]"),
        (["run", "letter", "--runs", "1" + "0" * 400], "--runs"),
        (["run", "letter", "--particles", "1000000000"], "memory limit"),
        (["sweep", _write(tmp_path, "h.toml", huge_grid)], "points"),
        (["sweep", str(ROOT / "scenarios" / "letter.toml")], "is a scenario file"),
        (["sweep", "x.toml", "--scheduler", "tcp://:::"], "--scheduler"),
        (["reproduce", "--runs", "many"], "reproduce: --runs = 'many'"),
        (["validate", str(tmp_path / "new\nline.toml")], "no such scenario file"),
        ([], "no command"),
    ]
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "locsec", *argv],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=tmp_path,
        )
        for argv, _ in cases
    ]
    for (argv, words), proc in zip(cases, procs, strict=True):
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 2, (argv, err)
        assert err.count("\n") == 1 and err.startswith("locsec: error: "), (argv, err)
        assert "Traceback" not in err and "locsec: error: locsec" not in err, (argv, err)
        assert words in err, (argv, err)
        if not argv:
            assert "usage: locsec" in out


def test_cli_debug_after_the_command():
    proc = subprocess.run(
        [sys.executable, "-m", "locsec", "validate", "letter", "--debug"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0 and "OK" in proc.stdout and "needs about" in proc.stdout
