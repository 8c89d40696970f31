"""The whole perception: oracle modes, the shipped weights, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from perception.scenes import with_depth
from scl.core.observation import Observation
from scl.models.pointnet2 import (
    PointNet2Classifier,
    PointNet2ClassifierConfig,
    PointNet2Segmenter,
    PointNet2SegmenterConfig,
)
from scl.objects.symmetry import symmetric_orientation_error
from scl.perception.errors import PerceptionError
from scl.perception.pipeline import (
    PerceptionModels,
    classify_segments,
    perceive,
    perceive_detailed,
)


@pytest.fixture(scope="module")
def untrained():
    # seeded: the weights must not depend on which tests ran before in the same worker (an
    # untrained classifier's random classes decide which fits survive)
    torch.manual_seed(0)
    return PerceptionModels(
        PointNet2Segmenter(PointNet2SegmenterConfig.light()).eval(),
        PointNet2Classifier(PointNet2ClassifierConfig.light()).eval(),
    )


def test_full_oracle_returns_ground_truth(scene_and_obs):
    scene, obs = scene_and_obs
    objects = perceive(obs, PerceptionModels(None, None), oracle="full", scene=scene)
    assert sorted(o.source_object_id for o in objects) == sorted(scene.ids)
    for o in objects:
        gt = scene.object(o.source_object_id)
        assert o.class_index == gt.class_index and o.pose == gt.pose
        assert o.embedding.shape == (256,)


def test_mask_oracle_with_untrained_classifier_runs(scene_and_obs, untrained):
    scene, obs = scene_and_obs
    result = perceive_detailed(obs, untrained, oracle="masks")
    assert len(result.objects) == len(scene.objects)
    for o in result.objects:
        assert o.class_probabilities.shape == (8,) and np.isclose(o.class_probabilities.sum(), 1)
        assert 0.0 <= o.confidence <= 1.0
        assert np.allclose(o.T_world_object, o.pose.as_matrix())
    assert set(result.timings_s) >= {"fusion", "segmentation", "classification", "pose", "total"}


def test_classifier_batch_matches_single(scene_and_obs, untrained):
    rng = np.random.default_rng(0)
    clouds = [rng.normal(0, 0.01, (300, 3)), rng.normal(0.1, 0.02, (40, 3))]
    p_all, e_all = classify_segments(untrained.classifier, clouds, 128, seed=1)
    p_one, e_one = classify_segments(untrained.classifier, clouds[:1], 128, seed=1)
    assert np.allclose(p_all[0], p_one[0], atol=1e-5) and np.allclose(e_all[0], e_one[0], atol=1e-5)


def test_empty_table_gives_no_objects_and_a_warning(empty_obs, untrained):
    with pytest.warns(UserWarning):
        assert perceive(empty_obs, untrained) == []


def test_bad_input_is_a_clear_error(scene_and_obs, untrained):
    _, obs = scene_and_obs
    with pytest.raises(PerceptionError, match="no camera frames"):
        perceive(Observation(()), untrained)
    wrong = dataclasses.replace(obs.frames[0], rgb=obs.frames[0].rgb[:, :10])
    with pytest.raises(PerceptionError, match="colour image"):
        perceive(Observation((wrong, *obs.frames[1:])), untrained)
    with pytest.raises(PerceptionError, match="needs a segmenter"):
        perceive(obs, PerceptionModels(None, untrained.classifier))
    with pytest.raises(PerceptionError, match="needs the rendered scene"):
        perceive(obs, untrained, oracle="full")
    with pytest.raises(PerceptionError, match="missing model weights"):
        PerceptionModels.load("/nonexistent")


def test_nan_depth_is_tolerated(scene_and_obs):
    scene, obs = scene_and_obs
    depth = obs.frames[2].depth_m.copy()
    depth[::7] = np.nan
    with pytest.warns(UserWarning, match="NaN"):
        objects = perceive(
            with_depth(obs, 2, depth), PerceptionModels(None, None), oracle="full", scene=scene
        )
    assert len(objects) == len(scene.objects)


def test_shipped_weights_perceive_the_small_scene(scene_and_obs):
    """Every block is found with its class and pose, the column of a cube on an upright
    cuboid (objects 1 on 0) included: from geometry alone the column reads as a cuboid on a
    cube as well, and the seam between the blocks' colours decides (docs/perception.md,
    "Colour seams and support")."""
    scene, obs = scene_and_obs
    objects = perceive(obs, PerceptionModels.load())
    found = {}
    for o in objects:
        found.setdefault(o.source_object_id, o)
    assert len(objects) == len(scene.objects)
    for obj in scene.objects:
        det = found[obj.id]
        assert det.class_index == obj.class_index, obj.shape
        assert np.linalg.norm(det.pose.position_array - obj.pose.position_array) < 0.004
        err = symmetric_orientation_error(
            obj.shape, det.pose.orientation_array, obj.pose.orientation_array
        )
        assert err < 0.05
