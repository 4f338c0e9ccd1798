"""No silent wait while the results are written (issue 22, item 1): after the progress bar,
run, reproduce and compare say on stderr that they are writing files and figures; with
--no-progress they say nothing."""

from __future__ import annotations

import pytest

from locsec.cli import main


def _run(argv):
    try:
        return main(argv)
    except SystemExit as done:
        return done.code


@pytest.mark.parametrize("progress", [True, False])
def test_run_says_it_is_writing_the_figures(tmp_path, capsys, progress):
    argv = ["run", "letter", "--runs", "2", "--particles", "20", "--out", str(tmp_path / "r")]
    assert _run(argv + ([] if progress else ["--no-progress"])) in (0, None)
    err = capsys.readouterr().err
    said = "letter: writing the results files and figures (PNG and PDF) ..." in err
    assert said == progress, err
