"""Dependency-model training: graph features, PyG batching, metrics, trainer, CLI."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from scl.cli import main
from scl.data.generate import DatasetSettings, generate_dataset
from scl.models.dependency import DependencyModel, DependencyModelConfig, complete_graph_edges
from scl.models.io import load_metadata, load_model, save_model
from scl.models.pointnet2 import PointNet2Classifier, PointNet2ClassifierConfig
from scl.models.posenc import PositionalEncoder
from scl.planning import DependencyPredictor
from scl.training.dependency import (
    DependencyTrainConfig,
    predict_probabilities,
    train_dependency,
)
from scl.training.graph_data import (
    GroundTruthFeatures,
    PerceivedFeatures,
    SceneGraph,
    batch_logits,
    build_graph_cache,
    collate_graphs,
    load_graph_cache,
    mesh_surface_centroid,
)
from scl.training.graph_metrics import choose_threshold, evaluate_graphs, sweep_thresholds

TINY = DependencyModelConfig(
    hidden_channels=32, out_channels=16, heads=2, decoder_hidden=16, residual=True
)


def synthetic_scene(rng: np.random.Generator, name: str) -> SceneGraph:
    """Towers of 1-3 blocks; the embedding says 'block' (constant) plus noise."""
    centroids, edges, ids = [], [], []
    next_id = 0
    for t in range(int(rng.integers(1, 4))):
        x, y = rng.uniform(-0.1, 0.1, 2) + 0.25 * t
        below = None
        for level in range(int(rng.integers(1, 4))):
            ids.append(next_id)
            centroids.append([x, y, 0.015 + 0.03 * level])
            if below is not None:
                edges.append([next_id, below])
            below = next_id
            next_id += 1
    n = len(ids)
    emb = np.ones((n, 256), np.float32) + 0.01 * rng.standard_normal((n, 256)).astype(np.float32)
    ids_a = np.array(ids, dtype=np.int64)
    return SceneGraph(
        name=name,
        centroids=np.array(centroids, np.float32),
        embeddings=emb,
        classes=np.zeros(n, dtype=np.int64),
        node_ids=ids_a.copy(),
        gt_ids=ids_a,
        gt_edges=np.array(edges, dtype=np.int64).reshape(-1, 2),
        num_levels=3,
    )


@pytest.fixture(scope="module")
def scenes():
    rng = np.random.default_rng(0)
    return [synthetic_scene(rng, f"s/{k}") for k in range(24)]


def test_collate_offsets_every_graph(scenes):
    batch = collate_graphs(scenes[:5], PositionalEncoder())
    assert batch.x.shape == (sum(g.num_nodes for g in scenes[:5]), 511)
    # the batched complete graph is exactly the per-graph complete graphs, offset
    expected = complete_graph_edges(batch.batch, self_loops=True)
    assert {tuple(e) for e in batch.edge_index.T.tolist()} == {
        tuple(e) for e in expected.T.tolist()
    }
    i, j = batch.pair_index
    assert torch.equal(batch.batch[i], batch.batch[j]) and bool((i != j).all())
    # labels follow each graph's own adjacency
    for k, g in enumerate(scenes[:5]):
        sel = batch.batch[i] == k
        adj = torch.zeros(g.num_nodes, g.num_nodes)
        off = int(batch.ptr[k])
        adj[i[sel] - off, j[sel] - off] = batch.pair_label[sel]
        assert torch.equal(adj.bool(), torch.from_numpy(g.adjacency()))


def test_batched_logits_equal_single_graph_logits(scenes):
    torch.manual_seed(0)
    model = DependencyModel(TINY).eval()
    enc = PositionalEncoder()
    batch = collate_graphs(scenes[:6], enc)
    batched = predict_probabilities(model, scenes[:6], enc, batch_size=6)
    with torch.no_grad():
        logits = batch_logits(model, batch)
    assert logits.shape == (batch.pair_index.shape[1],)
    for k, g in enumerate(scenes[:6]):
        single = predict_probabilities(model, [g], enc)[0]
        np.testing.assert_allclose(batched[k], single, atol=1e-6)
        x = collate_graphs([g], enc).x
        np.testing.assert_allclose(DependencyPredictor(model).probabilities(x), single, atol=1e-6)


def test_translation_shift_moves_only_the_positional_part(scenes):
    enc = PositionalEncoder()
    shift = np.array([[0.01, -0.02, 0.0]])
    a = collate_graphs(scenes[:1], enc).x
    b = collate_graphs(scenes[:1], enc, shift).x
    assert torch.equal(a[:, 255:], b[:, 255:])
    assert torch.allclose(b[:, :3] - a[:, :3], torch.tensor([[0.01, -0.02, 0.0]]), atol=1e-6)


def _perfect(g: SceneGraph) -> np.ndarray:
    return g.adjacency().astype(float) * 0.9 + 0.05


def test_metrics_perfect_missed_false_and_cycles(scenes):
    probs = [_perfect(g) for g in scenes]
    m = evaluate_graphs(scenes, probs, 0.5)
    assert m.edge_f1 == 1.0 and m.exact_graph_rate == 1.0 and m.exact_levels_rate == 1.0
    assert m.cycle_rate == 0.0
    sweep = sweep_thresholds(scenes, probs)
    assert sweep["f1"].max() == 1.0
    assert 0.05 < choose_threshold(sweep) < 0.95
    # a two-cycle in one scene: repaired (weaker direction dropped), graph still exact
    g0 = next(g for g in scenes if len(g.gt_edges))
    a, b = (int(v) for v in g0.gt_edges[0])
    p = _perfect(g0)
    p[list(g0.node_ids).index(b), list(g0.node_ids).index(a)] = 0.6
    m = evaluate_graphs([g0], [p], 0.5)
    assert m.cycle_rate == 1.0 and m.exact_graph_rate == 1.0 and m.raw_exact_graph_rate == 0.0
    # a missed object (its node removed) and a false detection
    keep = np.arange(g0.num_nodes) != list(g0.node_ids).index(a)
    missed = SceneGraph(
        g0.name,
        g0.centroids[keep],
        g0.embeddings[keep],
        g0.classes[keep],
        g0.node_ids[keep],
        g0.gt_ids,
        g0.gt_edges,
        3,
    )
    m = evaluate_graphs([missed], [_perfect(missed)], 0.5)
    assert m.missed_objects == 1 and m.exact_graph_rate == 0.0 and m.edge_recall < 1.0
    assert m.edge_precision == 1.0
    false = SceneGraph(
        g0.name,
        np.vstack([g0.centroids, g0.centroids[:1]]),
        np.vstack([g0.embeddings, g0.embeddings[:1]]),
        np.append(g0.classes, 0),
        np.append(g0.node_ids, -1),
        g0.gt_ids,
        g0.gt_edges,
        3,
    )
    p = np.pad(_perfect(g0), ((0, 1), (0, 1)), constant_values=0.05)
    p[-1, 0] = 0.9
    m = evaluate_graphs([false], [p], 0.5)
    assert m.false_detections == 1 and m.edge_precision < 1.0 and m.exact_graph_rate == 0.0


def _cfg(**kw) -> DependencyTrainConfig:
    return DependencyTrainConfig(**{"model": TINY, "epochs": 3, "batch_size": 8, "lr": 3e-3, **kw})


def test_trainer_learns_selects_and_writes_threshold(scenes, tmp_path):
    out = tmp_path / "dep.safetensors"
    records = []
    res = train_dependency(scenes, scenes[:8], out, _cfg(epochs=8), records.append)
    assert out.exists() and out.with_suffix(".json").exists()
    meta = load_metadata(out)
    assert meta["extra"]["threshold"] == res.threshold
    assert meta["extra"]["best_epoch"] == res.best_epoch
    assert meta["metrics"]["val_edge_f1"] == res.val.edge_f1
    assert records[-1]["epoch"] == 8 and "val_f1" in records[-1]
    assert records[-1]["loss"] < records[0]["loss"]  # it is learning
    best = max(r["val_f1"] for r in records)
    assert res.val.edge_f1 == best == records[res.best_epoch - 1]["val_f1"]
    predictor = DependencyPredictor.load(out)
    assert predictor.threshold == res.threshold


def test_training_is_seeded_and_resumes_exactly(scenes, tmp_path):
    def weights(path):
        return load_model(path).state_dict()

    a = tmp_path / "a.safetensors"
    b = tmp_path / "b.safetensors"
    train_dependency(scenes, scenes[:4], a, _cfg())
    train_dependency(scenes, scenes[:4], b, _cfg())
    for k, v in weights(a).items():
        assert torch.equal(v, weights(b)[k]), k

    class StopError(Exception):
        pass

    def stop_after_two(record):
        if record.get("epoch") == 2:
            raise StopError

    c = tmp_path / "c.safetensors"
    with pytest.raises(StopError):
        train_dependency(scenes, scenes[:4], c, _cfg(), stop_after_two)
    seen = []
    train_dependency(scenes, scenes[:4], c, _cfg(), seen.append)
    assert seen[0] == {"resumed_at_epoch": 2}
    ck_a = load_model(tmp_path / "a.ckpt" / "model.safetensors").state_dict()
    ck_c = load_model(tmp_path / "c.ckpt" / "model.safetensors").state_dict()
    for k, v in ck_a.items():
        assert torch.equal(v, ck_c[k]), k


def test_fine_tuning_starts_from_the_given_weights_and_keeps_their_network(scenes, tmp_path):
    base = tmp_path / "base.safetensors"
    first = []
    train_dependency(scenes, scenes[:4], base, _cfg(epochs=6), first.append)
    tuned = tmp_path / "tuned.safetensors"
    records = []
    other = dataclasses.replace(TINY, residual=not TINY.residual)  # ignored: the init's own
    train_dependency(
        scenes, scenes[:4], tuned, _cfg(epochs=1, model=other, init=str(base)), records.append
    )
    assert load_model(tuned).config == load_model(base).config
    # It starts where the base ended, not from a fresh initialisation.
    assert records[0]["loss"] < first[0]["loss"]


# ---------------------------------------------------------------- real (tiny) dataset, CLI


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("graphs")
    data = root / "data"
    settings = DatasetSettings(
        num_scenes=3, seed=5, objects=(4, 5), levels=(2, 2), resolution=128, initial=True
    )
    generate_dataset(data, settings, progress=False)
    torch.manual_seed(0)
    classifier = root / "classifier.safetensors"
    save_model(PointNet2Classifier(PointNet2ClassifierConfig.light()).eval(), classifier)
    return data, classifier


def test_ground_truth_features(tiny_dataset):
    from scl.core.scene import read_scene

    data, classifier = tiny_dataset
    source = GroundTruthFeatures(str(classifier), "test", num_points=64)
    g = source.scene_graph(data, 0)
    scene = read_scene(data / "scenes" / "000000.json")
    assert g.node_ids.tolist() == scene.ids
    for k, o in enumerate(scene.objects):
        want = o.pose.transform_points(mesh_surface_centroid(o.class_index)[None])[0]
        np.testing.assert_allclose(g.centroids[k], want, atol=1e-6)
    assert g.embeddings.shape == (len(scene.objects), 256)
    assert np.abs(g.embeddings).sum() > 0
    assert {tuple(e) for e in g.gt_edges.tolist()} == set(scene.dependencies)
    path = build_graph_cache(data, source, progress=False)
    graphs, meta = load_graph_cache(path)
    assert len(graphs) == 3 and meta["source"]["kind"] == "ground-truth"
    # The cache is computed again, not copied: the same float32 forward pass, whose sums
    # torch may reduce in another order (another kernel, blocking or thread count). Embeddings
    # are O(1), so such differences stay within a few float32 ulps (eps 1.2e-7; 9e-9 seen on
    # an AMD EPYC); 1e-6 absolute and relative keeps them out and still catches a lossy cache
    # (float16 storage would be off by ~1e-3).
    assert graphs[0].embeddings.dtype == g.embeddings.dtype
    np.testing.assert_allclose(graphs[0].embeddings, g.embeddings, rtol=1e-6, atol=1e-6)
    assert build_graph_cache(data, source, progress=False) == path  # reused


def test_mesh_surface_centroid_matches_samples():
    from scl.objects.catalog import get_class

    for c in (2, 5, 6):  # the non-symmetric shapes
        pts = get_class(c).sample_surface(40000, np.random.default_rng(0))
        np.testing.assert_allclose(mesh_surface_centroid(c), pts.mean(0), atol=4e-4)


def test_perceived_features_with_mask_oracle(tiny_dataset):
    data, classifier = tiny_dataset
    g = PerceivedFeatures(str(classifier), None, "masks", "test").scene_graph(data, 1)
    assert g.num_nodes >= 1
    assert set(g.node_ids.tolist()) <= set(g.gt_ids.tolist()) | {-1}
    assert g.embeddings.shape == (g.num_nodes, 256)
    with pytest.raises(ValueError, match="segmenter"):
        PerceivedFeatures(str(classifier)).scene_graph(data, 1)


def test_perceived_features_can_read_the_target_against_the_inventory(tiny_dataset):
    """With a sensor preset, the target (and with the inventory, the initial scene too) is
    seen through it, and the target read against the blocks perceived on the table, as the
    method plans; the default source's description stays as before."""
    from dataclasses import replace

    data, classifier = tiny_dataset
    seen = PerceivedFeatures(str(classifier), None, "masks", "test", sensors="realistic")
    method = replace(seen, inventory=True)
    for source in (seen, method):
        g = source.scene_graph(data, 1)
        assert g.num_nodes >= 1
        assert set(g.node_ids.tolist()) <= set(g.gt_ids.tolist()) | {-1}
    assert method.describe()["inventory"] is True and method.describe()["sensors"] == "realistic"
    assert not {"sensors", "inventory"} & set(PerceivedFeatures(str(classifier)).describe())
    with pytest.raises(ValueError, match="sensor preset"):
        replace(method, sensors=None).scene_graph(data, 1)


