"""Interrupts and output streams of the ``locsec`` command.

SIGINT and SIGTERM give one line (``locsec: interrupted``) and exit code 128 + the signal (130,
143), never a traceback: from the first import of :mod:`locsec.cli` when it is the program
(:func:`started_as_program`), then while a command runs and after it (:class:`Signals`). Lines on
stderr (:func:`say`) survive a closed, full or non-UTF-8 stream. Only the standard library
is imported here: the handler must be in place before the slow imports.
"""

from __future__ import annotations

import os
import signal
import sys
from typing import Any

__all__ = [
    "INTERRUPTED",
    "Signals",
    "say",
    "say_flush",
    "started_as_program",
    "tolerant_streams",
]

#: Exit codes of an interrupted command: 128 + the signal (SIGINT 130, SIGTERM 143).
INTERRUPTED: dict[int, int] = {signal.SIGINT: 130, signal.SIGTERM: 143}


def _interrupted_while_starting(signum: int, frame: object) -> None:
    """Ctrl-C or SIGTERM while the command is still importing: one line, no traceback."""
    os.write(2, b"locsec: interrupted\n")
    os._exit(INTERRUPTED.get(signum, 128 + signum))


def started_as_program() -> bool:
    """Whether this process is the ``locsec`` program (``python -m locsec`` or the script)."""
    main_module = sys.modules.get("__main__")
    spec = getattr(main_module, "__spec__", None)
    script = os.path.basename(getattr(main_module, "__file__", None) or "")
    return (spec is not None and spec.name == "locsec.__main__") or script == "locsec"


if started_as_program():  # the imports of the command take a noticeable fraction of a second
    for _sig in INTERRUPTED:
        signal.signal(_sig, _interrupted_while_starting)


class Signals:
    """SIGINT and SIGTERM as KeyboardInterrupt while a command runs; one line and exit after.

    While the command runs, either signal raises :class:`KeyboardInterrupt` (the commands clean
    up: staging folders removed, sweep workers stopped) and the exit code is 128 + the signal.
    Once the command is over (``late``), a signal prints one line and exits at once.
    """

    received: int | None = None
    late: bool = False

    @classmethod
    def handler(cls, signum: int, frame: object) -> None:
        cls.received = signum
        if cls.late:
            say("locsec: interrupted")
            os._exit(INTERRUPTED.get(signum, 128 + signum))
        raise KeyboardInterrupt

    @classmethod
    def unraisable(cls, info: Any) -> None:
        """A KeyboardInterrupt raised inside a finalizer is swallowed by Python; the signal is
        recorded (``received``), so ``main`` still reports it: print nothing here."""
        if issubclass(info.exc_type, KeyboardInterrupt):
            return
        sys.__unraisablehook__(info)

    @classmethod
    def install(cls) -> dict[int, Any]:
        cls.received, cls.late = None, False
        sys.unraisablehook = cls.unraisable
        previous: dict[int, Any] = {}
        try:
            for sig in INTERRUPTED:
                previous[sig] = signal.signal(sig, cls.handler)
        except ValueError:  # not the main thread: leave signals alone
            pass
        return previous

    @classmethod
    def code(cls) -> int:
        return INTERRUPTED.get(cls.received or signal.SIGINT, 130)


def say(line: str) -> None:
    """One line on stderr; nothing if stderr is closed (None), unwritable or not UTF-8."""
    try:
        sys.stderr.write(line + "\n")
        sys.stderr.flush()
    except (OSError, ValueError, AttributeError):
        pass


def tolerant_streams() -> None:
    """Characters the terminal's encoding lacks (``α`` under ``PYTHONIOENCODING=ascii``) are
    printed escaped, never a UnicodeEncodeError after the results are written."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.reconfigure(errors="backslashreplace")  # type: ignore[union-attr]  # TextIOWrapper
        except (AttributeError, ValueError, OSError):  # None, closed, or not a TextIOWrapper
            pass


def say_flush() -> None:
    """Flush stderr; nothing if it is closed or unwritable."""
    try:
        sys.stderr.flush()
    except (OSError, ValueError, AttributeError):
        pass
