"""Pose estimation: hypotheses, symmetry handling, partial synthetic views, real renders."""

from __future__ import annotations

import numpy as np
import pytest

from scl.core.geometry import quat_from_axis_angle, quat_multiply, quat_to_matrix
from scl.objects.catalog import CATALOG, get_class
from scl.objects.symmetry import symmetric_orientation_error
from scl.perception.fusion import fuse_observation
from scl.perception.pose import (
    DepthView,
    PoseConfig,
    estimate_pose,
    free_space_violation,
    initial_rotations,
    model_surface,
    nudge_from_free_space,
)


def test_initial_rotations_are_deduplicated_by_symmetry():
    assert len(initial_rotations(get_class("cube").index, 12)) == 3  # quarter turns are free
    # Cylinder: upright is one hypothesis (continuous z), lying needs yaws over half a turn.
    assert len(initial_rotations(get_class("cylinder").index, 12)) == 1 + 6
    n_cc = len(initial_rotations(get_class("ccuboid").index, 12))
    # The x half-turn is a yaw half-turn when x is vertical (arch, cradle): 12 + 12 + 6 + 6.
    assert n_cc == 36
    for c in CATALOG:
        R = initial_rotations(c.index, 12)
        assert np.allclose(np.einsum("hij,hkj->hik", R, R), np.eye(3), atol=1e-9)


def test_model_surface_grid_finds_nearest_samples():
    s = model_surface(get_class("cuboid").index)
    rng = np.random.default_rng(0)
    q = rng.uniform(-0.02, 0.02, size=(200, 3))
    idx = s.lookup(q)
    exact = np.linalg.norm(s.points_object[:, None] - q[None], axis=2).min(axis=0)
    approx = np.linalg.norm(s.points_object[idx] - q, axis=1)
    assert np.all(approx <= exact + s.cell_m)
    assert np.allclose(np.linalg.norm(s.normals_object, axis=1), 1.0)


def _partial_view(class_index: int, R, t, rng, noise_m=0.0005):
    """Model points facing one of the rig's three camera directions (above, and obliquely from
    +x+y and +x−y: the bottom and the −x sides stay unseen), posed and noisy."""
    s = model_surface(class_index)
    dirs = np.array([[0.0, 0.0, 1.0], [0.15, 0.15, 0.2], [0.15, -0.15, 0.2]])
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    facing = (s.normals_object @ R.T) @ dirs.T  # (S, 2)
    seen_by = np.argmax(facing, axis=1)
    keep = facing.max(axis=1) > 0.2
    pts = s.points_object[keep] @ R.T + t + rng.normal(0, noise_m, (keep.sum(), 3))
    sub = rng.choice(len(pts), size=min(len(pts), 800), replace=False)
    return pts[sub], dirs[seen_by[keep][sub]]


@pytest.mark.parametrize("shape", [c.name for c in CATALOG])
def test_partial_single_view_pose_is_recovered_up_to_symmetry(shape):
    cls = get_class(shape)
    rng = np.random.default_rng(cls.index)
    for rest in cls.resting[:2]:
        yaw = rng.uniform(-np.pi, np.pi)
        tilt = quat_from_axis_angle(rng.normal(size=3), np.radians(5.0))
        q = quat_multiply(tilt, quat_multiply(quat_from_axis_angle([0, 0, 1], yaw), rest.q_rest))
        R = quat_to_matrix(q)
        t = np.array([0.05, -0.02, 0.04])
        pts, dirs = _partial_view(cls.index, R, t, rng)
        est = estimate_pose(pts, dirs, cls.index, config=PoseConfig(seed=1))
        assert np.linalg.norm(est.pose.position_array - t) < 0.002, (shape, rest.name)
        err = symmetric_orientation_error(shape, est.pose.orientation_array, q)
        assert err < 0.03, (shape, rest.name, err)
        assert est.inlier_fraction > 0.9 and est.score > 0.8


def test_rendered_scene_with_oracle_masks(scene_and_obs):
    scene, obs = scene_and_obs
    cloud = fuse_observation(obs)
    views = DepthView.from_observation(obs)
    for o in scene.objects:
        m = cloud.object_ids == o.id
        est = estimate_pose(
            cloud.points_world[m], cloud.view_dirs_world[m], o.class_index, views=views
        )
        assert np.linalg.norm(est.pose.position_array - o.pose.position_array) < 0.002, o.shape
        err = symmetric_orientation_error(
            o.shape, est.pose.orientation_array, o.pose.orientation_array
        )
        assert err < 0.03, (o.shape, err)
        assert est.free_space_violation < 0.05
        # The reported pose is a symmetry representative: same object, canonical quaternion.
        assert np.allclose(est.T_world_object, est.pose.as_matrix())


def test_free_space_check_flags_a_model_the_cameras_see_through(scene_and_obs):
    scene, obs = scene_and_obs
    views = DepthView.from_observation(obs)
    s = model_surface(get_class("cube").index)
    cube = scene.object(1).pose
    at_truth = s.points_object @ cube.rotation_matrix.T + cube.position_array
    normals = s.normals_object @ cube.rotation_matrix.T
    bad, checked = free_space_violation(at_truth, normals, views, 0.006)
    assert checked > 100 and bad / checked < 0.05
    # Floating 4 cm above its true place: every camera sees the table/cuboid behind it.
    bad, checked = free_space_violation(at_truth + np.array([0, 0, 0.04]), normals, views, 0.006)
    assert bad / checked > 0.8


def test_a_model_slid_along_its_hidden_length_is_moved_back_out_of_free_space(scene_and_obs):
    """Only the middle of a lying tcuboid is seen (as under a block across it): its points
    hold the model equally well anywhere along its length, but slid 4 mm one way its end
    sticks out where the cameras see the table. The nudge moves it back."""
    scene, obs = scene_and_obs
    cloud = fuse_observation(obs)
    views = DepthView.from_observation(obs)
    block = scene.object(4)
    T = block.pose.as_matrix()
    mine = np.flatnonzero(cloud.object_ids == block.id)
    along = (cloud.points_world[mine] - T[:3, 3]) @ T[:3, 2]  # the long (object z) axis
    middle = mine[np.abs(along) < 0.015]
    slid = T.copy()
    slid[:3, 3] += 0.004 * T[:3, 2]
    s = model_surface(block.class_index)
    normals = s.normals_object @ slid[:3, :3].T
    slid_points = s.points_object @ slid[:3, :3].T + slid[:3, 3]
    bad, checked = free_space_violation(slid_points, normals, views, 0.006)
    out = nudge_from_free_space(
        cloud.points_world[middle], cloud.view_dirs_world[middle], block.class_index, slid,
        views=views,
    )  # fmt: skip
    assert bad / checked > 0.02
    assert np.linalg.norm(out.pose.position_array - block.pose.position_array) < 0.0015
    assert out.free_space_violation < bad / checked


def test_too_few_points_is_an_error():
    with pytest.raises(ValueError, match="at least 3"):
        estimate_pose(np.zeros((2, 3)), np.zeros((2, 3)), 0)