def test_perceived_features_are_not_reused_once_the_perception_code_changed(
    tiny_dataset, monkeypatch
):
    """A cache of perceived features is keyed by the perception code's digest as well as by
    the weights: after a change to the code the features are computed again. Ground-truth
    features do not depend on it."""
    import scl.training.graph_data as graph_data

    data, classifier = tiny_dataset
    perceived = PerceivedFeatures(str(classifier), None, "masks", "test")
    truth = GroundTruthFeatures(str(classifier), "test", num_points=64)
    assert len(graph_data.perception_code_digest()) == 16
    before = [graph_data.cache_file(data, s, [0, 1]) for s in (perceived, truth)]
    monkeypatch.setattr(graph_data, "perception_code_digest", lambda: "changed")
    after = [graph_data.cache_file(data, s, [0, 1]) for s in (perceived, truth)]
    assert after[0] != before[0] and after[1] == before[1]


def test_cli_train_and_evaluate_graph(tiny_dataset, tmp_path, capsys):
    data, classifier = tiny_dataset
    out = tmp_path / "dep.safetensors"
    common = ["--features", "gt", "--classifier", str(classifier)]
    rc = main(
        ["train", "dependency", "--data", str(data), "--val", str(data), "--out", str(out),
         "--epochs", "2", "--batch-size", "2", "--quiet", *common]
    )  # fmt: skip
    assert rc == 0 and out.exists()
    assert load_metadata(out)["extra"]["features"]["kind"] == "ground-truth"
    capsys.readouterr()
    rc = main(["evaluate-graph", "--data", str(data), "--weights", str(out), "--json", *common])
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    d = report["datasets"][str(data)]
    assert d["scenes"] == 3 and 0.0 <= d["edge_f1"] <= 1.0
    assert report["threshold"] == load_metadata(out)["extra"]["threshold"]
    mlp = tmp_path / "mlp.safetensors"
    rc = main(
        ["train", "mlp-baseline", "--data", str(data), "--val", str(data), "--out", str(mlp),
         "--epochs", "1", "--mlp-hidden", "16", "--quiet", *common]
    )  # fmt: skip
    assert rc == 0 and load_metadata(mlp)["config"]["hidden_channels"] == [16]


