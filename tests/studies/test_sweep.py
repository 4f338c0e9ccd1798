"""Sweeps: identical tables serial / processes / Dask, resume after a real kill, no mixing."""

from __future__ import annotations

import contextlib
import csv
import fcntl
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import LETTER_TEXT, cli_subprocess
from locsec.cli import main
from locsec.errors import LocsecError, ValidationError
from locsec.studies.sweep import load_sweep, run_sweep, verified_point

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
        assert (proc.returncode, "resume" in err) == (130, True), err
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
            r"grid\.controller\.alpha\[1\]: controller.alpha",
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


# -- resume verifies every point file (fault injection) ---------------------------------------
TINY = """
scenario = "letter"
[set]
"monte_carlo.runs" = 2
"adversary.particles" = 30
[grid]
"controller.alpha" = [0.5, 1.0, 2.0, 4.0]
"""


def _edit_row(key: str, value: object):
    def corrupt(json_path: Path, npz_path: Path) -> None:
        data = json.loads(json_path.read_text())
        data["row"][key] = value
        json_path.write_text(json.dumps(data))

    return corrupt


def _edit(key: str, value: object):
    def corrupt(json_path: Path, npz_path: Path) -> None:
        data = json.loads(json_path.read_text())
        data[key] = value
        json_path.write_text(json.dumps(data))

    return corrupt


CORRUPTIONS = {
    "truncated": lambda j, n: j.write_text(j.read_text()[:60]),
    "empty": lambda j, n: j.write_text(""),
    "json []": lambda j, n: j.write_text("[]"),
    "json {}": lambda j, n: j.write_text("{}"),
    "row null": lambda j, n: j.write_text('{"row": null}'),
    "old layout": lambda j, n: j.write_text(json.dumps({"row": json.loads(j.read_text())["row"]})),
    "binary garbage": lambda j, n: j.write_bytes(b"\xff\xfe\x00garbage"),
    "garbage value": _edit_row("psi", "garbage"),
    "NaN value": _edit_row("chi", float("nan")),
    "infinite value": _edit_row("sum_det_j", float("inf")),
    "missing value": _edit_row("effort", None),
    "boolean value": _edit_row("psi", True),
    "other grid value": _edit_row("controller.alpha", 3.0),
    "other point": _edit("point", 2),
    "other fingerprint": _edit("fingerprint", "0" * 16),
    "other settings": _edit("scenario", {"name": "other"}),
    "npz truncated": lambda j, n: n.write_bytes(n.read_bytes()[:100]),
    "npz missing": lambda j, n: n.unlink(),
    "json missing": lambda j, n: j.unlink(),
}


