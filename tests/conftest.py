"""Shared fixtures: the letter's network and a few small random layouts."""

from __future__ import annotations

import copy
import importlib.util
import os
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from locsec.config.scenario import letter_scenario

# One hypothesis profile for every property test: no per-example deadline (the machines are shared
# and loaded, so a deadline is noise) and no "too slow" health check (each example runs NumPy
# batches on purpose). The examples per test stay each test's own choice (max_examples). The
# default profile draws the same examples every run (derandomize), so that CI cannot fail on a
# new draw; HYPOTHESIS_PROFILE=explore searches afresh each run (its finds become @example lines).
_RELAXED = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow]}
settings.register_profile("locsec", derandomize=True, **_RELAXED)
settings.register_profile("explore", **_RELAXED)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "locsec"))

#: The repository's root (the tests live in tests/<layer>/, one folder per package layer).
ROOT = Path(__file__).resolve().parent.parent


def _load_docs_tables():
    """docs/docs_tables.py, the reference's table tool (docs tooling, not in the package)."""
    spec = importlib.util.spec_from_file_location("docs_tables", ROOT / "docs" / "docs_tables.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


#: docs/docs_tables.py, loaded once for the tests that check the reference's tables.
docs_tables = _load_docs_tables()

#: Section IV of the letter.
LETTER_NODES = np.array([[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]])


@pytest.fixture(scope="session")
def letter():
    return letter_scenario()


@pytest.fixture(scope="session")
def letter_plant(letter):
    return letter.build_plant()


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


#: A small letter scenario (Section IV's nodes, 6 steps, 100 particles, 10 runs): the text the
#: scenario-file tests start from, with their own tables appended.
LETTER_TEXT = """
steps = 6
[network]
nodes = [[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]]
[nominal]
kind = "schedule"
schedule = [{start = 0, u = [0.5, 0.5]}]
[adversary]
particles = 100
[monte_carlo]
runs = 10
"""


@pytest.fixture
def scenario_file(tmp_path):
    """``scenario_file(extra="", name="s.toml")``: :data:`LETTER_TEXT` plus ``extra`` written to a
    file in the test's tmp folder; returns its path."""

    def write(extra: str = "", name: str = "s.toml") -> Path:
        path = tmp_path / name
        path.write_text(LETTER_TEXT + extra)
        return path

    return write


def traced_peak(fn) -> int:
    """The peak of the memory NumPy and Python allocate while ``fn()`` runs (tracemalloc):
    what a computation holds at once, independent of the process's other memory."""
    import tracemalloc

    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def run_cli(argv: list[str], capsys) -> tuple[int, str, str]:
    """Run ``locsec argv`` in this process: (exit code, stdout, stderr); a ``SystemExit``
    (argparse's
    ``--help``, say) is caught and its code returned."""
    from locsec.cli import main

    capsys.readouterr()  # what the test printed before is not the command's output
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.fixture
def cli(capsys):
    """``cli(*argv)``: the command line run in-process, see :func:`run_cli`."""
    return lambda *argv: run_cli(list(argv), capsys)


def cli_env(**extra: str) -> dict[str, str]:
    """The environment of a ``python -m locsec`` child: this one's, with PYTHONPATH kept (so the
    child imports the same source tree) and ``extra`` added."""
    env = {**os.environ, **extra}
    src = str(ROOT / "src")
    paths = env.get("PYTHONPATH", "").split(os.pathsep)
    if src not in paths:
        env["PYTHONPATH"] = os.pathsep.join([src, *filter(None, paths)])
    return env


def cli_subprocess(*argv, timeout: float = 300, env: dict | None = None, **kwargs):
    """Run ``python -m locsec argv`` in a child process (``kwargs`` go to :func:`subprocess.run`:
    ``cwd``, ``stdout``, ...); returns the ``CompletedProcess``, with standard output and error
    captured as text unless redirected, and no exception on a non-zero exit code."""
    import subprocess
    import sys

    kwargs.setdefault("stdout", subprocess.PIPE)
    kwargs.setdefault("stderr", subprocess.PIPE)
    return subprocess.run(
        [sys.executable, "-m", "locsec", *map(str, argv)],
        text=True,
        timeout=timeout,
        check=False,
        env=cli_env() if env is None else env,
        **kwargs,
    )


#: The letter's scenario file (scenarios/letter.toml) as a TOML document: read only, take a copy
#: with :func:`letter_doc` to edit it.
LETTER_DOC = tomllib.loads((ROOT / "scenarios" / "letter.toml").read_text())


def letter_doc(base: dict = LETTER_DOC) -> dict:
    """A deep copy of ``base`` (the letter's document unless given), free to edit."""
    return copy.deepcopy(base)


def set_path(doc: dict, path: tuple, value: object) -> dict:
    """Set ``doc[path]`` (keys and list indices), creating tables on the way."""
    node = doc
    for part in path[:-1]:
        node = node.setdefault(part, {}) if isinstance(part, str) else node[part]
    node[path[-1]] = value
    return doc


#: A four-step letter scenario with 20 particles and 2 runs (no controller table), and the same
#: with a taylor or a horizon controller at alpha = 1.
SMALL_TEXT = """\
name = "t"
steps = 4
start = [0.0, 0.0, 0.0, 0.0]

[network]
nodes = [[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]]

[nominal]
kind = "schedule"
schedule = [{start = 0, u = [0.5, 0.5]}]

[adversary]
particles = 20

[monte_carlo]
runs = 2
"""
TAYLOR_TEXT = SMALL_TEXT + '\n[controller]\nname = "taylor"\nalpha = 1.0\n'
HORIZON_TEXT = SMALL_TEXT + (
    '\n[controller]\nname = "horizon"\noptions = {horizon = 3, speed_max = 2.0}\nalpha = 1.0\n'
)


def folder_bytes(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative POSIX path -> bytes): to check it was not touched."""
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


@pytest.fixture
def validated(monkeypatch):
    """The scenarios validated, in order (as their settings): :meth:`Scenario.check` runs once
    per Scenario built from a file, the built-in letter or :meth:`Scenario.with_updates`."""
    from locsec.config import scenario as config

    seen: list[str] = []
    check = config.Scenario.check

    def counted(self):
        seen.append(repr(self.model_dump()))
        return check(self)

    monkeypatch.setattr(config.Scenario, "check", counted)
    return seen
