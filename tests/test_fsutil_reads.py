"""aramvs.fsutil.read_file and read_ends: the bytes of Path.read_bytes in fewer system calls."""
from __future__ import annotations

import os

import numpy as np
import pytest

from aramvs import fsutil
from aramvs.fsutil import read_ends, read_file


@pytest.fixture
def files(tmp_path):
    rng = np.random.default_rng(0)
    out = {}
    for name, n in (("empty", 0), ("small", 100), ("edge", fsutil.ENDS), ("big", 3 * fsutil.ENDS + 17)):
        p = tmp_path / name
        p.write_bytes(rng.integers(0, 256, n, dtype="uint8").tobytes())
        out[name] = p
    return out


class TestReadFile:
    def test_the_bytes_of_read_bytes(self, files):
        for p in files.values():
            assert read_file(p) == p.read_bytes()
            assert read_file(str(p)) == p.read_bytes()

    def test_four_calls_for_a_regular_file(self, files, monkeypatch):
        calls = []
        for name in ("open", "fstat", "read", "close"):
            real = getattr(os, name)
            monkeypatch.setattr(os, name, lambda *a, _r=real, _n=name, **k: calls.append(_n) or _r(*a, **k))
        assert read_file(files["big"]) == files["big"].read_bytes()
        assert calls == ["open", "fstat", "read", "close"]

    @pytest.mark.parametrize("delta", [-50, 7])
    def test_a_size_that_was_wrong_reads_to_the_end(self, files, monkeypatch, delta):
        """A file that grew or shrank after its size was asked (or a file system that says
        another size) is still read whole."""
        real = os.fstat

        class _Stat:
            def __init__(self, st):
                self.st_size = max(st.st_size + delta, 0)

        monkeypatch.setattr(os, "fstat", lambda fd: _Stat(real(fd)))
        assert read_file(files["big"]) == files["big"].read_bytes()
        assert read_file(files["small"]) == files["small"].read_bytes()

    def test_errors_are_os_errors(self, tmp_path):
        with pytest.raises(FileNotFoundError):
            read_file(tmp_path / "none")
        with pytest.raises(OSError):
            read_file(tmp_path)  # a folder


class TestReadEnds:
    def test_the_ends_and_the_size(self, files):
        for name, p in files.items():
            data = p.read_bytes()
            head, tail, total = read_ends(p)
            assert total == len(data) and head == data[:fsutil.ENDS], name
            assert tail == (data[-fsutil.ENDS:] if data else b""), name
            if len(data) <= fsutil.ENDS:
                assert head == tail == data
        head, tail, total = read_ends(files["big"], 10)
        data = files["big"].read_bytes()
        assert (head, tail, total) == (data[:10], data[-10:], len(data))

    def test_errors_are_os_errors(self, tmp_path):
        with pytest.raises(FileNotFoundError):
            read_ends(tmp_path / "none")
