"""Pack rendered synthetic training scenes small enough to carry to the GPU machine, and
unpack them there into the MVSNet scene layout that ``aramvs train --data scenes:DIR`` reads.

Used when a GPU call is too short to install Warp first (the renderer needs it; the torch
kernel backend does not): the scenes are rendered here, on the CPU, from the synthetic
world's train split, and travel as one compressed file per scene.

    python training/pack_scenes.py pack OUT_DIR --families objects,room,outdoor,weak \
        --per-family 10 --size 320x256 --views 12 --first-seed 100000
    python training/pack_scenes.py unpack OUT_DIR SCENES_DIR      # on the GPU machine

A packed scene keeps the images as JPEG (quality 95: the synthetic world's camera effects
already include JPEG artefacts; JPEG sources are kept byte for byte), the cameras, pair.txt
and masks verbatim, and each depth map as a 16-bit PNG of uint16 codes over that view's
[min, max] of valid depth (0 = no depth): a step of (max - min) / 65534, far below the
1/128-of-range depth interval training measures in. PNG's row filters make the smooth
depth maps 2.5x smaller than zlib on the raw codes (46 KiB against 117 KiB a 320x256 view).

    python training/pack_scenes.py pack OUT_DIR --from-scenes DIR   # scenes rendered before
"""
from __future__ import annotations

import argparse
import io
import json
import sys
from pathlib import Path

import numpy as np


def _steps(bits: int) -> int:
    if not 8 <= bits <= 16:
        raise SystemExit(f"--depth-bits {bits}: must be 8 ... 16")
    return 2**bits - 2  # code 0 = no depth, codes 1 .. steps + 1 span [lo, hi]


def _encode_depth(d: np.ndarray, steps: int = 65534):
    valid = np.isfinite(d) & (d > 0)
    if not valid.any():
        return np.zeros(d.shape, np.uint16), 0.0, 0.0
    lo, hi = float(d[valid].min()), float(d[valid].max())
    span = max(hi - lo, 1e-12)
    code = np.zeros(d.shape, np.uint16)
    code[valid] = 1 + np.round((d[valid] - lo) / span * steps).astype(np.uint16)
    return code, lo, hi


def _decode_depth(code: np.ndarray, lo: float, hi: float, steps: int = 65534) -> np.ndarray:
    d = np.zeros(code.shape, np.float32)
    v = code > 0
    d[v] = lo + (code[v].astype(np.float64) - 1) / steps * (hi - lo)
    return d


def _depth_png(code: np.ndarray, where: str) -> np.ndarray:
    import cv2

    ok, png = cv2.imencode(".png", code, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise SystemExit(f"{where}: could not encode as PNG")
    return png.reshape(-1)


def _load_pack(packed: Path):
    z = np.load(packed)
    meta = json.loads(bytes(z["meta"]).decode())
    if meta.get("depth_format") != "png16":
        raise SystemExit(f"{packed}: packed with an older format; pack it again")
    return z, meta


def pack_scene(scene: Path, dest: Path, depth_bits: int = 16) -> int:
    import cv2

    from aramvs.data.pfm import read_pfm

    steps = _steps(depth_bits)
    blobs: dict[str, np.ndarray] = {}
    meta = {"name": scene.name, "depth_format": "png16", "depth_steps": steps, "views": []}
    for img in sorted((scene / "images").iterdir()):
        vid = img.stem
        if img.suffix.lower() in (".jpg", ".jpeg"):
            blobs[f"img_{vid}"] = np.frombuffer(img.read_bytes(), np.uint8)
        else:
            bgr = cv2.imread(str(img), cv2.IMREAD_COLOR)
            ok, jpg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 95])
            if not ok:
                raise SystemExit(f"{img}: could not encode as JPEG")
            blobs[f"img_{vid}"] = jpg.reshape(-1)
        depth = read_pfm(scene / "depths" / f"{vid}.pfm")
        code, lo, hi = _encode_depth(np.asarray(depth, np.float32), steps)
        blobs[f"depth_{vid}"] = _depth_png(code, f"{scene / 'depths' / vid}.pfm")
        mask = scene / "masks" / f"{vid}.png"
        if mask.is_file():
            blobs[f"mask_{vid}"] = np.frombuffer(mask.read_bytes(), np.uint8)
        blobs[f"cam_{vid}"] = np.frombuffer((scene / "cams" / f"{vid}_cam.txt").read_bytes(), np.uint8)
        meta["views"].append({"id": vid, "depth_lo": lo, "depth_hi": hi})
    blobs["pair"] = np.frombuffer((scene / "pair.txt").read_bytes(), np.uint8)
    return _write_pack(blobs, meta, dest)


