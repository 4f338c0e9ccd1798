"""An operating-system error that reaches the top is blamed on what it concerns (issue 24,
item 4): its file when it names one, else the library whose code met it (numba writing its
cache under a full disk once read "cannot write to standard output"), else the report."""

from __future__ import annotations

import errno
import sys
import textwrap

import pytest

from locsec.cli import program


@pytest.fixture
def library(tmp_path, monkeypatch):
    """A third-party package ``fakelib`` whose ``write()`` fails as a full disk does."""
    (tmp_path / "fakelib").mkdir()
    (tmp_path / "fakelib" / "__init__.py").write_text(
        textwrap.dedent(
            """
            import errno, json

            def write():
                # through a standard-library frame, as a library's own writer would be
                json.loads("1", object_hook=None, parse_int=_fail)

            def _fail(text):
                raise OSError(errno.ENOSPC, "No space left on device")
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("fakelib", None)
    import fakelib

    yield fakelib
    sys.modules.pop("fakelib", None)


def _failing_with(monkeypatch, failure):
    monkeypatch.setitem(program.COMMANDS, "validate", lambda args: failure())


def test_a_librarys_error_names_the_library_not_standard_output(monkeypatch, cli, library):
    _failing_with(monkeypatch, library.write)
    code, out, err = cli("validate", "letter")
    assert code == 2 and out == ""
    assert err.count("\n") == 1
    assert err.startswith("locsec: error: fakelib met an operating-system error: No space left")
    assert "standard output" not in err


@pytest.mark.parametrize(
    ("error", "said"),
    [  # a write error names the file; a read error naming its file is not called a write
        (OSError(errno.ENOSPC, "No space left on device", "x.png"), "cannot write to {}: {}"),
        (FileNotFoundError(errno.ENOENT, "No such file or directory", "x"), "{}: {}"),
    ],
)
def test_an_error_naming_its_file_names_the_file(monkeypatch, cli, tmp_path, error, said):
    path = str(tmp_path / error.filename)

    def fail():
        raise type(error)(error.errno, error.strerror, path)

    _failing_with(monkeypatch, fail)
    code, _, err = cli("validate", "letter")
    assert code == 2
    assert err == f"locsec: error: {said.format(path, error.strerror)}\n"


def test_locsecs_own_unnamed_write_is_the_report(monkeypatch, cli):
    # print() to a full standard output raises in locsec's own frame (the real case is
    # test_reliability's report under a file-size limit): a function of a locsec module.
    space: dict = {"__name__": "locsec.cli.report_writer", "errno": errno}
    source = "def fail():\n    raise OSError(errno.ENOSPC, 'No space left on device')\n"
    exec(compile(source, "locsec/cli/report_writer.py", "exec"), space)
    _failing_with(monkeypatch, space["fail"])
    code, _, err = cli("validate", "letter")
    assert code == 2
    assert err == "locsec: error: cannot write to standard output: No space left on device\n"


def test_a_write_into_the_open_file_names_the_file(tmp_path):
    # A full disk or a size limit while writing the temporary file has no file name: the file
    # the user asked for is named (a GIF streamed frame by frame met it so).
    from locsec.store import atomic_path

    target = tmp_path / "film.gif"
    with pytest.raises(OSError) as info, atomic_path(target) as tmp, open(tmp, "wb"):
        raise OSError(errno.EFBIG, "File too large")
    assert info.value.filename == str(target)
    assert program.os_error_text(info.value) == f"cannot write to {target}: File too large"


def test_a_library_message_without_errno_is_kept_as_it_is(tmp_path):
    # An OSError raised with a message only (no errno) has nothing to rename: its text stays.
    from locsec.store import atomic_path

    target = tmp_path / "picture.png"
    with pytest.raises(OSError) as info, atomic_path(target) as tmp, open(tmp, "wb"):
        raise OSError("cannot identify image file")
    assert str(info.value) == "cannot identify image file"
    assert not target.exists()


def test_a_film_whose_ffmpeg_dies_is_one_line_naming_the_file(tmp_path):
    import resource
    import signal

    from conftest import cli_subprocess
    from locsec.output import animation

    if animation._ffmpeg_path() is None:
        pytest.skip("no ffmpeg")

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_DFL)  # ffmpeg dies of it, as under ulimit -f
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    out = tmp_path / "o.mp4"
    argv = ["animate", "letter", "--particles", "30", "--resolution", "10", "--out", str(out)]
    # The NumPy kernel: on a fresh clone numba would first write its cache (over 20 kB).
    argv += ["--set", 'adversary.kernel="numpy"', "--no-progress"]
    proc = cli_subprocess(*argv, preexec_fn=limit)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith(f"locsec: error: cannot write to {out}: ")
