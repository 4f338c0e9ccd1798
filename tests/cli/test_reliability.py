"""Reliability promises, each held by a test in a real subprocess where it matters.

- Output folders: a bad ``--out`` fails before computing (one line, exit 2, fast); a write that
  fails later (file-size limit) gives one line, exit 2, and leaves the previous results as they
  were; a folder holds one complete run (staging folder swapped in, ``manifest.json``).
- Same seed, same files, bit for bit (``timing.json`` excepted).
- Signals: one line and exit 130 (SIGINT) / 143 (SIGTERM) at any moment of a command.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import resource
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from conftest import cli_subprocess
from locsec.cli import main
from locsec.errors import LocsecError
from locsec.output import report
from locsec.store import MANIFEST, output_folder

SMALL = ["--runs", "2", "--particles", "20", "--no-progress"]
#: Minutes of computing if it started: a bad --out must be refused before.
HEAVY = ["--runs", "300", "--particles", "4000", "--no-progress"]
#: Many chunks of runs queued: an interrupt must drop them, not wait for them.
LONG = ["--runs", "3000", "--particles", "4000", "--no-progress"]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _hidden_siblings(folder: Path) -> list[str]:
    return [p.name for p in folder.parent.iterdir() if p.name.startswith(".")]


@pytest.fixture(scope="module")
def previous(tmp_path_factory) -> Path:
    """A folder holding a complete previous run (data only, small)."""
    out = tmp_path_factory.mktemp("prev") / "letter"
    assert main(["reproduce", *SMALL, "--no-figures", "--out", str(out)]) == 0
    return out


def _bad_targets(root: Path, previous: Path) -> dict[str, str]:
    afile = root / "a-file"
    afile.write_text("not a folder\n")
    foreign = root / "documents"
    foreign.mkdir()
    (foreign / "letter.odt").write_text("someone's work\n")
    (root / "link-to-file").symlink_to(afile)
    return {
        "a file": str(afile),
        "a symlink to a file": str(root / "link-to-file"),
        "/dev/null": "/dev/null",
        "/dev/full": "/dev/full",
        "under a file": str(afile / "out"),
        "deep under a file": str(afile / "a" / "b"),
        "name too long": str(root / ("n" * 300)),
        "read-only (sysfs)": "/sys/locsec-out",
        "cannot be created (procfs)": "/proc/locsec/out",
        "a folder of other files": str(foreign),
        "a file of the previous run": str(previous / "fig2.csv"),
        "the working folder": ".",
        "the root folder": "/",
        "empty": "",
    }


def test_bad_out_targets_fail_fast_one_line_exit_2(tmp_path, previous):
    before = _snapshot(previous)
    targets = _bad_targets(tmp_path, previous)

    def attempt(out: str) -> tuple[subprocess.CompletedProcess, float]:
        tic = time.perf_counter()
        proc = cli_subprocess("reproduce", *HEAVY, "--out", out, cwd=tmp_path)
        return proc, time.perf_counter() - tic

    with ThreadPoolExecutor(4) as pool:
        results = dict(zip(targets, pool.map(attempt, targets.values()), strict=True))
    for case, (proc, seconds) in results.items():
        err = proc.stderr
        assert proc.returncode == 2, (case, err)
        assert err.startswith("locsec: error: ") and err.count("\n") == 1, (case, err)
        assert "Traceback" not in err
        assert seconds < 15, (case, seconds)  # computing would take minutes
        assert proc.stdout == ""
    assert _snapshot(previous) == before
    assert (tmp_path / "documents" / "letter.odt").read_text() == "someone's work\n"
    assert not _hidden_siblings(previous)


@pytest.mark.parametrize(
    "command",
    [["run", "letter"], ["compare", "letter"], ["sweep", "SWEEP"]],
    ids=["run", "compare", "sweep"],
)
def test_every_writing_command_checks_out_first(tmp_path, command):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('scenario = "letter"\n[grid]\n"controller.alpha" = [1.0, 2.0]\n')
    afile = tmp_path / "a-file"
    afile.write_text("x\n")
    command = [str(sweep) if c == "SWEEP" else c for c in command]
    for out in (afile, afile / "sub", "/dev/null"):
        tic = time.perf_counter()
        proc = cli_subprocess(*command, "--out", str(out), "--no-progress")
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.startswith("locsec: error: output folder ")
        assert proc.stderr.count("\n") == 1
        assert time.perf_counter() - tic < 15


def test_stdout_at_dev_full_is_refused_before_computing(tmp_path):
    with open("/dev/full", "w") as full:
        tic = time.perf_counter()
        proc = cli_subprocess(
            "reproduce", *HEAVY, "--out", tmp_path / "o", stdout=full, timeout=120
        )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert proc.stderr.startswith("locsec: error: standard output")
    assert time.perf_counter() - tic < 15
    assert not (tmp_path / "o").exists()


def _file_size_limit(limit: int):
    def preexec() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # so that write() raises EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return preexec


def test_failed_write_leaves_previous_results_as_they_were(previous):
    before = _snapshot(previous)
    proc = cli_subprocess(
        # (the NumPy kernel: no numba cache written under the size limit, see below)
        *("reproduce", *SMALL, "--kernel", "numpy", "--out", str(previous)),
        preexec_fn=_file_size_limit(20_000),
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("locsec: error: cannot write the results to ")
    assert proc.stderr.count("\n") == 1 and "left as it was" in proc.stderr
    assert _snapshot(previous) == before
    assert not _hidden_siblings(previous)


def _manifest_matches(folder: Path) -> None:
    manifest = json.loads((folder / MANIFEST).read_text())
    listed = {f["name"]: f for f in manifest["files"]}
    on_disk = {p.name for p in folder.iterdir()}
    assert on_disk == set(listed) | {MANIFEST, *manifest["not_hashed"]}
    for name, entry in listed.items():
        data = (folder / name).read_bytes()
        assert entry["bytes"] == len(data)
        assert entry["sha256"] == hashlib.sha256(data).hexdigest()


def test_folder_holds_one_complete_run_or_is_left_as_it_was(tmp_path, monkeypatch):
    out = tmp_path / "letter"
    stale = tmp_path / ".letter.locsec-0123456789ab.tmp"  # left by a killed run
    stale.mkdir()
    (stale / "fig2.csv").write_text("half\n")
    assert main(["reproduce", *SMALL, "--out", str(out)]) == 0
    _manifest_matches(out)
    assert {"fig2a.png", "fig3.pdf", "timing.json"} <= {p.name for p in out.iterdir()}
    assert not _hidden_siblings(out)  # the stale staging folder was cleaned up
    first = _snapshot(out)

    # Ctrl-C while the figures are written: the first run stays, whole.
    from locsec.output import figure_files

    real_save, calls = figure_files.write_rendered, []

    def interrupted_save(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_save(*args, **kwargs)

    monkeypatch.setattr(figure_files, "write_rendered", interrupted_save)
    assert main(["reproduce", *SMALL, "--seed", "1", "--out", str(out)]) == 130
    monkeypatch.undo()
    assert _snapshot(out) == first
    assert not _hidden_siblings(out)

    # A second run replaces the first whole: no figures of the first beside its data.
    assert main(["reproduce", *SMALL, "--seed", "1", "--no-figures", "--out", str(out)]) == 0
    _manifest_matches(out)
    assert not list(out.glob("*.png")) and not list(out.glob("*.pdf"))


def test_output_folder_removes_staging_on_error(tmp_path):
    out = tmp_path / "o"
    with pytest.raises(ZeroDivisionError), output_folder(out) as stage:
        (stage / "a.csv").write_text("1\n")
        1 / 0  # noqa: B018
    assert not out.exists() and not list(tmp_path.iterdir())
    # Killed between the two renames of a swap: the previous run is put back, not removed.
    previous = tmp_path / ".o.locsec-0123456789ab.old"
    previous.mkdir()
    (previous / MANIFEST).write_text("{}\n")
    with pytest.raises(KeyboardInterrupt), output_folder(out):
        raise KeyboardInterrupt
    assert [p.name for p in tmp_path.iterdir()] == ["o"] and (out / MANIFEST).exists()
    with pytest.raises(LocsecError, match="is a file"):
        report.write_experiment(None, Path(__file__))  # refused before it is used


def test_reproduce_is_byte_identical_for_the_same_seed(tmp_path):
    outs = [tmp_path / "a", tmp_path / "b"]
    with ThreadPoolExecutor(2) as pool:
        procs = list(
            pool.map(
                lambda out: cli_subprocess(
                    "reproduce",
                    "--runs",
                    "3",
                    "--particles",
                    "40",
                    "--out",
                    str(out),
                    "--no-progress",
                ),
                outs,
            )
        )
    assert all(p.returncode == 0 for p in procs), [p.stderr for p in procs]
    a, b = (_snapshot(out) for out in outs)
    assert set(a) == set(b) and {"fig2b.pdf", "fig2b.png", MANIFEST} <= set(a)
    differ = sorted(name for name in a if a[name] != b[name])
    assert differ == ["timing.json"]  # wall-clock time: the one documented exception
    assert b"CreationDate" not in a["fig2b.pdf"]


# -- signals --------------------------------------------------------------------------------


def _wait_until_caught(pid: int, timeout: float = 60.0) -> None:
    """Wait until process ``pid`` catches SIGTERM (its ``SigCgt`` mask in /proc): the moment
    locsec's start-up handlers are in place (SIGINT's, then SIGTERM's; Python itself catches
    SIGINT from the start, so that bit says nothing). Before it, the interpreter and the
    package's first imports run, which no program can make answer a signal; a fixed delay
    reached that moment only on an idle machine (a loaded 2-core machine took over 0.4 s to
    get there, failing CI on noise)."""
    sig = signal.SIGTERM
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with contextlib.suppress(OSError):
            for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                if line.startswith("SigCgt:") and int(line.split()[1], 16) >> (sig - 1) & 1:
                    return
        time.sleep(0.005)
    raise AssertionError(f"process {pid} did not install a handler for {sig} in {timeout} s")


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.parametrize("delay", [0.0, 2.5])
def test_interrupt_at_start_up_or_while_computing_is_one_line(tmp_path, sig, code, delay):
    """The signal as soon as locsec's code runs (0 s: while it still imports), or while it
    computes (2.5 s later)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "locsec", "reproduce", *LONG, "--out", str(tmp_path / "o")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _wait_until_caught(proc.pid)
    time.sleep(delay)
    proc.send_signal(sig)
    tic = time.perf_counter()
    _, err = proc.communicate(timeout=30)
    # Queued work dropped, not waited for (waiting would take the whole run, minutes): a liveness
    # bound a loaded 2-core machine meets, not a speed target (that belongs in benchmarks/).
    assert time.perf_counter() - tic < 10.0
    assert proc.returncode == code, err
    assert err == "locsec: interrupted\n"
    assert not (tmp_path / "o").exists() and not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    "failure", [RuntimeError("half-done"), LocsecError("cut short"), MemoryError()]
)
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_failure_after_a_signal_is_reported_as_the_interrupt(monkeypatch, cli, failure, sig, code):
    """A command whose clean-up, after the signal, fails in another way (the signal cut a step
    short) ends as interrupted: one line and 128 + the signal, not a traceback, exit 1 or 2."""
    from locsec.cli import program
    from locsec.cli.signals import Signals

    def interrupted_then_failing(args):
        Signals.received = sig  # what the handler records before it raises
        raise failure

    monkeypatch.setitem(program.COMMANDS, "validate", interrupted_then_failing)
    assert cli("validate", "letter") == (code, "", "locsec: interrupted\n")


