"""The perception-backed observer: robot self-filter, tracking from the cameras alone."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.scenes import small_scene
from scl.core.geometry import Pose, quat_multiply, yaw_quat
from scl.execution.perception_observer import (
    ROBOT_MASK_ID,
    ObserverConfig,
    PerceptionObserver,
    self_filter,
)
from scl.perception.pipeline import PerceptionModels
from scl.sim.camera import default_rig, render_observation
from scl.sim.robot.arm import UR5eArm
from scl.sim.world import World


@pytest.fixture(scope="module")
def models() -> PerceptionModels:
    return PerceptionModels.load()


@pytest.fixture
def world_with_arm():
    world = World()
    scene = small_scene()
    world.spawn_scene(scene)
    base = Pose((-0.5, 0.0, 0.0), tuple(float(v) for v in yaw_quat(math.pi)))
    arm = UR5eArm(world.client_id, base)
    # the cup 6 cm above the stack, pointing down, as after a place and retreat
    tool = Pose.from_arrays([0.0, 0.0, 0.16], quat_multiply(yaw_quat(0.0), [1.0, 0.0, 0.0, 0.0]))
    q = arm.solve_ik(tool)
    assert q is not None
    arm.set_joint_positions(q)
    yield world, scene, arm
    world.close()


def test_self_filter_removes_exactly_the_robot_pixels(world_with_arm):
    world, _, arm = world_with_arm
    views = default_rig((0.0, 0.0), resolution=128)
    obs = render_observation(world.client_id, views, {arm.body_id: ROBOT_MASK_ID})
    robot = [f.instance_ids == ROBOT_MASK_ID for f in obs.frames]
    assert sum(int(m.sum()) for m in robot) > 100  # the arm is in view
    filtered = self_filter(obs)
    for f, g, m in zip(obs.frames, filtered.frames, robot, strict=True):
        assert np.all(g.depth_m[m] == 0.0) and not np.any(g.instance_ids == ROBOT_MASK_ID)
        np.testing.assert_array_equal(g.depth_m[~m], f.depth_m[~m])


def test_tracks_follow_the_objects_from_images_only(world_with_arm, models):
    world, scene, _ = world_with_arm
    rng = np.random.default_rng(0)
    off = np.array([0.012, -0.008, 0.0])
    tracks = {
        o.id: (o.class_index, Pose.from_arrays(o.pose.position_array + off, o.pose.orientation))
        for o in scene.objects
    }
    tracks[99] = (0, Pose((0.0, -0.31, 0.02), (0.0, 0.0, 0.0, 1.0)))  # nowhere to be seen
    observer = PerceptionObserver(
        models, tracks, rng, ObserverConfig(rig_centers_xy=((0.0, 0.0),), resolution_px=256)
    )
    sighting = observer.observe(world)
    assert sighting.source == "perception" and observer.calls == 1
    truth = world.poses()
    seen = observer.last_seen
    assert 99 not in seen and sighting.poses[99] == tracks[99][1]  # unseen: kept
    assert len(seen) >= len(scene.objects) - 1  # the arm may hide at most one block
    for oid in seen:
        err = np.linalg.norm(sighting.poses[oid].position_array - truth[oid].position_array)
        assert err < 0.004, (oid, err)


def test_a_second_look_with_nothing_moved_reuses_the_images(world_with_arm, models):
    world, scene, _ = world_with_arm
    tracks = {o.id: (o.class_index, o.pose) for o in scene.objects}
    observer = PerceptionObserver(
        models,
        tracks,
        np.random.default_rng(1),
        ObserverConfig(rig_centers_xy=((0.0, 0.0),), resolution_px=128),
    )
    first = observer.observe(world)
    world.step(1)
    second = observer.observe(world)
    assert observer.reused == 1 and second.observation is first.observation
    world.step(120)  # half a second later: look again
    third = observer.observe(world)
    assert observer.reused == 1 and third.observation is not first.observation
