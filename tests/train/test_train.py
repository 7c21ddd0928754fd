"""aramvs train: the loss falls, resume is exact (crash and SIGTERM), torchrun with gloo."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from aramvs.checkpoint import load_checkpoint
from aramvs.cli.main import main as cli

REPO = Path(__file__).resolve().parents[2]
def _wait_for_steps(p: subprocess.Popen, log: Path, steps: int = 2) -> None:
    """Wait until the training process ``p`` has logged ``steps`` steps; it must still run."""
    deadline = time.time() + 240
    while time.time() < deadline and p.poll() is None:
        if log.is_file() and len(log.read_text().splitlines()) >= steps:
            break
        time.sleep(0.2)
    assert p.poll() is None, "training ended before it could be interrupted"


TINY = ["--planes", "8,8,4,4", "--no-progress", "--log-every", "1", "--image-every", "1000", "--seed", "3"]


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from aramvs.synth import generate_scene, preset

    return generate_scene(preset("tiny", seed=5), tmp_path_factory.mktemp("synth") / "tiny", progress=False)


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    """An indoor scene: every pixel sees a surface, so every sample has the same valid count."""
    from aramvs.synth import generate_scene, preset

    cfg = preset("indoor", seed=2, width=128, height=128, num_views=12, supersample=1, gt_point_spacing=0.05,
                 pair_samples=3000)
    return generate_scene(cfg, tmp_path_factory.mktemp("synth") / "room", progress=False)


def _losses(run: Path) -> list[float]:
    recs = [json.loads(line) for line in (run / "train_log.jsonl").read_text().splitlines()]
    return [r["loss"] for r in recs if "loss" in r]


def _weights(run: Path) -> dict:
    return load_checkpoint(run / "ckpt" / "last.pt")["model"]


def _same_weights(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


class TestTrainLoop:
    def test_tiny_config_overfits_one_scene(self, scene, tmp_path):
        run = tmp_path / "run"
        assert cli(["train", "--data", str(scene), "--out", str(run), "--max-steps", "40", "--lr", "2e-3",
                    "--ckpt-every", "100", *TINY]) == 0
        losses = _losses(run)
        assert len(losses) == 40
        first, last = sum(losses[:8]) / 8, sum(losses[-8:]) / 8
        assert last < 0.6 * first, (first, last)
        ck = load_checkpoint(run / "ckpt" / "last.pt")
        assert ck["step"] == 40 and ck["meta"]["tag"] == "final"

    def test_backend_flag_same_loop(self, scene, tmp_path):
        """The same run with --backend warp and --backend torch.

        Step 1 (same weights) must give the same loss to float tolerance, step 2 (one update
        later) within 5 %. Later steps are not compared: RMSprop's first updates are
        ~lr * sign(g), so float-level differences in tiny gradient components move the
        weights apart, more with every step (step 3 differed by 8 % on this CPU, 2026-12-24,
        with the code of the previous CI run too). That the two backends' gradients are the
        same is tested in float64 at the model (test_warp_and_torch_backends_agree).
        """
        out = {}
        for b in ("warp", "torch"):
            run = tmp_path / b
            assert cli(["train", "--data", str(scene), "--out", str(run), "--max-steps", "3", "--backend", b, *TINY]) == 0
            out[b] = _losses(run)
        assert len(out["warp"]) == len(out["torch"]) == 3
        assert all(math.isfinite(v) for v in out["warp"] + out["torch"])
        assert out["warp"][0] == pytest.approx(out["torch"][0], rel=1e-4)
        assert out["warp"][1] == pytest.approx(out["torch"][1], rel=0.05)

    def test_crash_then_resume_is_exact(self, scene, tmp_path):
        from aramvs.model import ModelConfig
        from aramvs.train import TrainConfig, train

        args = ["--data", str(scene), "--max-steps", "6", "--ckpt-every", "2", *TINY]
        assert cli(["train", "--out", str(tmp_path / "a"), *args]) == 0
        cfg = TrainConfig.from_dict(dict(load_checkpoint(tmp_path / "a" / "ckpt" / "last.pt")["train_config"],
                                         out_dir=str(tmp_path / "b")))
        mcfg = ModelConfig.from_dict(load_checkpoint(tmp_path / "a" / "ckpt" / "last.pt")["model_config"])

        def crash(step):
            if step == 3:
                raise RuntimeError("simulated crash")

        with pytest.raises(RuntimeError, match="simulated crash"):
            train(mcfg, cfg, after_step=crash)
        assert load_checkpoint(tmp_path / "b" / "ckpt" / "last.pt")["step"] == 2
        assert cli(["train", "--out", str(tmp_path / "b"), "--resume", "--no-progress"]) == 0
        assert _same_weights(_weights(tmp_path / "a"), _weights(tmp_path / "b"))

    def test_sigterm_writes_checkpoint_and_resume_is_exact(self, scene, tmp_path):
        args = ["--data", str(scene), "--max-steps", "8", "--ckpt-every", "100", *TINY]
        assert cli(["train", "--out", str(tmp_path / "a"), *args]) == 0
        b = tmp_path / "b"
        # the interrupted part runs with this process's thread count, as run "a" and the
        # resumption do here (another count sums in another order: not the same weights)
        env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS=str(torch.get_num_threads()))
        p = subprocess.Popen([sys.executable, "-m", "aramvs.cli.main", "train", "--out", str(b), *args],
                             cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        _wait_for_steps(p, b / "train_log.jsonl")
        p.send_signal(signal.SIGTERM)
        out, _ = p.communicate(timeout=240)
        assert p.returncode == 130, out
        ck = load_checkpoint(b / "ckpt" / "last.pt")
        assert ck["meta"]["tag"] == "signal" and 2 <= ck["step"] < 8
        assert cli(["train", "--out", str(b), "--resume", "--no-progress"]) == 0
        assert _same_weights(_weights(tmp_path / "a"), _weights(b))

    def test_sigterm_to_the_process_group_with_workers_writes_checkpoint(self, scene, tmp_path):
        # what timeout(1) and Slurm do: the signal reaches the DataLoader workers too
        run = tmp_path / "g"
        args = ["--data", str(scene), "--max-steps", "1000", "--ckpt-every", "100", "--workers", "2", *TINY]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        p = subprocess.Popen([sys.executable, "-m", "aramvs.cli.main", "train", "--out", str(run), *args],
                             cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             start_new_session=True)
        _wait_for_steps(p, run / "train_log.jsonl")
        os.killpg(p.pid, signal.SIGTERM)
        out, _ = p.communicate(timeout=240)
        assert p.returncode == 130, out
        assert load_checkpoint(run / "ckpt" / "last.pt")["meta"]["tag"] == "signal"

    def test_src_pool_draws_sources_from_the_best_n(self, scene, tmp_path):
        from aramvs.train.data import build_dataset

        ds = build_dataset([str(scene)], num_src=2, max_size=None, seed=1, src_pool=4)
        assert ds.sampling.mode == "random" and all(len(srcs) == 4 for _, _, srcs in ds.items)
        assert build_dataset([str(scene)], num_src=2, max_size=None, seed=1).sampling.mode == "top"
        run = tmp_path / "run"
        assert cli(["train", "--data", str(scene), "--out", str(run), "--max-steps", "2", "--num-src", "2",
                    "--src-pool", "4", *TINY]) == 0
        assert load_checkpoint(run / "ckpt" / "last.pt")["train_config"]["src_pool"] == 4

    def test_refuses_to_overwrite_a_run(self, scene, tmp_path):
        run = tmp_path / "run"
        assert cli(["train", "--data", str(scene), "--out", str(run), "--max-steps", "1", *TINY]) == 0
        assert cli(["train", "--data", str(scene), "--out", str(run), "--max-steps", "1", *TINY]) == 2

    def test_bad_data_is_a_clear_error(self, tmp_path, capsys):
        assert cli(["train", "--data", str(tmp_path / "nope"), "--out", str(tmp_path / "r"), *TINY]) == 2
        assert "does not exist" in capsys.readouterr().err

    def test_resume_refuses_settings_from_another_version(self, scene, tmp_path, capsys):
        from aramvs.checkpoint import save_checkpoint

        run = tmp_path / "run"
        assert cli(["train", "--data", str(scene), "--out", str(run), "--max-steps", "1", *TINY]) == 0
        ck = load_checkpoint(run / "ckpt" / "last.pt")
        ck["train_config"] = dict(ck["train_config"], warmup_steps=100)  # a setting this version lacks
        save_checkpoint(run / "ckpt" / "last.pt", {k: v for k, v in ck.items() if not k.startswith("_")})
        assert cli(["train", "--out", str(run), "--resume", "--max-steps", "2", "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert "warmup_steps" in err and "--init" in err

    def test_untrusted_checkpoint_is_refused(self, scene, tmp_path, capsys):
        bad = tmp_path / "evil.pt"

        class Evil:
            def __reduce__(self):
                return (os.system, ("echo pwned",))

        torch.save({"format": "aramvs-checkpoint", "x": Evil()}, bad)
        assert cli(["train", "--data", str(scene), "--out", str(tmp_path / "r"), "--init", str(bad), *TINY]) == 2
        assert "refused to load" in capsys.readouterr().err

    def test_init_into_an_ablation_drops_the_modules_it_lacks(self, scene, tmp_path, capsys):
        full = tmp_path / "full"
        assert cli(["train", "--data", str(scene), "--out", str(full), "--max-steps", "1", *TINY]) == 0
        src = _weights(full)
        capsys.readouterr()
        abl = tmp_path / "no_adrp"
        assert cli(["train", "--data", str(scene), "--out", str(abl), "--max-steps", "1", "--init",
                    str(full / "ckpt" / "last.pt"), "--no-adrp", "--lr", "1e-30", *TINY]) == 0
        err = capsys.readouterr().err
        assert "left out" in err and "adrp.scn" in err
        ck = load_checkpoint(abl / "ckpt" / "last.pt")
        assert ck["model_config"]["adrp"] is False
        got = ck["model"]
        assert not any(k.startswith("adrp.scn") for k in got)
        shared = [k for k in got if k in src and "running" not in k and "num_batches" not in k]
        assert shared and all(torch.allclose(got[k], src[k], rtol=0, atol=1e-20) for k in shared)  # the loaded ones


class TestDistributed:
    def test_two_gloo_ranks_match_single_process(self, room, tmp_path):
        """2 gloo ranks x batch 1 == 1 process x batch 1 x 2 accumulated micro-batches.

        Both see the same samples per step with per-sample BatchNorm statistics (SyncBN is
        CUDA-only), so losses and parameters agree; BN running buffers differ by design.
        Plain SGD keeps the update linear in the averaged gradient (RMSprop's first steps are
        ~sign(g), which would hide a wrong average and amplify rounding).
        """
        steps = "3"
        common = ["--data", str(room), "--max-steps", steps, "--ckpt-every", "100", "--num-src", "1",
                  "--optimizer", "sgd", "--lr", "1e-4", "--weight-decay", "0", *TINY]
        assert cli(["train", "--out", str(tmp_path / "single"), "--batch-size", "1", "--accumulate", "2", *common]) == 0
        env = dict(os.environ, OMP_NUM_THREADS="1", ARAMVS_CPU_THREADS="1")
        cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
               "-m", "aramvs.cli.main", "train", "--out", str(tmp_path / "ddp"), "--batch-size", "1",
               "--device", "cpu", *common]
        res = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
        ck = load_checkpoint(tmp_path / "ddp" / "ckpt" / "last.pt")
        assert ck["meta"]["world_size"] == 2 and ck["meta"]["ranks_in_sync"] is True
        torch.testing.assert_close(torch.tensor(_losses(tmp_path / "ddp")), torch.tensor(_losses(tmp_path / "single")),
                                   rtol=1e-4, atol=1e-4)
        a, b = _weights(tmp_path / "single"), _weights(tmp_path / "ddp")
        for k in [k for k in a if not k.endswith(("running_mean", "running_var", "num_batches_tracked"))]:
            torch.testing.assert_close(a[k].double(), b[k].double(), rtol=1e-3, atol=1e-5, msg=k)
        # resume the 2-process run in one process: it continues the same global sample order
        assert ck["epoch_samples"] == 6
        assert cli(["train", "--out", str(tmp_path / "ddp"), "--resume", "--max-steps", "5", "--no-progress",
                    "--device", "cpu"]) == 0
        ck2 = load_checkpoint(tmp_path / "ddp" / "ckpt" / "last.pt")
        assert ck2["step"] == 5 and ck2["epoch_samples"] == 8 and ck2["meta"]["world_size"] == 1