@pytest.fixture(scope="module")
def tiny_reference(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny")
    sweep = load_sweep(_write(root, TINY))
    table, _ = run_sweep(sweep, root / "reference")
    return sweep, root / "reference", _table(table)


@pytest.mark.parametrize("how", list(CORRUPTIONS))
def test_corrupt_point_file_is_detected_and_recomputed(tmp_path, tiny_reference, how):
    sweep, reference, expected = tiny_reference
    out = tmp_path / "out"
    shutil.copytree(reference, out)
    CORRUPTIONS[how](out / "points" / "00001.json", out / "points" / "00001.npz")
    notes: list[str] = []
    table, computed = run_sweep(sweep, out, notice=notes.append)
    assert computed == 1  # the corrupt point only
    assert _table(table) == expected
    if how not in ("npz missing", "json missing"):
        assert len(notes) == 1 and "recomputed" in notes[0]
    _, again = run_sweep(sweep, out)
    assert again == 0


def test_points_of_another_sweep_are_never_reused(tmp_path, tiny_reference):
    """With sweep.json deleted, another sweep's points are recomputed, not reused."""
    sweep, _, expected = tiny_reference
    other = load_sweep(
        _write(tmp_path, TINY.replace('"monte_carlo.runs" = 2', '"monte_carlo.runs" = 3'))
    )
    out = tmp_path / "out"
    run_sweep(other, out)
    (out / "sweep.json").unlink()
    table, computed = run_sweep(sweep, out)
    assert computed == len(sweep.points)
    assert _table(table) == expected


def test_unreadable_sweep_json_is_rewritten(tmp_path, tiny_reference):
    sweep, reference, expected = tiny_reference
    out = tmp_path / "out"
    shutil.copytree(reference, out)
    (out / "sweep.json").write_text("[]")
    notes: list[str] = []
    table, computed = run_sweep(sweep, out, notice=notes.append)
    assert computed == 0 and _table(table) == expected and "sweep.json" in notes[0]


def test_a_second_sweep_on_the_same_folder_is_refused(tmp_path, tiny_reference, capsys):
    sweep, _, _ = tiny_reference
    out = tmp_path / "out"
    out.mkdir()
    spec = _write(tmp_path, TINY)
    with open(out / "sweep.lock", "w") as held:  # as a running sweep holds it
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(LocsecError, match="another sweep is running"):
            run_sweep(sweep, out)
        assert main(["sweep", str(spec), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("locsec: error: another sweep is running") and err.count("\n") == 1
    assert not (out / "points").exists() or not list((out / "points").iterdir())
    _, computed = run_sweep(sweep, out)  # the lock released: runs
    assert computed == len(sweep.points)


@pytest.mark.parametrize("link", ["points", "results.csv", "sweep.json"])
def test_writes_never_leave_the_sweep_folder_through_a_symlink(tmp_path, tiny_reference, link):
    sweep, _, _ = tiny_reference
    outside = tmp_path / "outside"
    outside.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    target = outside if link == "points" else outside / link
    (out / link).symlink_to(target)
    with pytest.raises(LocsecError, match="would leave the output folder"):
        run_sweep(sweep, out)
    assert not list(outside.iterdir())


# -- signals: Ctrl-C stops two workers at once; workers never outlive the parent --------------
SIGNALS = """
scenario = "letter"
[set]
"monte_carlo.runs" = 10
"adversary.particles" = 1000
[grid]
"controller.alpha" = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0]
"monte_carlo.seed" = [0, 1, 2, 3, 4]
"""


def _start_sweep(
    tmp_path: Path, done: int = 3, extra: tuple[str, ...] = ()
) -> tuple[subprocess.Popen, Path, Path]:
    spec = _write(tmp_path, SIGNALS)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "locsec",
            "sweep",
            str(spec),
            "--out",
            str(out),
            "--workers",
            "2",
            "--no-progress",
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 60
    while time.time() < deadline and len(list(out.glob("points/*.json"))) < done:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    return proc, spec, out


def _children(pid: int) -> list[int]:
    """Every descendant process of ``pid`` (Dask's nannies have workers of their own)."""
    found = []
    for path in Path(f"/proc/{pid}/task").glob("*/children"):
        with contextlib.suppress(OSError):
            for child in map(int, path.read_text().split()):
                found += [child, *_children(child)]
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"  # a zombie has stopped; only its parent has not reaped it yet


@pytest.mark.parametrize(
    ("sig", "code", "extra"),
    [
        (signal.SIGINT, 130, ()),
        (signal.SIGTERM, 143, ()),
        (signal.SIGINT, 130, ("--scheduler", "local")),
    ],
)
def test_interrupt_stops_two_workers_at_once_and_keeps_finished_points(tmp_path, sig, code, extra):
    proc, spec, out = _start_sweep(tmp_path, extra=extra)
    workers = _children(proc.pid)
    assert len(workers) >= 2
    kept = {p.name: p.read_bytes() for p in out.glob("points/[0-9]*")}  # not the .tmp files
    proc.send_signal(sig)
    tic = time.perf_counter()
    _, err = proc.communicate(timeout=30)
    elapsed = time.perf_counter() - tic
    assert proc.returncode == code, err
    # A liveness bound, not a speed target: a loaded 2-core machine once took 2.05 s where 2 was
    # asked, failing CI on a clean clone (issue 20); waiting for the points would take minutes.
    assert elapsed < 10.0, f"{elapsed:.1f} s from the signal to the exit"
    assert err.count("\n") == 1 and err.startswith("locsec: interrupted: ") and "resume" in err
    # Local workers are killed and reaped before the exit; Dask's nannies stop theirs just after.
    deadline = time.time() + (20 if extra else 0)
    while time.time() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.05)
    assert not any(_alive(w) for w in workers)
    finished = sorted(out.glob("points/*.json"))
    assert len(finished) < 20, "the pending points should have been cancelled"
    assert {p.name: p.read_bytes() for p in out.glob("points/[0-9]*") if p.name in kept} == kept
    sweep = load_sweep(spec)
    assert all(verified_point(out, sweep, int(p.stem)) is not None for p in finished)
    assert f" {len(finished)} of 60 points" in err


def test_workers_do_not_outlive_a_killed_parent(tmp_path):
    proc, _, _ = _start_sweep(tmp_path, done=1)
    workers = _children(proc.pid)
    assert len(workers) >= 2
    proc.kill()
    proc.wait()
    deadline = time.time() + 5
    while time.time() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.05)
    assert not any(_alive(w) for w in workers)


def test_a_local_cluster_says_nothing_when_the_dashboard_port_is_taken(tmp_path):
    pytest.importorskip("distributed")
    import socket

    holder = socket.socket()
    try:
        holder.bind(("127.0.0.1", 8787))  # Dask's default dashboard port: another cluster's
    except OSError:
        holder.close()
        pytest.skip("port 8787 is not free to hold")
    holder.listen()
    try:
        spec = _write(tmp_path, SMALL)
        done = cli_subprocess(
            *("sweep", spec, "--out", tmp_path / "o", "--workers", "2"),
            *("--scheduler", "local", "--no-progress"),
            timeout=600,
        )
    finally:
        holder.close()
    assert done.returncode == 0, done.stderr
    assert done.stderr == "", done.stderr


def test_sweep_point_limit_message_gives_the_exact_count(tmp_path):
    """The point-limit message once said "more than 100000 points" without the count the grid
    makes."""
    from locsec.studies.sweep import load_sweep

    path = tmp_path / "sw.toml"
    path.write_text(f'scenario = "letter"\n[grid]\n"monte_carlo.seed" = {list(range(100001))}\n')
    with pytest.raises(ValidationError, match="makes 100001 points"):
        load_sweep(path)


def test_bad_last_grid_value_is_found_before_building_points(tmp_path, monkeypatch):
    """A bad last grid value was once found only after every point's scenario had been built (the
    Cartesian product first, minutes for a large grid); values are checked before."""
    from locsec.config.scenario import Scenario
    from locsec.studies.sweep import load_sweep

    built = []
    original = Scenario.with_updates
    monkeypatch.setattr(
        Scenario, "with_updates", lambda self, u: built.append(u) or original(self, u)
    )
    values = [*range(20000), -1]
    path = tmp_path / "sw.toml"
    path.write_text(f'scenario = "letter"\n[grid]\n"monte_carlo.seed" = {values}\n')
    tic = time.perf_counter()
    with pytest.raises(ValidationError, match=r"grid\.monte_carlo\.seed\[20000\]"):
        load_sweep(path)
    assert len(built) <= 1  # the [set] only: no grid point was built
    assert time.perf_counter() - tic < 10


def test_a_sweep_field_both_set_and_swept_is_refused(tmp_path, cli, scenario_file):
    """The grid once overrode a [set] value of the same field without a word."""
    scenario_file()
    sweep = tmp_path / "w.sweep.toml"
    sweep.write_text(
        'scenario = "s.toml"\n[set]\n"monte_carlo.runs" = 2\n[grid]\n"monte_carlo.runs" = [2, 3]\n'
    )
    code, _, err = cli("sweep", sweep, "--out", tmp_path / "o")
    assert code == 2
    assert "set.monte_carlo.runs" in err


def _sweep(tmp_path, body: str, cli) -> tuple[int, str]:
    (tmp_path / "s.toml").write_text(LETTER_TEXT.replace("runs = 10", "runs = 2"))
    sweep = tmp_path / "w.sweep.toml"
    sweep.write_text('scenario = "s.toml"\n' + body)
    code, _, err = cli("sweep", sweep, "--out", tmp_path / "o", "--no-progress")
    return code, err


def test_a_sweep_setting_idle_at_some_points_is_accepted(tmp_path, cli):
    """A [set] resampling with ess_threshold swept over 0 was once refused at point 0, and a [set]
    field read only with a grid value was refused on [set] alone."""
    body = (
        '[set]\n"adversary.particles" = 20\n"adversary.filter" = "bootstrap"\n'
        '"adversary.resampling" = "multinomial"\n[grid]\n"adversary.ess_threshold" = [0.0, 0.5]\n'
    )
    code, err = _sweep(tmp_path, body, cli)
    assert code == 0, err


def test_a_sweep_setting_idle_at_every_point_is_refused(tmp_path, cli):
    """The per-point fix must still refuse a setting that no grid point reads."""
    body = (
        '[set]\n"adversary.particles" = 20\n"adversary.filter" = "bootstrap"\n'
        '"adversary.resampling" = "multinomial"\n"adversary.ess_threshold" = 0.0\n'
        '[grid]\n"controller.alpha" = [1.0, 2.0]\n'
    )
    code, err = _sweep(tmp_path, body, cli)
    assert code == 2 and "every grid point: adversary.resampling" in err, err


def test_sweep_points_are_counted_before_they_are_built(tmp_path):
    """A million-point grid was once built before the point limit was checked."""
    from locsec.studies.sweep import load_sweep

    sweep = tmp_path / "huge.toml"
    grid = {
        "controller.alpha": [float(k) for k in range(100)],
        "monte_carlo.seed": list(range(100)),
        "adversary.particles": list(range(1, 101)),
    }
    sweep.write_text(tomli_w.dumps({"scenario": "letter", "grid": grid}))
    with pytest.raises(ValidationError, match=r"makes 1000000 points"):
        load_sweep(sweep)


GOOD_SCHEDULERS = ["local", "127.0.0.1:8786", "tcp://scheduler:8786", "tls://a.b.c:1", "[::1]:8786"]


BAD_SCHEDULERS = ["", "tcp://", "tcp://:::", "host", "host:0", "host:99999", "http://h:1", "a b:1"]


@settings(max_examples=200)
@given(st.one_of(st.text(max_size=30), st.sampled_from(GOOD_SCHEDULERS + BAD_SCHEDULERS)))
def test_scheduler_addresses_are_checked_before_connecting(text):
    """A malformed scheduler address once failed inside Dask after a connection timeout."""
    import argparse

    from locsec.cli.options import scheduler

    try:
        value = scheduler(text)
    except argparse.ArgumentTypeError as exc:
        assert text not in GOOD_SCHEDULERS
        assert "\n" not in str(exc).replace(repr(text), "")
        return
    assert text not in BAD_SCHEDULERS
    assert value == text
    assert value == "local" or os.path.isfile(value) or re.search(r":\d{1,5}/?$", value)


def test_a_sweep_set_table_sets_the_fields_it_names(tmp_path):
    """A [set] table once replaced the whole base table (`[set.network] sigma = 2` lost the
    letter's nodes), where `sweep --set 'network={sigma=2}'` sets sigma alone."""
    path = _write(
        tmp_path,
        'scenario = "letter"\n[set.network]\nsigma = 2.0\n[set.monte_carlo]\nruns = 3\n'
        '[grid]\n"controller.alpha" = [1.0, 2.0]\n',
    )
    from_file = load_sweep(path)
    assert from_file.spec.set == {"network.sigma": 2.0, "monte_carlo.runs": 3}
    base = from_file.base
    assert base.network.sigma == 2.0 and base.monte_carlo.runs == 3
    assert base.network.nodes == load_sweep(_write(tmp_path, SMALL, "b.toml")).base.network.nodes
    # The command line's inline table and the file's table make the same points.
    plain = _write(tmp_path, 'scenario = "letter"\n[grid]\n"controller.alpha" = [1.0, 2.0]\n', "c")
    given = load_sweep(plain, {"network": {"sigma": 2.0}, "monte_carlo": {"runs": 3}})
    assert [p.data() for p in given.points] == [p.data() for p in from_file.points]
    # A table beside a swept field of the same table is no conflict: the fields differ.
    both = '[set.controller]\nname = "exact"\n[grid]\n"controller.alpha" = [1.0]\n'
    assert load_sweep(_write(tmp_path, both, "d.toml")).points[0].controller.name == "exact"


def test_a_set_that_holds_only_with_the_grid_builds_every_point(tmp_path):
    """An outside attack: a [set] start that only the swept controller.d_max keeps out of the
    zone was refused on the base alone, where `validate --set` accepted every point."""
    robot = Path(__file__).resolve().parents[2] / "scenarios" / "unicycle_keep_out.toml"
    start = [10.994, 2.603, 0.326, 0.185]  # refused at the file's d_max = 0.5
    body = (
        f'scenario = "{robot}"\n[set]\nstart = {start}\n[grid]\n"controller.d_max" = [100.0, 2.0]\n'
    )
    sweep = load_sweep(_write(tmp_path, body))
    assert [p.start for p in sweep.points] == [start, start]
    assert [p.controller.d_max for p in sweep.points] == [100.0, 2.0]
    # A grid value under which the [set] fails is named, as the point's problem.
    bad = body.replace("[100.0, 2.0]", "[100.0, 0.5]")
    with pytest.raises(ValidationError, match=r"grid point 1: start"):
        load_sweep(_write(tmp_path, bad, "bad.toml"))
    # With no grid value that repairs it, the [set] itself is named.
    alone = body.replace('"controller.d_max" = [100.0, 2.0]', '"controller.alpha" = [1.0]')
    with pytest.raises(ValidationError, match=r"set: start"):
        load_sweep(_write(tmp_path, alone, "alone.toml"))


def test_a_set_field_given_twice_is_named_and_an_empty_table_sets_nothing(tmp_path, cli):
    grid = '[grid]\n"controller.alpha" = [1.0]\n'
    twice = '[set]\n"network.sigma" = 2.0\n[set.network]\nsigma = 3.0\n' + grid
    with pytest.raises(ValidationError, match=r"set\.network\.sigma.*given twice"):
        load_sweep(_write(tmp_path, twice))
    empty = load_sweep(_write(tmp_path, "[set.network]\n" + grid, "e.toml"))
    assert empty.points[0].network == load_sweep(_write(tmp_path, grid, "g.toml")).points[0].network
    code, _, err = cli("sweep", _write(tmp_path, twice, "t.toml"), "--out", tmp_path / "o")
    assert code == 2 and err.count("\n") == 1 and "given twice" in err, err
