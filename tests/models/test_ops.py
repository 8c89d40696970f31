"""Plain-PyTorch FPS / ball query / kNN against brute-force references."""

from __future__ import annotations

import math

import pytest
import torch

from scl.models import ops
from scl.models.ops import (
    ball_query,
    farthest_point_sample,
    fpsample_available,
    knn,
    knn_interpolate,
)


def _clouds(sizes: list[int], seed: int = 0, dtype=torch.float64):
    gen = torch.Generator().manual_seed(seed)
    pos = torch.rand(sum(sizes), 3, generator=gen, dtype=dtype)
    batch = torch.cat([torch.full((n,), b, dtype=torch.long) for b, n in enumerate(sizes)])
    return pos, batch


def _fps_reference(points: torch.Tensor, k: int, start: int) -> list[int]:
    """Textbook O(k n) FPS on one cloud, ties to the lowest index."""
    chosen = [start]
    dist = [math.inf] * points.size(0)
    for _ in range(k - 1):
        last = points[chosen[-1]]
        for i in range(points.size(0)):
            dist[i] = min(dist[i], float(((points[i] - last) ** 2).sum()))
        best, best_d = -1, -1.0
        for i in range(points.size(0)):
            if i not in chosen and dist[i] > best_d:
                best, best_d = i, dist[i]
        chosen.append(best)
    return chosen


def _neighbour_reference(pos_src, pos_query, batch_src, batch_query, k, radius):
    """Brute force: per query, same-graph sources within radius, nearest k (ties: lower idx)."""
    pairs = []
    for q in range(pos_query.size(0)):
        cand = []
        for s in range(pos_src.size(0)):
            if batch_src[s] != batch_query[q]:
                continue
            d = float(((pos_query[q] - pos_src[s]) ** 2).sum())
            if radius is None or d <= radius**2:
                cand.append((d, s))
        cand.sort()
        pairs += sorted((q, s) for _, s in cand[:k])
    return pairs


def _as_pairs(result):
    q, s = result
    return list(zip(q.tolist(), s.tolist(), strict=True))


def test_fps_matches_reference_fixed_start():
    sizes = [40, 25, 33]
    pos, batch = _clouds(sizes)
    idx = farthest_point_sample(pos, batch, ratio=0.3, random_start=False)
    offset = 0
    expected = []
    for n in sizes:
        k = math.ceil(0.3 * n)
        expected += [offset + i for i in _fps_reference(pos[offset : offset + n], k, 0)]
        offset += n
    assert idx.tolist() == expected


def test_fps_random_start_reproducible_and_matches_reference():
    sizes = [30, 17]
    pos, batch = _clouds(sizes, seed=3)
    a = farthest_point_sample(pos, batch, 0.5, True, torch.Generator().manual_seed(7))
    b = farthest_point_sample(pos, batch, 0.5, True, torch.Generator().manual_seed(7))
    assert torch.equal(a, b)
    # each graph's sequence is the reference FPS from the start point that was drawn
    first = a[:15]
    assert first.tolist() == _fps_reference(pos[:30], 15, int(first[0]))
    second = a[15:] - 30
    assert second.tolist() == _fps_reference(pos[30:], 9, int(second[0]))


def test_fps_known_configuration_on_a_line():
    # points 0, 1, ..., 9 on the x axis: from 0 the farthest is 9, then 4 (ties -> lower index)
    pos = torch.zeros(10, 3)
    pos[:, 0] = torch.arange(10.0)
    idx = farthest_point_sample(pos, None, ratio=0.4, random_start=False)
    assert idx.tolist() == [0, 9, 4, 2]


def test_fps_distinct_counts_and_duplicates():
    pos, batch = _clouds([7, 1, 12])
    pos[8:14] = pos[8]  # graph 2 has six copies of one point
    idx = farthest_point_sample(pos, batch, ratio=1.0, random_start=False)
    assert sorted(idx.tolist()) == list(range(20))  # every point exactly once
    idx = farthest_point_sample(pos, batch, ratio=0.25, random_start=False)
    counts = torch.bincount(batch[idx]).tolist()
    assert counts == [2, 1, 3]
    assert idx.unique().numel() == idx.numel()


def test_fps_unsorted_batch():
    # interleaved graph ids: each graph is sampled over its points in order of appearance
    pos, _ = _clouds([24], seed=5)
    batch = torch.tensor([1, 0, 0, 1, 1, 0] * 4)
    idx = farthest_point_sample(pos, batch, 0.5, random_start=False)
    expected = []
    for g in (0, 1):
        members = (batch == g).nonzero().flatten()
        expected += members[_fps_reference(pos[members], 6, 0)].tolist()
    assert idx.tolist() == expected


