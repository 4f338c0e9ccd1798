"""Local worker processes for studies: rollouts of one scenario side by side.

A comparison rolls out dozens of controllers on the same scenario, one after the other: with
few runs each rollout is one chunk, one thread (Python's work on small arrays holds the
interpreter), so a second core sat idle. :class:`RolloutPool` rolls them out in worker
processes instead, each on its own core; every rollout uses the scenario's seed (common random
numbers), so each result is the one the main process would compute (the same bits: a rollout
does not depend on where it runs). The progress of every decision reaches the main process
through a queue, so a bar still moves with every decision.

Workers leave Ctrl-C to the main process, which kills them at once (:func:`stop_workers`), and
die with it (``PR_SET_PDEATHSIG`` on Linux, and a thread that watches the parent):
:func:`worker_init`, which sweeps use too.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import pickle
import signal
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

__all__ = ["RolloutPool", "collect", "default_workers", "stop_workers", "worker_init"]

_PR_SET_PDEATHSIG = 1


def worker_init(parent: int) -> None:
    """In each worker: leave Ctrl-C to the parent, and die with it.

    The kernel kills the worker when its parent dies (``prctl(PR_SET_PDEATHSIG)`` on Linux); a
    thread also watches for the worker being orphaned (any platform, and the start-up race).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the workers itself
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    ppid = os.getppid()
    if parent not in (ppid, 0) and multiprocessing.get_start_method() == "fork":
        os._exit(1)  # the parent died before prctl took effect

    def watch() -> None:
        while os.getppid() == ppid:
            time.sleep(0.25)
        os._exit(1)

    threading.Thread(target=watch, name="locsec-parent-watch", daemon=True).start()


def stop_workers(pool: ProcessPoolExecutor) -> None:
    """Stop the pool now: pending jobs cancelled, workers killed (their unfinished work lost)."""
    # Taken before shutdown(), which forgets them.
    procs = list((getattr(pool, "_processes", None) or {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.kill()
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.join(timeout=2)
    if manager is not None:
        manager.join(timeout=2)


def default_workers() -> int:
    """Processes for side-by-side rollouts: 2 where the process may use at least 2 cores and
    ``fork`` exists (the workers inherit the imports), else 1 (in the main process)."""
    if "fork" not in multiprocessing.get_all_start_methods():
        return 1
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return 2 if (cores or 1) >= 2 else 1


def collect(future: Future[Any]) -> Any:
    """``future.result()``, a dead worker said in one line (:class:`~locsec.errors.LocsecError`)."""
    try:
        return future.result()
    except BrokenProcessPool:
        from locsec.errors import LocsecError

        raise LocsecError(
            "a worker process died (killed, or out of memory?): nothing was written"
        ) from None


# -- the rollout pool ------------------------------------------------------------------------
#: Each worker's roller (:func:`locsec.studies.letter.scenario_roller`), set by _start_roller.
_ROLL: Callable[[Any], Any] | None = None


def _start_roller(parent: int, scenario: Any, queue: Any) -> None:
    global _ROLL
    from locsec.studies.letter import scenario_roller

    worker_init(parent)
    _ROLL = scenario_roller(scenario, queue.put, workers=1)


def _roll(controller: Any) -> Any:
    assert _ROLL is not None  # set by the initializer
    return _ROLL(controller)


class RolloutPool:
    """Roll out controllers on one scenario in ``workers`` processes (1: here, in order).

    Parameters
    ----------
    scenario : Scenario
        Its plant, adversary, start and Monte Carlo settings (every rollout on its seed).
    progress : callable, optional
        Called in this process with the runs' worth of work done, as by
        :func:`locsec.sim.rollout.rollout` (from a thread of this process).
    workers : int, optional
        Default :func:`default_workers`. Controllers that cannot be sent to a process (a
        plugin's that does not pickle) are rolled out here.
    """

    def __init__(self, scenario: Any, progress: Any = None, workers: int | None = None) -> None:
        from locsec.checks import require_integer
        from locsec.studies.letter import scenario_roller

        require_integer("workers", workers, 1, optional=True)  # 0 never means "the default"
        self.workers = default_workers() if workers is None else int(workers)
        self._here = scenario_roller(scenario, progress, workers=1)
        self._pool: ProcessPoolExecutor | None = None
        self._drain: threading.Thread | None = None
        if self.workers > 1:
            context = multiprocessing.get_context("fork")
            # A SimpleQueue writes at once (no feeder thread): a worker's last progress is in
            # the pipe before its result, so the end marker below comes after every count.
            self._queue = context.SimpleQueue()
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=context,
                initializer=_start_roller,
                initargs=(os.getpid(), scenario, self._queue),
            )
            self._drain = threading.Thread(
                target=self._forward, args=(progress,), name="locsec-progress", daemon=True
            )
            self._drain.start()

    def _forward(self, progress: Any) -> None:
        while True:
            done = self._queue.get()
            if done is None:
                return
            if progress is not None:
                progress(done)

    def submit(self, controller: Any) -> Future[Any]:
        """The rollout of ``controller`` (started in a worker, or computed here now)."""
        if self._pool is not None:
            try:
                pickle.dumps(controller)
            except Exception:  # whatever a plugin's object raises: rolled out here
                pass
            else:
                return self._pool.submit(_roll, controller)
        future: Future[Any] = Future()
        future.set_result(self._here(controller))
        return future

    def close(self, interrupted: bool = False) -> None:
        """Wait for the workers and stop them (``interrupted``: kill them at once)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if interrupted:
            stop_workers(pool)  # the progress thread is a daemon: left blocked on its queue
            return
        pool.shutdown(wait=True)
        self._queue.put(None)  # after every worker's last count: the progress thread ends
        if self._drain is not None:
            self._drain.join()

    def __enter__(self) -> RolloutPool:
        return self

    def __exit__(self, kind: type[BaseException] | None, *exc: object) -> None:
        self.close(interrupted=kind is not None)
