"""Figures drawn in other processes while the main one computes and writes its tables.

Importing matplotlib and drawing a figure are pure CPU work in one thread (about 1 s and 0.5 s a
figure, PNG and PDF), which the main process would otherwise do after the computing, one figure
after the other. A :class:`FigurePool` forks its workers when a command starts (before the
computing's threads, while the main process is still importing on one core), imports matplotlib
in each of them at once, and draws each figure (:func:`render`: its PNG and PDF bytes) in a worker
while the main process writes the CSV and JSON files; the bytes are then written into the results
folder by the main process (:meth:`FigurePool.write`), atomically, as :func:`plotting.save` does.

The bytes are those :func:`locsec.output.plotting.save` writes (the same library draws the same
figure from the same arrays). Where ``fork`` is not available (or ``workers=0``), every figure is
drawn in the main process when it is asked for: the same files, later.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import CancelledError, Future, ProcessPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["FIGURE_DEADLINE", "HEARTBEAT", "FigureJob", "FigurePool", "quiet", "render", "warm_up"]

#: Seconds between two "still drawing" calls while a figure is awaited from a worker.
HEARTBEAT = 1.5
#: Seconds a figure may take in a worker before the workers are stopped and it is drawn here (a
#: worker that hangs, e.g. forked while another thread held a lock, is not a dead one).
FIGURE_DEADLINE = 300.0


@dataclass(frozen=True)
class FigureJob:
    """One figure file pair: ``stem.png`` and ``stem.pdf``, drawn by the function ``builder``
    of :mod:`locsec.output.plotting` from plain arrays and values (sent to a worker by pickle)."""

    stem: str
    builder: str
    args: tuple[Any, ...] = ()
    kwargs: Mapping[str, Any] = field(default_factory=dict)


def render(job: FigureJob) -> dict[str, bytes]:
    """The PNG and PDF bytes of one figure (:func:`locsec.output.plotting.render`)."""
    from locsec.output import plotting

    fig = getattr(plotting, job.builder)(*job.args, **dict(job.kwargs))
    return plotting.render(fig)


def quiet() -> None:
    """A worker's start: interrupts are the main process's (which stops the workers)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def warm_up() -> None:
    """Import matplotlib and the figures' module (about 0.5 s of CPU), nothing drawn: a figure
    drawn ahead saves the next one only about 0.1 s of the 0.5 s it costs."""
    import locsec.output.plotting  # noqa: F401


def _fork_available() -> bool:
    return "fork" in multiprocessing.get_all_start_methods()


class FigurePool:
    """Draw figures in ``workers`` forked processes (0: in the main process, on demand).

    Parameters
    ----------
    workers : int
        Processes (default: 2 where the machine has at least 2 cores and ``fork`` exists,
        else 0). One imports matplotlib as soon as the pool is made (while the main process
        imports and computes), the others at their first figure: an import done ahead in each
        would take that CPU from the computing.
    """

    def __init__(self, workers: int | None = None) -> None:
        if workers is not None and (
            isinstance(workers, bool) or not isinstance(workers, int) or workers < 0
        ):
            from locsec.errors import ValidationError

            raise ValidationError("workers", workers, "must be a whole number >= 0 (0: here)")
        if workers is None:
            cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
            workers = min(2, cores or os.cpu_count() or 1) if _fork_available() else 0
            workers = workers if workers >= 2 else 0  # one core: nothing to overlap with
        self._jobs: dict[str, FigureJob] = {}
        self._futures: dict[str, Future[dict[str, bytes]]] = {}
        self._executor: ProcessPoolExecutor | None = None
        #: Called with ``(stem, k, n)`` after the ``k``-th of ``n`` figures is written.
        self.progress: Callable[[str, int, int], None] | None = None
        #: Called with ``(stem, k, n)`` every :data:`HEARTBEAT` seconds while the ``k``-th of
        #: ``n`` figures is still being drawn by a worker (no silent wait).
        self.waiting: Callable[[str, int, int], None] | None = None
        if workers > 0 and _fork_available():
            context = multiprocessing.get_context("fork")
            self._executor = ProcessPoolExecutor(
                max_workers=workers, mp_context=context, initializer=quiet
            )
            self._executor.submit(warm_up)  # forks every worker now; one of them imports

    @property
    def queued(self) -> set[str]:
        """The stems of the figures queued and not written yet."""
        return set(self._jobs)

    @property
    def parallel(self) -> bool:
        """True when the figures are drawn in other processes."""
        return self._executor is not None

    def submit(self, jobs: Sequence[FigureJob]) -> None:
        """Queue ``jobs`` (drawn now in a worker, or at :meth:`write` without workers)."""
        for job in jobs:
            self._jobs[job.stem] = job
            if self._executor is not None:
                try:
                    self._futures[job.stem] = self._executor.submit(render, job)
                except BrokenProcessPool:  # a worker died: the rest are drawn here
                    self.close(wait=False)

    def write(
        self, out_dir: str | Path, on_figure: Callable[[str], None] | None = None
    ) -> list[Path]:
        """Write every queued figure's ``stem.png`` and ``stem.pdf`` into ``out_dir``
        (atomically; in the order queued), waiting for the workers; returns the paths."""
        from locsec.output.figure_files import write_rendered

        paths: list[Path] = []
        for k, (stem, job) in enumerate(self._jobs.items(), 1):
            data = self._result(stem, job, k, len(self._jobs))
            paths += write_rendered(data, out_dir, stem)
            if on_figure is not None:
                on_figure(stem)
            if self.progress is not None:
                self.progress(stem, k, len(self._jobs))
        self._jobs.clear()
        self._futures.clear()
        return paths

    def _result(self, stem: str, job: FigureJob, k: int, n: int) -> dict[str, bytes]:
        future = self._futures.get(stem)
        if future is None:
            return render(job)
        started = time.perf_counter()
        try:
            while True:
                try:
                    return future.result(timeout=HEARTBEAT)
                except FutureTimeout:  # still drawing: say so, then wait on
                    if time.perf_counter() - started > FIGURE_DEADLINE:
                        self.close(wait=False)  # a hung worker: stop them, draw the rest here
                        return render(job)
                    if self.waiting is not None:
                        self.waiting(stem, k, n)
        except (BrokenProcessPool, CancelledError):  # a worker died, or the pool was closed
            return render(job)

    def close(self, wait: bool = True) -> None:
        """Stop the workers: once idle (``wait``), or at once, dropping queued figures."""
        executor, self._executor = self._executor, None
        if executor is None:
            return
        if not wait:
            for process in list(getattr(executor, "_processes", {}).values()):
                process.terminate()  # an interrupt or error: do not wait for a drawing
        executor.shutdown(wait=wait, cancel_futures=True)

    def __enter__(self) -> FigurePool:
        return self

    def __exit__(self, kind: type[BaseException] | None, *exc: object) -> None:
        self.close(wait=kind is None)
