"""Whole-model benchmarks: inference per view and training steps, Warp vs torch kernels.

Random weights and a DTU-like camera arc (timing does not depend on what the network has
learned). Prints a table with the device name; the paper's figure for the DTU test setting
is 0.61 s and 5386 MB per view at 1280x960 with 7 views on an RTX 2080 Ti class card.

  python -m bench.bench_pipeline --device cuda
  python -m bench.bench_pipeline --device cpu --infer 640x512:3 --train 320x256:3
  python -m bench.bench_pipeline --device cuda --amp off,bf16 --train-batch 4 --json r.json
  python -m bench.bench_pipeline --device cuda --amp bf16 --channels-last off,on --train ''

Every (AMP, backend) pair runs in the same process, so the warp/torch ratios of the table
compare like with like. ``--channels-last off,on`` adds the CUDA memory-format A/B (the
runtime setting ``cuda_channels_last``, see aramvs.runtime) in the same process, with each
"on" row's largest final-depth difference from its "off" twin (same seeded weights).
--json writes the bench/results/ record (card, driver, torch and warp versions, commit,
rows of what / backend / amp / channels_last / ms / peak_mib).
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from contextlib import nullcontext
from datetime import date
from pathlib import Path

import torch

from aramvs.bench.harness import PeakMemory, device_name, time_ms
from aramvs.runtime import override


def arc_views(B: int, N: int, H: int, W: int, *, radius=600.0, step_deg=8.0, device="cpu"):
    """images [B,N,3,H,W], intrinsics [B,N,3,3], extrinsics [B,N,4,4], depth_range [B,2]."""
    f = 1.1 * W
    K = torch.tensor([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1]])
    Es = []
    for i in range(N):
        a = math.radians((i - (N - 1) / 2) * step_deg)
        c = torch.tensor([radius * math.sin(a), -80.0, -radius * math.cos(a)], dtype=torch.float64)
        fwd = -c / c.norm()
        right = torch.linalg.cross(torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64), fwd)
        right /= right.norm()
        R = torch.stack([right, torch.linalg.cross(fwd, right), fwd])
        E = torch.eye(4, dtype=torch.float64)
        E[:3, :3] = R
        E[:3, 3] = -R @ c
        Es.append(E.float())
    order = [N // 2] + [i for i in range(N) if i != N // 2]
    E = torch.stack([Es[i] for i in order])
    g = torch.Generator().manual_seed(0)
    imgs = torch.rand(B, N, 3, H, W, generator=g)
    return (imgs.to(device), K.expand(B, N, 3, 3).contiguous().to(device), E.expand(B, N, 4, 4).contiguous().to(device),
            torch.tensor([[425.0, 935.0]]).expand(B, 2).contiguous().to(device))


def _size(spec: str):
    wh, n = spec.split(":")
    w, h = (int(x) for x in wh.split("x"))
    return h, w, int(n)


def _autocast(amp: str, dev: torch.device):
    if amp == "off":
        return nullcontext()
    if dev.type != "cuda":
        raise SystemExit(f"--amp {amp}: bf16 autocast is for CUDA devices, not {dev}")
    return torch.autocast("cuda", dtype=torch.bfloat16)


def _versions(dev: torch.device) -> dict:
    info = {"date": str(date.today()), "card": device_name(dev), "torch": torch.__version__}
    try:
        import warp

        info["warp"] = warp.__version__
    except ImportError:
        info["warp"] = None
    if dev.type == "cuda":
        try:
            info["driver"] = subprocess.run(
                ["nvidia-smi", "--query-gpu=driver_version", "--format=csv,noheader"],
                capture_output=True, text=True, timeout=30).stdout.strip().splitlines()[0]
        except (OSError, IndexError, subprocess.SubprocessError):
            info["driver"] = None
    try:
        info["commit"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                        text=True, timeout=30, cwd=Path(__file__).parent).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        info["commit"] = None
    return info


def main(argv=None) -> int:
    from aramvs.model import ARAIMVSNet, ModelConfig, mvs_loss

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--infer", default="1280x960:7", help="WxH:views for inference ('' to skip)")
    ap.add_argument("--infer-planes", default="16,64,16,8")
    ap.add_argument("--train", default="640x512:3", help="WxH:views for training steps ('' to skip)")
    ap.add_argument("--train-batch", default="1,2")
    ap.add_argument("--backends", default="torch,warp")
    ap.add_argument("--reps", type=int, default=0)
    ap.add_argument("--amp", default="off", help="comma list of off,bf16 (bf16 autocast: CUDA only)")
    ap.add_argument("--channels-last", default="on",
                    help="comma list of off,on: CUDA convolutions on channels-last memory (A/B; "
                         "on is the runtime default)")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as a bench/results JSON")
    args = ap.parse_args(argv)
    amps = [a.strip() for a in args.amp.split(",") if a.strip()]
    bad = [a for a in amps if a not in ("off", "bf16")]
    if bad or not amps:
        ap.error(f"--amp: expected a comma list of off,bf16, got {args.amp!r}")
    mems = [m.strip() for m in args.channels_last.split(",") if m.strip()]
    if not mems or any(m not in ("off", "on") for m in mems):
        ap.error(f"--channels-last: expected a comma list of off,on, got {args.channels_last!r}")
    dev = torch.device(args.device)
    reps = args.reps or (10 if dev.type == "cuda" else 2)
    rows = []
    if dev.type == "cuda":
        torch.backends.cudnn.benchmark = True
    if args.infer:
        H, W, N = _size(args.infer)
        planes = tuple(int(x) for x in args.infer_planes.split(","))
        depth_off = {}
        for amp, backend, mem in ((a, k, m) for a in amps for k in args.backends.split(",") for m in mems):
            torch.manual_seed(0)
            model = ARAIMVSNet(ModelConfig(num_planes=planes), backend=backend).to(dev).eval()
            inp = arc_views(1, N, H, W, device=dev)
            with override(cuda_channels_last=mem == "on"), torch.no_grad(), _autocast(amp, dev):
                depth = model(*inp)["depth"].float()
                with PeakMemory(dev) as pm:
                    model(*inp)
                ms, _ = time_ms(lambda: model(*inp), dev, reps=reps, warmup=1)
            diff = "-"
            if mem == "off":
                depth_off[(amp, backend)] = depth
            elif (amp, backend) in depth_off:
                diff = f"{(depth - depth_off[(amp, backend)]).abs().max().item():.3g}"
            rows.append((f"infer {W}x{H} N={N} planes {planes}", backend, amp, mem, ms, pm.mb, diff))
            print(rows[-1], file=sys.stderr, flush=True)
            del model, inp, depth
    if args.train:
        H, W, N = _size(args.train)
        for B, amp, backend, mem in ((int(b), a, k, m) for b in args.train_batch.split(",") for a in amps
                                     for k in args.backends.split(",") for m in mems):
            torch.manual_seed(0)
            model = ARAIMVSNet(ModelConfig(), backend=backend).to(dev).train()
            opt = torch.optim.RMSprop(model.parameters(), lr=6e-4, weight_decay=1e-3)
            inp = arc_views(B, N, H, W, device=dev)
            gt = torch.full((B, H, W), 600.0, device=dev)

            def step():
                with override(cuda_channels_last=mem == "on"), _autocast(amp, dev):
                    out = model(*inp)
                    loss, _ = mvs_loss(out, gt, None, model.config)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()

            step()
            with PeakMemory(dev) as pm:
                step()
            ms, _ = time_ms(step, dev, reps=reps, warmup=1)
            rows.append((f"train step {W}x{H} N={N} B={B} planes (16,48,16,8)", backend, amp, mem, ms, pm.mb, "-"))
            print(rows[-1], file=sys.stderr, flush=True)
            del model, opt, inp
    print(f"device: {device_name(dev)}; torch {torch.__version__}; date {date.today()}")
    torch_ms = {(w, a, m): ms for w, b, a, m, ms, _, _ in rows if b == "torch"}
    off_ms = {(w, b, a): ms for w, b, a, m, ms, _, _ in rows if m == "off"}
    print("| what | backend | amp | channels-last | ms | peak MiB | torch/this | off/on | depth diff |")
    print("|---|---|---|---|---|---|---|---|---|")
    for what, b, a, m, ms, mb, diff in rows:
        ref, off = torch_ms.get((what, a, m)), off_ms.get((what, b, a))
        ratio = f"{ref / ms:.2f}x" if ref else "-"
        speedup = f"{off / ms:.2f}x" if off and m == "on" else "-"
        print(f"| {what} | {b} | {a} | {m} | {ms:.1f} | {mb:.0f} | {ratio} | {speedup} | {diff} |")
    if args.json:
        rec = _versions(dev)
        rec["source"] = "python -m bench.bench_pipeline " + " ".join(argv if argv is not None else sys.argv[1:])
        rec["rows"] = [{"what": w, "backend": b, "amp": a, "channels_last": m, "ms": round(ms, 2),
                        "peak_mib": round(mb), "depth_diff_vs_off": None if d == "-" else float(d)}
                       for w, b, a, m, ms, mb, d in rows]
        args.json.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.json.with_suffix(args.json.suffix + ".tmp")
        tmp.write_text(json.dumps(rec, indent=1) + "\n")
        tmp.replace(args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
