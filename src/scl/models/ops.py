"""Point-cloud sampling and grouping operators in plain PyTorch.

PyG 2.8 delegates :func:`torch_geometric.nn.fps`, :func:`~torch_geometric.nn.radius` and
:func:`~torch_geometric.nn.knn` to the compiled ``pyg-lib`` / ``torch-cluster`` extensions, which
cannot be installed here. This module re-implements the three operators (plus the inverse-distance
:func:`knn_interpolate` used by PointNet++ feature propagation) on top of ordinary tensor ops, so
they run on any device that PyTorch supports.

All operators use PyG's flat *batch* layout: the points of ``B`` graphs (point clouds) are stacked
into one ``pos`` tensor of shape ``(N, 3)`` and ``batch[n]`` in ``{0, ..., B-1}`` names the graph
of point ``n``. Internally every operator scatters the points into a zero-padded dense tensor of
shape ``(B, N_max, 3)`` and works on all graphs at once; the only Python loops are the unavoidable
``k`` iterations of farthest point sampling and a loop over memory-bounded chunks in the
neighbour searches.

Results contract (the same on every device and for every backend):

* :func:`farthest_point_sample` returns, graph after graph (in graph-id order), the sampled
  indices of that graph in the order FPS picked them. Graph ``b`` with ``n_b`` points yields
  ``ceil(ratio * n_b)`` samples (at least one, at most ``n_b``), all distinct indices.
* :func:`ball_query` and :func:`knn` return an edge list ``(query_index, src_index)`` sorted by
  query and then by source index. For each query it holds the ``k`` nearest source points of the
  same graph (within ``radius`` for the ball query); where several candidates lie at exactly the
  same distance on the cut-off, the ones with lower source index win. The choice is therefore a
  pure function of the inputs, which makes the operators deterministic and testable against a
  brute-force reference.
"""

from __future__ import annotations

import math
from typing import Literal

import torch
from torch import Tensor

__all__ = [
    "ball_query",
    "farthest_point_sample",
    "fpsample_available",
    "knn",
    "knn_interpolate",
]

FPSBackend = Literal["auto", "torch", "fpsample"]

# Upper bound on the number of entries of the (graphs, queries, sources) distance matrix that the
# neighbour searches materialise at once (2**23 float32 values = 32 MiB).
_CHUNK_ELEMENTS = 1 << 23


def fpsample_available() -> bool:
    """Return whether the optional ``fpsample`` package (CPU FPS in Rust) can be imported."""
    try:
        import fpsample  # noqa: F401
    except ImportError:
        return False
    return True


def _as_batch(batch: Tensor | None, num_points: int, device: torch.device) -> Tensor:
    if batch is None:
        return torch.zeros(num_points, dtype=torch.long, device=device)
    if batch.dim() != 1 or batch.numel() != num_points:
        raise ValueError(f"batch must have shape ({num_points},), got {tuple(batch.shape)}")
    return batch.long()


class _DenseLayout:
    """Padded dense view ``(B, N_max, D)`` of a flat PyG-style point set.

    Attributes:
        dense: ``(B, N_max, D)`` values, padding filled with ``pad_value``.
        valid: ``(B, N_max)`` boolean mask of real (non-padding) entries.
        index: ``(B, N_max)`` flat index of each dense entry into the original tensor (-1 for
            padding). Points keep their relative order inside each graph.
        counts: ``(B,)`` number of points per graph.
    """

    def __init__(
        self, values: Tensor, batch: Tensor, num_graphs: int, pad_value: float = 0.0
    ) -> None:
        device = values.device
        n = values.size(0)
        perm = torch.argsort(batch, stable=True)
        batch_sorted = batch[perm]
        self.counts = torch.bincount(batch_sorted, minlength=num_graphs)
        ptr = torch.cumsum(self.counts, 0) - self.counts
        rank = torch.arange(n, device=device) - ptr[batch_sorted]
        n_max = int(self.counts.max()) if num_graphs > 0 and n > 0 else 0
        self.dense = values.new_full((num_graphs, n_max, values.size(1)), pad_value)
        self.dense[batch_sorted, rank] = values[perm]
        self.valid = torch.zeros(num_graphs, n_max, dtype=torch.bool, device=device)
        self.valid[batch_sorted, rank] = True
        self.index = torch.full((num_graphs, n_max), -1, dtype=torch.long, device=device)
        self.index[batch_sorted, rank] = perm


