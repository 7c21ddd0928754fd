"""aramvs.eval._grid: exact neighbour queries, the same whatever the query chunking."""
from __future__ import annotations

import math

import pytest
import torch

from aramvs.eval import _grid


def _cloud(n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    surf = torch.rand(n, 3, generator=g, dtype=torch.float64)
    surf[:, 2] = 0.1 * torch.sin(6 * surf[:, 0])  # a surface-like cloud, as the grid expects
    return surf


@pytest.mark.parametrize("bound", [None, 0.05])
def test_nn_distances_equal_brute_force_for_any_query_chunk(bound):
    ref = _cloud(700, 0)
    query = torch.cat([_cloud(300, 1), torch.tensor([[5.0, 5.0, 5.0]], dtype=torch.float64)])
    brute = torch.cdist(query, ref).amin(1)
    if bound is not None:
        brute = torch.where(brute <= bound, brute, torch.full_like(brute, math.inf))
    whole = _grid.nn_distances(query, ref, bound=bound, query_chunk=1 << 30)
    for chunk in (1, 7, 64):
        got = _grid.nn_distances(query, ref, bound=bound, query_chunk=chunk, budget=50)
        torch.testing.assert_close(got, whole, rtol=0, atol=0)
    torch.testing.assert_close(whole, brute, rtol=1e-12, atol=1e-12)


def test_radius_pairs_equal_brute_force_for_any_query_chunk():
    pts = _cloud(400, 2)
    r = 0.04
    d = torch.cdist(pts, pts)
    want = {(i, j) for i, j in (d <= r).nonzero().tolist() if i < j}
    for chunk in (1, 13, 1 << 30):
        i, j = _grid.radius_pairs(pts, r, query_chunk=chunk, budget=100)
        got = {(min(a, b), max(a, b)) for a, b in zip(i.tolist(), j.tolist())}
        assert len(got) == len(i), "a pair was listed twice"
        assert got == want
