"""Exact neighbour queries on a uniform hash grid, in plain torch (CPU or CUDA).

Points are bucketed into cubic cells of side ``c`` and sorted by cell key; a query looks at the
3x3x3 block of cells around its own, which holds every point within distance ``c`` of it. So a
nearest neighbour found at distance <= c is exact; queries with nothing that close move on to a
grid of twice the cell size, and so on up to the caller's bound (or to brute force, when that is
cheaper). Work is chunked so that at most ``budget`` candidate pairs exist at a time, and the
27-cell look-ups are made for at most ``query_chunk`` queries at a time (they take about 2 kB a
query: 20 M ground-truth points at once took tens of GB of GPU memory).
"""
from __future__ import annotations

import math

import torch

_OFFSETS27 = torch.tensor([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)])
# the cell itself plus 13 "forward" neighbours: each unordered cell pair appears once
_OFFSETS14 = _OFFSETS27[[i for i, o in enumerate(_OFFSETS27.tolist()) if o > [0, 0, 0] or o == [0, 0, 0]]]
DEFAULT_BUDGET = 1 << 22
#: Queries whose neighbour-cell ranges exist at a time (about 2 kB each: 2 GB a chunk).
QUERY_CHUNK = 1 << 20


class Grid:
    """Reference points sorted into cells of side ``cell`` (grown if the key space overflows)."""

    def __init__(self, ref: torch.Tensor, cell: float):
        lo = ref.amin(0) if ref.shape[0] else torch.zeros(3, dtype=ref.dtype, device=ref.device)
        hi = ref.amax(0) if ref.shape[0] else lo
        while True:
            dims = torch.floor((hi - lo) / cell).long() + 3  # one empty cell of padding each side
            if math.prod(dims.tolist()) < (1 << 62):
                break
            cell *= 2.0
        self.cell, self.origin, self.dims = cell, lo - cell, dims
        self.strides = torch.stack([dims[1] * dims[2], dims[2], torch.ones_like(dims[2])])
        keys = self._key(self.coords(ref))
        self.keys, self.order = torch.sort(keys)
        self.ukeys, self.ucount = torch.unique_consecutive(self.keys, return_counts=True)
        self.ustart = torch.cumsum(self.ucount, 0) - self.ucount
        self.sref = ref[self.order]  # reference points in cell order

    def coords(self, p: torch.Tensor) -> torch.Tensor:
        return torch.floor((p - self.origin) / self.cell).long()

    def _key(self, c: torch.Tensor) -> torch.Tensor:
        return (c * self.strides).sum(-1)

    def ranges(self, q: torch.Tensor, offsets: torch.Tensor = _OFFSETS27):
        """Start (in sorted order) and count of the points in each neighbour cell: [M, K] each.

        Fastest when the queries come sorted by cell (the look-ups then walk memory in order).
        """
        off = offsets.to(q.device)
        c = self.coords(q)[None, :, :] + off[:, None, :]  # [K, M, 3], offset-major
        inside = ((c >= 0) & (c < self.dims)).all(-1)
        keys = self._key(c)
        idx = torch.searchsorted(self.ukeys, keys).clamp_max(self.ukeys.numel() - 1)
        hit = inside & (self.ukeys[idx] == keys)
        start = self.ustart[idx]
        count = torch.where(hit, self.ucount[idx], torch.zeros_like(start))
        return start.T.contiguous(), count.T.contiguous()

    def sort_queries(self, q: torch.Tensor) -> torch.Tensor:
        """Permutation that orders queries by their cell key."""
        return torch.argsort(self._key(self.coords(q)))


def _chunks(per_query: torch.Tensor, budget: int):
    """Split query indices 0..M-1 into consecutive runs holding <= budget candidates each."""
    m = per_query.numel()
    if m == 0:
        return
    csum = torch.cumsum(per_query, 0)
    cuts = torch.searchsorted(csum, torch.arange(budget, int(csum[-1]) + budget, budget,
                                                 device=csum.device), right=True).tolist()
    begin = 0
    for end in cuts + [m]:
        end = max(end, begin + 1)  # a single query above budget still runs alone
        if begin >= m:
            break
        yield begin, min(end, m)
        begin = min(end, m)


def _expand(start: torch.Tensor, count: torch.Tensor):
    """Flatten per-(query, cell) ranges: returns (query row, sorted ref position)."""
    m, k = count.shape
    flat = count.reshape(-1)
    total = int(flat.sum())
    rows = torch.repeat_interleave(torch.arange(m, device=count.device).repeat_interleave(k), flat,
                                   output_size=total)
    first = torch.cumsum(flat, 0) - flat
    local = torch.arange(total, device=count.device) - torch.repeat_interleave(first, flat, output_size=total)
    pos = torch.repeat_interleave(start.reshape(-1), flat, output_size=total) + local
    return rows, pos


