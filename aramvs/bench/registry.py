"""The ops the benchmarks know, each with its named cases (shared with the tests)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from aramvs.bench import cases_cost_volume as cv
from aramvs.bench import cases_fusion as fu
from aramvs.bench import cases_hypotheses as hy


@dataclass(frozen=True)
class OpSpec:
    """How to build inputs for a case, run the op, and what it must move at the least."""

    name: str
    cases: dict
    make_inputs: Callable[..., dict]  # (case, device, dtype, seed, requires_grad) -> dict
    run: Callable[[dict, str], object]  # (inputs, backend) -> tensor | tuple
    grad_inputs: tuple[str, ...]  # names of differentiable inputs ("" = not differentiable)
    min_bytes: Callable[[object, torch.dtype], int] | None = None
    warm_case: object = None  # a tiny case run first, so module loads stay out of the numbers
    dtypes: tuple[str, ...] = ("float32", "float64")  # what --dtype may be for this op
    channels_last: bool = False  # takes channels_last=True (returns channels_last_3d memory)


def _cv_run(inputs, backend):
    from aramvs.ops import homography_warp_variance

    return homography_warp_variance(**inputs, backend=backend)


def _cv_bytes(case, dtype):
    e = torch.tensor([], dtype=dtype).element_size()  # features and volume
    ed = 4 if e == 2 else e  # float32 hypotheses with 16-bit features
    n = case.B * case.H * case.W
    return e * (n * case.C * case.D + n * case.C * (case.V + 1)) + ed * n * case.D


def _hy_cases(op):
    return {n.replace("_" + op, "").replace("_s", "-stage"): c for n, c in hy.CASES.items() if c.op == op}


def _hy_make(case, device, dtype, seed, requires_grad):
    return hy.make_inputs(case.op, case.B, case.D, case.H, case.W, device=device, dtype=dtype, seed=seed,
                          requires_grad=requires_grad)


def _adia_run(inputs, backend):
    from aramvs.ops import adia_hypotheses

    return adia_hypotheses(inputs["depth"], inputs["sigma"], inputs["num_planes"], backend=backend)


def _reg_run(inputs, backend):
    from aramvs.ops import depth_regression

    return depth_regression(inputs["prob"], inputs["hypotheses"], backend=backend)


def _adia_bytes(case, dtype):
    e = torch.tensor([], dtype=dtype).element_size()
    return e * case.B * case.H * case.W * (2 + case.D)


def _reg_bytes(case, dtype):
    e = torch.tensor([], dtype=dtype).element_size()
    return e * case.B * case.H * case.W * (2 * case.D + 3)


def _fusion_bytes(case, dtype):
    e = torch.tensor([], dtype=dtype).element_size()
    return case.N * case.H * case.W * (2 * e + 3 + 1 + 3 * 4)


OPS: dict[str, OpSpec] = {
    "cost_volume": OpSpec(
        "cost_volume", cv.CASES,
        lambda case, device, dtype, seed, requires_grad: cv.make_inputs(
            case, device=device, dtype=dtype, seed=seed, requires_grad=requires_grad),
        _cv_run, ("ref_feat", "src_feats", "depth"), _cv_bytes,
        cv.CostVolumeCase("warm", 1, 1, 4, 2, 8, 8, per_pixel=True),
        dtypes=("float32", "float64", "bfloat16", "float16"), channels_last=True,
    ),
    "adia_hypotheses": OpSpec(
        "adia_hypotheses", _hy_cases("adia"), _hy_make, _adia_run, ("depth", "sigma"), _adia_bytes,
        hy.Case("adia", 1, 4, 8, 8),
    ),
    "depth_regression": OpSpec(
        "depth_regression", _hy_cases("regression"), _hy_make, _reg_run, ("prob", "hypotheses"), _reg_bytes,
        hy.Case("regression", 1, 4, 8, 8),
    ),
    "fusion": OpSpec(
        "fusion", {n: c for n, c in fu.CASES.items() if n != "tiny"},
        lambda case, device, dtype, seed, requires_grad: fu.make_inputs(case, device=device, dtype=dtype, seed=seed),
        fu.registry_run, (), _fusion_bytes, fu.CASES["tiny"],
    ),
}
