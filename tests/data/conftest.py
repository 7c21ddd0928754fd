"""Fixtures of the data tests: a seeded random generator (the real sample data fixture,
``shared_data``, is in tests/conftest.py)."""
from __future__ import annotations

import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))  # for _datafixtures


@pytest.fixture
def rng(request) -> np.random.Generator:
    """A generator seeded from the test's name: fresh per test, reproducible."""
    return np.random.default_rng(zlib.crc32(request.node.nodeid.encode()))
