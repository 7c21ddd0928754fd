"""bench/bench_infer_io.py: what `aramvs infer` spends on the disk per view (CPU run)."""
from __future__ import annotations

import re

from bench.bench_infer_io import main


class TestBenchInferIO:
    def test_rows(self, scene, capsys):
        assert main([str(scene), "--num-src", "2", "--views", "2", "--device", "cpu"]) == 0
        printed = capsys.readouterr().out
        assert printed.startswith("device: ")
        rows = {k.strip(): v for k, v in re.findall(r"^\| (.+?) \| ([0-9.]+) \|$", printed, re.M)}
        for what in ("read a view's images (decode, resize, pad)", "write a view's files (with the PNG previews)",
                     "the same, its parts side by side on 3 writer threads (submit to done)",
                     "write a view's files (no previews)",
                     "loop thread: the view's arrays, the image made by the reading thread (now)",
                     "reading thread: the camera check and the uint8 reference image",
                     "reading thread: stack the images, then copy them to pin them (before)",
                     "reading thread: stack the cached resized images into a cached (pinned) buffer (now)"):
            assert float(rows[what]) >= 0, what
        assert float(rows["write a view's files (with the PNG previews)"]) > 0
