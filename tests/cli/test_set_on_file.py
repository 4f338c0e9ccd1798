"""``--set`` is applied to a scenario file's settings as written, before the one validation
(issue 24, item 2): it can repair a bad file, and a file's problems and the command line's are
named together, each by its source (``--set FIELD`` or the file's path). The same for a sweep's
``[set]`` over a bad base scenario, and ``--controller`` says which file options it drops."""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import pytest
import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

from locsec.cli import main
from locsec.cli.overrides import scenario_with_settings
from locsec.config.stages import overlaps
from locsec.errors import ValidationError

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "config"))
from test_all_problems import BASES, CATALOGUE, Mistake, _apply


def _lookup(data: dict, path: str) -> tuple[bool, object]:
    """``(found, value)`` of the dotted ``path`` in ``data`` (``name[i]`` a list entry)."""
    node: object = data
    for part in path.split("."):
        name, _, index = part.partition("[")
        if not isinstance(node, dict) or name not in node:
            return False, None
        node = node[name]
        if index:
            k = int(index.rstrip("]"))
            if not isinstance(node, list) or k >= len(node):
                return False, None
            node = node[k]
    return True, node


def _write(tmp: Path, data: dict, name: str = "s.toml") -> Path:
    path = tmp / name
    path.write_text(tomli_w.dumps(data))
    return path


def _as_settings(mistake: Mistake) -> list[tuple[str, object]]:
    return [(k, copy.deepcopy(v)) for k, v in mistake.updates.items()]


def _settable(mistake: Mistake) -> bool:
    """A mistake ``--set`` can give: its fields start with a scenario table or field."""
    return all(k.split(".")[0].split("[")[0] != "bogus" for k in mistake.updates)


def _repairable(base: str, mistake: Mistake) -> bool:
    """A mistake whose every field the base writes, so that ``--set`` can give its value back."""
    return all(_lookup(BASES[base], k)[0] for k in mistake.updates)


def _under(field: str, keys) -> bool:
    return any(field == k or field.startswith((k + ".", k + "[")) for k in keys)


@st.composite
def _split(draw):
    """A base, mistakes written in the file and others given by ``--set``, all independent."""
    base = draw(st.sampled_from(sorted(CATALOGUE)))
    chosen: list[Mistake] = []
    for m in draw(st.permutations(CATALOGUE[base])):
        if len(chosen) == draw(st.integers(2, 4)):
            break
        if all(not any(overlaps(a, b) for a in m.touches for b in n.touches) for n in chosen):
            chosen.append(m)
    cut = draw(st.integers(1, len(chosen) - 1))
    in_file, by_set = chosen[:cut], [m for m in chosen[cut:] if _settable(m)]
    return base, in_file, by_set


@settings(max_examples=40, deadline=None)
@given(_split())
def test_file_and_set_mistakes_are_named_together_each_by_its_source(tmp_path_factory, case):
    base, in_file, by_set = case
    data = copy.deepcopy(BASES[base])
    for m in in_file:
        _apply(data, m.updates)
    path = _write(tmp_path_factory.mktemp("f"), data)
    given_settings = [s for m in by_set for s in _as_settings(m)]
    with pytest.raises(ValidationError) as info:
        scenario_with_settings(str(path), given_settings)
    fields = [p.field.removeprefix(f"{path}: ") for p in info.value.problems]
    set_keys = [k for k, _ in given_settings]
    expected = {f for m in in_file for f in m.names}
    # A problem under a field the command line set is named by its option; one it causes in a
    # field the file wrote (a schedule beyond --set steps) is the file's.
    expected |= {(f"--set {f}" if _under(f, set_keys) else f) for m in by_set for f in m.names}
    assert set(fields) == expected
    file_named = [p.field for p in info.value.problems if p.field.startswith(f"{path}: ")]
    assert len(file_named) == (1 if any(not f.startswith("--set ") for f in fields) else 0)


@pytest.mark.parametrize(
    ("base", "mistake"),
    [(b, m) for b, ms in CATALOGUE.items() for m in ms if _repairable(b, m)],
    ids=lambda x: x if isinstance(x, str) else ",".join(x.updates),
)
def test_set_repairs_a_file_with_the_bases_own_values(tmp_path, base, mistake):
    data = copy.deepcopy(BASES[base])
    _apply(data, mistake.updates)
    path = _write(tmp_path, data)
    with pytest.raises(ValidationError):
        scenario_with_settings(str(path), [])
    repair = [(k, copy.deepcopy(_lookup(BASES[base], k)[1])) for k in mistake.updates]
    scenario, notes = scenario_with_settings(str(path), repair)
    assert notes == []
    expected, _ = scenario_with_settings(str(_write(tmp_path, BASES[base], "base.toml")), [])
    assert scenario == expected


