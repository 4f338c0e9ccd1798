"""An empty ``--out`` is refused on every command that writes a folder, never taken for the
default folder (root cause guarded: ``args.out or default`` read ``""`` as no option given, so
``sweep --out ""`` wrote to ``results/sweep-<stem>``)."""

from __future__ import annotations

import pytest

from conftest import ROOT


@pytest.mark.parametrize(
    "argv",
    [
        ["reproduce"],
        ["run", "letter"],
        ["compare", "letter"],
        ["sweep", str(ROOT / "scenarios" / "sweep_alpha.toml")],
        ["bound", "letter"],
    ],
)
def test_an_empty_out_is_refused_not_read_as_the_default(argv, cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = cli(*argv, "--out", "")
    assert (code, out) == (2, "")
    assert err == "locsec: error: --out: give a folder name\n"
    assert not (tmp_path / "results").exists()
