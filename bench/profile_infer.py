"""Where whole-model inference spends its time: wall time per component, median of reps.

Wraps the network's parts (ASPFNet, ADRP with its SCN, each stage's cost volume, 3D U-Net,
softmax and regression, the ADIA hypotheses) with perf_counter timers, in place; the model
and inputs are those of ``bench_pipeline`` (random weights, DTU-like arc), under
``torch.inference_mode``. Each row is the median over the reps of that part alone, so the
rows need not add up to the median total exactly ("other" is the difference).

  python -m bench.profile_infer --size 640x512:3 --planes 16,64,16,8 --reps 3
  python -m bench.profile_infer --device cuda --amp bf16 --backend warp --size 1280x960:7 --reps 10

On CUDA every timer synchronises the device on entry and exit, so a row is that part's GPU
time plus its own launch overhead, and the total (timed the same way) is a little above the
unsynchronised figure of ``bench_pipeline``; the parts' shares are what this is for.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections import defaultdict
from contextlib import contextmanager

import torch

from aramvs.bench.harness import device_name
from bench.bench_pipeline import _autocast, _size, arc_views

TIMES: dict[str, list[float]] = defaultdict(list)
_current: dict[str, float] = defaultdict(float)
_SYNC = {"cuda": False}


def _sync() -> None:
    if _SYNC["cuda"]:
        torch.cuda.synchronize()


@contextmanager
def _timed(name: str):
    _sync()
    t0 = time.perf_counter()
    try:
        yield
    finally:
        _sync()
        _current[name] += time.perf_counter() - t0


def _wrap(module, attr: str, name: str):
    fn = getattr(module, attr)

    def inner(*a, **k):
        with _timed(name):
            return fn(*a, **k)

    setattr(module, attr, inner)


def _hook_module(mod: torch.nn.Module, name: str):
    fwd = mod.forward

    def inner(*a, **k):
        with _timed(name):
            return fwd(*a, **k)

    mod.forward = inner


def instrument(model) -> None:
    """Wrap the model's parts and the ops the stages call with timers (in place)."""
    import aramvs.model.network as network
    import aramvs.model.stage as stage

    _hook_module(model.features, "features (ASPFNet)")
    if model.adrp is not None:
        _hook_module(model.adrp, "ADRP (SCN)")
    _wrap(network, "refine_hypotheses", "hypotheses (ADIA, stages 3-4)")
    _wrap(network, "stage_projections", "projections")
    for k, st in enumerate(model.stages):
        _hook_module(st.regularise, f"stage {k + 1} 3D U-Net")
    # The stage module looks these names up in its own namespace at call time.
    orig_cv, orig_reg, orig_softmax = stage.homography_warp_variance, stage.depth_regression, torch.softmax
    counter = {"k": 0}

    def cv(*a, **kw):
        D = a[4].shape[1]
        with _timed(f"stage {counter['k'] + 1} cost volume (D={D})"):
            return orig_cv(*a, **kw)

    def reg(*a, **kw):
        with _timed(f"stage {counter['k'] + 1} regression"):
            out = orig_reg(*a, **kw)
        counter["k"] = (counter["k"] + 1) % len(model.stages)
        return out

    stage.homography_warp_variance = cv
    stage.depth_regression = reg

    class _SoftmaxTimer:
        def __getattr__(self, item):
            return getattr(torch, item)

        @staticmethod
        def softmax(*a, **kw):
            with _timed(f"stage {counter['k'] + 1} softmax"):
                return orig_softmax(*a, **kw)

    stage.torch = _SoftmaxTimer()


def main(argv=None) -> int:
    from aramvs.model import ARAIMVSNet, ModelConfig

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", default="640x512:3")
    ap.add_argument("--planes", default="16,64,16,8")
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--device", default="cpu", help="cpu or cuda[:k]")
    ap.add_argument("--amp", default="off", choices=("off", "bf16"), help="bf16 autocast (CUDA only)")
    args = ap.parse_args(argv)
    H, W, N = _size(args.size)
    planes = tuple(int(x) for x in args.planes.split(","))
    dev = torch.device(args.device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        ap.error(f"--device {args.device}: torch sees no CUDA device")
    _SYNC["cuda"] = dev.type == "cuda"
    torch.manual_seed(0)
    model = ARAIMVSNet(ModelConfig(num_planes=planes), backend=args.backend).eval().to(dev)
    inp = arc_views(1, N, H, W, device=dev)
    instrument(model)
    totals = []
    with torch.inference_mode(), _autocast(args.amp, dev):
        model(*inp)  # warm-up (kernel builds, allocator, cuDNN autotuning)
        for _ in range(args.reps):
            _current.clear()
            _sync()
            t0 = time.perf_counter()
            model(*inp)
            _sync()
            totals.append(time.perf_counter() - t0)
            for k, v in _current.items():
                TIMES[k].append(v)
    total = statistics.median(totals)
    print(f"device: {device_name(dev)}; torch {torch.__version__}; backend {args.backend}; amp {args.amp}; "
          f"{W}x{H} N={N} planes {planes}; median of {args.reps}")
    print("| part | ms | share |\n|---|---|---|")
    acc = 0.0
    prec = 1 if dev.type == "cuda" else 0
    for k in sorted(TIMES, key=lambda n: (n.split()[:2] if n.startswith("stage") else ["0", n])):
        ms = statistics.median(TIMES[k]) * 1e3
        acc += ms
        print(f"| {k} | {ms:.{prec}f} | {ms / (total * 1e3):.0%} |")
    print(f"| other (checks, ranges, upsampling) | {total * 1e3 - acc:.{prec}f} | {(total * 1e3 - acc) / (total * 1e3):.0%} |")
    print(f"| **total** | {total * 1e3:.{prec}f} | 100% |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