def _brute_min(q: torch.Tensor, ref: torch.Tensor, budget: int) -> torch.Tensor:
    out = torch.full((q.shape[0],), math.inf, dtype=q.dtype, device=q.device)
    if ref.shape[0] == 0:
        return out
    step_r = max(1, min(ref.shape[0], budget))
    step_q = max(1, budget // step_r)
    for i in range(0, q.shape[0], step_q):
        qi = q[i:i + step_q]
        best = out[i:i + step_q]
        for j in range(0, ref.shape[0], step_r):
            best = torch.minimum(best, torch.cdist(qi, ref[j:j + step_r]).amin(1))
        out[i:i + step_q] = best
    return out


def _candidates(grid: Grid, q: torch.Tensor, query_chunk: int) -> int:
    """How many (query, reference) pairs the 27 surrounding cells hold, over all queries."""
    return sum(int(grid.ranges(q[a:a + query_chunk])[1].sum()) for a in range(0, q.shape[0], query_chunk))


def _grid_min(grid: Grid, q: torch.Tensor, budget: int, query_chunk: int = QUERY_CHUNK) -> torch.Tensor:
    """Distance to the nearest candidate in the 27 surrounding cells (inf if none)."""
    out = torch.full((q.shape[0],), math.inf, dtype=q.dtype, device=q.device)
    for a in range(0, q.shape[0], query_chunk):
        qa = q[a:a + query_chunk]
        oa = out[a:a + query_chunk]
        start, count = grid.ranges(qa)
        for b, e in _chunks(count.sum(1), budget):
            rows, pos = _expand(start[b:e], count[b:e])
            if rows.numel() == 0:
                continue
            d2 = (qa[b:e][rows] - grid.sref[pos]).square().sum(1)
            oa[b:e] = oa[b:e].scatter_reduce(0, rows, d2, reduce="amin")
    return out.sqrt()


def initial_cell(ref: torch.Tensor) -> float:
    """A cell holding a few points of a surface-like cloud: 2 sqrt(A / N), A the largest face."""
    ext = (ref.amax(0) - ref.amin(0)).sort(descending=True).values.tolist()
    area = max(ext[0] * ext[1], ext[0] ** 2 * 1e-6, 1e-12)
    return 2.0 * math.sqrt(area / max(ref.shape[0], 1))


def nn_distances(query: torch.Tensor, ref: torch.Tensor, *, bound: float | None = None,
                 cell: float | None = None, budget: int = DEFAULT_BUDGET,
                 query_chunk: int = QUERY_CHUNK) -> torch.Tensor:
    """Exact distance from each query to its nearest reference point.

    Returns:
        [M] on the queries' device; +inf where the distance exceeds ``bound`` (or no ref).
    """
    m = query.shape[0]
    out = torch.full((m,), math.inf, dtype=query.dtype, device=query.device)
    if m == 0 or ref.shape[0] == 0:
        return out
    c = cell if cell is not None else initial_cell(ref)
    if bound is not None:
        c = min(c, bound)
    both = torch.cat([query, ref])
    span = float((both.amax(0) - both.amin(0)).norm())
    del both
    todo = torch.arange(m, device=query.device)
    while todo.numel():
        last = bound is not None and c >= bound
        if last:
            c = bound
        grid = Grid(ref, c)
        todo = todo[grid.sort_queries(query[todo])]
        q = query[todo]
        if _candidates(grid, q, query_chunk) >= q.shape[0] * ref.shape[0] or c > 2 * span + 1e-12:
            d = _brute_min(q, ref, budget)  # brute force is no dearer here
            if bound is not None:
                d = torch.where(d <= bound, d, torch.full_like(d, math.inf))
            out[todo] = d
            break
        d = _grid_min(grid, q, budget, query_chunk)
        done = d <= grid.cell
        out[todo[done]] = d[done]
        if last:
            break
        todo = todo[~done]
        c = grid.cell * 2.0
        if bound is not None and c * 1.5 > bound:
            c = bound  # one last level instead of a nearly-as-large one and the bound
    return out


def radius_pairs(points: torch.Tensor, radius: float, *, budget: int = DEFAULT_BUDGET,
                 query_chunk: int = QUERY_CHUNK):
    """All unordered pairs (i < j by sorted position) with ``|p_i - p_j| <= radius``.

    Returns:
        (i, j): int64 [E] each, indices into ``points``.
    """
    grid = Grid(points, radius)
    sp = grid.sref  # points in sorted (cell) order
    # in the point's own cell (offset index 0 is (0,0,0)) only look at later positions
    assert _OFFSETS14[0].tolist() == [0, 0, 0]
    ii, jj = [], []
    for a in range(0, sp.shape[0], query_chunk):
        start, count = grid.ranges(sp[a:a + query_chunk], _OFFSETS14)
        own = torch.arange(a, a + start.shape[0], device=sp.device)
        end0 = start[:, 0] + count[:, 0]
        start[:, 0] = own + 1
        count[:, 0] = (end0 - own - 1).clamp_min(0)
        for b, e in _chunks(count.sum(1), budget):
            rows, pos = _expand(start[b:e], count[b:e])
            rows = rows + a + b
            keep = (sp[rows] - sp[pos]).norm(dim=1) <= radius
            ii.append(grid.order[rows[keep]])
            jj.append(grid.order[pos[keep]])
    if not ii:
        empty = torch.zeros(0, dtype=torch.long, device=points.device)
        return empty, empty
    return torch.cat(ii), torch.cat(jj)
