"""What the commands share: the output checks made before computing, the progress bar, the
folder names, and the warnings on stderr."""

from __future__ import annotations

import os
import stat
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from locsec.cli.signals import say
from locsec.errors import LocsecError

__all__ = [
    "activity",
    "check_format",
    "check_out",
    "check_stdout",
    "extreme_input_named",
    "figure_pool",
    "out_folder",
    "progress_bar",
    "safe_name",
    "warn",
]


#: Seconds between two redraws of a progress bar whose count has not moved (a decision of an
#: optimising controller can take longer than that: its elapsed time and rate still show).
BAR_HEARTBEAT = 1.0


@contextmanager
def progress_bar(total: int, enabled: bool, desc: str) -> Iterator[Any]:
    """A tqdm bar of ``total`` runs on stderr, redrawn every :data:`BAR_HEARTBEAT` seconds
    by a thread while it is open, so that no wait is silent (the bar moves with every
    decision, and one decision can take seconds); closed on exit."""
    from tqdm import tqdm

    enabled = enabled and sys.stderr is not None  # stderr closed (`2>&-`): no bar
    with tqdm(total=total, unit="run", desc=desc, disable=not enabled, leave=False) as bar:
        # bar.refresh takes the bar's lock, as the updates from the rollout's threads do
        with heartbeat(enabled, BAR_HEARTBEAT, bar.refresh, "progress-heartbeat"):
            yield bar


@contextmanager
def heartbeat(enabled: bool, every: float, beat: Callable[[], None], name: str) -> Iterator[None]:
    """Call ``beat()`` every ``every`` seconds from a thread while the block runs (nothing
    when not ``enabled``); the thread is stopped and joined on exit."""
    stop = threading.Event()

    def loop() -> None:
        while not stop.wait(every):
            beat()

    thread = threading.Thread(target=loop, name=name, daemon=True)
    if enabled:
        thread.start()
    try:
        yield
    finally:
        stop.set()
        if enabled:
            thread.join()


@contextmanager
def writing(
    enabled: bool, desc: str, figures: bool, pool: Any = None
) -> Iterator[Callable[[str, int, int], None]]:
    """A status line on stderr while the results files (and figures) are written, after the
    progress bar is gone, so that no command is silent for the seconds matplotlib takes; on a
    terminal it is erased when done. With a figure ``pool``
    (:class:`locsec.output.figure_pool.FigurePool`), each figure written is said too (on a
    terminal the line is updated; otherwise a line when a second has passed since the last),
    with the time left at the pace measured so far (``~T s left``), and each heartbeat of a
    figure still drawn in a worker."""
    enabled = enabled and sys.stderr is not None
    tty = enabled and sys.stderr.isatty()
    what = "files and figures (PNG and PDF)" if figures else "files"
    line = f"{desc}: writing the results {what} ..."
    started = time.perf_counter()
    last = [started]
    written = [0]  # figures written so far: the measured pace of the ETA

    def left(n: int) -> str:
        """``, ~T s left`` from the pace of the figures written so far (none yet: nothing)."""
        if not written[0] or written[0] >= n:
            return ""
        pace = (time.perf_counter() - started) / written[0]
        return f", ~{max(1, round(pace * (n - written[0])))} s left"

    def step(stem: str, k: int, n: int) -> None:
        written[0] = k
        now = time.perf_counter()
        if not enabled or (not tty and now - last[0] < 1.0 and k < n):
            return
        last[0] = now
        sys.stderr.write(f"\r\033[K{line} figure {k} of {n} ({stem}){left(n)}" if tty else
                         f"{desc}: figure {k} of {n} written ({stem}){left(n)}\n")  # fmt: skip
        sys.stderr.flush()

    def drawing(stem: str, k: int, n: int) -> None:
        """A figure still drawn by a worker: said at each heartbeat (no silent wait)."""
        if not enabled:
            return
        last[0] = time.perf_counter()
        sys.stderr.write(f"\r\033[K{line} drawing figure {k} of {n} ({stem}){left(n)}"
                         if tty else
                         f"{desc}: drawing figure {k} of {n} ({stem}){left(n)} ...\n")  # fmt: skip
        sys.stderr.flush()

    if enabled:
        sys.stderr.write(line + ("\r" if tty else "\n"))
        sys.stderr.flush()
    if pool is not None:
        pool.progress, pool.waiting = step, drawing
    try:
        yield step
    finally:
        if pool is not None:
            pool.progress = pool.waiting = None
        if tty:
            sys.stderr.write("\r\033[K")
            sys.stderr.flush()


