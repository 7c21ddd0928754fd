"""bench/regression_bwd_split.py: the regression backward's parts, on the CPU."""
from __future__ import annotations

import json

import pytest


class TestRegressionSplit:
    def test_table_and_json(self, tmp_path, capsys):
        from bench import regression_bwd_split as rs

        path = tmp_path / "split.json"
        assert rs.main(["--device", "cpu", "--cases", "train-stage4", "--reps", "2", "--json", str(path)]) == 0
        printed = capsys.readouterr().out
        assert "depth regression backward, split" in printed and "| train-stage4 |" in printed
        rows = json.loads(path.read_text())["rows"]
        assert len(rows) == 1 and all(rows[0][c] > 0 for c in rs.COLUMNS)

    def test_an_unknown_case_is_named(self, capsys):
        from bench import regression_bwd_split as rs

        with pytest.raises(SystemExit):
            rs.main(["--device", "cpu", "--cases", "no-such-case", "--reps", "1"])
        err = capsys.readouterr().err
        assert "no-such-case" in err and "train-stage2" in err
