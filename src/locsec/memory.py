"""The memory limit a request is checked against, and the estimate of a request's cost.

Work is refused before it starts when its estimated memory exceeds :func:`memory_limit` (80 % of
the machine's memory unless set, e.g. with ``--max-memory`` or :func:`set_memory_limit`). The
estimates of whole studies are in :mod:`locsec.studies.estimate`; the filters check their own
particle arrays against the same limit.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from locsec.errors import LocsecError

__all__ = [
    "BASE_BYTES",
    "PARTICLE_BYTES",
    "Estimate",
    "check_memory",
    "duration_text",
    "gib_text",
    "machine_memory",
    "memory_limit",
    "set_memory_limit",
]

_override: float | None = None


#: Bytes per particle of a chunk while the filter runs (state, weights and temporaries).
PARTICLE_BYTES = 160
#: Memory of the interpreter with numpy and locsec imported.
BASE_BYTES = 150 * 2**20


def machine_memory() -> int:
    """The machine's memory in bytes (the cgroup limit when it is lower), or 8 GiB if unknown."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        total = 8 * 2**30
    try:
        with open("/sys/fs/cgroup/memory.max", encoding="ascii") as fh:
            text = fh.read().strip()
        if text.isdigit():
            total = min(total, int(text))
    except OSError:
        pass
    return int(total)


def set_memory_limit(gib: float | None) -> None:
    """Set the memory limit (GiB) that :func:`memory_limit` returns; ``None``: the default."""
    global _override
    _override = None if gib is None else float(gib)


def memory_limit() -> int:
    """The limit in bytes: the value set with :func:`set_memory_limit`, else 80 % of the machine."""
    if _override is not None:
        return int(_override * 2**30)
    return int(0.8 * machine_memory())


@dataclass(frozen=True)
class Estimate:
    """Estimated peak memory (bytes) and work (particle-steps) of a request.

    Parameters
    ----------
    memory : int
        Peak resident memory in bytes.
    particle_steps : int
        Particle updates of the adversary's filter (about 1e7 per second and core).
    what : str
        What was estimated, for messages.
    step_seconds : float
        Time that does not scale with the particles: the Python work of each time step of each
        chunk of runs (controller, streams, bookkeeping), which dominates with few particles.
    processes : int
        Processes the work is shared among side by side (compare's rows): the time shown is
        the work's over that many.
    """

    memory: int
    particle_steps: int
    what: str
    step_seconds: float = 0.0
    processes: int = 1

    @property
    def seconds(self) -> float:
        """The time :meth:`describe` shows: ``particle_steps / 1e7 + step_seconds`` over the
        :attr:`processes`."""
        return (self.particle_steps / 1e7 + self.step_seconds) / max(1, self.processes)

    def describe(self) -> str:
        """``"about 1.2 GiB and 3.4e+09 particle-steps (~6 min)"`` (memory alone without work)."""
        if self.particle_steps == 0 and self.step_seconds == 0:
            return f"about {gib_text(self.memory)}"
        seconds = self.seconds
        if self.particle_steps == 0:  # no filter (locsec bound): the time alone
            return f"about {gib_text(self.memory)} (~{duration_text(seconds)})"
        work = f"{self.particle_steps:.2g} particle-steps (~{duration_text(seconds)})"
        return f"about {gib_text(self.memory)} and {work}"


def gib_text(n: float) -> str:
    return f"{n / 2**30:.3g} GiB" if n >= 2**28 else f"{n / 2**20:.3g} MiB"


def duration_text(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.0f} h"
    return f"{seconds / 86400:.3g} days"


def check_memory(
    estimate: Estimate, option: str = "--max-memory", advice: str = "fewer runs, steps or particles"
) -> Estimate:
    """Raise :class:`LocsecError` if ``estimate`` needs more memory than :func:`memory_limit`.

    Parameters
    ----------
    estimate : Estimate
    option : str
        The option that raises the limit, named in the message (``--max-memory``, followed
        by ``GIB``; or a call such as ``locsec.memory.set_memory_limit(gib)``, as it is).
    advice : str
        What to use fewer of, named in the message.
    """
    limit = memory_limit()
    if estimate.memory > limit:
        raise LocsecError(
            f"{estimate.what} needs {estimate.describe()}, more than the memory limit "
            f"{gib_text(limit)}; use {advice} (or raise the limit with "
            f"{option if '(' in option else option + ' GIB'})"
        )
    return estimate
