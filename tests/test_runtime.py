"""aramvs.runtime: the environment is read once into a frozen RuntimeConfig; override() for tests."""
from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import pytest

from aramvs import runtime
from aramvs.errors import ConfigError
from aramvs.runtime import RuntimeConfig

REPO = Path(__file__).resolve().parents[1]


class TestFromEnv:
    def test_defaults(self):
        assert RuntimeConfig.from_env({}) == RuntimeConfig()
        cfg = RuntimeConfig()
        assert (cfg.backend, cfg.cv_layout, cfg.cv_chunk, cfg.cv_sampler, cfg.cv_save_mean, cfg.cpu_threads,
                cfg.dist_timeout_min, cfg.cuda_channels_last) == ("auto", None, 8, None, True, None, 120.0, True)

    def test_every_variable(self):
        cfg = RuntimeConfig.from_env({"ARAMVS_BACKEND": "torch", "ARAMVS_CV_LAYOUT": "planar",
                                      "ARAMVS_CV_CHUNK": "16", "ARAMVS_CV_SAMPLER": "texture",
                                      "ARAMVS_CV_SAVE_MEAN": "off", "ARAMVS_CPU_THREADS": "3",
                                      "ARAMVS_DIST_TIMEOUT_MIN": "7.5", "ARAMVS_CUDA_CHANNELS_LAST": "off",
                                      "UNRELATED": "x"})
        assert cfg == RuntimeConfig(backend="torch", cv_layout="planar", cv_chunk=16, cv_sampler="texture", cv_save_mean=False,
                                    cpu_threads=3,
                                    dist_timeout_min=7.5, cuda_channels_last=False)

    @pytest.mark.parametrize("raw,value", [("1", True), ("On", True), ("true", True), ("0", False),
                                           ("off", False), ("NO", False)])
    def test_channels_last_spellings(self, raw, value):
        assert RuntimeConfig.from_env({"ARAMVS_CUDA_CHANNELS_LAST": raw}).cuda_channels_last is value

    def test_empty_values_keep_defaults(self):
        assert RuntimeConfig.from_env({"ARAMVS_CV_LAYOUT": "", "ARAMVS_CPU_THREADS": " "}) == RuntimeConfig()

    @pytest.mark.parametrize("var,value", [
        ("ARAMVS_BACKEND", "cuda"), ("ARAMVS_CV_LAYOUT", "nhwc"), ("ARAMVS_CV_CHUNK", "5"),
        ("ARAMVS_CV_CHUNK", "eight"), ("ARAMVS_CV_SAMPLER", "tex"), ("ARAMVS_CV_SAVE_MEAN", "2"), ("ARAMVS_CPU_THREADS", "0"), ("ARAMVS_CPU_THREADS", "1.5"),
        ("ARAMVS_DIST_TIMEOUT_MIN", "-1"), ("ARAMVS_DIST_TIMEOUT_MIN", "nan"), ("ARAMVS_DIST_TIMEOUT_MIN", "soon"),
        ("ARAMVS_CUDA_CHANNELS_LAST", "2"), ("ARAMVS_CUDA_CHANNELS_LAST", "nhwc"),
    ])
    def test_bad_values_name_the_variable(self, var, value):
        with pytest.raises(ConfigError, match=var):
            RuntimeConfig.from_env({var: value})

    def test_frozen(self):
        with pytest.raises(dataclasses.FrozenInstanceError):
            runtime.runtime().backend = "torch"  # type: ignore[misc]


def test_read_once_per_process(tmp_path):
    """Changing the environment after the first read changes nothing (a fresh interpreter)."""
    code = ("import os; from aramvs.runtime import runtime\n"
            "a = runtime(); os.environ['ARAMVS_CPU_THREADS'] = '5'; os.environ['ARAMVS_BACKEND'] = 'warp'\n"
            "b = runtime(); print(a is b, b.cpu_threads, b.backend)")
    env = dict(os.environ, PYTHONPATH=str(REPO), ARAMVS_CPU_THREADS="2", ARAMVS_BACKEND="torch")
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["True", "2", "torch"]


class TestOverride:
    def test_changes_and_restores(self):
        before = runtime.runtime()
        with runtime.override(backend="torch", cpu_threads=3) as cfg:
            assert runtime.runtime() is cfg and (cfg.backend, cfg.cpu_threads) == ("torch", 3)
            assert cfg.cv_layout == before.cv_layout
        assert runtime.runtime() is before

    def test_restores_after_an_error(self):
        before = runtime.runtime()
        with pytest.raises(KeyError):
            with runtime.override(cv_layout="planar"):
                raise KeyError("boom")
        assert runtime.runtime() is before

    def test_rejects_unknown_and_bad_values(self):
        with pytest.raises(ConfigError, match="unknown runtime settings"):
            with runtime.override(layout="planar"):
                pass
        with pytest.raises(ConfigError, match="ARAMVS_CV_LAYOUT"):
            with runtime.override(cv_layout="nhwc"):
                pass

    def test_chunk_is_fixed_once_the_planar_kernels_load(self):
        pytest.importorskip("warp")
        import aramvs.kernels.cost_volume_planar as k

        assert k.CHUNK == runtime.runtime().cv_chunk
        other = next(c for c in runtime.CV_CHUNKS if c != k.CHUNK)
        with pytest.raises(ConfigError, match="ARAMVS_CV_CHUNK"):
            with runtime.override(cv_chunk=other):
                pass


def test_library_reads_no_runtime_variable_itself():
    """Only aramvs/runtime.py reads the ARAMVS_* switches of the table (one place); setting
    them for a child process (the benchmark does) is no read."""
    import re

    reads = [re.compile(r"(environ\.get|getenv)\(\s*['\"]%s['\"]" % n) for n in runtime.ENV.values()]
    reads += [re.compile(r"environ\[\s*['\"]%s['\"]\s*\](?!\s*=[^=])" % n) for n in runtime.ENV.values()]
    files = {p.resolve() for root in ("aramvs", "kernels") for p in (REPO / root).rglob("*.py")}
    offenders = []
    for path in sorted(files - {(REPO / "aramvs" / "runtime.py").resolve()}):
        text = path.read_text(encoding="utf-8")
        offenders += [f"{path.relative_to(REPO)}: {r.pattern}" for r in reads if r.search(text)]
    assert not offenders, offenders
    assert any(r.search('os.environ.get("ARAMVS_BACKEND", "auto")') for r in reads)  # the patterns bite
