"""Shared test fixtures: the location of the real sample data, and one torch thread."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path:
    env = os.environ.get("ARAMVS_SHARED_DATA")
    return Path(env) if env else (REPO / ".." / "shared" / "data").resolve()


@pytest.fixture(scope="session")
def shared_data() -> Path:
    d = shared_data_dir()
    if not d.is_dir():
        pytest.skip(f"real sample data not found at {d} (set ARAMVS_SHARED_DATA)")
    return d


@pytest.fixture
def one_torch_thread():
    """Run a test on one torch thread: on a loaded 2-core machine (CI, shared development
    boxes) OpenMP threads of tiny ops spin against each other and are ~5x slower. Folders of
    small-tensor tests use it for every test (autouse in their conftest.py)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