def test_failure_without_a_signal_is_not_called_an_interrupt(monkeypatch, cli):
    from locsec.cli import program

    def failing(args):
        raise RuntimeError("a bug")

    monkeypatch.setitem(program.COMMANDS, "validate", failing)
    with pytest.raises(RuntimeError, match="a bug"):
        cli("validate", "letter")


def test_report_that_cannot_be_written_is_one_line_exit_2(tmp_path):
    """Standard output fails at the end (a file at its size limit): one line, exit 2.

    With the NumPy kernel: the size limit holds for every file the process writes, and on a
    fresh clone numba would first write its cache of the compiled kernels (over 20 kB), which
    failed the run before its report (seen in CI on a clean clone)."""
    report = tmp_path / "report.txt"
    report.write_bytes(b"x" * 19_990)
    with open(report, "a") as stdout:
        proc = cli_subprocess(
            *("reproduce", *SMALL, "--kernel", "numpy", "--no-figures", "--out", tmp_path / "o"),
            stdout=stdout,
            timeout=120,
            preexec_fn=_file_size_limit(20_000),
        )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("locsec: error: cannot write to standard output")
    assert proc.stderr.count("\n") == 1
    _manifest_matches(tmp_path / "o")  # the results themselves are complete


def test_signal_after_the_command_is_over_is_one_line_exit_130():
    """Once the files are written and the report flushed, a signal still gives one line."""
    script = (
        "import os, signal, time\n"
        "from locsec.cli.signals import Signals\n"
        "Signals.install()\n"
        "Signals.late = True\n"
        "os.kill(os.getpid(), signal.SIGINT)\n"
        "time.sleep(5)\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert proc.returncode == 130 and proc.stderr == "locsec: interrupted\n"


def test_signal_swallowed_by_a_finalizer_still_exits_130(monkeypatch, capsys):
    # A KeyboardInterrupt raised inside a finalizer (e.g. a weakref callback during Dask's
    # shutdown) never reaches main: Python prints "Exception ignored" and carries on. The
    # recorded signal must still give one line and exit 130, and the finalizer report nothing.
    import signal

    from locsec.cli import program
    from locsec.cli.signals import Signals

    def swallowed(argv):
        Signals.received = signal.SIGINT
        sys.unraisablehook(type("Info", (), {"exc_type": KeyboardInterrupt, "exc_value": None})())
        return 0

    monkeypatch.setattr(program, "run", swallowed)
    assert program.main(["validate", "letter"]) == 130
    err = capsys.readouterr().err
    assert err == "locsec: interrupted\n"


def test_floating_point_warnings_of_extreme_inputs_stay_off_stderr(tmp_path):
    """Extreme but valid node settings once printed NumPy RuntimeWarnings (overflow in the
    path-loss power) to standard error."""
    scenario = tmp_path / "ext.toml"
    scenario.write_text(
        "[[network.node]]\nposition = [5.0, 3.0]\nsigma = 1e-6\nexponent = 8.0\nd0 = 1e6\n"
        "[adversary]\nparticles = 100\n[monte_carlo]\nruns = 10\n"
    )
    done = cli_subprocess(
        "run", scenario, "--out", tmp_path / "o", "--no-figures", "--no-progress", timeout=300
    )
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert "RuntimeWarning" not in done.stderr
    assert done.returncode in (0, 2)
    assert done.returncode == 0 or len(lines) == 1, done.stderr
