"""The ``locsec`` program: parse, run the command, turn every user error into one line.

User errors (bad files, bad options) are printed on one line to stderr with exit code 2
(:data:`EXIT_USAGE`); a traceback is shown only with ``--debug``. An interrupt gives one line and
exit code 130 (SIGINT) or 143 (SIGTERM) (:mod:`locsec.cli.signals`).
"""

from __future__ import annotations

import errno
import os
import signal
import sys
import warnings
from collections.abc import Sequence

from locsec.cli.commands import (
    bound_command,
    compare_command,
    reproduce_command,
    run_command,
    sweep_command,
    validate_command,
)
from locsec.cli.parser import build_parser
from locsec.cli.pictures import animate_command, map_command
from locsec.cli.signals import Signals, say, say_flush, tolerant_streams
from locsec.errors import LocsecError

__all__ = ["COMMANDS", "EXIT_USAGE", "error_line", "main", "os_error_text", "run"]

#: Exit code of a user error (a bad option, file or setting) and of a failed write.
EXIT_USAGE = 2

#: The function of each subcommand: it takes the parsed arguments and returns the exit code.
COMMANDS = {
    "reproduce": reproduce_command,
    "run": run_command,
    "compare": compare_command,
    "sweep": sweep_command,
    "bound": bound_command,
    "validate": validate_command,
    "map": map_command,
    "animate": animate_command,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``locsec`` console script; returns the exit code.

    Called without ``argv`` (as the program), it ends the process itself once the report is
    flushed, so that no signal or failed write during interpreter shutdown prints a traceback:
    every interruption gives one line on stderr and exit code 130 (SIGINT) or 143 (SIGTERM).
    """
    as_program = argv is None
    debug = "--debug" in (sys.argv[1:] if argv is None else argv)
    tolerant_streams()
    previous = Signals.install()
    try:
        try:
            code = run(argv)
            if Signals.received is not None and code == 0:  # swallowed in a finalizer
                raise KeyboardInterrupt
        except KeyboardInterrupt:
            say("locsec: interrupted")
            code = Signals.code()
        except Exception as exc:
            if debug:
                raise
            if Signals.received is not None:  # a failure after the signal is its consequence
                say("locsec: interrupted")
                code = Signals.code()
            elif isinstance(exc, OSError):  # files are LocsecErrors (locsec.store): the report
                say(f"locsec: error: {os_error_text(exc)}")
                code = EXIT_USAGE
            else:
                raise
        if as_program:
            Signals.late = True
    except KeyboardInterrupt:  # between the command's end and the line above
        say("locsec: interrupted")
        code = Signals.code()
    finally:
        if not as_program:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            sys.unraisablehook = sys.__unraisablehook__
    if sys.stdout is None and code == 0:  # closed (`>&-`): the report was lost
        say("locsec: error: cannot write to standard output: it is closed (the report was lost)")
        code = EXIT_USAGE
    if not as_program:
        return code
    try:
        if sys.stdout is not None:
            sys.stdout.flush()
    except BrokenPipeError:
        pass
    except OSError as exc:
        say(f"locsec: error: cannot write to standard output: {exc.strerror or exc}")
        code = code or EXIT_USAGE
    say_flush()
    os._exit(code)


def os_error_text(exc: OSError) -> str:
    """What an operating-system error that reached the top concerns: its file when it names one;
    else the library whose code met it (numba writing its cache, say), found as the innermost
    frame of the traceback outside the standard library; else (locsec's own code, whose files
    are named by :mod:`locsec.store`) the report on standard output."""
    import sysconfig

    reason = exc.strerror or str(exc) or type(exc).__name__
    if exc.filename:
        writing = exc.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EROFS)
        return (
            f"cannot write to {exc.filename}: {reason}" if writing else f"{exc.filename}: {reason}"
        )
    stdlib = (sysconfig.get_paths()["stdlib"], sysconfig.get_paths()["platstdlib"])
    frames = []
    tb = exc.__traceback__
    while tb is not None:
        frames.append(tb.tb_frame)
        tb = tb.tb_next
    for frame in reversed(frames):
        path = frame.f_code.co_filename
        if path.startswith(stdlib) and "-packages" not in path:
            continue
        package = str(frame.f_globals.get("__name__", "")).partition(".")[0]
        if package and package != "locsec":
            return (
                f"{package} met an operating-system error: {reason} (a full disk or a file "
                "size limit? --debug shows where)"
            )
        break
    return f"cannot write to standard output: {reason}"


def error_line(message: str) -> None:
    """``locsec: error: MESSAGE`` as exactly one line on stderr (line breaks in the message,
    e.g. from a file name, are shown escaped)."""
    text = message.replace("\r", "\\r").replace("\n", "\\n")
    text = text.removeprefix("locsec: error: ")
    say(f"locsec: error: {text}")


def run(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the command; user errors become one line and exit code 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    try:
        parser = build_parser()
        if not [a for a in argv if a != "--debug"]:
            parser.print_help()  # the usage on stdout; the one-line error on stderr, exit 2
            raise LocsecError("no command given (see the usage above)")
        args = parser.parse_args(argv)
        from locsec import memory

        memory.set_memory_limit(getattr(args, "max_memory", None))
        with warnings.catch_warnings():
            # Floating-point warnings of extreme inputs stay off stderr (one line per error):
            # every results file is checked for NaN and infinity before it is written.
            warnings.simplefilter("ignore", RuntimeWarning)
            return COMMANDS[args.command](args)
    except LocsecError as exc:
        if debug:
            raise
        if Signals.received is not None:  # e.g. a file left half-read by the interrupt
            say("locsec: interrupted")
            return Signals.code()
        # Notes: what the command knows of the cause (cli.common.extreme_input_named).
        error_line("; ".join([str(exc), *getattr(exc, "__notes__", ())]))
        return EXIT_USAGE
    except MemoryError:
        if debug:
            raise
        if Signals.received is not None:
            say("locsec: interrupted")
            return Signals.code()
        error_line(
            "ran out of memory (the estimate was too low); use fewer runs, steps or particles"
        )
        return EXIT_USAGE
    except RecursionError:
        if debug:
            raise
        error_line("an input is nested too deeply")
        return EXIT_USAGE
    except KeyboardInterrupt:
        say("locsec: interrupted")
        return Signals.code()
    except BrokenPipeError:  # e.g. `locsec ... | head`: the reader left; nothing to report
        if sys.stderr is not None:
            sys.stderr.close()
        return 0