@pytest.mark.skipif(not fpsample_available(), reason="optional package fpsample not installed")
def test_fps_fpsample_backend_same_contract():
    pos, batch = _clouds([64, 50], dtype=torch.float32)
    a = farthest_point_sample(pos, batch, 0.5, True, torch.Generator().manual_seed(2))
    b = farthest_point_sample(
        pos, batch, 0.5, True, torch.Generator().manual_seed(2), backend="fpsample"
    )
    assert torch.equal(a, b)


def test_ball_query_matches_brute_force():
    pos, batch = _clouds([30, 22, 41], seed=1)
    gen = torch.Generator().manual_seed(9)
    q_idx = torch.randperm(93, generator=gen)[:25].sort().values
    pos_q, batch_q = pos[q_idx], batch[q_idx]
    for radius, cap in [(0.35, 64), (0.35, 4), (0.2, 1), (2.0, 7)]:
        got = _as_pairs(ball_query(pos, pos_q, batch, batch_q, radius, cap))
        assert got == _neighbour_reference(pos, pos_q, batch, batch_q, cap, radius)
    # every query finds itself, since it is a source point
    q, s = ball_query(pos, pos_q, batch, batch_q, 0.05, 64)
    assert set(zip(q.tolist(), q_idx[q].tolist(), strict=True)) <= set(
        zip(q.tolist(), s.tolist(), strict=True)
    )


def test_ball_query_ties_go_to_lower_index():
    # four sources at exactly distance 1 from the query, one at 0.5
    src = torch.tensor([[1.0, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [0.5, 0, 0]])
    qry = torch.zeros(1, 3)
    _, s = ball_query(src, qry, radius=1.0, max_neighbors=3)
    assert s.tolist() == [0, 1, 4]
    _, s = ball_query(src, qry, radius=0.99, max_neighbors=3)
    assert s.tolist() == [4]


def test_ball_query_unsorted_batch_and_chunking(monkeypatch):
    pos, batch = _clouds([15, 20, 9], seed=4)
    perm = torch.randperm(44, generator=torch.Generator().manual_seed(0))
    pos_p, batch_p = pos[perm], batch[perm]
    ref = _neighbour_reference(pos_p, pos_p[:10], batch_p, batch_p[:10], 5, 0.4)
    assert _as_pairs(ball_query(pos_p, pos_p[:10], batch_p, batch_p[:10], 0.4, 5)) == ref
    monkeypatch.setattr(ops, "_CHUNK_ELEMENTS", 16)  # force one small block at a time
    assert _as_pairs(ball_query(pos_p, pos_p[:10], batch_p, batch_p[:10], 0.4, 5)) == ref


def test_ball_query_graph_without_sources_and_empty():
    pos, batch = _clouds([5, 6])
    q, s = ball_query(pos[:5], pos[5:], batch[:5], batch[5:], 10.0, 8)
    assert q.numel() == 0 and s.numel() == 0
    q, s = ball_query(pos[:0], pos, None, None, 1.0, 4)
    assert q.numel() == 0


def test_knn_matches_brute_force():
    pos, batch = _clouds([12, 2, 30], seed=2)
    pos_q, batch_q = _clouds([5, 4, 6], seed=8)
    for k in (1, 3, 13):
        got = _as_pairs(knn(pos, pos_q, batch, batch_q, k))
        assert got == _neighbour_reference(pos, pos_q, batch, batch_q, k, None)


def test_knn_interpolate_formula_and_exact_points():
    pos_x, batch_x = _clouds([8, 6], seed=6)
    x = torch.randn(14, 4, dtype=torch.float64)
    pos_y, batch_y = _clouds([3, 5], seed=7)
    out = knn_interpolate(x, pos_x, pos_y, batch_x, batch_y, k=3)
    for q in range(8):
        same = (batch_x == batch_y[q]).nonzero().flatten()
        d = ((pos_x[same] - pos_y[q]) ** 2).sum(1)
        near = same[d.argsort()[:3]]
        w = 1.0 / ((pos_x[near] - pos_y[q]) ** 2).sum(1)
        assert torch.allclose(out[q], (w[:, None] * x[near]).sum(0) / w.sum())
    # interpolating onto the source points themselves returns their features
    assert torch.allclose(knn_interpolate(x, pos_x, pos_x, batch_x, batch_x), x)
