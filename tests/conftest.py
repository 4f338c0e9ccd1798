"""Shared fixtures: the letter's network and a few small random layouts."""

from __future__ import annotations

import numpy as np
import pytest

from locsec.config.scenario import letter_scenario

#: Section IV of the letter.
LETTER_NODES = np.array([[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]])


@pytest.fixture(scope="session")
def letter():
    return letter_scenario()


@pytest.fixture(scope="session")
def letter_plant(letter):
    return letter.build_plant()


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
