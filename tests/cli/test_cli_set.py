"""One consistent CLI (issue 22): ``--set FIELD=VALUE`` on every command that reads a scenario,
checked as the file is; ``run --controller/--alpha``; ``sweep --runs``; option choices that follow
from the settings' declarations."""

from __future__ import annotations

import argparse
import json
import textwrap
from pathlib import Path

import pytest

from locsec.cli import main, options
from locsec.cli.overrides import apply_settings, setting
from locsec.cli.parser import build_parser
from locsec.config.scenario import letter_scenario, load_scenario
from locsec.config.settings import SETTINGS
from locsec.errors import ValidationError

SMALL = ["--runs", "3", "--particles", "100", "--no-figures", "--no-progress"]
KEEP_OUT = str(Path(__file__).resolve().parents[2] / "scenarios" / "keep_out.toml")


@pytest.mark.parametrize(
    ("text", "field", "value"),
    [
        ("network.sigma=2", "network.sigma", 2),
        ("network.sigma=2.5", "network.sigma", 2.5),
        ('controller.options.objective="posterior"', "controller.options.objective", "posterior"),
        ("controller.options.objective=posterior", "controller.options.objective", "posterior"),
        ("start=[1, 2, 0, 0]", "start", [1, 2, 0, 0]),
        ('controller={alpha = 3, name = "exact"}', "controller", {"alpha": 3, "name": "exact"}),
        ("controller.name=pkg.mod:Class", "controller.name", "pkg.mod:Class"),
        ("safety.keep_out[0].radius=2", "safety.keep_out[0].radius", 2),
        ("mission.arrive_within=inf", "mission.arrive_within", float("inf")),
        ("safety.segments=false", "safety.segments", False),
    ],
)
def test_set_reads_a_toml_value_and_a_bare_word_as_a_string(text, field, value):
    assert setting(text) == (field, value)


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("network.sigma", "give FIELD=VALUE"),
        ("=2", "give FIELD=VALUE"),
        ("network..sigma=2", "not a dotted scenario field"),
        ("network.sigma=[1", "not a TOML value"),
        ("network.sigma=1\nsteps = 3", "give one TOML value"),
        ("name=two words", "not a TOML value"),
    ],
)
def test_set_refuses_what_is_not_field_equals_value(text, says):
    with pytest.raises(argparse.ArgumentTypeError, match=says):
        setting(text)


def test_set_applies_like_the_file():
    base = load_scenario(KEEP_OUT)
    got = apply_settings(base, [setting("network.sigma=2"), setting("safety.keep_out[0].radius=2")])
    assert got.network.sigma == 2.0
    zone = got.safety.keep_out[0]
    assert zone.radius == 2.0 and tuple(zone.center) == (5.0, 5.0)  # the rest of the zone kept
    assert got == base.with_updates({"network.sigma": 2.0}).with_updates(
        {"safety.keep_out": [{"center": [5.0, 5.0], "radius": 2.0}]}
    )
    # An inline table sets the keys it names; a later --set wins.
    given = ["controller.name=exact", "controller={alpha = 3}", "controller.alpha=4"]
    merged = apply_settings(letter_scenario(), [setting(g) for g in given])
    assert merged.controller.name == "exact" and merged.controller.alpha == 4.0


@pytest.mark.parametrize(
    ("given", "says"),
    [
        ("network.sigma=-1", "--set network.sigma = -1: must be in"),
        ("network.sigmaa=2", "--set network.sigmaa = 2: is not a known field of [network]"),
        ("nosuch.x=1", "--set nosuch.x = 1: 'nosuch' is not a scenario field"),
        ("controller.alpha=fast", "--set controller.alpha = 'fast': must be a number"),
        ("safety.keep_out[3].radius=2", "--set safety.keep_out[3].radius = 2: no such element"),
        ("steps.x=2", "--set steps.x = 2: steps is not a table"),
    ],
)
def test_a_bad_set_is_one_line_naming_the_field(given, says, capsys):
    assert main(["validate", KEEP_OUT, "--set", given]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"locsec: error: {says}"), err


