"""What :func:`aramvs.pipeline.infer.infer_scene` writes of a finished view: its host arrays cut
to the valid window, its files (camera, image, previews, then the two maps that mark it done)
and its line of the run's log."""
from __future__ import annotations

import json
from pathlib import Path


def view_arrays(item: dict, plan, res: dict, config) -> dict:
    """What :func:`write_view` writes of a view, as host arrays cut back to the valid window
    (taken in the calling thread, so the device memory is free before the files are written)."""
    depth = res["depth"][0].float().cpu().numpy()
    conf = (res["confidence"] if config.confidence == "final" else res["confidence_per_stage"][:, 0])[0]
    conf = conf.float().cpu().numpy()
    ys, xs = plan.valid_window
    K = item["intrinsics"][0].double().numpy().copy()
    K[0, 2] -= xs.start
    K[1, 2] -= ys.start
    return {"depth": depth[ys, xs], "confidence": conf[ys, xs], "K": K,
            "image": item["images"][0].permute(1, 2, 0).numpy()[ys, xs]}


def write_view(out: Path, vid: int, arrays: dict, cam, config) -> None:
    """The view's camera, image, previews and maps; the depth and confidence maps last
    (their presence marks the view as done)."""
    from aramvs.data.cams import Camera, write_cam
    from aramvs.data.pfm import write_pfm
    from aramvs.viz import colorize_confidence, colorize_depth, write_png

    depth, conf = arrays["depth"], arrays["confidence"]
    write_cam(out / "cams" / f"{vid:08d}_cam.txt",
              Camera(K=arrays["K"], E=cam.E, depth_min=cam.depth_min, depth_max=cam.depth_max,
                     depth_interval=cam.depth_interval, num_planes=cam.num_planes))
    write_png(out / "images" / f"{vid:08d}.png", arrays["image"])
    if config.previews:
        write_png(out / "depth_est" / f"{vid:08d}.png", colorize_depth(depth))
        write_png(out / "confidence" / f"{vid:08d}.png", colorize_confidence(conf))
    write_pfm(out / "confidence" / f"{vid:08d}.pfm", conf)
    write_pfm(out / "depth_est" / f"{vid:08d}.pfm", depth)


def log_record(log, rec: dict) -> None:
    log.write(json.dumps(rec) + "\n")
    log.flush()