def _is_sorted(batch: Tensor) -> bool:
    return batch.numel() < 2 or bool((batch[1:] >= batch[:-1]).all())


def _num_samples(counts: Tensor, ratio: float) -> Tensor:
    """``ceil(ratio * n)`` clamped to ``[min(1, n), n]``, computed in float64 like torch-cluster."""
    k = torch.ceil(counts.to(torch.float64) * ratio).long()
    return torch.minimum(torch.clamp(k, min=1), counts)


def _start_indices(counts: Tensor, random_start: bool, generator: torch.Generator | None) -> Tensor:
    """Per-graph FPS start position (local index inside the graph)."""
    if not random_start:
        return torch.zeros_like(counts)
    gen_device = generator.device if generator is not None else counts.device
    u = torch.rand(counts.numel(), generator=generator, device=gen_device, dtype=torch.float64)
    start = torch.floor(u.to(counts.device) * counts.to(torch.float64)).long()
    return torch.minimum(start, torch.clamp(counts - 1, min=0))


def _fps_dense_torch(dense: Tensor, valid: Tensor, start: Tensor, k_max: int) -> Tensor:
    """Farthest point sampling on a padded ``(B, N_max, D)`` tensor; returns ``(B, k_max)``."""
    num_graphs, n_max, dim = dense.shape
    coords = [dense[..., c].contiguous() for c in range(dim)]  # D x (B, N_max)
    # Squared distance of every point to the current sample set. Padding holds -2 and already
    # chosen points hold -1, so neither can be picked again while real candidates remain (this
    # keeps indices distinct even with duplicated points).
    min_dist = torch.full((num_graphs, n_max), math.inf, dtype=dense.dtype, device=dense.device)
    min_dist.masked_fill_(~valid, -2.0)
    dist = torch.empty_like(min_dist)
    diff = torch.empty_like(min_dist)
    selected = torch.empty(num_graphs, k_max, dtype=torch.long, device=dense.device)
    current = start.unsqueeze(1)  # (B, 1)
    for step in range(k_max):
        selected[:, step : step + 1] = current
        dist.zero_()
        for coord in coords:
            torch.sub(coord, coord.gather(1, current), out=diff)
            dist.addcmul_(diff, diff)
        torch.minimum(min_dist, dist, out=min_dist)
        min_dist.scatter_(1, current, -1.0)
        current = torch.argmax(min_dist, dim=1, keepdim=True)
    return selected


def _fps_dense_fpsample(dense: Tensor, counts: Tensor, start: Tensor, k: Tensor) -> Tensor:
    import fpsample
    import numpy as np

    num_graphs = dense.size(0)
    k_max = int(k.max()) if num_graphs else 0
    out = torch.zeros(num_graphs, k_max, dtype=torch.long)
    cloud = dense.detach().cpu().to(torch.float32).numpy()
    for b in range(num_graphs):
        n_b, k_b = int(counts[b]), int(k[b])
        if k_b == 0:
            continue
        pick = fpsample.fps_sampling(cloud[b, :n_b], k_b, start_idx=int(start[b]))
        out[b, :k_b] = torch.from_numpy(np.asarray(pick, dtype=np.int64))
    return out.to(dense.device)


