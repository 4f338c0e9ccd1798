"""The README stays true: its Python example is a file that runs and prints what the README shows,
its set-up matches CI, and the reference's option tables (docs/reference.md) are the ones
generated from the code."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import docs_tables  # docs/docs_tables.py, loaded once there
from locsec import checks

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
REFERENCE = ROOT / "docs" / "reference.md"
EXAMPLE = ROOT / "examples" / "api_example.py"
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e[+-]?\d+)?")


def _section(title: str, path: Path = README) -> str:
    """The part of ``path`` under the heading ``title`` (any level), up to the next heading of
    the same or a higher level (lines inside code blocks are not headings)."""
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    start, level, fence = None, 0, False
    for i, line in enumerate(lines):
        if line.startswith("```"):
            fence = not fence
        heading = None if fence else re.match(r"(#+) (.*)\n", line)
        if heading and start is None and heading.group(2) == title:
            start, level = i, len(heading.group(1))
        elif heading and start is not None and len(heading.group(1)) <= level:
            return "".join(lines[start:i])
    assert start is not None, title
    return "".join(lines[start:])


def _blocks(text: str, lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```$", text, flags=re.S | re.M)


API = "5. The Python API, and your own controller"


def test_python_api_block_is_the_example_file() -> None:
    blocks = _blocks(_section(API), "python")
    assert blocks[0] == EXAMPLE.read_text(encoding="utf-8")


def _numbers_match(expected: str, actual: str) -> None:
    """Same text and the same numbers to the printed precision (one unit of the last digit)."""
    assert NUMBER.sub("#", expected) == NUMBER.sub("#", actual)
    for want, got in zip(NUMBER.findall(expected), NUMBER.findall(actual), strict=True):
        digits = len(want.partition(".")[2]) if "." in want and "e" not in want else 0
        assert float(got) == pytest.approx(float(want), abs=1.01 * 10.0**-digits), (want, got)


def test_example_runs_and_prints_what_the_readme_shows() -> None:
    done = subprocess.run(
        [sys.executable, str(EXAMPLE)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    shown = _blocks(_section(API), "text")
    assert "det J at the origin: 0.447059" in done.stdout  # 1225/4250 + 400/6800 + 2500/25000
    assert "psi = " in done.stdout and "chi = " in done.stdout
    _numbers_match(shown[0], done.stdout)


def test_option_tables_are_current() -> None:
    text = REFERENCE.read_text(encoding="utf-8")
    assert docs_tables.update_text(text) == text, (
        "the reference's option tables are out of date: "
        "run python docs/docs_tables.py docs/reference.md"
    )


def test_every_option_and_field_is_documented() -> None:
    assert docs_tables.undocumented() == []


def test_tables_name_every_field() -> None:
    from locsec.config.scenario import Scenario
    from locsec.control.optimal import OptimalController
    from locsec.studies.sweep import SweepSpec

    text = docs_tables.render()
    names = [f.name for f in dataclasses.fields(OptimalController) if f.name != "name"]
    names += list(SweepSpec.model_fields)
    models = [Scenario]
    while models:
        model = models.pop()
        for name, info in model.model_fields.items():
            sub = info.annotation
            if isinstance(sub, type) and hasattr(sub, "model_fields"):
                models.append(sub)  # a table of its own
            else:
                names.append(name)
    for name in set(names) - {"settings"}:
        assert f"| `{name}` |" in text, name


def test_parse_parameters_reads_numpydoc() -> None:
    doc = """Summary.

    Parameters
    ----------
    a, b : int
        Two limits,
        on two lines.
    c : float

    Returns
    -------
    d : float
        Not a parameter.
    """
    assert docs_tables.parse_parameters(doc) == {
        "a": "Two limits, on two lines.",
        "b": "Two limits, on two lines.",
        "c": "float",
    }


def test_docs_tables_check_command(tmp_path: Path) -> None:
    stale = tmp_path / "README.md"
    stale.write_text(
        f"intro\n{docs_tables.BEGIN}\nold\n{docs_tables.END}\nrest\n", encoding="utf-8"
    )
    assert docs_tables.main([str(stale), "--check"]) == 1
    assert docs_tables.main([str(stale)]) == 0
    assert docs_tables.main([str(stale), "--check"]) == 0
    text = stale.read_text(encoding="utf-8")
    assert text.startswith("intro\n") and text.endswith(f"{docs_tables.END}\nrest\n")


def test_setup_makes_a_venv_and_runs_the_ci_test_command() -> None:
    setup = _section("Set-up (two commands, fresh machine, Python ≥ 3.11)")
    commands = [b.strip() for b in _blocks(setup, "bash")]
    assert commands[0] == "python3 -m venv .venv && . .venv/bin/activate"
    assert commands[1].endswith("&& locsec reproduce")
    install, _, test_command = commands[2].partition(" && ")
    assert install == 'python -m pip install -e ".[test]"'
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert test_command in ci, f"CI does not run the README's test command {test_command!r}"
    assert any(line.strip() == install.replace("install", "install --quiet") for line in ci)


def test_readme_lists_the_limits_of_the_code():
    """The reference's table of limits once drifted from the bounds the code checks."""
    assert checks.readme_table() in (ROOT / "docs/reference.md").read_text(encoding="utf-8")


def test_readme_synopsis_lists_every_option_of_the_help():
    """The CLI guide's synopsis once missed options that ``--help`` lists (and listed gone ones)."""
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
