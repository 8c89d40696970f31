"""PointNet++ classifier / embedder and segmenter."""

from __future__ import annotations

import pytest
import torch

from scl.models.pointnet2 import (
    PointNet2Classifier,
    PointNet2ClassifierConfig,
    PointNet2Segmenter,
    PointNet2SegmenterConfig,
    normalize_to_unit_ball,
)


def _clouds(num: int, points: int, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    pos = torch.randn(num * points, 3, generator=gen) * 0.03 + 0.1
    batch = torch.arange(num).repeat_interleave(points)
    return pos, batch


def _num_params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_normalize_to_unit_ball():
    pos, batch = _clouds(3, 20)
    pos[batch == 2] *= 5.0
    out, centres, scales = normalize_to_unit_ball(pos, batch)
    for b in range(3):
        pts = out[batch == b]
        assert torch.allclose(pts.mean(0), torch.zeros(3), atol=1e-6)
        assert torch.isclose(pts.norm(dim=1).max(), torch.tensor(1.0))
    assert torch.allclose(out * scales[batch, None] + centres[batch], pos, atol=1e-6)
    single, _, s = normalize_to_unit_ball(torch.ones(1, 3))
    assert torch.equal(single, torch.zeros(1, 3)) and s.item() == 1.0


def test_classifier_paper_config_shapes_and_params():
    torch.manual_seed(0)
    model = PointNet2Classifier()
    # SA 3-64-64-128, SA 131-128-128-256, global 259-256-512-1024, head 1024-512-256-8
    assert _num_params(model) == 1_463_112
    assert model.config.embedding_dim == 256
    pos, batch = _clouds(3, 64)
    pos, _, _ = normalize_to_unit_ball(pos, batch)
    model.eval()
    with torch.no_grad():
        logits = model(pos, batch)
        emb = model.embed(pos, batch)
        logits2, emb2 = model.logits_and_embedding(pos, batch)
    assert logits.shape == (3, 8) and emb.shape == (3, 256)
    assert torch.equal(logits, logits2) and torch.equal(emb, emb2)
    assert (emb >= 0).all()  # ReLU activation of the last hidden layer


def test_classifier_light_train_step_and_batch_independence():
    torch.manual_seed(0)
    model = PointNet2Classifier(PointNet2ClassifierConfig.light())
    assert _num_params(model) == 401_960
    pos, batch = _clouds(4, 48, seed=1)
    pos, _, _ = normalize_to_unit_ball(pos, batch)
    logits = model(pos, batch, generator=torch.Generator().manual_seed(0))
    loss = torch.nn.functional.cross_entropy(logits, torch.tensor([0, 1, 2, 3]))
    loss.backward()
    assert all(p.grad is not None for p in model.parameters())
    # evaluation: a cloud's embedding does not depend on the other clouds of the batch
    model.eval()
    with torch.no_grad():
        together = model.embed(pos, batch)
        alone = model.embed(pos[batch == 2], None)
    assert torch.allclose(together[2], alone[0], atol=1e-5)


@pytest.mark.parametrize("in_channels", [0, 3])
def test_segmenter_shapes(in_channels):
    torch.manual_seed(0)
    config = PointNet2SegmenterConfig.light(in_channels=in_channels, num_classes=9)
    model = PointNet2Segmenter(config)
    pos, batch = _clouds(2, 80, seed=2)
    x = torch.rand(160, 3) if in_channels else None
    logits, offsets = model(pos, x, batch, generator=torch.Generator().manual_seed(1))
    assert logits.shape == (160, 9) and offsets.shape == (160, 3)
    (logits.sum() + offsets.sum()).backward()
    with pytest.raises(ValueError):
        model(pos, torch.rand(160, 5), batch)


def test_segmenter_paper_config_params():
    model = PointNet2Segmenter(PointNet2SegmenterConfig(in_channels=3))
    assert _num_params(model) == 1_432_844
