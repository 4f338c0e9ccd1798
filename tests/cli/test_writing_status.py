"""No silent wait while the results are written (issue 22, item 1): after the progress bar,
run, reproduce and compare say on stderr that they are writing files and figures; with
--no-progress they say nothing."""

from __future__ import annotations

import pytest


@pytest.mark.parametrize("progress", [True, False])
def test_run_says_it_is_writing_the_figures(tmp_path, cli, progress):
    argv = ["run", "letter", "--runs", "2", "--particles", "20", "--out", str(tmp_path / "r")]
    code, _, err = cli(*argv, *([] if progress else ["--no-progress"]))
    assert code in (0, None)
    said = "letter: writing the results files and figures (PNG and PDF) ..." in err
    assert said == progress, err
