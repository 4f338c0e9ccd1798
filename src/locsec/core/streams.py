"""Random streams by block of runs: draws that do not depend on how runs are grouped.

Runs are split into fixed blocks of :data:`RUN_BLOCK` runs; each block has its own generators,
spawned from ``SeedSequence(seed)``. :class:`RunStreams` looks like a ``numpy.random.Generator``
for draws whose leading axis is the runs of several consecutive blocks: each block's slice comes
from that block's own generator. So a run's random numbers are the same whether it is simulated
alone, in a chunk of 50 runs, in a thread or in another process, and for any particle count.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = ["RUN_BLOCK", "RandomSource", "RunStreams", "block_sizes"]

#: Runs per random-stream block.
RUN_BLOCK = 10


def block_sizes(runs: int, block: int = RUN_BLOCK) -> list[int]:
    """Sizes of the consecutive blocks that make up ``runs`` runs."""
    return [min(block, runs - start) for start in range(0, runs, block)]


@runtime_checkable
class RandomSource(Protocol):
    """The draws the controllers and the adversary's filters take from their random source: a
    ``numpy.random.Generator`` or a :class:`RunStreams` (the rollout's and the environments'
    streams).

    Both give arrays of the requested shape; a :class:`RunStreams` needs the runs as its
    leading axis (every draw is per run: the random baseline's input noise, the systematic
    belief samples of :func:`locsec.core.resampling.systematic_points`, a filter's particles,
    disturbances and resampling uniforms). The compiled filter step
    (:func:`locsec.adversary.kernels.fused_step`) draws from the generators themselves, so it
    takes one of these two classes and refuses any other source.

    Methods
    -------
    standard_normal(size)
        Standard-normal draws of shape ``size``.
    random(size)
        Uniform draws on ``[0, 1)`` of shape ``size``.
    """

    def standard_normal(self, size: int | tuple[int, ...]) -> NDArray[np.float64]:
        """Standard-normal draws of shape ``size``."""
        ...

    def random(self, size: int | tuple[int, ...]) -> NDArray[np.float64]:
        """Uniform draws on ``[0, 1)`` of shape ``size``."""
        ...


class RunStreams:
    """Draws over the runs of consecutive blocks, each block from its own generator.

    Parameters
    ----------
    generators : sequence of numpy.random.Generator
        One per block.
    sizes : sequence of int
        Runs in each block.
    """

    def __init__(self, generators: Sequence[np.random.Generator], sizes: Sequence[int]) -> None:
        if len(generators) != len(sizes):
            raise ValueError("one generator per block is needed")
        self.generators = list(generators)
        self.sizes = list(sizes)
        self.runs = int(sum(sizes))

    def _fill(self, method: str, size: int | tuple[int, ...]) -> NDArray[np.float64]:
        shape = (size,) if isinstance(size, int | np.integer) else tuple(size)
        if not shape or shape[0] != self.runs:
            raise ValueError(f"draws must have the runs ({self.runs}) as leading axis, got {shape}")
        out = np.empty(shape)
        start = 0
        for gen, n in zip(self.generators, self.sizes, strict=True):
            getattr(gen, method)(out=out[start : start + n])
            start += n
        return out

    def standard_normal(self, size: int | tuple[int, ...]) -> NDArray[np.float64]:
        """Standard-normal draws of shape ``size`` (leading axis: runs)."""
        return self._fill("standard_normal", size)

    def random(self, size: int | tuple[int, ...]) -> NDArray[np.float64]:
        """Uniform draws on ``[0, 1)`` of shape ``size`` (leading axis: runs)."""
        return self._fill("random", size)
