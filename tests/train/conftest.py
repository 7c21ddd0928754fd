"""Fixtures of the tests of training/ (scripts run from the repository, not the package)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def training_script():
    """``load(name)``: the module of ``training/<name>.py``, imported from its file."""
    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, ROOT / "training" / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod

    return load
