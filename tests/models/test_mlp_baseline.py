"""MLP object-selection baseline."""

from __future__ import annotations

import pytest
import torch

from scl.models.mlp_baseline import (
    MLPSelectionBaseline,
    MLPSelectionBaselineConfig,
    pad_node_features,
)


def test_input_size_and_output():
    config = MLPSelectionBaselineConfig()
    assert config.in_features == 10 * 511 * 2 + 10
    torch.manual_seed(0)
    model = MLPSelectionBaseline(config).eval()
    cur, tgt = torch.randn(3, 10, 511), torch.randn(3, 10, 511)
    mask = torch.zeros(3, 10, dtype=torch.bool)
    mask[0, :4] = mask[1, :10] = mask[2, :1] = True
    logits = model(cur, tgt, mask)
    assert logits.shape == (3, 10)
    assert (logits[~mask] == torch.finfo(logits.dtype).min).all()
    assert logits.softmax(-1)[2, 0] == 1.0
    # whatever sits in padded slots is ignored
    cur2 = cur.clone()
    cur2[0, 4:] = 100.0
    assert torch.equal(model(cur2, tgt, mask), logits)


def test_pad_node_features():
    x = torch.randn(7, 511)
    batch = torch.tensor([0, 0, 0, 1, 1, 1, 1])
    dense, mask = pad_node_features(x, batch)
    assert dense.shape == (2, 10, 511) and mask.sum().item() == 7
    assert torch.equal(dense[1, :4], x[3:]) and (dense[0, 3:] == 0).all()
    with pytest.raises(ValueError):
        pad_node_features(torch.randn(11, 511))


def test_train_step():
    model = MLPSelectionBaseline(MLPSelectionBaselineConfig(hidden_channels=(32,)))
    cur, mask = pad_node_features(torch.randn(5, 511), torch.tensor([0, 0, 1, 1, 1]))
    logits = model(cur, cur, mask)
    loss = torch.nn.functional.cross_entropy(logits, torch.tensor([1, 2]))
    loss.backward()
    assert torch.isfinite(loss)
