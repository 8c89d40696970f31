"""GATv2 dependency model: complete-graph batching, pair decoding, parameter counts."""

from __future__ import annotations

import torch

from scl.models.dependency import (
    DependencyModel,
    DependencyModelConfig,
    all_ordered_pairs,
    complete_graph_edges,
    node_features,
    pairs_to_dense,
)
from scl.models.posenc import PositionalEncoder


def _num_params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def _features(n: int, seed: int) -> torch.Tensor:
    return torch.randn(n, 511, generator=torch.Generator().manual_seed(seed))


def test_complete_graph_edges_offsets():
    batch = torch.tensor([0, 0, 1, 1, 1])
    e = complete_graph_edges(batch)
    assert e.shape == (2, 4 + 9)
    expected = [(i, j) for i in (0, 1) for j in (0, 1)] + [
        (i, j) for i in (2, 3, 4) for j in (2, 3, 4)
    ]
    assert list(zip(*e.tolist(), strict=True)) == expected
    pairs = all_ordered_pairs(batch)
    assert pairs.shape == (2, 2 + 6)
    assert (pairs[0] != pairs[1]).all()
    assert (batch[pairs[0]] == batch[pairs[1]]).all()


def test_complete_graph_edges_unsorted_and_singletons():
    batch = torch.tensor([2, 0, 2, 1, 0])
    e = complete_graph_edges(batch, self_loops=True)
    got = set(zip(*e.tolist(), strict=True))
    want = {(i, j) for i in range(5) for j in range(5) if batch[i] == batch[j]}
    assert got == want and e.size(1) == len(want)
    assert all_ordered_pairs(torch.tensor([0])).shape == (2, 0)
    assert complete_graph_edges(torch.empty(0, dtype=torch.long)).shape == (2, 0)


def test_paper_model_parameter_count():
    model = DependencyModel()
    assert model.config.heads == 16
    # conv1: 2 * (511 * 16 * 256 + 16 * 256) + 16 * 256 + 256 = 4,198,656
    # conv2: 2 * (256 * 16 * 128 + 16 * 128) + 16 * 128 + 128 = 1,054,848
    # decoder: 256 * 128 + 128 + 128 + 1 = 33,025
    assert _num_params(model) == 5_286_529
    x = _features(6, 0)
    with torch.no_grad():
        pair_index, logits = model(x)
    assert pair_index.shape == (2, 30) and logits.shape == (30,)


def test_light_model_parameter_count():
    assert _num_params(DependencyModel(DependencyModelConfig.light())) == 1_346_689
    assert _num_params(DependencyModel(DependencyModelConfig(heads=4, residual=True))) > 1_346_689


def test_batched_graphs_give_the_same_logits_as_alone():
    torch.manual_seed(0)
    model = DependencyModel(DependencyModelConfig.light()).eval()
    xa, xb, xc = _features(3, 1), _features(5, 2), _features(1, 3)
    with torch.no_grad():
        alone = [model(x)[1] for x in (xa, xb, xc)]
        x = torch.cat([xa, xb, xc])
        batch = torch.tensor([0] * 3 + [1] * 5 + [2])
        pair_index, logits = model(x, batch)
    assert pair_index.size(1) == 6 + 20 + 0
    assert torch.allclose(logits[:6], alone[0], atol=1e-6, rtol=0)
    assert torch.allclose(logits[6:], alone[1], atol=1e-6, rtol=0)
    # interleaved node order: same per-graph results after mapping pairs back
    perm = torch.tensor([3, 0, 8, 4, 1, 5, 6, 2, 7])
    with torch.no_grad():
        p_perm, l_perm = model(x[perm], batch[perm])
    dense_ref = pairs_to_dense(pair_index, logits, batch)
    dense_perm = pairs_to_dense(perm[p_perm], l_perm, batch[perm][torch.argsort(perm)])
    assert torch.allclose(dense_ref, dense_perm, atol=1e-6, rtol=0)


def test_dense_logits_and_pairs_to_dense():
    model = DependencyModel(DependencyModelConfig.light()).eval()
    x = torch.cat([_features(2, 4), _features(4, 5)])
    batch = torch.tensor([0, 0, 1, 1, 1, 1])
    with torch.no_grad():
        dense = model.dense_logits(x, batch)
        pair_index, logits = model(x, batch)
    assert dense.shape == (2, 4, 4)
    assert torch.isinf(dense[0, 2:]).all() and torch.isinf(dense.diagonal(dim1=1, dim2=2)).all()
    i, j = pair_index[:, 7]  # a pair of graph 1: global -> local indices
    assert dense[1, i - 2, j - 2] == logits[7]
    # asymmetry: the decoder scores (i, j) and (j, i) differently in general
    assert not torch.allclose(dense[1], dense[1].transpose(0, 1))


def test_gradients_and_node_features():
    enc = PositionalEncoder()
    centroids = torch.rand(4, 3)
    emb = torch.rand(4, 256)
    x = node_features(enc(centroids), emb)
    assert x.shape == (4, 511)
    model = DependencyModel(DependencyModelConfig(heads=2))
    _, logits = model(x)
    target = torch.zeros_like(logits)
    torch.nn.functional.binary_cross_entropy_with_logits(logits, target).backward()
    assert all(p.grad is not None for p in model.parameters())
