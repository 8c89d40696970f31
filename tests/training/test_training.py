"""Perception trainers: a few steps on tiny data, checkpoints, resume, weights, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from perception.scenes import render, small_scene
from scl.cli import main
from scl.models.io import load_metadata, load_model
from scl.models.pointnet2 import PointNet2Classifier, PointNet2Segmenter
from scl.perception.fusion import fuse_observation
from scl.sim.camera import DepthNoise
from scl.training.classifier import ClassifierTrainConfig, ObjectSamples, train_classifier
from scl.training.common import Log, LoopConfig, checkpoint_dir
from scl.training.data import CloudCache, LabelledCloud, save_clouds
from scl.training.segmenter import SegmenterTrainConfig, train_segmenter


@pytest.fixture(scope="module")
def tiny_cache(tmp_path_factory):
    scene = small_scene()
    clouds = []
    for seed in (0, 1):
        cloud = fuse_observation(render(scene, seed, DepthNoise.default()))
        clouds.append(
            LabelledCloud(
                cloud.points_world.astype(np.float32),
                cloud.view_dirs_world.astype(np.float32),
                cloud.object_ids,
                scene,
                f"{seed}/target",
                cloud.colors,
            )
        )
    path = tmp_path_factory.mktemp("cache") / "c.npz"
    save_clouds(clouds, path, {"test": True})
    return CloudCache.load(path)


def test_cache_round_trip(tiny_cache):
    assert len(tiny_cache) == 2
    _, cls, centres = tiny_cache.point_targets(0)
    ids = tiny_cache.cloud(0)[1]
    cube = small_scene().object(1)
    assert np.all(cls[ids == 1] == cube.class_index)
    assert np.allclose(centres[ids == 1], cube.pose.position_array)
    assert len(ObjectSamples.of([tiny_cache])) == 2 * len(small_scene().objects)


def test_segmenter_trains_checkpoints_and_resumes(tiny_cache, tmp_path):
    out = tmp_path / "seg.safetensors"
    loop = LoopConfig(steps=2, batch_size=2, eval_every=2, seed=0)
    cfg = SegmenterTrainConfig(loop=loop, num_points=256, val_clouds=1)
    metrics = train_segmenter([tiny_cache], tiny_cache, out, cfg, Log(None, quiet=True))
    assert out.exists() and checkpoint_dir(out).is_dir()
    assert 0.0 <= metrics["val_recovery_iou50"] <= 1.0
    model = load_model(out)
    assert isinstance(model, PointNet2Segmenter)
    assert model.config.in_channels == 3  # RGB input by default
    meta = load_metadata(out)
    assert meta["extra"]["train_config"]["num_points"] == 256
    # Resume: a longer run continues from step 2.
    state = json.loads((checkpoint_dir(out) / "state.json").read_text())
    assert state["step"] == 2
    cfg3 = SegmenterTrainConfig(
        loop=LoopConfig(steps=3, batch_size=2, eval_every=3), num_points=256
    )
    train_segmenter([tiny_cache], None, out, cfg3, Log(None, quiet=True))
    assert json.loads((checkpoint_dir(out) / "state.json").read_text())["step"] == 3


def test_segmenter_training_is_seeded(tiny_cache, tmp_path):
    def run(name):
        out = tmp_path / f"{name}.safetensors"
        loop = LoopConfig(steps=1, batch_size=1, eval_every=1, seed=5)
        train_segmenter([tiny_cache], None, out, SegmenterTrainConfig(loop=loop, num_points=128))
        return load_model(out).state_dict()

    a, b = run("a"), run("b")
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_geometry_only_segmenter_trains_without_colours(tiny_cache, tmp_path):
    out = tmp_path / "xyz.safetensors"
    loop = LoopConfig(steps=1, batch_size=1, eval_every=1)
    train_segmenter(
        [tiny_cache], None, out, SegmenterTrainConfig(loop=loop, num_points=128, color=False)
    )
    assert load_model(out).config.in_channels == 0


def test_classifier_trains(tiny_cache, tmp_path):
    out = tmp_path / "cls.safetensors"
    cfg = ClassifierTrainConfig(
        loop=LoopConfig(steps=2, batch_size=4, eval_every=2), num_points=128, val_objects=6
    )
    metrics = train_classifier([tiny_cache], tiny_cache, out, cfg, Log(None, quiet=True))
    assert 0.0 <= metrics["val_accuracy"] <= 1.0
    model = load_model(out)
    assert isinstance(model, PointNet2Classifier)
    assert model.config.embedding_dim == 256


def test_train_cli_builds_cache_and_trains(tmp_path):
    data = tmp_path / "data"
    assert (
        main(
            [
                "generate",
                "--num-scenes",
                "1",
                "--seed",
                "3",
                "--out",
                str(data),
                "--resolution",
                "96",
                "--quiet",
            ]
        )
        == 0
    )
    out = tmp_path / "w" / "cls.safetensors"
    rc = main(
        [
            "train",
            "classifier",
            "--data",
            str(data),
            "--out",
            str(out),
            "--steps",
            "1",
            "--batch-size",
            "2",
            "--num-points",
            "64",
            "--eval-every",
            "1",
            "--quiet",
        ]
    )
    # the cache is seen through the default (realistic) sensor preset, and named after it
    cache = data / "cache" / "perception-v2-realistic-seed0.npz"
    assert rc == 0 and out.exists() and cache.exists()


def test_train_cli_rejects_bad_input(tmp_path, capsys):
    assert main(["train", "segmenter", "--data", str(tmp_path), "--out", "x.pt"]) == 2
    assert "safetensors" in capsys.readouterr().err
    rc = main(
        [
            "train",
            "segmenter",
            "--data",
            str(tmp_path / "nope"),
            "--out",
            str(tmp_path / "s.safetensors"),
        ]
    )
    assert rc == 1 and "not a dataset folder" in capsys.readouterr().err