def farthest_point_sample(
    pos: Tensor,
    batch: Tensor | None = None,
    ratio: float = 0.5,
    random_start: bool = True,
    generator: torch.Generator | None = None,
    backend: FPSBackend = "torch",
) -> Tensor:
    r"""Iterative farthest point sampling (FPS), per graph of a PyG batch.

    Starting from one seed point :math:`s_1`, FPS repeatedly adds the point farthest from the
    points chosen so far,

    .. math::
        s_{t+1} = \operatorname*{arg\,max}_{p \in P_b \setminus S_t}\;
                  \min_{s \in S_t} \lVert p - s \rVert_2^2 ,

    until graph :math:`b` has :math:`k_b = \lceil \text{ratio} \cdot n_b \rceil` samples (ties go to
    the lowest index). All graphs are processed together on a padded dense tensor, so the cost is
    ``k_max`` vectorised steps of :math:`O(B \cdot N_{max})` work.

    Args:
        pos: Point coordinates.
        batch: Graph id of every point (``None``: a single graph).
        ratio: Sampling ratio in ``(0, 1]``.
        random_start: Seed each graph with a uniformly random point (drawn from ``generator``);
            otherwise with its first point.
        generator: Random generator for the start points (its device is used for the draw).
        backend: ``"torch"`` (default, any device), ``"fpsample"`` (the optional Rust package
            ``fpsample``; CPU, float32, a Python loop over graphs) or ``"auto"`` (``fpsample``
            when importable and the input is on the CPU, else ``"torch"``). Both backends consume
            the generator identically and choose the same points up to floating-point ties.

    Returns:
        Flat indices into ``pos`` of the sampled points, graph after graph, each graph's samples
        in picking order.

    Shapes:
        - **pos** :math:`(N, D)`, **batch** :math:`(N,)`
        - **output** :math:`(\sum_b k_b,)`
    """
    if not 0.0 < ratio <= 1.0:
        raise ValueError(f"ratio must be in (0, 1], got {ratio}")
    if pos.dim() != 2:
        raise ValueError(f"pos must have shape (N, D), got {tuple(pos.shape)}")
    n = pos.size(0)
    batch = _as_batch(batch, n, pos.device)
    if n == 0:
        return torch.empty(0, dtype=torch.long, device=pos.device)
    num_graphs = int(batch.max()) + 1
    layout = _DenseLayout(pos.detach(), batch, num_graphs)
    counts = layout.counts
    k = _num_samples(counts, ratio)
    start = _start_indices(counts, random_start, generator)

    if backend not in ("auto", "torch", "fpsample"):
        raise ValueError(f"unknown FPS backend {backend!r}")
    use_fpsample = backend == "fpsample" or (
        backend == "auto" and pos.device.type == "cpu" and fpsample_available()
    )
    if use_fpsample:
        if not fpsample_available():
            raise ImportError("backend='fpsample' needs the optional package 'fpsample'")
        local = _fps_dense_fpsample(layout.dense, counts, start, k)
    else:
        local = _fps_dense_torch(layout.dense, layout.valid, start, int(k.max()))

    keep = torch.arange(local.size(1), device=pos.device).unsqueeze(0) < k.unsqueeze(1)
    return torch.gather(layout.index, 1, local)[keep]


def _pairwise_sq_dist(query: Tensor, src: Tensor) -> Tensor:
    """``(G, Q, D) x (G, S, D) -> (G, Q, S)`` squared Euclidean distances."""
    dist = (query[..., 0:1] - src[..., 0].unsqueeze(1)).square_()
    for c in range(1, query.size(-1)):
        dist.add_((query[..., c : c + 1] - src[..., c].unsqueeze(1)).square_())
    return dist


def _cap_nearest(dist: Tensor, cand: Tensor, k: int) -> Tensor:
    """Restrict the candidate mask ``cand`` to the ``k`` nearest candidates of every row.

    Candidates are always the smallest distances of their row (everything within the radius is
    closer than everything outside it), so the k-th smallest distance overall is the cut-off for
    rows with more than ``k`` candidates, while rows with at most ``k`` keep all of theirs. Ties
    at the cut-off go to the lower (last-axis) index.

    Shapes:
        - **dist**, **cand** :math:`(..., S)`; **output** :math:`(..., S)` boolean
    """
    kth = torch.topk(dist, k, dim=-1, largest=False, sorted=False).values.amax(-1, keepdim=True)
    keep = cand & (dist <= kth)
    excess = keep.view(torch.uint8).sum(-1, dtype=torch.int32) > k  # ties at the k-th distance
    if bool(excess.any()):
        d_ex, kth_ex, cand_ex = dist[excess], kth[excess], cand[excess]
        closer = cand_ex & (d_ex < kth_ex)
        tie = cand_ex & (d_ex == kth_ex)
        slots = k - closer.sum(-1, keepdim=True)
        keep[excess] = closer | (tie & (torch.cumsum(tie.long(), -1) <= slots))
    return keep