def test_cli_validate_and_run_accept_a_file_set_repairs(tmp_path, capsys):
    data = copy.deepcopy(BASES["letter"])
    data["network"]["sigma"] = -1.0
    data["monte_carlo"] = {**data.get("monte_carlo", {}), "runs": 2}
    data["adversary"] = {**data.get("adversary", {}), "particles": 50}
    path = _write(tmp_path, data)
    assert main(["validate", str(path)]) == 2
    assert "network.sigma = -1.0" in capsys.readouterr().err
    assert main(["validate", str(path), "--set", "network.sigma=2"]) == 0
    out = tmp_path / "out"
    code = main(["run", str(path), "--set", "network.sigma=2", "--out", str(out), "--no-figures"])
    assert code == 0
    assert (out / "summary.json").exists()
    assert main(["validate", str(path), "--set", "dynamics.dt=-2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--set dynamics.dt = -2: must be" in err
    assert f"{path}: network.sigma = -1.0: must be" in err


def test_controller_option_drops_are_said(tmp_path, capsys):
    data = copy.deepcopy(BASES["letter"])
    data["controller"] = {"name": "horizon", "alpha": 1.0, "options": {"horizon": 3}}
    path = _write(tmp_path, data)
    scenario, notes = scenario_with_settings(str(path), [], controller="taylor")
    assert scenario.controller.name == "taylor" and scenario.controller.options == {}
    assert len(notes) == 1 and "controller.options = {horizon = 3}" in notes[0]
    assert "--controller taylor runs without them" in notes[0]
    # The same controller keeps its options and says nothing.
    scenario, notes = scenario_with_settings(str(path), [], controller="horizon")
    assert scenario.controller.options == {"horizon": 3} and notes == []
    # An option the other controller lacks is then the command line's problem, named so.
    with pytest.raises(ValidationError, match=r"--set controller\.options\.horizon = 3"):
        scenario_with_settings(str(path), [("controller.options.horizon", 3)], "taylor")


def _sweep(tmp: Path, base: dict, fixed: dict) -> Path:
    _write(tmp, base, "base.toml")
    sweep = {"scenario": "base.toml", "set": fixed, "grid": {"controller.alpha": [1.0, 2.0]}}
    return _write(tmp, sweep, "sweep.toml")


def test_a_sweeps_set_repairs_its_base_or_is_named_beside_it(tmp_path):
    from locsec.studies.sweep import load_sweep

    data = copy.deepcopy(BASES["letter"])
    data["network"]["sigma"] = -1.0
    sweep = load_sweep(_sweep(tmp_path, data, {"network.sigma": 2.0}))
    assert [p.network.sigma for p in sweep.points] == [2.0, 2.0]
    path = _sweep(tmp_path, data, {"dynamics.dt": -1.0})
    with pytest.raises(ValidationError) as info:
        load_sweep(path)
    text = str(info.value)
    assert "set: dynamics.dt = -1.0" in text
    assert f"{tmp_path / 'base.toml'}: network.sigma = -1.0" in text


def test_a_sweeps_command_line_set_is_named_as_such(tmp_path, capsys):
    data = copy.deepcopy(BASES["letter"])
    data["network"]["sigma"] = -1.0
    path = _sweep(tmp_path, data, {"dynamics.dt": -1.0})
    assert main(
        ["sweep", str(path), "--set", "adversary.particles=0", "--out", str(tmp_path / "o")]
    )
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("locsec: error: --set adversary.particles = 0: must be")
    assert f"{path}: set: dynamics.dt = -1.0" in err  # the file's [set], the file named once
    assert f"{tmp_path / 'base.toml'}: network.sigma = -1.0" in err


def _bad_sigma(tmp_path: Path, sigma: object = -1.0) -> Path:
    data = copy.deepcopy(BASES["letter"])
    data["network"]["sigma"] = sigma
    return _write(tmp_path, data, "bad.toml")


@pytest.mark.parametrize(
    ("given", "named"),
    [
        ([("foo.x", 1)], "--set foo.x = 1: 'foo' is not a scenario field"),
        ([("network.nodes[5]", 1)], "--set network.nodes[5] = 1: no such element"),
        ([("network.sigma.x", 1)], "--set network.sigma.x = 1: network.sigma is not a table"),
    ],
)
def test_a_set_that_cannot_be_assigned_is_named_beside_the_files_problems(tmp_path, given, named):
    path = _bad_sigma(tmp_path)
    with pytest.raises(ValidationError) as info:
        scenario_with_settings(str(path), [*given, ("bogus", 2), ("dynamics.dt", -2.0)])
    text = str(info.value)
    assert named in text and "--set bogus = 2" in text and "--set dynamics.dt = -2.0" in text
    assert f"{path}: network.sigma = -1.0" in text


def test_an_unknown_controller_is_named_beside_every_other_problem(tmp_path):
    data = copy.deepcopy(BASES["letter"])
    data["controller"] = 5  # not a table: the name is still checked
    path = _write(tmp_path, data)
    with pytest.raises(ValidationError) as info:
        scenario_with_settings(str(path), [("network.sigma", -3.0)], controller="nosuch")
    fields = [p.field for p in info.value.problems]
    assert fields[0] == "--controller" and "--set network.sigma" in fields
    assert any(f.startswith(f"{path}: controller") for f in fields)


def test_an_inline_table_owns_only_the_keys_it_names(tmp_path):
    path = _bad_sigma(tmp_path)
    with pytest.raises(ValidationError) as info:
        scenario_with_settings(str(path), [("network", {"nodes": [[5.0, 3.0], [5.0, 10.0]]})])
    assert [p.field for p in info.value.problems] == [f"{path}: network.sigma"]  # the file's


def test_a_problem_the_set_made_in_a_valid_file_names_the_set(tmp_path):
    data = copy.deepcopy(BASES["letter"])
    data["controller"] = {"name": "horizon", "alpha": 1.0, "options": {"terminal_radius": 1.0}}
    path = _write(tmp_path, data)
    scenario_with_settings(str(path), [])  # valid alone
    with pytest.raises(ValidationError) as info:
        scenario_with_settings(str(path), [("mission.arrive_within", 2.0)])
    first = info.value.problems[0].field
    assert first == f"{path} with --set mission.arrive_within: controller.options.terminal_radius"


def test_a_sweep_file_with_a_network_set_is_still_called_a_sweep_file(tmp_path):
    sweep = _sweep(tmp_path, BASES["letter"], {"monte_carlo.runs": 2})
    with pytest.raises(ValidationError, match="is a sweep file"):
        scenario_with_settings(str(sweep), [("network.sigma", 2.0)])


def test_an_inline_table_on_a_list_element_keeps_its_other_keys():
    scenario, _ = scenario_with_settings("letter", [("nominal.schedule[0]", {"start": 0})])
    assert scenario == scenario_with_settings("letter", [])[0]


def test_the_dropped_options_are_written_as_toml(tmp_path):
    data = copy.deepcopy(BASES["letter"])
    options = {"horizon": 3, "d_max": float("inf"), "objective": "posterior"}
    data["controller"] = {"name": "horizon", "alpha": 1.0, "options": options}
    path = _write(tmp_path, data)
    _, notes = scenario_with_settings(str(path), [], controller="taylor")
    assert 'controller.options = {horizon = 3, d_max = inf, objective = "posterior"}' in notes[0]


def test_a_set_value_beyond_pythons_integer_digits_is_one_short_line():
    import argparse

    from locsec.cli.overrides import setting

    with pytest.raises(argparse.ArgumentTypeError) as info:
        setting("steps=" + "9" * 5000)
    assert "not a TOML value" in str(info.value) and len(str(info.value)) < 400


def test_a_sweeps_set_of_a_list_element_and_the_command_lines_both_swept(tmp_path, capsys):
    from locsec.studies.sweep import load_sweep

    data = copy.deepcopy(BASES["letter"])
    path = _sweep(tmp_path, data, {"network.nodes[0]": [1.0, 1.0]})
    assert [p.network.nodes[0] for p in load_sweep(path).points] == [(1.0, 1.0)] * 2
    out = str(tmp_path / "o")
    assert main(["sweep", str(path), "--set", "controller.alpha=3", "--out", out]) == 2
    assert capsys.readouterr().err.startswith("locsec: error: --set controller.alpha = 3: is also")


def test_map_applies_controller_as_run_does(tmp_path, cli):
    data = copy.deepcopy(BASES["letter"])
    data["controller"] = {"name": "horizon", "alpha": 1.0, "options": {"horizon": 3}}
    path = _write(tmp_path, data)
    argv = ["map", path, "--controller", "taylor", "--out", tmp_path / "m.png", "--runs", "2"]
    code, out, err = cli(*argv, "--resolution", "12", "--particles", "30", "--no-progress")
    assert code == 0 and "taylor" in out
    assert err.startswith("locsec: warning: ") and "controller.options = {horizon = 3}" in err