def _write_pack(blobs: dict, meta: dict, dest: Path) -> int:
    blobs["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    buf = io.BytesIO()
    np.savez(buf, **blobs)  # every blob is compressed already
    tmp = dest.with_suffix(".tmp")
    tmp.write_bytes(buf.getvalue())
    tmp.replace(dest)
    return dest.stat().st_size


def unpack_scene(packed: Path, root: Path) -> Path:
    import cv2

    from aramvs.data.pfm import write_pfm

    z, meta = _load_pack(packed)
    steps = int(meta.get("depth_steps", 65534))
    out = root / meta["name"]
    for sub in ("images", "depths", "cams", "masks"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    for v in meta["views"]:
        vid = v["id"]
        (out / "images" / f"{vid}.jpg").write_bytes(bytes(z[f"img_{vid}"]))
        code = cv2.imdecode(z[f"depth_{vid}"], cv2.IMREAD_UNCHANGED)
        write_pfm(out / "depths" / f"{vid}.pfm", _decode_depth(code, v["depth_lo"], v["depth_hi"], steps))
        if f"mask_{vid}" in z:
            (out / "masks" / f"{vid}.png").write_bytes(bytes(z[f"mask_{vid}"]))
        (out / "cams" / f"{vid}_cam.txt").write_bytes(bytes(z[f"cam_{vid}"]))
    (out / "pair.txt").write_bytes(bytes(z["pair"]))
    return out


def requantize_pack(packed: Path, dest: Path, depth_bits: int) -> int:
    """Re-encode a packed scene's depth codes with ``depth_bits`` bits (images, cameras, masks
    unchanged): 12 bits is a step of 1/4094 of the view's depth span, under 1/30 of the depth
    interval training measures in, and makes the depth blobs 2.4x smaller than 16 bits."""
    import cv2

    z, meta = _load_pack(packed)
    old, new = int(meta.get("depth_steps", 65534)), _steps(depth_bits)
    if new > old:
        raise SystemExit(f"{packed}: has {old} depth steps; requantizing cannot add precision")
    blobs = {k: z[k] for k in z.files if k != "meta"}
    for v in meta["views"]:
        key = f"depth_{v['id']}"
        code = cv2.imdecode(z[key], cv2.IMREAD_UNCHANGED).astype(np.int64)
        valid = code > 0
        q = np.zeros(code.shape, np.uint16)
        q[valid] = 1 + np.round((code[valid] - 1) * (new / old)).astype(np.uint16)
        blobs[key] = _depth_png(q, f"{packed}: {key}")
    meta["depth_steps"] = new
    return _write_pack(blobs, meta, dest)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("pack")
    p.add_argument("out")
    p.add_argument("--families", default="objects,room,outdoor,weak")
    p.add_argument("--per-family", type=int, default=10)
    p.add_argument("--size", default="320x256")
    p.add_argument("--views", type=int, default=12)
    p.add_argument("--first-seed", type=int, default=100_000)
    p.add_argument("--from-scenes", help="pack the scenes already rendered in this folder instead")
    p.add_argument("--scenes", default="",
                   help="render and pack these scenes only, by name (FAMILY_SEED,...; replaces existing packs)")
    p.add_argument("--depth-bits", type=int, default=16, help="bits per depth code (default 16; 12 halves the pack)")
    r = sub.add_parser("requantize", help="copy packs with fewer depth bits")
    r.add_argument("packed", nargs="+", help="folders of packed scenes")
    r.add_argument("out")
    r.add_argument("--depth-bits", type=int, default=12)
    r.add_argument("--max-scenes", type=int, default=0,
                   help="stop after this many scenes, taken in turn from each family (0: all)")
    u = sub.add_parser("unpack")
    u.add_argument("packed")
    u.add_argument("scenes")
    a = ap.parse_args(argv)
    if a.cmd == "unpack":
        files = sorted(Path(a.packed).glob("*.npz"))
        for f in files:
            unpack_scene(f, Path(a.scenes))
        print(f"unpacked {len(files)} scenes into {a.scenes}")
        return 0
    if a.cmd == "requantize":
        _steps(a.depth_bits)
        files = [f for d in a.packed for f in sorted(Path(d).glob("*.npz"))]
        if not files:
            raise SystemExit(f"{' '.join(a.packed)}: no packed scenes (*.npz)")
        by_family: dict[str, list[Path]] = {}
        for f in files:
            by_family.setdefault(f.stem.rsplit("_", 1)[0], []).append(f)
        order = [f for group in zip(*by_family.values()) for f in group]
        order += [f for f in files if f not in order]
        if a.max_scenes > 0:
            order = order[: a.max_scenes]
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        for f in order:
            requantize_pack(f, out / f.name, a.depth_bits)
        print(f"requantized {len(order)} scenes into {out}: "
              f"{sum(f.stat().st_size for f in out.glob('*.npz')) / 2**20:.1f} MiB")
        return 0

    import shutil
    import tempfile

    from aramvs.synth.config import preset
    from aramvs.synth.generate import generate_scene
    from aramvs.synth.splits import split_of

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.from_scenes:
        scenes = sorted(p for p in Path(a.from_scenes).iterdir() if (p / "pair.txt").is_file())
        if not scenes:
            raise SystemExit(f"--from-scenes {a.from_scenes}: no scene folders (with pair.txt) in it")
        for scene in scenes:
            dest = out / f"{scene.name}.npz"
            if not dest.is_file():
                pack_scene(scene, dest, a.depth_bits)
        print(f"packed {len(scenes)} scenes into {out}: "
              f"{sum(f.stat().st_size for f in out.glob('*.npz')) / 2**20:.1f} MiB")
        return 0
    w, h = (int(x) for x in a.size.split("x"))
    if a.scenes:
        jobs = []
        for name in a.scenes.split(","):
            fam, _, seed = name.strip().rpartition("_")
            if not fam or not seed.isdigit():
                raise SystemExit(f"--scenes: {name!r} is not FAMILY_SEED")
            jobs.append((fam, int(seed), True))
    else:
        jobs = [(fam, a.first_seed + fi * 10_000 + k, False)
                for fi, fam in enumerate(a.families.split(",")) for k in range(a.per_family)]
    for fam, seed, replace in jobs:
        if split_of(seed) != "train":
            raise SystemExit(f"seed {seed} is not in the train split")
        dest = out / f"{fam}_{seed}.npz"
        if dest.is_file() and not replace:
            continue
        with tempfile.TemporaryDirectory() as td:
            scene = Path(td) / f"{fam}_{seed}"
            generate_scene(preset(fam, seed=seed, width=w, height=h, num_views=a.views), scene, progress=False)
            if dest.is_file():
                dest.unlink()  # a hard link into other packs: break it rather than write through it
            pack_scene(scene, dest, a.depth_bits)
            shutil.rmtree(scene / "gt", ignore_errors=True)
        print(f"{dest.name}: {dest.stat().st_size / 2**20:.2f} MiB", flush=True)
    print(f"packed into {out}: {sum(f.stat().st_size for f in out.glob('*.npz')) / 2**20:.1f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
