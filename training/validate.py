"""Score checkpoints on the fixed validation items of the synthetic world's validation split.

    python training/validate.py CKPT [CKPT ...] [--size 320x256 --views 8 --scenes 8 --refs 2 --num-src 4]

The same items and rule the training loop's validation uses (``aramvs.train.validate``):
scenes of the validation split (seeds 2000-2999, never trained on), taken in turn from the
four world families, e1 / e3 / EPE of the final stage in intervals of (d_max - d_min) / 128
by the percentile-interval rule. Used to compare runs that trained on other data or
machines (a GPU run on packed scenes, a CPU run on the stream) on one footing.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--size", default="320x256")
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--refs", type=int, default=2)
    ap.add_argument("--num-src", type=int, default=4)
    ap.add_argument("--families", default="objects,room,outdoor,weak")
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--device", default="cpu",
                    help="where the items are rendered and scored (default cpu; cuda: float32, TF32 off)")
    ap.add_argument("--adia", choices=("zscore", "linear", "off"), default=None,
                    help="score with this ADIA mode instead of the checkpoint's (the ablation at inference)")
    ap.add_argument("--no-adrp", action="store_true",
                    help="score without ADRP (its scale network's weights are left out)")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import torch

    from aramvs.checkpoint import load_checkpoint, load_weights
    from aramvs.model import ARAIMVSNet, ModelConfig
    from aramvs.train.config import TrainConfig
    from aramvs.train.validate import Validator

    w, h = (int(x) for x in args.size.split("x"))
    cfg = TrainConfig(data=(), out_dir="unused", synth=tuple(args.families.split(",")), synth_size=(w, h), synth_views=args.views,
                      num_src=args.num_src, val_scenes=args.scenes, val_refs=args.refs)
    device = torch.device(args.device)
    val = Validator(cfg, device, amp=False)
    for path in args.checkpoints:
        ck = load_checkpoint(path)
        mc = ModelConfig.from_dict(ck["model_config"])
        if args.adia or args.no_adrp:
            mc = dataclasses.replace(mc, adia_mode=args.adia or mc.adia_mode, adrp=mc.adrp and not args.no_adrp)
        model = ARAIMVSNet(mc, backend=args.backend)
        load_weights(model, ck["model"], path)
        model.to(device)
        res = val.run(model)
        a = res["all"]
        fams = "  ".join(f"{k} {v['e1'] * 100:.2f}" for k, v in res.items() if k != "all")
        tag = f" [adia {mc.adia_mode}, adrp {'on' if mc.adrp else 'off'}]" if args.adia or args.no_adrp else ""
        print(f"{path}{tag}: step {ck.get('step')}  e1 {a['e1'] * 100:.2f}%  e3 {a['e3'] * 100:.2f}%  "
              f"epe {a['epe']:.2f}  ({fams})")
        print(json.dumps({"checkpoint": str(path), "step": ck.get("step"), "adia": mc.adia_mode, "adrp": mc.adrp,
                          "val": res}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