@contextmanager
def activity(enabled: bool, desc: str, every: float = 1.5) -> Iterator[Callable[[str], None]]:
    """A status line on stderr saying what a command without a progress bar is doing (``map``,
    ``animate``): yields ``status(text)``, which says ``desc: text ...`` when it changes, and a
    heartbeat says it again with the seconds it has lasted every ``every`` seconds, so that no
    stage is silent (the time is measured, not assumed). On a terminal the line is updated in
    place and erased when done."""
    enabled = enabled and sys.stderr is not None
    tty = enabled and sys.stderr.isatty()
    lock = threading.Lock()
    said = ["starting"]  # the stage said last
    since = [time.perf_counter()]  # when it started
    shown = [0.0]  # when a line was last written

    def show(lasted: bool) -> None:
        now = time.perf_counter()
        text = f"{desc}: {said[0]} ..." + (f" {now - since[0]:.0f} s" if lasted else "")
        shown[0] = now
        sys.stderr.write(f"\r\033[K{text}" if tty else text + "\n")
        sys.stderr.flush()

    def status(text: str) -> None:
        if not enabled:
            return
        with lock:
            if text != said[0]:
                said[0], since[0] = text, time.perf_counter()
                # a log (not a terminal) gets a line a second at most
                if tty or since[0] - shown[0] >= 1.0:
                    show(False)

    def beat() -> None:
        with lock:
            show(True)

    try:
        with heartbeat(enabled, every, beat, "locsec-activity"):
            yield status
    finally:
        if tty:
            sys.stderr.write("\r\033[K")
            sys.stderr.flush()


def figure_pool(figures: bool) -> Any:
    """The :class:`locsec.output.figure_pool.FigurePool` of a command that writes ``figures``
    (its workers forked now, before the computing's threads; none without figures)."""
    from locsec.output.figure_pool import FigurePool

    return FigurePool() if figures else FigurePool(workers=0)


def warn(warnings: Sequence[str]) -> None:
    """Each warning on its own line of stderr (``locsec: warning: ...``)."""
    for text in warnings:
        say(f"locsec: warning: {text}")


def out_folder(args: Any, default: str) -> str:
    """``--out`` as given (an empty name is refused by the output checks, never taken for the
    default), else ``results/<default>``."""
    return args.out if args.out is not None else str(Path("results") / default)


def safe_name(name: str) -> str:
    cleaned = "".join(c if c.isalnum() or c in "-_." else "_" for c in name).strip(".")
    return cleaned or "scenario"


def check_format(fmt: str) -> None:
    """``--format netcdf`` needs xarray (the 'xarray' extra): checked before computing."""
    if fmt == "netcdf":
        from locsec.sim.dataset import require_netcdf

        require_netcdf()


def check_out(
    out: str, replace: bool = True, origin: dict[str, str] | None = None, force: bool = False
) -> None:
    """Check the output folder and standard output before anything is computed (exit 2);
    ``origin``, ``force``: :func:`locsec.store.check_output_folder`."""
    from locsec.store import check_output_folder

    check_output_folder(out, replace=replace, origin=origin, force=force)
    check_stdout()


def check_stdout() -> None:
    """Refuse, before computing, a standard output that cannot take the report (/dev/full)."""
    try:
        info = os.fstat(sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # captured or closed: nothing to check
        return
    if stat.S_ISCHR(info.st_mode) and info.st_rdev == os.makedev(1, 7):
        raise LocsecError("standard output is /dev/full: the report cannot be written")


@contextmanager
def extreme_input_named(scenario: Any) -> Iterator[None]:
    """A results file refused for a non-finite number (:class:`locsec.store.NonFiniteResult`)
    names the scenario's most extreme input, its likely cause, in a note the error line adds."""
    from locsec.store import NonFiniteResult

    try:
        yield
    except NonFiniteResult as exc:
        field, value = scenario.extreme_field()
        if field:
            exc.add_note(f"the most extreme input is {field} = {value!r}")
        raise
