"""Never lose a result (issue 22): a command replaces an existing results folder only when that
folder was written by the same command for the same scenario source; otherwise it refuses on one
line naming --force and leaves every byte as it was; ``--force`` replaces it. ``run`` writes to
``results/<scenario file stem>/`` by default (a copy of letter.toml keeps ``name = "letter"``)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from conftest import cli_subprocess

ROOT = Path(__file__).resolve().parents[2]
FAST = ["--runs", "2", "--particles", "20", "--no-figures", "--no-progress"]


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.fixture
def work(tmp_path):
    shutil.copy(ROOT / "scenarios" / "letter.toml", tmp_path / "copy.toml")
    shutil.copy(ROOT / "scenarios" / "waypoints.toml", tmp_path / "other.toml")
    return tmp_path


def test_run_writes_under_the_file_stem_and_never_over_reproduce(work):
    assert cli_subprocess("reproduce", *FAST, cwd=work).returncode == 0
    kept = snapshot(work / "results" / "letter")
    done = cli_subprocess("run", "copy.toml", *FAST, cwd=work)
    assert done.returncode == 0, done.stderr
    assert (work / "results" / "copy" / "manifest.json").is_file()
    assert snapshot(work / "results" / "letter") == kept
    manifest = json.loads((work / "results" / "copy" / "manifest.json").read_text())
    assert manifest["origin"] == {"command": "run", "source": str(work / "copy.toml")}


@pytest.mark.parametrize(
    ("first", "second"),
    [
        (["reproduce"], ["run", "letter"]),  # another command, the same scenario
        (["run", "copy.toml"], ["run", "other.toml"]),  # the same command, another source
        (["run", "copy.toml"], ["compare", "copy.toml", "--controllers", "taylor"]),
    ],
)
def test_another_command_or_source_is_refused_and_leaves_the_bytes(work, first, second):
    out = ["--out", "res"]
    assert cli_subprocess(*first, *FAST, *out, cwd=work).returncode == 0
    kept = snapshot(work / "res")
    refused = cli_subprocess(*second, *FAST, *out, cwd=work)
    assert refused.returncode == 2
    assert refused.stderr.startswith("locsec: error: output folder res holds the results of")
    assert "--force" in refused.stderr and refused.stderr.count("\n") == 1
    assert snapshot(work / "res") == kept
    forced = cli_subprocess(*second, *FAST, *out, "--force", cwd=work)
    assert forced.returncode == 0, forced.stderr
    assert snapshot(work / "res") != kept


def test_the_same_command_and_source_replaces_its_own_results(work):
    out = ["--out", "res"]
    assert cli_subprocess("run", "copy.toml", *FAST, *out, cwd=work).returncode == 0
    again = cli_subprocess("run", str(work / "copy.toml"), *FAST, *out, "--seed", "1", cwd=work)
    assert again.returncode == 0, again.stderr  # the same file, by another path: the same source
    summary = json.loads((work / "res" / "summary.json").read_text())
    assert summary["seed"] == 1
