r"""Structural dependency model: GATv2 node encoder :math:`g_\Phi` + MLP edge decoder
:math:`h_\Psi`.

Each scene is a complete directed graph over its :math:`N` objects (self loops included) with
511-d node features :math:`n_i = [\, b_i \,\|\, w_i \,]` (255-d positional encoding of the
object's centroid, 256-d PointNet++ embedding; see :func:`node_features`).

Encoder (two GATv2 layers, Brody et al. 2022, heads averaged):

.. math::
    n'_i = \frac{1}{H} \sum_{h=1}^{H} \sum_{j \in \mathcal N(i) \cup \{i\}}
           \alpha^{h}_{ij}\, \Theta^{h}_{s} n_j, \qquad
    \alpha^{h}_{ij} = \operatorname{softmax}_j\!\Big(
        a^{h\top} \operatorname{LeakyReLU}_{0.2}\big(\Theta^{h}_{s} n_j + \Theta^{h}_{t} n_i\big)
    \Big),

:math:`z = \mathrm{GATv2}_2(\operatorname{LeakyReLU}(\mathrm{GATv2}_1(n)))` with widths
511 → 256 → 128.

Decoder, for every ordered pair :math:`i \ne j` of the same scene:

.. math::
    \ell_{ij} = W_2\, \operatorname{LeakyReLU}(W_1 [\, z_i \,\|\, z_j \,] + c_1) + c_2,
    \qquad \rho_{ij} = \sigma(\ell_{ij}) = P(\text{object } i \text{ rests on object } j),

trained with binary cross-entropy on logits. ``depg[i, j] = 1`` means ``i`` rests on ``j`` (so
``j`` is placed first).

Batching: graphs of a PyG batch are disjoint blocks; :func:`complete_graph_edges` and
:func:`all_ordered_pairs` never connect nodes of different graphs and handle any node order, so
a batch gives exactly the per-graph results (the authors' release had an edge-index batching bug
here).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.nn import functional
from torch_geometric.nn import GATv2Conv

__all__ = [
    "DependencyModel",
    "DependencyModelConfig",
    "all_ordered_pairs",
    "complete_graph_edges",
    "node_features",
    "pairs_to_dense",
]


def _group(batch: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """``(perm, batch_sorted, ptr)``: stable sort of nodes by graph and graph start offsets."""
    perm = torch.argsort(batch, stable=True)
    batch_sorted = batch[perm]
    num_graphs = int(batch_sorted[-1]) + 1 if batch.numel() else 0
    counts = torch.bincount(batch_sorted, minlength=num_graphs)
    ptr = torch.cumsum(counts, 0) - counts
    return perm, batch_sorted, ptr


def complete_graph_edges(batch: Tensor, self_loops: bool = True) -> Tensor:
    r"""Complete directed graph of every graph in a PyG batch.

    Returns every ordered pair ``(i, j)`` of nodes with ``batch[i] == batch[j]`` (and
    ``i != j`` unless ``self_loops``), node indices being global (already offset per graph).
    Rows are ordered by graph, then ``i``, then ``j`` (graph-local order), so one graph's pairs
    reshape row-major into its :math:`N \times N` matrix.

    Args:
        batch: Graph id of every node.
        self_loops: Include the pairs ``(i, i)``.

    Returns:
        ``edge_index`` with ``edge_index[0] = i`` and ``edge_index[1] = j``. The graph is
        symmetric, so it can be passed to PyG message passing as is.

    Shapes:
        - **batch** :math:`(N,)`
        - **output** :math:`(2, \sum_b n_b^2)`, or :math:`(2, \sum_b n_b (n_b - 1))`
    """
    device = batch.device
    if batch.numel() == 0:
        return torch.empty(2, 0, dtype=torch.long, device=device)
    batch = batch.long()
    perm, batch_sorted, ptr = _group(batch)
    counts = torch.bincount(batch_sorted)
    n = batch.numel()
    size = counts[batch_sorted]  # size of the graph of each (sorted) node
    row = torch.repeat_interleave(torch.arange(n, device=device), size)
    starts = torch.cumsum(size, 0) - size
    local = torch.arange(row.numel(), device=device) - torch.repeat_interleave(starts, size)
    col = ptr[batch_sorted[row]] + local
    if not self_loops:
        keep = row != col
        row, col = row[keep], col[keep]
    return torch.stack([perm[row], perm[col]], dim=0)


def all_ordered_pairs(batch: Tensor) -> Tensor:
    """All ordered pairs ``(i, j)``, ``i != j``, inside each graph (see
    :func:`complete_graph_edges`). Shape :math:`(2, \\sum_b n_b (n_b - 1))`."""
    return complete_graph_edges(batch, self_loops=False)


def pairs_to_dense(
    pair_index: Tensor, values: Tensor, batch: Tensor, fill_value: float = 0.0
) -> Tensor:
    r"""Scatter per-pair values into zero-padded per-graph matrices.

    ``out[b, u, v] = values[p]`` for pair ``p = (i, j)`` where ``i``, ``j`` are the ``u``-th and
    ``v``-th nodes of graph ``b`` (in node order). Unset entries (diagonal, padding) hold
    ``fill_value``.

    Shapes:
        - **pair_index** :math:`(2, P)`, **values** :math:`(P,)`, **batch** :math:`(N,)`
        - **output** :math:`(B, N_{max}, N_{max})`
    """
    batch = batch.long()
    perm, batch_sorted, ptr = _group(batch)
    n = batch.numel()
    local = torch.empty(n, dtype=torch.long, device=batch.device)
    local[perm] = torch.arange(n, device=batch.device) - ptr[batch_sorted]
    num_graphs = ptr.numel()
    n_max = int(torch.bincount(batch_sorted).max()) if n else 0
    out = values.new_full((num_graphs, n_max, n_max), fill_value)
    i, j = pair_index
    out[batch[i], local[i], local[j]] = values
    return out


def node_features(positional: Tensor, embedding: Tensor) -> Tensor:
    """Node features ``[positional (255) || embedding (256)] -> (N, 511)`` (release order)."""
    return torch.cat([positional, embedding], dim=-1)


@dataclass(frozen=True)
class DependencyModelConfig:
    """Configuration of :class:`DependencyModel`; defaults are the deployed release network.

    ``heads=16`` gives 5,286,529 parameters (the paper's ~5.3 M); ``DependencyModelConfig.light()``
    uses 4 heads (1,346,689 parameters) with otherwise identical shapes.

    Attributes:
        in_channels: Node feature size (255 positional + 256 embedding).
        hidden_channels: Output of the first GATv2 layer.
        out_channels: Output of the second GATv2 layer (:math:`z_i`).
        heads: Attention heads per layer (averaged, ``concat=False``).
        decoder_hidden: Hidden width of the edge decoder.
        negative_slope: Slope of the LeakyReLU between layers and in the decoder.
        attention_slope: Slope of the LeakyReLU inside GATv2 attention (0.2 in the paper).
        attention_dropout: Dropout on attention coefficients (training only).
        residual: Add a linear skip connection in each GATv2 layer (PyG ``residual=True``).
            Off in the paper. Without it a node's output is a convex combination of transformed
            neighbour features over the *complete* graph, so nodes of one scene differ only
            through their attention weights (all :math:`z_i` coincide at uniform attention, as at
            initialisation); the skip keeps each node's own features.
    """

    in_channels: int = 511
    hidden_channels: int = 256
    out_channels: int = 128
    heads: int = 16
    decoder_hidden: int = 128
    negative_slope: float = 0.01
    attention_slope: float = 0.2
    attention_dropout: float = 0.0
    residual: bool = False

    @classmethod
    def light(cls) -> DependencyModelConfig:
        """Four attention heads instead of sixteen (about 4x fewer parameters)."""
        return cls(heads=4)


class DependencyModel(nn.Module):
    r"""GATv2 encoder + pairwise MLP decoder predicting "object i rests on object j".

    Args:
        config: Network configuration.

    Shapes:
        - **x** :math:`(N, 511)` node features, **batch** :math:`(N,)` graph ids
        - :meth:`encode` output :math:`(N, 128)`
        - :meth:`forward` output ``(pair_index (2, P), logits (P,))`` with
          :math:`P = \sum_b n_b (n_b - 1)`
    """

    def __init__(self, config: DependencyModelConfig | None = None) -> None:
        super().__init__()
        self.config = c = config or DependencyModelConfig()
        common = dict(
            heads=c.heads,
            concat=False,
            negative_slope=c.attention_slope,
            dropout=c.attention_dropout,
            add_self_loops=False,  # the complete graph already holds them
            residual=c.residual,
        )
        self.conv1 = GATv2Conv(c.in_channels, c.hidden_channels, **common)
        self.conv2 = GATv2Conv(c.hidden_channels, c.out_channels, **common)
        self.decoder = nn.Sequential(
            nn.Linear(2 * c.out_channels, c.decoder_hidden),
            nn.LeakyReLU(c.negative_slope),
            nn.Linear(c.decoder_hidden, 1),
        )

    def encode(
        self, x: Tensor, batch: Tensor | None = None, edge_index: Tensor | None = None
    ) -> Tensor:
        """Node embeddings :math:`z = g_\\Phi(x)`, ``(N, out_channels)``.

        ``edge_index`` defaults to :func:`complete_graph_edges` of ``batch`` (self loops
        included).
        """
        if batch is None:
            batch = torch.zeros(x.size(0), dtype=torch.long, device=x.device)
        if edge_index is None:
            edge_index = complete_graph_edges(batch, self_loops=True)
        h = functional.leaky_relu(self.conv1(x, edge_index), self.config.negative_slope)
        return self.conv2(h, edge_index)

    def decode(self, z: Tensor, pair_index: Tensor) -> Tensor:
        """Logits :math:`h_\\Psi([z_i \\| z_j])` for the given pairs, ``(P,)``."""
        i, j = pair_index
        return self.decoder(torch.cat([z[i], z[j]], dim=-1)).squeeze(-1)

    def pair_logits(self, z: Tensor, batch: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Logits for all ordered pairs ``i != j`` inside each graph.

        Returns:
            ``(pair_index (2, P), logits (P,))`` with ``pair_index[0] = i`` (the object that may
            rest on) ``pair_index[1] = j``.
        """
        if batch is None:
            batch = torch.zeros(z.size(0), dtype=torch.long, device=z.device)
        pair_index = all_ordered_pairs(batch)
        return pair_index, self.decode(z, pair_index)

    def forward(self, x: Tensor, batch: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """``(pair_index (2, P), logits (P,))`` for every ordered pair of every graph."""
        return self.pair_logits(self.encode(x, batch), batch)

    def dense_logits(self, x: Tensor, batch: Tensor | None = None) -> Tensor:
        """Per-graph logit matrices ``(B, N_max, N_max)``; diagonal and padding are ``-inf``."""
        if batch is None:
            batch = torch.zeros(x.size(0), dtype=torch.long, device=x.device)
        pair_index, logits = self(x, batch)
        return pairs_to_dense(pair_index, logits, batch, fill_value=float("-inf"))
