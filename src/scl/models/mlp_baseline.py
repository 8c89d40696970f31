r"""The paper's MLP baseline: choose the next object to move from padded node features.

For a scene with :math:`N \le N_{max} = 10` objects, the input is the concatenation of the
current-scene node features :math:`n^{(N)}_i` and the target-scene node features
:math:`n^{(N)}_T` (511-d each, object order shared through the correspondences), zero-padded to
:math:`N_{max}` slots, plus the slot mask; the output is one logit per slot for "move this object
next":

.. math::
    \ell = \mathrm{MLP}\big(\big[\, \operatorname{vec}(n_i) \,\|\, \operatorname{vec}(n_T)
           \,\|\, m \,\big]\big) \in \mathbb R^{N_{max}},
    \qquad \ell_s \leftarrow -\infty\ \text{(dtype minimum) where } m_s = 0,

with input size :math:`2 \cdot 10 \cdot 511 + 10 = 10230`. Train with cross-entropy against the
slot of the object the ground-truth plan moves next. The paper gives no widths; the defaults
here (1024-256, ReLU, dropout 0.1) are this project's choice.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn
from torch_geometric.utils import to_dense_batch

__all__ = [
    "MLPSelectionBaseline",
    "MLPSelectionBaselineConfig",
    "pad_node_features",
    "selection_slots",
]


def pad_node_features(
    x: Tensor, batch: Tensor | None = None, max_objects: int = 10
) -> tuple[Tensor, Tensor]:
    r"""Flat PyG node features to zero-padded slots.

    Args:
        x: Node features of one or several scenes.
        batch: Scene id of every node (``None``: one scene).
        max_objects: Number of slots; a scene with more nodes raises ``ValueError``.

    Returns:
        ``(dense (B, max_objects, F), mask (B, max_objects) bool)``.
    """
    if batch is None:
        batch = torch.zeros(x.size(0), dtype=torch.long, device=x.device)
    counts = torch.bincount(batch.long())
    if counts.numel() and int(counts.max()) > max_objects:
        raise ValueError(f"a scene has {int(counts.max())} objects, more than {max_objects}")
    dense, mask = to_dense_batch(x, batch.long(), max_num_nodes=max_objects)
    if dense.size(1) < max_objects:  # to_dense_batch may return fewer slots
        pad = max_objects - dense.size(1)
        dense = torch.cat([dense, dense.new_zeros(dense.size(0), pad, dense.size(2))], 1)
        mask = torch.cat([mask, mask.new_zeros(mask.size(0), pad)], 1)
    return dense, mask


def selection_slots(
    centroids_m: np.ndarray, embeddings: np.ndarray, encoder: nn.Module, max_objects: int = 10
) -> tuple[Tensor, Tensor]:
    """One scene's node features ``[b(centroid) || embedding]`` in ``max_objects`` zero-padded
    slots, and the slot mask: the input of one side (current or target) of the baseline, the
    same in training and in planning. A scene with more objects raises ``ValueError``."""
    c = np.asarray(centroids_m, np.float64).reshape(-1, 3)
    n = c.shape[0]
    if n > max_objects:
        raise ValueError(f"a scene has {n} objects, more than {max_objects}")
    emb = torch.from_numpy(np.asarray(embeddings, np.float32).reshape(n, -1))
    slots = torch.zeros(max_objects, 511)
    mask = torch.zeros(max_objects, dtype=torch.bool)
    if n:
        slots[:n] = torch.cat([encoder(torch.from_numpy(c)).float(), emb], 1)
        mask[:n] = True
    return slots, mask


@dataclass(frozen=True)
class MLPSelectionBaselineConfig:
    """Configuration of :class:`MLPSelectionBaseline`.

    Attributes:
        max_objects: Number of object slots (10 in the paper).
        node_dim: Node feature size (511).
        hidden_channels: Hidden layer widths.
        dropout: Dropout after each hidden layer.
        mask_input: Append the slot mask to the input vector.
    """

    max_objects: int = 10
    node_dim: int = 511
    hidden_channels: tuple[int, ...] = (1024, 256)
    dropout: float = 0.1
    mask_input: bool = True

    @property
    def in_features(self) -> int:
        return 2 * self.max_objects * self.node_dim + (self.max_objects if self.mask_input else 0)


class MLPSelectionBaseline(nn.Module):
    r"""MLP over [current ‖ target] padded node features → logits over object slots.

    Args:
        config: Network configuration.

    Shapes:
        - **current**, **target** :math:`(B, N_{max}, 511)`; **mask** :math:`(B, N_{max})` bool
        - **output** :math:`(B, N_{max})` logits; masked slots hold the dtype's minimum
    """

    def __init__(self, config: MLPSelectionBaselineConfig | None = None) -> None:
        super().__init__()
        self.config = c = config or MLPSelectionBaselineConfig()
        layers: list[nn.Module] = []
        width = c.in_features
        for hidden in c.hidden_channels:
            layers += [nn.Linear(width, hidden), nn.ReLU(), nn.Dropout(c.dropout)]
            width = hidden
        layers.append(nn.Linear(width, c.max_objects))
        self.mlp = nn.Sequential(*layers)

    def forward(self, current: Tensor, target: Tensor, mask: Tensor) -> Tensor:
        c = self.config
        expected = (c.max_objects, c.node_dim)
        if tuple(current.shape[1:]) != expected or tuple(target.shape[1:]) != expected:
            raise ValueError(f"expected node features of shape (B, {expected[0]}, {expected[1]})")
        mask = mask.bool()
        # zero the padding explicitly so the output never depends on what padding held
        keep = mask.unsqueeze(-1).to(current.dtype)
        parts = [(current * keep).flatten(1), (target * keep).flatten(1)]
        if c.mask_input:
            parts.append(mask.to(current.dtype))
        logits = self.mlp(torch.cat(parts, dim=1))
        return logits.masked_fill(~mask, torch.finfo(logits.dtype).min)
