"""Figures drawn in forked workers (locsec.output.figure_pool): the same bytes as drawn here."""

from __future__ import annotations

import os
import signal

import pytest

from locsec import studies as experiments
from locsec.config.scenario import letter_scenario
from locsec.output import report
from locsec.output.figure_pool import FigurePool

pytestmark = pytest.mark.skipif(
    not hasattr(os, "fork"), reason="the workers are forked (no fork here: drawn in-process)"
)


@pytest.fixture(scope="module")
def small():
    return experiments.run_experiment(letter_scenario(), (1.0,), (1.0, 2.0), runs=3, particles=32)


def _files(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_workers_write_the_bytes_drawn_here(small, tmp_path):
    here, there = tmp_path / "here", tmp_path / "there"
    report._write_figures(small, here)  # in this process, plotting.save
    with FigurePool(workers=2) as pool:
        assert pool.parallel
        pool.submit(report.experiment_figures(small))
        seen: list[str] = []
        paths = pool.write(there, on_figure=seen.append)
    assert seen == ["fig2a", "fig2b", "error", "fig3"]  # in the order queued
    assert [p.name for p in paths] == [f"{s}.{e}" for s in seen for e in ("png", "pdf")]
    assert _files(there) == _files(here)
    assert len(_files(here)) == 8


def test_a_dead_worker_is_replaced_by_drawing_here(small, tmp_path):
    with FigurePool(workers=1) as pool:
        pool.submit(report.experiment_figures(small)[:1])
        pool.write(tmp_path / "warm")  # the worker is up
        for process in list(pool._executor._processes.values()):
            os.kill(process.pid, signal.SIGKILL)
            process.join()
        pool.submit(report.experiment_figures(small)[3:])
        paths = pool.write(tmp_path / "after")
    assert [p.name for p in paths] == ["fig3.png", "fig3.pdf"]
    report._write_figures(small, tmp_path / "here")
    assert (tmp_path / "after/fig3.png").read_bytes() == (tmp_path / "here/fig3.png").read_bytes()


def test_a_figure_whose_worker_died_is_drawn_here(small, tmp_path):
    from concurrent.futures import Future
    from concurrent.futures.process import BrokenProcessPool

    pool = FigurePool(workers=0)
    job = report.experiment_figures(small)[3]
    pool._jobs[job.stem] = job
    died: Future = Future()
    died.set_exception(BrokenProcessPool("killed"))
    pool._futures[job.stem] = died  # as the pool leaves a queued figure when its worker dies
    assert [p.name for p in pool.write(tmp_path)] == ["fig3.png", "fig3.pdf"]


def test_no_workers_draws_here_on_write(small, tmp_path):
    pool = FigurePool(workers=0)
    assert not pool.parallel
    pool.submit(report.experiment_figures(small)[3:])
    assert not list(tmp_path.iterdir())  # nothing drawn before write
    assert [p.name for p in pool.write(tmp_path)] == ["fig3.png", "fig3.pdf"]
    pool.close()


def test_the_cli_with_workers_writes_the_same_results(tmp_path, capsys):
    from locsec.cli import main

    argv = ["reproduce", "--runs", "2", "--particles", "24", "--no-progress"]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    exp = experiments.reproduce(runs=2, particles=24)
    report.write_experiment(exp, tmp_path / "b", origin=None)  # drawn here
    a, b = _files(tmp_path / "a"), _files(tmp_path / "b")
    for name in ("fig2a.png", "fig2b.pdf", "error.png", "fig3.pdf", "fig2.csv"):
        assert a[name] == b[name], name
    capsys.readouterr()


def test_writing_says_each_figure_as_it_is_written(tmp_path, capsys):
    from locsec.cli import main

    argv = ["reproduce", "--runs", "2", "--particles", "24", "--out", str(tmp_path / "a")]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "reproduce: writing the results files and figures (PNG and PDF) ..." in err
    assert "reproduce: figure 4 of 4 written (fig3)" in err  # the last is always said
    assert main([*argv, "--no-progress"]) == 0
    assert "written" not in capsys.readouterr().err


def test_a_figure_still_drawn_is_said_at_each_heartbeat(small, tmp_path, monkeypatch):
    # Root cause: compare sat silent for 14 s while the workers drew its first figure.
    from locsec.output import figure_pool

    monkeypatch.setattr(figure_pool, "HEARTBEAT", 0.01)
    events: list[tuple[str, str, int, int]] = []
    with FigurePool(workers=2) as pool:
        pool.waiting = lambda stem, k, n: events.append(("drawing", stem, k, n))
        pool.progress = lambda stem, k, n: events.append(("written", stem, k, n))
        pool.submit(report.experiment_figures(small))
        pool.write(tmp_path)
    assert events[0][:3] == ("drawing", "fig2a", 1)  # the first is awaited, and said
    written = [e for e in events if e[0] == "written"]
    assert [e[1] for e in written] == ["fig2a", "fig2b", "error", "fig3"]
    for drawing in (e for e in events if e[0] == "drawing"):
        # said only while that figure is awaited: before it is written, after the one before
        k = drawing[2]
        assert events.index(drawing) < events.index(written[k - 1])
        assert k == 1 or events.index(drawing) > events.index(written[k - 2])


def test_a_figure_past_its_deadline_is_drawn_here(small, tmp_path, monkeypatch):
    # Review: a worker that hangs (not dead) would be awaited for ever; past the deadline the
    # workers are stopped and the figure is drawn in this process, the same bytes.
    from locsec.output import figure_pool

    monkeypatch.setattr(figure_pool, "HEARTBEAT", 0.001)
    monkeypatch.setattr(figure_pool, "FIGURE_DEADLINE", 0.0)
    with FigurePool(workers=1) as pool:
        pool.submit(report.experiment_figures(small))
        paths = pool.write(tmp_path / "late")
        assert not pool.parallel  # stopped
    assert len(paths) == 8
    report._write_figures(small, tmp_path / "here")
    assert _files(tmp_path / "late") == _files(tmp_path / "here")


@pytest.mark.parametrize("workers", [-1, 1.5, True, "2"])
def test_bad_worker_counts_are_refused(workers):
    from locsec.errors import ValidationError

    with pytest.raises(ValidationError, match="workers"):
        FigurePool(workers=workers)