def test_cli_errors_are_one_line(tmp_path, capsys):
    rc = main(["evaluate-graph", "--data", str(tmp_path), "--weights", str(tmp_path / "no")])
    err = capsys.readouterr().err
    assert rc == 1 and "missing weights" in err and err.count("\n") == 1
    rc = main(["evaluate-graph", "--data", str(tmp_path), "--inventory"])
    err = capsys.readouterr().err
    assert rc == 1 and "--inventory needs --sensors" in err and err.count("\n") == 1
    rc = main(["train", "dependency", "--data", str(tmp_path), "--out", str(tmp_path / "x.pt"),
               "--features", "gt", "--classifier", str(tmp_path / "none")])  # fmt: skip
    assert rc == 2 and "must end in .safetensors" in capsys.readouterr().err


def test_mlp_baseline_samples_and_training(scenes, tmp_path):
    from scl.models.mlp_baseline import MLPSelectionBaseline, MLPSelectionBaselineConfig
    from scl.training.mlp_baseline import MLPTrainConfig, scene_samples, train_mlp_baseline

    g = next(s for s in scenes if len(s.gt_edges) >= 2)
    samples = scene_samples(g)
    assert len(samples) == g.num_nodes
    placed: set[int] = set()
    for s in samples:
        assert s.valid[s.choice]  # the ground-truth step is always a valid choice
        for p in placed:  # placed objects sit at their target
            np.testing.assert_array_equal(s.current[p], g.centroids[p])
        placed.add(s.choice)
    small = [s for s in scenes if s.num_nodes <= 10]
    out = tmp_path / "mlp.safetensors"
    for target in ("plan-step", "any-valid"):
        model = MLPSelectionBaselineConfig(hidden_channels=(32,))
        cfg = MLPTrainConfig(model=model, epochs=2, batch_size=16, target=target)
        summary = train_mlp_baseline(small, small[:4], out, cfg)
        assert 0.0 <= summary["val_rollout_success"] <= 1.0
    assert isinstance(load_model(out), MLPSelectionBaseline)


def test_cli_train_mixes_ground_truth_folders(tiny_dataset, tmp_path):
    data, classifier = tiny_dataset
    out = tmp_path / "mixed.safetensors"
    rc = main(
        ["train", "dependency", "--data", str(data), "--val", str(data), "--out", str(out),
         "--features", "perceived", "--oracle", "masks", "--classifier", str(classifier),
         "--gt-data", str(data), "--gt-limit", "2", "--epochs", "1", "--batch-size", "2",
         "--quiet"]
    )  # fmt: skip
    assert rc == 0
    extra = load_metadata(out)["extra"]
    assert extra["features"]["kind"] == "perceived"
    assert extra["gt_features"]["kind"] == "ground-truth"
    assert extra["train_scenes"] == 3 + 2 and extra["val_scenes"] == 3
