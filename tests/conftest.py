"""Shared fixtures: the letter's network and a few small random layouts."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from locsec.config.scenario import letter_scenario

# One hypothesis profile for every property test: no per-example deadline (the machines are shared
# and loaded, so a deadline is noise) and no "too slow" health check (each example runs NumPy
# batches on purpose). The examples per test stay each test's own choice (max_examples).
settings.register_profile("locsec", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "locsec"))

#: The repository's root (the tests live in tests/<layer>/, one folder per package layer).
ROOT = Path(__file__).resolve().parent.parent


def _load_docs_tables():
    """docs/docs_tables.py, the reference's table tool (docs tooling, not in the package)."""
    spec = importlib.util.spec_from_file_location("docs_tables", ROOT / "docs" / "docs_tables.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


#: docs/docs_tables.py, loaded once for the tests that check the reference's tables.
docs_tables = _load_docs_tables()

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
