"""bench/lock_profile.py: the interpreter lock held by the start-up steps, on the CPU."""
from __future__ import annotations

import json

import pytest

from aramvs.kernels import _launch


class TestLockProfile:
    @pytest.mark.skipif(not _launch.available("cpu"), reason="Warp's CPU backend is not installed")
    def test_table_and_json(self, tmp_path, capsys):
        from bench import lock_profile

        path = tmp_path / "locks.json"
        assert lock_profile.main(["--json", str(path)]) == 0
        printed = capsys.readouterr().out
        assert "| import warp |" in printed and "| Warp initialised (_launch.warp()) |" in printed
        got = json.loads(path.read_text())
        assert [r["step"] for r in got["rows"]][-2:] == [
            "import warp", "Warp initialised (_launch.warp())"]
        assert all(r["s"] >= 0 and r["longest_wait_ms"] >= 0 and r["beyond_5ms_ms"] >= 0 for r in got["rows"])
