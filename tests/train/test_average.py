"""training/average.py: the mean of a run's checkpoints, integer buffers from the last, and
the refusals (mismatched configs, the output over an input)."""
from __future__ import annotations

import pytest
import torch

from aramvs.checkpoint import load_checkpoint, save_checkpoint


@pytest.fixture(scope="module")
def avg(training_script):
    return training_script("average")


def _ckpt(path, w, steps, config=None, step=0):
    save_checkpoint(path, {"model_config": config or {"planes": [16, 8]}, "step": step,
                           "model": {"conv.weight": w, "bn.num_batches_tracked": torch.tensor(steps)}})
    return path


class TestAverageWeights:
    def test_mean_in_the_inputs_dtype(self, avg):
        a = {"w": torch.tensor([1.0, 2.0], dtype=torch.float32), "n": torch.tensor(3)}
        b = {"w": torch.tensor([2.0, 5.0], dtype=torch.float32), "n": torch.tensor(7)}
        out = avg.average_weights([a, b])
        assert out["w"].dtype == torch.float32 and torch.equal(out["w"], torch.tensor([1.5, 3.5]))
        assert out["n"].item() == 7  # integer buffers: the last checkpoint's

    def test_shape_mismatch_names_the_tensor(self, avg):
        with pytest.raises(ValueError, match="w: shapes differ"):
            avg.average_weights([{"w": torch.zeros(2)}, {"w": torch.zeros(3)}])


class TestMain:
    def test_writes_the_average_with_its_sources(self, avg, tmp_path, capsys):
        p1 = _ckpt(tmp_path / "a.pt", torch.full((2, 2), 1.0), 10, step=100)
        p2 = _ckpt(tmp_path / "b.pt", torch.full((2, 2), 3.0), 20, step=200)
        assert avg.main([str(tmp_path / "m.pt"), str(p1), str(p2)]) == 0
        m = load_checkpoint(tmp_path / "m.pt")
        assert torch.equal(m["model"]["conv.weight"], torch.full((2, 2), 2.0))
        assert m["model"]["bn.num_batches_tracked"].item() == 20 and m["step"] == 200
        assert [s["step"] for s in m["meta"]["averaged_from"]] == [100, 200]
        assert all(len(s["sha256"]) == 64 for s in m["meta"]["averaged_from"])

    def test_refuses_other_model_configs(self, avg, tmp_path, capsys):
        p1 = _ckpt(tmp_path / "a.pt", torch.zeros(2), 1)
        p2 = _ckpt(tmp_path / "b.pt", torch.zeros(2), 1, config={"planes": [32, 8]})
        assert avg.main([str(tmp_path / "m.pt"), str(p1), str(p2)]) == 2
        assert "b.pt: its model config differs" in capsys.readouterr().err
        assert not (tmp_path / "m.pt").exists()

    def test_never_writes_over_an_input(self, avg, tmp_path):
        p1 = _ckpt(tmp_path / "a.pt", torch.zeros(2), 1)
        p2 = _ckpt(tmp_path / "b.pt", torch.ones(2), 1)
        before = p1.read_bytes()
        with pytest.raises(SystemExit):
            avg.main([str(p1), str(p1), str(p2)])
        assert p1.read_bytes() == before

    def test_unreadable_checkpoint_is_named(self, avg, tmp_path, capsys):
        p1 = _ckpt(tmp_path / "a.pt", torch.zeros(2), 1)
        bad = tmp_path / "bad.pt"
        bad.write_bytes(b"not a checkpoint")
        assert avg.main([str(tmp_path / "m.pt"), str(p1), str(bad)]) == 2
        assert "bad.pt" in capsys.readouterr().err
