r"""PointNet++ (Qi et al., 2017) object classifier / embedder and scene segmenter.

Both networks follow PyG's PointNet++ examples (``pointnet2_classification.py`` and
``pointnet2_segmentation.py``), built from :class:`torch_geometric.nn.PointNetConv` and
:class:`torch_geometric.nn.MLP`, with the sampling / grouping operators of :mod:`scl.models.ops`
in place of the compiled ``torch-cluster`` ones.

Set abstraction (SA) level: sample centroids :math:`c` by farthest point sampling, group the
points :math:`p_j` within radius :math:`r` of each centroid (at most ``max_neighbors``, nearest
first) and apply a shared MLP followed by max pooling,

.. math::
    f'(c) = \max_{j:\ \lVert p_j - c \rVert \le r} h_\theta\big([\, f(p_j) \,\|\, p_j - c \,]\big).

The global SA level applies :math:`h_\theta([f(p) \| p])` to all remaining points and max-pools
over each cloud. Feature propagation (FP) interpolates coarse features back onto finer points by
inverse-squared-distance weighted kNN (:func:`scl.models.ops.knn_interpolate`), concatenates the
skip features and applies an MLP.

Farthest point sampling starts at a random point while a module is in training mode (drawn from
the ``generator`` passed to ``forward``) and at each cloud's first point in evaluation mode, so
embeddings used downstream are deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch_geometric.nn import MLP, PointNetConv, global_max_pool

from scl.models.ops import ball_query, farthest_point_sample, knn_interpolate

__all__ = [
    "FeaturePropagation",
    "GlobalSetAbstraction",
    "PointNet2Classifier",
    "PointNet2ClassifierConfig",
    "PointNet2Segmenter",
    "PointNet2SegmenterConfig",
    "SetAbstraction",
    "normalize_to_unit_ball",
]


def _batch_or_zeros(batch: Tensor | None, n: int, device: torch.device) -> Tensor:
    if batch is None:
        return torch.zeros(n, dtype=torch.long, device=device)
    return batch.long()


def _num_graphs(batch: Tensor, num_graphs: int | None) -> int:
    if num_graphs is not None:
        return num_graphs
    return int(batch.max()) + 1 if batch.numel() else 0


def normalize_to_unit_ball(
    pos: Tensor, batch: Tensor | None = None, eps: float = 1e-12
) -> tuple[Tensor, Tensor, Tensor]:
    r"""Centre every cloud on its centroid and scale it into the unit ball.

    .. math::
        \hat p = \frac{p - \bar p_b}{s_b}, \qquad
        \bar p_b = \frac{1}{n_b} \sum_{p \in P_b} p, \qquad
        s_b = \max_{p \in P_b} \lVert p - \bar p_b \rVert_2

    (:math:`s_b = 1` for degenerate clouds with :math:`s_b \le` ``eps``). This is the input
    normalisation of the object classifier.

    Args:
        pos: Points of one or several clouds.
        batch: Cloud id of every point (``None``: one cloud).
        eps: Scales at or below this are replaced by 1.

    Returns:
        ``(normalised pos (N, 3), centres (B, 3), scales (B,))``; invert with
        ``pos = normalised * scales[batch, None] + centres[batch]``.
    """
    batch = _batch_or_zeros(batch, pos.size(0), pos.device)
    b = _num_graphs(batch, None)
    counts = torch.bincount(batch, minlength=b).clamp(min=1).to(pos.dtype)
    centres = pos.new_zeros(b, pos.size(1)).index_add_(0, batch, pos) / counts.unsqueeze(1)
    centred = pos - centres[batch]
    radius = centred.norm(dim=1)
    scales = pos.new_zeros(b).scatter_reduce_(0, batch, radius, reduce="amax", include_self=True)
    scales = torch.where(scales > eps, scales, torch.ones_like(scales))
    return centred / scales[batch].unsqueeze(1), centres, scales


class SetAbstraction(nn.Module):
    r"""PointNet++ set-abstraction level: FPS + ball query + :class:`PointNetConv` (max).

    Args:
        ratio: FPS sampling ratio.
        radius: Grouping radius.
        channels: MLP widths; ``channels[0]`` must be ``in_features + 3`` (relative coordinates
            are appended to the neighbour features).
        max_neighbors: Neighbour cap per centroid.

    Shapes:
        - **input** ``x`` :math:`(N, F)` or ``None``, ``pos`` :math:`(N, 3)`, ``batch`` :math:`(N,)`
        - **output** ``(x' (M, channels[-1]), pos' (M, 3), batch' (M,))``,
          :math:`M = \sum_b \lceil \text{ratio}\, n_b \rceil`
    """

    def __init__(
        self, ratio: float, radius: float, channels: list[int], max_neighbors: int = 64
    ) -> None:
        super().__init__()
        self.ratio = ratio
        self.radius = radius
        self.max_neighbors = max_neighbors
        self.conv = PointNetConv(MLP(channels), add_self_loops=False)

    def forward(
        self,
        x: Tensor | None,
        pos: Tensor,
        batch: Tensor,
        generator: torch.Generator | None = None,
    ) -> tuple[Tensor, Tensor, Tensor]:
        idx = farthest_point_sample(
            pos, batch, self.ratio, random_start=self.training, generator=generator
        )
        query, src = ball_query(pos, pos[idx], batch, batch[idx], self.radius, self.max_neighbors)
        edge_index = torch.stack([src, query], dim=0)
        x_dst = None if x is None else x[idx]
        out = self.conv((x, x_dst), (pos, pos[idx]), edge_index)
        return out, pos[idx], batch[idx]

    def extra_repr(self) -> str:
        return f"ratio={self.ratio}, radius={self.radius}, max_neighbors={self.max_neighbors}"


class GlobalSetAbstraction(nn.Module):
    r"""Global set abstraction: :math:`\max_{p \in P_b} h_\theta([f(p) \| p])` per cloud.

    Args:
        channels: MLP widths; ``channels[0] = in_features + 3``.

    Shapes:
        - **output** ``(x' (B, channels[-1]), pos' (B, 3) zeros, batch' (B,))``
    """

    def __init__(self, channels: list[int]) -> None:
        super().__init__()
        self.mlp = MLP(channels)

    def forward(
        self, x: Tensor, pos: Tensor, batch: Tensor, num_graphs: int | None = None
    ) -> tuple[Tensor, Tensor, Tensor]:
        b = _num_graphs(batch, num_graphs)
        out = global_max_pool(self.mlp(torch.cat([x, pos], dim=1)), batch, size=b)
        return out, pos.new_zeros(b, 3), torch.arange(b, device=batch.device)


class FeaturePropagation(nn.Module):
    r"""PointNet++ feature propagation: kNN interpolation, skip concatenation, MLP.

    .. math::
        f'(y) = h_\theta\Big(\Big[\, \frac{\sum_{i} w_i f(x_i)}{\sum_i w_i}
                \,\Big\|\, f_{skip}(y) \,\Big]\Big)

    Args:
        k: Interpolation neighbours.
        channels: MLP widths; ``channels[0] = coarse_features + skip_features``.
    """

    def __init__(self, k: int, channels: list[int]) -> None:
        super().__init__()
        self.k = k
        self.mlp = MLP(channels)

    def forward(
        self,
        x: Tensor,
        pos: Tensor,
        batch: Tensor,
        x_skip: Tensor | None,
        pos_skip: Tensor,
        batch_skip: Tensor,
    ) -> tuple[Tensor, Tensor, Tensor]:
        out = knn_interpolate(x, pos, pos_skip, batch, batch_skip, k=self.k)
        if x_skip is not None:
            out = torch.cat([out, x_skip], dim=1)
        return self.mlp(out), pos_skip, batch_skip

    def extra_repr(self) -> str:
        return f"k={self.k}"


@dataclass(frozen=True)
class PointNet2ClassifierConfig:
    """Configuration of :class:`PointNet2Classifier`; defaults are the release's network.

    Widths list the *output* sizes of each MLP layer; input sizes follow from the previous level
    (+3 for coordinates). Defaults give SA(0.5, 0.2, 3-64-64-128) → SA(0.25, 0.4, 131-128-128-256)
    → global SA(259-256-512-1024) → MLP 1024-512-256-8 with dropout 0.5.

    ``PointNet2ClassifierConfig.light()`` halves every width except the 256-d embedding (which
    the 511-d node features depend on) and caps groups at 32 neighbours: about 4x fewer
    parameters and proportionally less compute, for CPU experiments.

    Attributes:
        num_classes: Object classes (8 primitives).
        ratios: FPS ratios of the two SA levels.
        radii: Grouping radii of the two SA levels (input is normalised to the unit ball).
        sa1_channels, sa2_channels, global_channels: MLP output widths.
        head_channels: Hidden widths of the classification MLP; the last one is the embedding.
        dropout: Dropout of the classification MLP's hidden layers.
        max_neighbors: Neighbour cap of the ball queries.
    """

    num_classes: int = 8
    ratios: tuple[float, float] = (0.5, 0.25)
    radii: tuple[float, float] = (0.2, 0.4)
    sa1_channels: tuple[int, ...] = (64, 64, 128)
    sa2_channels: tuple[int, ...] = (128, 128, 256)
    global_channels: tuple[int, ...] = (256, 512, 1024)
    head_channels: tuple[int, ...] = (512, 256)
    dropout: float = 0.5
    max_neighbors: int = 64

    @classmethod
    def light(cls) -> PointNet2ClassifierConfig:
        """A lighter CPU-friendly variant with the same 256-d embedding."""
        return cls(
            sa1_channels=(32, 32, 64),
            sa2_channels=(64, 64, 128),
            global_channels=(128, 256, 512),
            head_channels=(256, 256),
            max_neighbors=32,
        )

    @property
    def embedding_dim(self) -> int:
        return self.head_channels[-1]


class PointNet2Classifier(nn.Module):
    r"""PointNet++ object classifier whose last hidden layer is the object embedding.

    SA → SA → global SA → MLP head (ReLU, dropout on hidden layers). :meth:`forward` returns raw
    logits (use ``cross_entropy``, equivalent to the release's log-softmax + NLL);
    :meth:`embed` returns the 256-d activation of the last hidden head layer, the
    object-level feature :math:`w_o` of the scene graph.

    Inputs should be normalised per object with :func:`normalize_to_unit_ball` (the radii are in
    those units).

    Args:
        config: Network configuration.

    Shapes:
        - **pos** :math:`(N, 3)`, **batch** :math:`(N,)` (one graph per object cloud)
        - **forward output** :math:`(B, \text{num\_classes})`
        - **embed output** :math:`(B, 256)`
    """

    def __init__(self, config: PointNet2ClassifierConfig | None = None) -> None:
        super().__init__()
        self.config = c = config or PointNet2ClassifierConfig()
        self.sa1 = SetAbstraction(c.ratios[0], c.radii[0], [3, *c.sa1_channels], c.max_neighbors)
        self.sa2 = SetAbstraction(
            c.ratios[1], c.radii[1], [c.sa1_channels[-1] + 3, *c.sa2_channels], c.max_neighbors
        )
        self.sa3 = GlobalSetAbstraction([c.sa2_channels[-1] + 3, *c.global_channels])
        self.head = MLP(
            [c.global_channels[-1], *c.head_channels, c.num_classes],
            dropout=c.dropout,
            norm=None,
        )

    def _global_features(
        self,
        pos: Tensor,
        batch: Tensor | None,
        generator: torch.Generator | None,
        num_graphs: int | None,
    ) -> Tensor:
        batch = _batch_or_zeros(batch, pos.size(0), pos.device)
        x, p, b = self.sa1(None, pos, batch, generator)
        x, p, b = self.sa2(x, p, b, generator)
        x, _, _ = self.sa3(x, p, b, _num_graphs(batch, num_graphs))
        return x

    def logits_and_embedding(
        self,
        pos: Tensor,
        batch: Tensor | None = None,
        generator: torch.Generator | None = None,
        num_graphs: int | None = None,
    ) -> tuple[Tensor, Tensor]:
        """Both outputs from one pass: ``(logits (B, C), embedding (B, 256))``."""
        g = self._global_features(pos, batch, generator, num_graphs)
        logits, emb = self.head(g, return_emb=True)
        return logits, emb

    def forward(
        self,
        pos: Tensor,
        batch: Tensor | None = None,
        generator: torch.Generator | None = None,
        num_graphs: int | None = None,
    ) -> Tensor:
        """Class logits ``(B, num_classes)``; ``generator`` seeds FPS in training mode."""
        return self.head(self._global_features(pos, batch, generator, num_graphs))

    def embed(
        self,
        pos: Tensor,
        batch: Tensor | None = None,
        generator: torch.Generator | None = None,
        num_graphs: int | None = None,
    ) -> Tensor:
        """Object embeddings ``(B, embedding_dim)`` (call ``eval()`` first for determinism)."""
        return self.logits_and_embedding(pos, batch, generator, num_graphs)[1]


@dataclass(frozen=True)
class PointNet2SegmenterConfig:
    """Configuration of :class:`PointNet2Segmenter`; defaults follow PyG's segmentation example.

    SA(0.2, 0.2, [3+F]-64-64-128) → SA(0.25, 0.4, 131-128-128-256) → global SA(259-256-512-1024)
    → FP(k=1, 1280-256-256) → FP(k=3, 384-256-128) → FP(k=3, [128+F]-128-128-128) → heads.
    ``F = in_channels`` per-point input features (0: coordinates only). The class head is
    128-128-128-C with dropout 0.5 (the example's head); the offset head 128-128-3 regresses the
    vector from each point to its object's centre, for instance separation by clustering.

    ``PointNet2SegmenterConfig.light()`` halves the widths.

    Attributes:
        in_channels: Per-point input feature size (e.g. 3 for RGB, 0 for none).
        num_classes: Per-point classes (8 primitives + 1 background by default).
        ratios, radii: FPS ratios and grouping radii of the two SA levels, in the units of the
            input (normalise scenes, e.g. with :func:`normalize_to_unit_ball`).
        sa1_channels, sa2_channels, global_channels: SA MLP output widths.
        fp3_channels, fp2_channels, fp1_channels: FP MLP output widths (coarse to fine).
        fp_k: Interpolation neighbours of the two fine FP levels (the global one uses k=1).
        head_channels: Hidden widths of the class head; the offset head uses all but the last.
        dropout: Dropout of the class head.
        max_neighbors: Neighbour cap of the ball queries.
    """

    in_channels: int = 0
    num_classes: int = 9
    ratios: tuple[float, float] = (0.2, 0.25)
    radii: tuple[float, float] = (0.2, 0.4)
    sa1_channels: tuple[int, ...] = (64, 64, 128)
    sa2_channels: tuple[int, ...] = (128, 128, 256)
    global_channels: tuple[int, ...] = (256, 512, 1024)
    fp3_channels: tuple[int, ...] = (256, 256)
    fp2_channels: tuple[int, ...] = (256, 128)
    fp1_channels: tuple[int, ...] = (128, 128, 128)
    fp_k: int = 3
    head_channels: tuple[int, ...] = (128, 128)
    dropout: float = 0.5
    max_neighbors: int = 64

    @classmethod
    def light(cls, in_channels: int = 0, num_classes: int = 9) -> PointNet2SegmenterConfig:
        """Half-width variant for CPU experiments."""
        return cls(
            in_channels=in_channels,
            num_classes=num_classes,
            sa1_channels=(32, 32, 64),
            sa2_channels=(64, 64, 128),
            global_channels=(128, 256, 512),
            fp3_channels=(128, 128),
            fp2_channels=(128, 64),
            fp1_channels=(64, 64, 64),
            head_channels=(64, 64),
            max_neighbors=32,
        )


class PointNet2Segmenter(nn.Module):
    r"""PointNet++ per-point segmentation with a class head and a centre-offset head.

    For every input point returns class logits (object primitive or background) and a 3-D
    offset :math:`\delta_p \approx c_{o(p)} - p` to the centre of the object it belongs to, so
    that :math:`p + \delta_p` clusters by instance.

    Args:
        config: Network configuration.

    Shapes:
        - **pos** :math:`(N, 3)`, **x** :math:`(N, F)` or ``None``, **batch** :math:`(N,)`
        - **output** ``(class_logits (N, num_classes), offsets (N, 3))``
    """

    def __init__(self, config: PointNet2SegmenterConfig | None = None) -> None:
        super().__init__()
        self.config = c = config or PointNet2SegmenterConfig()
        f = c.in_channels
        self.sa1 = SetAbstraction(
            c.ratios[0], c.radii[0], [f + 3, *c.sa1_channels], c.max_neighbors
        )
        self.sa2 = SetAbstraction(
            c.ratios[1], c.radii[1], [c.sa1_channels[-1] + 3, *c.sa2_channels], c.max_neighbors
        )
        self.sa3 = GlobalSetAbstraction([c.sa2_channels[-1] + 3, *c.global_channels])
        self.fp3 = FeaturePropagation(
            1, [c.global_channels[-1] + c.sa2_channels[-1], *c.fp3_channels]
        )
        self.fp2 = FeaturePropagation(
            c.fp_k, [c.fp3_channels[-1] + c.sa1_channels[-1], *c.fp2_channels]
        )
        self.fp1 = FeaturePropagation(c.fp_k, [c.fp2_channels[-1] + f, *c.fp1_channels])
        width = c.fp1_channels[-1]
        self.class_head = MLP(
            [width, *c.head_channels, c.num_classes], dropout=c.dropout, norm=None
        )
        self.offset_head = MLP([width, *c.head_channels[:-1], 3], norm=None)

    def forward(
        self,
        pos: Tensor,
        x: Tensor | None = None,
        batch: Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> tuple[Tensor, Tensor]:
        """Per-point ``(class_logits (N, C), offsets (N, 3))``."""
        c = self.config
        if (x is None) != (c.in_channels == 0) or (x is not None and x.size(1) != c.in_channels):
            raise ValueError(f"expected per-point features of size {c.in_channels}")
        batch = _batch_or_zeros(batch, pos.size(0), pos.device)
        x1, p1, b1 = self.sa1(x, pos, batch, generator)
        x2, p2, b2 = self.sa2(x1, p1, b1, generator)
        x3, p3, b3 = self.sa3(x2, p2, b2, _num_graphs(batch, None))
        h, _, _ = self.fp3(x3, p3, b3, x2, p2, b2)
        h, _, _ = self.fp2(h, p2, b2, x1, p1, b1)
        h, _, _ = self.fp1(h, p1, b1, x, pos, batch)
        return self.class_head(h), self.offset_head(h)
