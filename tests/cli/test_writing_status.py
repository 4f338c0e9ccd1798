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


def test_a_figure_still_drawn_is_said_not_waited_for_in_silence(capsys):
    # The figure pool calls ``waiting`` at each heartbeat while a worker still draws.
    from types import SimpleNamespace

    from locsec.cli.common import writing

    pool = SimpleNamespace(progress=None, waiting=None)
    with writing(True, "compare", True, pool):
        pool.waiting("pareto", 1, 11)
        pool.waiting("pareto", 1, 11)
    assert pool.waiting is None and pool.progress is None  # unhooked after writing
    lines = capsys.readouterr().err.splitlines()
    assert lines[1:] == ["compare: drawing figure 1 of 11 (pareto) ..."] * 2
