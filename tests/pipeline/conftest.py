"""Fixtures shared by the pipeline tests: a tiny synthetic scene and a random checkpoint."""
from __future__ import annotations

import pytest

from _pipelinefixtures import random_checkpoint, tiny_scene


@pytest.fixture(scope="session")
def scene(tmp_path_factory):
    """The "tiny" preset, seed 11, 6 views (test_scoreboard has a scene of its own)."""
    return tiny_scene(tmp_path_factory.mktemp("s"), seed=11, num_views=6)


@pytest.fixture(scope="session")
def ckpt(tmp_path_factory):
    """A randomly initialised small network (seed 0)."""
    return random_checkpoint(tmp_path_factory.mktemp("ck") / "tiny.pt", seed=0)


@pytest.fixture(scope="module")
def model_and_item(scene, ckpt):
    """The random network (torch backend, eval mode) and the scene's item of view 1 (1 + 2 views)."""
    from aramvs.checkpoint import build_model, load_checkpoint
    from aramvs.data.datasets import SceneDataset

    model = build_model(load_checkpoint(ckpt), backend="torch").eval()
    ds = SceneDataset(scene, num_src=2, allow_fewer=True, load_gt=False, multiple=64)
    return model, ds[1]