def _nearest_edges(
    pos_src: Tensor,
    pos_query: Tensor,
    batch_src: Tensor | None,
    batch_query: Tensor | None,
    k: int,
    radius: float | None,
) -> tuple[Tensor, Tensor]:
    """Shared engine of :func:`ball_query` and :func:`knn` (see the module docstring)."""
    if pos_src.dim() != 2 or pos_query.dim() != 2 or pos_src.size(1) != pos_query.size(1):
        raise ValueError(
            "pos_src and pos_query must have shapes (N, D) and (M, D), got "
            f"{tuple(pos_src.shape)} and {tuple(pos_query.shape)}"
        )
    if k < 1:
        raise ValueError(f"the neighbour count must be >= 1, got {k}")
    device = pos_src.device
    empty = torch.empty(0, dtype=torch.long, device=device)
    batch_src = _as_batch(batch_src, pos_src.size(0), device)
    batch_query = _as_batch(batch_query, pos_query.size(0), device)
    if pos_src.size(0) == 0 or pos_query.size(0) == 0:
        return empty, empty
    num_graphs = max(int(batch_src.max()), int(batch_query.max())) + 1
    # Padding sits at infinity: its distance to anything is inf (or NaN between two padding
    # entries), which fails both the radius test and the finiteness test below.
    src = _DenseLayout(pos_src.detach(), batch_src, num_graphs, pad_value=math.inf)
    qry = _DenseLayout(pos_query.detach(), batch_query, num_graphs, pad_value=math.inf)
    n_src, n_qry = src.dense.size(1), qry.dense.size(1)
    k_eff = min(k, n_src)
    r2 = None if radius is None else float(radius) ** 2

    per_query = max(1, n_src)
    q_block = max(1, min(n_qry, _CHUNK_ELEMENTS // per_query))
    g_block = max(1, min(num_graphs, _CHUNK_ELEMENTS // (per_query * q_block)))

    out_q: list[Tensor] = []
    out_s: list[Tensor] = []
    for g0 in range(0, num_graphs, g_block):
        g1 = min(num_graphs, g0 + g_block)
        s_pos = src.dense[g0:g1]
        for q0 in range(0, n_qry, q_block):
            q1 = min(n_qry, q0 + q_block)
            q_pos = qry.dense[g0:g1, q0:q1]
            # (G, Q, S) squared distances, accumulated coordinate by coordinate (the same
            # arithmetic as a brute-force loop, without a (G, Q, S, D) temporary).
            dist = _pairwise_sq_dist(q_pos, s_pos)
            keep = dist <= r2 if r2 is not None else dist < math.inf
            # (G, Q): queries with more candidates than the cap (uint8 sum: no int64 copy).
            over = keep.view(torch.uint8).sum(-1, dtype=torch.int32) > k_eff
            n_over = int(over.sum())
            if 4 * n_over > over.numel():  # most rows capped (e.g. kNN): work in place
                keep = _cap_nearest(dist, keep, k_eff)
            elif n_over > 0:  # a few capped rows: gather them first
                keep[over] = _cap_nearest(dist[over], keep[over], k_eff)
            g_idx, q_idx, s_idx = keep.nonzero(as_tuple=True)
            g_idx = g_idx + g0
            out_q.append(qry.index[g_idx, q_idx + q0])
            out_s.append(src.index[g_idx, s_idx])

    query_index = torch.cat(out_q) if out_q else empty
    src_index = torch.cat(out_s) if out_s else empty
    # Canonical order: by query, then source index. ``nonzero`` already yields it when both batch
    # vectors are sorted (the PyG convention); otherwise sort explicitly.
    if not (_is_sorted(batch_src) and _is_sorted(batch_query)):
        order = torch.argsort(query_index * pos_src.size(0) + src_index)
        query_index, src_index = query_index[order], src_index[order]
    return query_index, src_index


def ball_query(
    pos_src: Tensor,
    pos_query: Tensor,
    batch_src: Tensor | None = None,
    batch_query: Tensor | None = None,
    radius: float = 0.2,
    max_neighbors: int = 64,
) -> tuple[Tensor, Tensor]:
    r"""Radius neighbour search (the grouping step of PointNet++ set abstraction).

    For every query point :math:`q` of graph :math:`b` returns the source points

    .. math::
        \mathcal N(q) = \{\, p \in P_b : \lVert p - q \rVert_2 \le r \,\},

    capped at the ``max_neighbors`` nearest (ties at the cut-off go to the lower source index).
    Same convention as ``torch_cluster.radius(x=pos_src, y=pos_query, ...)``: the first output
    indexes the queries, the second the sources. For PyG message passing from sources to queries
    use ``edge_index = torch.stack([src_index, query_index])``.

    Args:
        pos_src: Source points.
        pos_query: Query points (e.g. the FPS centroids).
        batch_src: Graph id of every source point (``None``: one graph).
        batch_query: Graph id of every query point (``None``: one graph).
        radius: Ball radius :math:`r` (inclusive).
        max_neighbors: Maximum number of neighbours kept per query.

    Returns:
        ``(query_index, src_index)``, sorted by query and then source index.

    Shapes:
        - **pos_src** :math:`(N, D)`, **batch_src** :math:`(N,)`
        - **pos_query** :math:`(M, D)`, **batch_query** :math:`(M,)`
        - **output** two :math:`(E,)` long tensors, :math:`E \le M \cdot` ``max_neighbors``
    """
    if radius < 0:
        raise ValueError(f"radius must be non-negative, got {radius}")
    return _nearest_edges(pos_src, pos_query, batch_src, batch_query, max_neighbors, radius)


def knn(
    pos_src: Tensor,
    pos_query: Tensor,
    batch_src: Tensor | None = None,
    batch_query: Tensor | None = None,
    k: int = 3,
) -> tuple[Tensor, Tensor]:
    r"""k-nearest-neighbour search within each graph.

    For every query point returns its :math:`\min(k, n_b)` nearest source points of the same
    graph (Euclidean distance; ties at the cut-off go to the lower source index).

    Args:
        pos_src: Source points.
        pos_query: Query points.
        batch_src: Graph id of every source point (``None``: one graph).
        batch_query: Graph id of every query point (``None``: one graph).
        k: Number of neighbours.

    Returns:
        ``(query_index, src_index)``, sorted by query and then source index.

    Shapes:
        - **pos_src** :math:`(N, D)`, **batch_src** :math:`(N,)`
        - **pos_query** :math:`(M, D)`, **batch_query** :math:`(M,)`
        - **output** two :math:`(E,)` long tensors, :math:`E \le M k`
    """
    return _nearest_edges(pos_src, pos_query, batch_src, batch_query, k, None)


def knn_interpolate(
    x: Tensor,
    pos_x: Tensor,
    pos_y: Tensor,
    batch_x: Tensor | None = None,
    batch_y: Tensor | None = None,
    k: int = 3,
) -> Tensor:
    r"""Inverse-squared-distance interpolation of features from ``pos_x`` onto ``pos_y``.

    The feature-propagation rule of PointNet++ (and of
    :func:`torch_geometric.nn.knn_interpolate`):

    .. math::
        \mathbf f(y) = \frac{\sum_{i \in \mathcal N_k(y)} w_i\, \mathbf f(x_i)}
                            {\sum_{i \in \mathcal N_k(y)} w_i},
        \qquad w_i = \frac{1}{\max(\lVert y - x_i \rVert_2^2,\ 10^{-16})},

    where :math:`\mathcal N_k(y)` are the :math:`k` nearest points of ``pos_x`` in the same graph.
    The weights carry no gradient; the features do.

    Args:
        x: Features at the coarse points.
        pos_x: Coarse point coordinates.
        pos_y: Fine point coordinates to interpolate to.
        batch_x: Graph id of every coarse point.
        batch_y: Graph id of every fine point.
        k: Number of neighbours.

    Shapes:
        - **x** :math:`(N, F)`, **pos_x** :math:`(N, D)`, **pos_y** :math:`(M, D)`
        - **output** :math:`(M, F)`
    """
    with torch.no_grad():
        y_idx, x_idx = knn(pos_x, pos_y, batch_x, batch_y, k)
        sq = (pos_x[x_idx] - pos_y[y_idx]).square().sum(-1, keepdim=True)
        weights = 1.0 / torch.clamp(sq, min=1e-16)
    weights = weights.to(x.dtype)
    num = x.new_zeros(pos_y.size(0), x.size(1)).index_add_(0, y_idx, x[x_idx] * weights)
    den = x.new_zeros(pos_y.size(0), 1).index_add_(0, y_idx, weights)
    return num / den