#: Every command that reads a scenario, with what else it needs (``{out}``: a fresh path).
COMMANDS = {
    "reproduce": ["reproduce", "--out", "{out}"],
    "run": ["run", "letter", "--out", "{out}"],
    "compare": ["compare", "letter", "--out", "{out}"],
    "bound": ["bound", "letter", "--out", "{out}"],
    "validate": ["validate", "letter"],
    "map": ["map", "letter", "--out", "{out}.png"],
    "animate": ["animate", "letter", "--out", "{out}.gif"],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_scenario_command_takes_set_and_checks_it(command, tmp_path, capsys):
    out = str(tmp_path / "out")
    argv = [a.format(out=out) for a in COMMANDS[command]]
    assert main([*argv, "--set", "network.sigma=-1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--set network.sigma = -1: must be in" in err, err
    assert not list(tmp_path.iterdir())  # refused before anything was written


def test_sweep_takes_set_and_runs(tmp_path, capsys):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        textwrap.dedent(
            """
            scenario = "letter"
            [set]
            "adversary.particles" = 100
            [grid]
            "controller.alpha" = [1.0, 2.0]
            """
        )
    )
    out = tmp_path / "sw"
    bad = main(["sweep", str(sweep), "--set", "network.sigma=-1", "--out", str(out)])
    assert bad == 2 and "network.sigma = -1: must be in" in capsys.readouterr().err
    argv = ["sweep", str(sweep), "--set", "network.sigma=2", "--runs", "2", "--out", str(out)]
    assert main([*argv, "--no-progress"]) == 0, capsys.readouterr().err
    point = json.loads((out / "points" / "00001.json").read_text())["scenario"]
    assert point["network"]["sigma"] == 2.0 and point["monte_carlo"]["runs"] == 2
    assert point["controller"]["alpha"] == 2.0


def _fig2(folder):
    return (folder / "fig2.csv").read_bytes()


def test_run_with_set_equals_the_edited_file_and_records_it(tmp_path, capsys):
    edited = tmp_path / "edited.toml"
    edited.write_text(letter_scenario().with_updates({"network.sigma": 2.0}).to_toml())
    assert main(["run", str(edited), "--out", str(tmp_path / "file"), *SMALL]) == 0
    argv = ["run", "letter", "--set", "network.sigma=2", "--out", str(tmp_path / "set")]
    assert main([*argv, *SMALL]) == 0, capsys.readouterr().err
    assert _fig2(tmp_path / "set") == _fig2(tmp_path / "file")
    plain = tmp_path / "plain"
    assert main(["run", "letter", "--out", str(plain), *SMALL]) == 0
    assert _fig2(plain) != _fig2(tmp_path / "set")  # the field reached the study
    summary = json.loads((tmp_path / "set" / "summary.json").read_text())
    assert summary["set"] == {"network.sigma": 2}
    assert summary["scenario"]["network"]["sigma"] == 2.0


def test_run_controller_and_alpha(tmp_path, capsys):
    out = tmp_path / "o"
    argv = ["run", "letter", "--controller", "exact", "--alpha", "2", "--out", str(out)]
    assert main([*argv, *SMALL]) == 0, capsys.readouterr().err
    controller = json.loads((out / "summary.json").read_text())["scenario"]["controller"]
    assert controller["name"] == "exact" and controller["alpha"] == 2.0
    assert "exact α=2" in capsys.readouterr().out
    again = ["--out", str(tmp_path / "refused"), *SMALL]
    assert main(["run", "letter", "--controller", "nominal", "--alpha", "2", *again]) == 2
    assert "--alpha = 2.0: has no effect on the nominal controller" in capsys.readouterr().err
    assert main(["run", "letter", "--controller", "no_such", *again]) == 2
    assert "--controller = 'no_such': unknown controller" in capsys.readouterr().err


def _option(command, flag):
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return next((a for a in sub.choices[command]._actions if flag in a.option_strings), None)


def test_run_map_and_animate_share_the_controller_options():
    for flag in ("--controller", "--alpha"):
        ours = [_option(c, flag) for c in ("run", "map", "animate")]
        assert all(a is not None for a in ours)
        assert len({(a.help, a.type, a.default) for a in ours}) == 1
    assert _option("sweep", "--runs") is not None
    for command in ("reproduce", "run", "compare", "sweep", "bound", "validate", "map"):
        assert _option(command, "--set") is not None, command


def test_offered_choices_follow_the_declarations(monkeypatch, capsys):
    from locsec.adversary import kernels

    for command in ("reproduce", "run", "compare"):
        assert _option(command, "--filter").choices == SETTINGS["adversary.filter"].choices
    monkeypatch.setattr(kernels, "available", lambda: True)
    assert _option("run", "--kernel").choices == SETTINGS["adversary.kernel"].choices
    # Without numba the synopsis does not offer it, and asking for it says why (one line).
    monkeypatch.setattr(kernels, "available", lambda: False)
    kernel = _option("run", "--kernel")
    assert "numba" not in kernel.choices and set(kernel.choices) < set(
        SETTINGS["adversary.kernel"].choices
    )
    assert options.kernels_missing() == {"numba": "needs numba (the 'fast' extra)"}
    assert main(["run", "letter", "--kernel", "numba", "--out", "unused"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--kernel = 'numba': needs numba" in err


def test_the_api_error_for_a_bad_set_is_a_validation_error():
    with pytest.raises(ValidationError) as info:
        apply_settings(letter_scenario(), [("network.sigma", -1)])
    assert info.value.field == "--set network.sigma"


@pytest.mark.parametrize(
    ("argv", "module", "name"),
    [
        (["compare", "letter", "--objectives", "nope"], "locsec.studies.compare", "OBJECTIVES"),
        (["compare", "letter", "--adversaries", "nope"], "locsec.studies.compare", "ADVERSARIES"),
        (["bound", "letter", "--targets", "nope"], "locsec.studies.bound", "TARGETS"),
    ],
)
def test_listed_choices_are_read_from_their_declaration(argv, module, name, monkeypatch, capsys):
    import importlib

    declared = (*getattr(importlib.import_module(module), name), "declared_here")
    monkeypatch.setattr(importlib.import_module(module), name, declared)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.rstrip().endswith("= 'nope': must be one of " + ", ".join(declared)), err


def test_a_run_with_other_set_fields_does_not_replace_the_results(tmp_path, capsys):
    out = tmp_path / "o"
    plain = ["run", "letter", "--out", str(out), *SMALL]
    assert main(plain) == 0
    before = _fig2(out)
    assert main([*plain, "--set", "network.sigma=2"]) == 2
    err = capsys.readouterr().err
    assert "with --set network.sigma=2" in err and "--force" in err, err
    assert _fig2(out) == before  # untouched
    assert main([*plain, "--set", "network.sigma=2", "--force"]) == 0
    changed = _fig2(out)
    assert changed != before
    assert main([*plain, "--set", "network.sigma=2"]) == 0  # the same --set: replaced
    origin = json.loads((out / "manifest.json").read_text())["origin"]
    assert origin["source"] == "letter with --set network.sigma=2"
