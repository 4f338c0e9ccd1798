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


def test_the_time_left_is_the_pace_measured_so_far(monkeypatch, capsys):
    """After k of n figures in t seconds, about t / k x (n - k) s are left; none is said before
    the first figure or after the last."""
    from types import SimpleNamespace

    from locsec.cli import common

    clock = [100.0]
    monkeypatch.setattr(common.time, "perf_counter", lambda: clock[0])
    pool = SimpleNamespace(progress=None, waiting=None)
    with common.writing(True, "run", True, pool):
        pool.waiting("paths", 1, 5)
        clock[0] += 4.0
        pool.progress("paths", 1, 5)  # 4 s a figure: 16 s for the 4 left
        clock[0] += 2.0
        pool.waiting("det_j", 2, 5)  # 6 s for 1: 24 s for the 4 left
        clock[0] += 2.0
        pool.progress("det_j", 2, 5)  # 8 s for 2: 12 s for the 3 left
        clock[0] += 9.0
        pool.progress("error", 5, 5)
    lines = capsys.readouterr().err.splitlines()[1:]
    assert lines == [
        "run: drawing figure 1 of 5 (paths) ...",
        "run: figure 1 of 5 written (paths), ~16 s left",
        "run: drawing figure 2 of 5 (det_j), ~24 s left ...",
        "run: figure 2 of 5 written (det_j), ~12 s left",
        "run: figure 5 of 5 written (error)",
    ]


def test_a_bar_whose_count_does_not_move_is_still_redrawn(monkeypatch, capsys):
    """One decision of an optimising controller can take seconds (a robot's horizon plan:
    9.7 s without a line before): the bar is redrawn every heartbeat while it is open, and
    not after it is closed; a disabled bar draws nothing."""
    import time

    from locsec.cli import common

    monkeypatch.setattr(common, "BAR_HEARTBEAT", 0.01)
    with common.progress_bar(10, True, "slow") as bar:
        bar.update(1)
        capsys.readouterr()
        time.sleep(0.5)  # about 50 heartbeats; 2 are asked for
    drawn = capsys.readouterr().err.count("slow:")
    assert drawn >= 2, drawn
    time.sleep(0.1)
    assert capsys.readouterr().err == ""  # the heartbeat stopped with the bar
    with common.progress_bar(10, False, "off"):
        time.sleep(0.1)
    assert capsys.readouterr().err == ""
