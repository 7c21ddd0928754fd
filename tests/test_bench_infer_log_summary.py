"""bench/infer_log_summary.py: the one-line summary of an infer_log.jsonl."""
from __future__ import annotations

import json

from bench.infer_log_summary import main, summary


class TestInferLogSummary:
    def test_first_view_apart_from_the_warm_median(self, tmp_path):
        log = tmp_path / "infer_log.jsonl"
        recs = [{"view": 0, "seconds": 5.2, "size": [1280, 960], "peak_mb": 2400}]
        recs += [{"view": i, "seconds": s, "size": [1280, 960], "peak_mb": 2441} for i, s in
                 enumerate([0.07, 0.06, 0.08, 0.06, 0.5], start=1)]
        log.write_text("\n".join(json.dumps(r) for r in recs) + "\n")
        line = summary(str(log), "warp off")
        assert line == ("  warp off: 6 views, size [1280, 960], first view 5.20 s, network median 70.0 ms a view "
                        "(warm), peak 2441 MiB")

    def test_host_queueing_times(self, tmp_path):
        log = tmp_path / "infer_log.jsonl"
        host = [1.2, 0.4, 0.002, 0.001, 0.003]
        log.write_text("\n".join(json.dumps({"view": i, "seconds": 0.04, "host_seconds": h, "size": [64, 64],
                                              "peak_mb": 10}) for i, h in enumerate(host)) + "\n")
        assert summary(str(log)).endswith("; host queueing: first 1.20 s, second 0.40 s, median of the others 2.0 ms")

    @staticmethod
    def _log(tmp_path, key: str, values) -> str:
        """A log of small views, each with ``key`` set to the next of ``values``."""
        log = tmp_path / "infer_log.jsonl"
        log.write_text("\n".join(json.dumps({"view": i, "seconds": 0.04, "size": [64, 64], "peak_mb": 10, key: v})
                                 for i, v in enumerate(values)) + "\n")
        return str(log)

    def test_device_idle_before_the_views(self, tmp_path):
        line = summary(self._log(tmp_path, "idle_before", [0.0, 0.12, 0.002, 0.0, 0.003]))
        assert line.endswith("; the device idle before the second view 120 ms, before the others 5 ms in all")

    def test_the_waits_for_reads(self, tmp_path):
        line = summary(self._log(tmp_path, "read_wait", [0.61, 0.2, 0.01, 0.0, 0.03]))
        assert line.endswith("; waiting for reads: the first item 0.61 s, the second 0.20 s, the others 0.04 s in all")

    def test_missing_or_empty_log(self, tmp_path, capsys):
        assert summary(str(tmp_path / "none.jsonl")) is None
        (tmp_path / "empty.jsonl").write_text("\n")
        assert summary(str(tmp_path / "empty.jsonl")) is None
        assert main([str(tmp_path / "none.jsonl")]) == 0 and capsys.readouterr().out == ""
        assert main([]) == 2
