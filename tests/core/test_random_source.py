"""The controllers' random source, :class:`locsec.core.streams.RandomSource`.

Root cause of the gap it closes (issue 20, item 5): ``decide(rng)`` was typed with a
``numpy.random.Generator`` while the rollout and the environments pass their controller stream, a
:class:`~locsec.core.streams.RunStreams`, hidden by two ``type: ignore[arg-type]``.
"""

from __future__ import annotations

import numpy as np

from locsec.core.resampling import systematic_points
from locsec.core.streams import RandomSource, RunStreams, block_sizes


def streams(runs: int, seed: int = 5) -> RunStreams:
    sizes = block_sizes(runs)
    gens = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(len(sizes))]
    return RunStreams(gens, sizes)


def test_a_generator_and_run_streams_are_random_sources():
    assert isinstance(np.random.default_rng(0), RandomSource)
    assert isinstance(streams(25), RandomSource)


def test_an_object_without_a_draw_is_not_a_random_source():
    class NormalOnly:
        def standard_normal(self, size):
            return np.zeros(size)

    assert not isinstance(NormalOnly(), RandomSource)


def test_both_give_the_shapes_the_controllers_ask_for():
    """The draws the controllers take: the random baseline's ``standard_normal((R, 2))`` and
    the systematic belief samples' ``random((R, 1))``, from either source."""
    weights = np.full((25, 40), 1.0 / 40)
    for source in (np.random.default_rng(1), streams(25)):
        assert source.standard_normal((25, 2)).shape == (25, 2)
        assert source.random((25, 1)).shape == (25, 1)
        idx = systematic_points(weights, 7, source)
        assert idx.shape == (25, 7)
        assert np.all((idx >= 0) & (idx < 40))
