"""Sweeps: identical tables serial / processes / Dask, resume after a real kill, no mixing."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from locsec.cli import main
from locsec.errors import LocsecError, ValidationError
from locsec.sweep import load_sweep, run_sweep

SMALL = """
scenario = "letter"
[set]
"monte_carlo.runs" = 4
"adversary.particles" = 50
[grid]
"controller.name" = ["taylor", "exact"]
"controller.alpha" = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0]
"monte_carlo.seed" = [0, 1]
"""


def _write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _table(path: Path) -> list[list[str]]:
    with open(path) as fh:
        return list(csv.reader(fh))


def test_forty_points_identical_serial_processes_dask(tmp_path):
    sweep = load_sweep(_write(tmp_path, SMALL))
    assert len(sweep.points) == 40
    serial, n = run_sweep(sweep, tmp_path / "serial")
    assert n == 40
    procs, _ = run_sweep(sweep, tmp_path / "procs", workers=2)
    dask, _ = run_sweep(sweep, tmp_path / "dask", workers=2, scheduler="local")
    assert _table(serial) == _table(procs) == _table(dask)
    rows = _table(serial)
    assert rows[0][:4] == ["point", "controller.name", "controller.alpha", "monte_carlo.seed"]
    assert len(rows) == 41


def test_rerun_computes_nothing_and_refuses_other_settings(tmp_path):
    sweep = load_sweep(_write(tmp_path, SMALL))
    out = tmp_path / "out"
    run_sweep(sweep, out)
    _, again = run_sweep(sweep, out)
    assert again == 0
    other = load_sweep(_write(tmp_path, SMALL.replace("= 4\n", "= 5\n"), "other.toml"))
    with pytest.raises(LocsecError, match="other settings"):
        run_sweep(other, out)


SLOW = """
scenario = "letter"
[set]
"monte_carlo.runs" = 20
"adversary.particles" = 3000
[grid]
"controller.alpha" = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0]
"""


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])
def test_killed_sweep_resumes_without_losing_or_redoing_points(tmp_path, sig):
    spec = _write(tmp_path, SLOW)
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "locsec", "sweep", str(spec), "--out", str(out), "--no-progress"],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "points").glob("*.json"))) < 3:
        time.sleep(0.05)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    if sig == signal.SIGINT:
        assert proc.returncode == 130 and "resume" in err
    finished = sorted((out / "points").glob("*.json"))
    assert 3 <= len(finished) < 12, "the sweep should have been stopped mid-way"
    stamps = {p.name: p.stat().st_mtime_ns for p in finished}
    sweep = load_sweep(spec)
    table, computed = run_sweep(sweep, out)
    assert computed == 12 - len(finished)
    assert {p.name: p.stat().st_mtime_ns for p in finished} == stamps  # not recomputed
    reference, _ = run_sweep(sweep, tmp_path / "uninterrupted")
    assert _table(table) == _table(reference)
    assert not list(out.rglob("*.tmp"))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('scenario = "letter"\n[grid]\n"controller.alpha" = []\n', "grid.controller.alpha"),
        (
            'scenario = "letter"\n[grid]\n"controller.alpha" = [1.0, -2.0]\n',
            "grid point 1: controller.alpha",
        ),
        ('scenario = "letter"\n[grid]\n"controller.name" = ["nope"]\n', "controller.name"),
        ('scenario = "missing.toml"\n', "no such scenario file"),
        ('scenario = "letter"\ncolour = 3\n', "colour"),
        ('scenario = "letter"\n[set]\n"adversary.particles" = 0\n', "set: adversary.particles"),
    ],
)
def test_bad_sweep_files(tmp_path, text, message, capsys):
    path = _write(tmp_path, text)
    with pytest.raises((ValidationError, LocsecError), match=message):
        load_sweep(path)
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("locsec: error:") and err.count("\n") == 1
