"""Same seed and settings: bit-identical result files across processes."""

from __future__ import annotations

import json

from conftest import cli_subprocess


def _reproduce(out):
    done = cli_subprocess(
        *("reproduce", "--runs", "6", "--particles", "100", "--out", out),
        *("--no-progress", "--no-figures"),
    )
    assert done.returncode == 0, done.stderr


def test_two_processes_write_identical_files(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    _reproduce(a)
    _reproduce(b)
    # Every file but timing.json (the wall time) is identical, bit for bit; the manifest too.
    names = {p.name for p in a.iterdir()} - {"timing.json"}
    assert names == {p.name for p in b.iterdir()} - {"timing.json"}
    assert {"fig2.csv", "fig3.csv", "summary.json", "manifest.json"} <= names
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert json.loads((a / "summary.json").read_text())["seed"] == 0


def test_outputs_stay_inside_the_folder(tmp_path):
    import pytest

    from locsec.errors import LocsecError
    from locsec.store import inside

    assert inside(tmp_path, "fig2.csv") == (tmp_path / "fig2.csv").resolve()
    for name in ("../escape.csv", "/etc/passwd", "a/../../b"):
        with pytest.raises(LocsecError):
            inside(tmp_path, name)
