"""Backend dispatch: "auto" runs the backend the CPU table names; the runtime override and an
explicit backend are honoured. Each op's twin and Warp entry are spied on, so a test fails
when the wrong one runs (comparing outputs cannot tell: both backends agree)."""
from __future__ import annotations

import pytest
import torch

from aramvs import runtime
from aramvs.kernels import _launch
from aramvs.ops import (_cost_volume_torch, _cost_volume_warp, _fusion_torch, _fusion_warp, _hypotheses_torch,
                        _hypotheses_warp, adia_hypotheses, depth_regression, fuse_depth_maps,
                        homography_warp_variance)
from aramvs.ops._backend import CPU_AUTO, CPU_AUTO_NO_GRAD
from aramvs.bench import cases_fusion, cases_hypotheses
from aramvs.bench.cases_cost_volume import CostVolumeCase, make_inputs

pytestmark = pytest.mark.skipif(not _launch.available("cpu"), reason="Warp cannot run on the CPU here")


def _cost_volume():
    inp = make_inputs(CostVolumeCase("d", 1, 2, 4, 2, 6, 7, per_pixel=True), seed=1)
    return lambda backend: homography_warp_variance(**inp, backend=backend)


def _adia():
    inp = cases_hypotheses.make_inputs("adia", 1, 4, 3, 5, seed=1)
    return lambda backend: adia_hypotheses(inp["depth"], inp["sigma"], 4, backend=backend)


def _regression():
    inp = cases_hypotheses.make_inputs("regression", 1, 4, 3, 5, seed=1)
    return lambda backend: depth_regression(inp["prob"], inp["hypotheses"], backend=backend)


def _fusion():
    inp = cases_fusion.make_inputs("tiny", seed=1)
    return lambda backend: fuse_depth_maps(**inp, backend=backend)


# op name in CPU_AUTO -> (input maker, (module, name) of the twin, (module, name) of the Warp entry)
OPS = {
    "cost_volume": (_cost_volume, (_cost_volume_torch, "homography_warp_variance"), (_cost_volume_warp, "cost_volume")),
    "adia_hypotheses": (_adia, (_hypotheses_torch, "adia_hypotheses"), (_hypotheses_warp, "adia_hypotheses")),
    "depth_regression": (_regression, (_hypotheses_torch, "depth_regression"), (_hypotheses_warp, "depth_regression")),
    "fusion": (_fusion, (_fusion_torch, "fusion_consistency"), (_fusion_warp, "fusion_consistency")),
}


@pytest.fixture
def spied(monkeypatch):
    """calls(op) -> the backends that ran, in order."""
    log: list[str] = []
    for op, (_, twin, warp) in OPS.items():
        for (mod, name), label in ((twin, "torch"), (warp, "warp")):
            real = getattr(mod, name)

            def spy(*a, _real=real, _label=label, **kw):
                log.append(_label)
                return _real(*a, **kw)

            monkeypatch.setattr(mod, name, spy)

    def calls(op: str, backend: str) -> set[str]:
        run = OPS[op][0]()
        log.clear()
        run(backend)
        return set(log)

    return calls


def test_every_op_has_a_cpu_choice():
    assert set(CPU_AUTO) == set(OPS)


@pytest.mark.parametrize("op", list(OPS))
def test_auto_on_the_cpu_runs_the_measured_choice(spied, op):
    with runtime.override(backend="auto"):
        assert spied(op, "auto") == {CPU_AUTO[op]}
        with torch.no_grad():  # inference has its own table where it differs
            assert spied(op, "auto") == {CPU_AUTO_NO_GRAD.get(op, CPU_AUTO[op])}


@pytest.mark.parametrize("op", list(OPS))
@pytest.mark.parametrize("forced", ["warp", "torch"])
def test_runtime_backend_decides_what_auto_means(spied, op, forced):
    with runtime.override(backend=forced):
        assert spied(op, "auto") == {forced}
        other = "torch" if forced == "warp" else "warp"
        assert spied(op, other) == {other}  # an explicit backend wins over the runtime setting


def test_warp_requested_where_it_cannot_run_is_a_clear_error(monkeypatch):
    from aramvs.errors import ConfigError

    monkeypatch.setattr(_launch, "available", lambda device="cpu": False)
    run = _adia()
    with pytest.raises(ConfigError, match="backend='warp' requested"):
        run("warp")
    assert run("auto").shape == (1, 4, 3, 5)  # auto falls back to the twin
    assert isinstance(run("torch"), torch.Tensor)
