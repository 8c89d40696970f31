"""Fusion: table removal, voxels, outliers, bad input — on real (noisy) renders."""

from __future__ import annotations

import numpy as np
import pytest

from perception.scenes import with_depth
from scl.core.observation import Observation
from scl.perception.errors import PerceptionError
from scl.perception.fusion import (
    FusionConfig,
    fit_table_plane,
    fuse_observation,
    statistical_outliers,
    voxel_downsample,
)


def test_fusion_keeps_objects_and_drops_table(scene_and_obs):
    scene, obs = scene_and_obs
    cloud = fuse_observation(obs)
    assert len(cloud) > 1000
    # Table gone: nothing within the threshold of z = 0, and almost no background labels.
    assert cloud.points_world[:, 2].min() > cloud.table.threshold_m - 1e-9
    assert np.mean(cloud.object_ids == -1) < 0.01
    # Every object is seen, the noise-aware threshold reflects sensor noise (σ ≈ 0.6 mm).
    assert set(np.unique(cloud.object_ids)) >= set(scene.ids)
    assert 0.0003 < cloud.table.residual_sigma_m < 0.0012
    assert cloud.table.fitted and abs(cloud.table.c) < 0.0005
    # View directions are unit vectors pointing up towards the cameras.
    assert np.allclose(np.linalg.norm(cloud.view_dirs_world, axis=1), 1.0)
    assert np.all(cloud.view_dirs_world[:, 2] > 0)
    # All points lie near the surface of their object's box: no flying pixels survive.
    cube = scene.object(1).pose
    local = (cloud.points_world[cloud.object_ids == 1] - cube.position_array) @ (
        cube.rotation_matrix
    )
    assert np.abs(local).max() < 0.015 + 0.004


def test_voxel_pitch_controls_density(scene_and_obs):
    _, obs = scene_and_obs
    fine = fuse_observation(obs, FusionConfig(voxel_m=0.002))
    coarse = fuse_observation(obs, FusionConfig(voxel_m=0.004))
    assert len(coarse) < 0.5 * len(fine)


def test_voxel_downsample_means_and_majority():
    pts = np.array(
        [[0.0001, 0.0001, 0.0001], [0.0003, 0.0001, 0.0001], [0.0009, 0, 0], [0.005, 0, 0]]
    )
    dirs = np.tile([0.0, 0.0, 1.0], (4, 1))
    cols = np.zeros((4, 3), dtype=np.uint8)
    ids = np.array([3, 3, 7, 5], dtype=np.int32)
    p, _, _, n, lab = voxel_downsample(pts, dirs, cols, ids, 0.001)
    assert len(p) == 2
    assert np.allclose(p[0], pts[:3].mean(axis=0))
    assert list(n) == [3, 1] and list(lab) == [3, 5]


def test_table_plane_recovers_tilt_and_offset():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.3, 0.3, size=(20000, 2))
    z = 0.002 + 0.003 * xy[:, 0] - 0.002 * xy[:, 1] + rng.normal(0, 0.0005, 20000)
    outliers = np.column_stack([rng.uniform(-0.1, 0.1, (500, 2)), rng.uniform(0.003, 0.006, 500)])
    pts = np.vstack([np.column_stack([xy, z]), outliers])
    plane = fit_table_plane(pts, FusionConfig())
    assert plane.fitted
    assert abs(plane.c - 0.002) < 1e-4 and abs(plane.a - 0.003) < 1e-3
    assert 0.0004 < plane.residual_sigma_m < 0.0006
    assert np.isclose(plane.threshold_m, 4 * plane.residual_sigma_m)


def test_statistical_outliers_drop_isolated_points():
    rng = np.random.default_rng(1)
    pts = np.vstack([rng.normal(0, 0.01, (500, 3)), [[0.2, 0.2, 0.2]]])
    keep = statistical_outliers(pts, 8, 2.5)
    assert not keep[-1] and keep[:-1].mean() > 0.95


def test_empty_table_gives_empty_cloud_with_warning(empty_obs):
    with pytest.warns(UserWarning, match="no object points"):
        cloud = fuse_observation(empty_obs)
    assert len(cloud) == 0


def test_nan_depth_is_no_reading_with_warning(scene_and_obs):
    _, obs = scene_and_obs
    depth = obs.frames[0].depth_m.copy()
    depth[:10] = np.nan
    with pytest.warns(UserWarning, match="NaN/inf"):
        cloud = fuse_observation(with_depth(obs, 0, depth))
    assert len(cloud) > 1000 and np.all(np.isfinite(cloud.points_world))


def test_bad_observations_raise_one_line_errors(scene_and_obs):
    _, obs = scene_and_obs
    with pytest.raises(PerceptionError, match="no camera frames"):
        fuse_observation(Observation(()))
    with pytest.raises(PerceptionError, match="camera_1: depth image"):
        fuse_observation(with_depth(obs, 1, obs.frames[1].depth_m[:-1]))
    with pytest.raises(PerceptionError, match="negative depth"):
        fuse_observation(with_depth(obs, 2, -obs.frames[2].depth_m))
