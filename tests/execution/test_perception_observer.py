"""The perception-backed observer and the cell's cameras: robot self-filter, tracking from the
cameras alone."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.scenes import small_scene
from scl.core.geometry import Pose, quat_multiply, yaw_quat
from scl.core.observation import BACKGROUND_ID
from scl.execution.perception_observer import ObserverConfig, PerceptionObserver
from scl.perception.pipeline import PerceptionModels
from scl.robot.motion import HOME_Q_RAD
from scl.robot.ur5e_model import UR5E_SPEC
from scl.sim.camera import TablePlane, default_rig, render_observation
from scl.sim.cell import ROBOT_MASK_ID, SimCell
from scl.sim.sensors import SensorPreset, sensor_preset
from scl.sim.world import TABLE_HALF_SIZE_M, World


@pytest.fixture(scope="module")
def models() -> PerceptionModels:
    return PerceptionModels.load()


def _cell(sensors: SensorPreset | None):
    """A cell with the small scene and one arm, its cup 6 cm above the stack pointing down (as
    after a place and retreat)."""
    scene = small_scene()
    base = Pose((-0.5, 0.0, 0.0), tuple(float(v) for v in yaw_quat(math.pi)))
    start = [np.asarray(HOME_Q_RAD)]
    cell = SimCell(scene, World(), [base], start, UR5E_SPEC, sensors=sensors)
    arm = cell.arms[0]
    tool = Pose.from_arrays([0.0, 0.0, 0.16], quat_multiply(yaw_quat(0.0), [1.0, 0.0, 0.0, 0.0]))
    q = arm.solve_ik(tool)
    assert q is not None
    arm.set_joint_positions(q)
    return cell, scene


@pytest.fixture
def cell_with_arm():
    cell, scene = _cell(sensor_preset("ideal"))
    yield cell, scene
    cell.close()


def test_the_cells_cameras_remove_exactly_the_robot_pixels_and_name_nothing():
    cell, _ = _cell(None)
    try:
        views = default_rig((0.0, 0.0), resolution=128)
        arm = cell.arms[0]
        robot = {arm.body_id: ROBOT_MASK_ID}
        table = TablePlane(half_size_m=TABLE_HALF_SIZE_M)
        plain = render_observation(cell.world.client_id, views, robot, table=table)
        robot = [f.instance_ids == ROBOT_MASK_ID for f in plain.frames]
        assert sum(int(m.sum()) for m in robot) > 100  # the arm is in view
        seen = cell.look(views)
        for f, g, m in zip(plain.frames, seen.frames, robot, strict=True):
            assert np.all(g.depth_m[m] == 0.0) and np.all(g.instance_ids == BACKGROUND_ID)
            np.testing.assert_array_equal(g.depth_m[~m], f.depth_m[~m])
    finally:
        cell.close()


def test_tracks_follow_the_objects_from_images_only(cell_with_arm, models):
    cell, scene = cell_with_arm
    off = np.array([0.012, -0.008, 0.0])
    tracks = {
        o.id: (o.class_index, Pose.from_arrays(o.pose.position_array + off, o.pose.orientation))
        for o in scene.objects
    }
    tracks[99] = (0, Pose((0.0, -0.31, 0.02), (0.0, 0.0, 0.0, 1.0)))  # nowhere to be seen
    observer = PerceptionObserver(
        models, tracks, ObserverConfig(rig_centers_xy=((0.0, 0.0),), resolution_px=256)
    )
    sighting = observer.observe(cell)
    assert sighting.source == "perception" and observer.calls == 1
    with cell.world.truth("test: score"):
        truth = cell.world.poses()
    seen = observer.last_seen
    assert 99 not in seen and sighting.poses[99] == tracks[99][1]  # unseen: kept
    # the arm may hide at most one block; the column of a cube on an upright cuboid is the
    # shipped weights' known failure (read as a cuboid on a cube, docs/perception.md), so its
    # tracks may go unseen or be given each other's detection
    column = {a for pair in scene.dependencies for a in pair}
    free = set(scene.ids) - column
    assert len(seen & free) >= len(free) - 1
    for oid in seen & free:
        err = np.linalg.norm(sighting.poses[oid].position_array - truth[oid].position_array)
        assert err < 0.004, (oid, err)


def test_a_second_look_with_nothing_moved_reuses_the_images(cell_with_arm, models):
    cell, scene = cell_with_arm
    tracks = {o.id: (o.class_index, o.pose) for o in scene.objects}
    observer = PerceptionObserver(
        models, tracks, ObserverConfig(rig_centers_xy=((0.0, 0.0),), resolution_px=128)
    )
    first = observer.observe(cell)
    cell.step()
    second = observer.observe(cell)
    assert observer.reused == 1 and second.observation is first.observation
    for _ in range(120):  # half a second later: look again
        cell.step()
    third = observer.observe(cell)
    assert observer.reused == 1 and third.observation is not first.observation


def _one_look(cell, models, tracks):
    """One observation by an observer of ``tracks`` with the build area's rig at 256 px."""
    config = ObserverConfig(rig_centers_xy=((0.0, 0.0),), resolution_px=256)
    observer = PerceptionObserver(models, tracks, config)
    try:
        return observer, observer.observe(cell)
    finally:
        observer.close()


def test_a_look_that_the_belief_explains_runs_no_perception(cell_with_arm):
    cell, scene = cell_with_arm
    tracks = {o.id: (o.class_index, o.pose) for o in scene.objects}
    no_networks = PerceptionModels(None, None)  # perceiving would raise
    observer, sighting = _one_look(cell, no_networks, tracks)
    assert sighting.source == "expected" and observer.confirmed == 1
    assert sighting.poses == {oid: pose for oid, (_, pose) in tracks.items()}
    assert len(observer.last_seen) >= len(tracks) - 1  # the arm may hide one block


def test_a_refuted_look_moves_only_the_tracks_the_images_did_not_confirm(cell_with_arm, models):
    cell, scene = cell_with_arm
    tracks = {o.id: (o.class_index, o.pose) for o in scene.objects}
    moved = 2  # the cylinder, free on the table: believed 14 mm off
    c, pose = tracks[moved]
    tracks[moved] = (
        c,
        Pose.from_arrays(pose.position_array + np.array([0.012, -0.008, 0.0]), pose.orientation),
    )
    observer, sighting = _one_look(cell, models, tracks)
    assert sighting.source == "perception" and observer.confirmed == 0
    with cell.world.truth("test: score"):
        truth = cell.world.poses()
    # seen, and exactly as believed: the images confirmed them, perception moved none of them
    kept = [o for o in observer.last_seen - {moved} if sighting.poses[o] == tracks[o][1]]
    assert len(kept) >= 3, (observer.last_seen, kept)
    err = np.linalg.norm(sighting.poses[moved].position_array - truth[moved].position_array)
    assert err < 0.004


def test_a_far_detection_moves_only_a_track_the_images_refuted(cell_with_arm, models):
    """The cylinder's track is lost; another cylinder track takes its detection (beyond the
    3 cm gate) only where the images showed that track's place empty, not from out of view."""
    cell, scene = cell_with_arm
    tracks = {o.id: (o.class_index, o.pose) for o in scene.objects}
    c, pose = tracks.pop(2)  # the cylinder, free on the table at (0.07, 0.03)
    with cell.world.truth("test: score"):
        truth = cell.world.poses()[2]
    for believed_xy_m, moves in (((0.12, 0.09), True), ((0.07, 0.33), False)):
        believed = Pose((*believed_xy_m, pose.position[2]), pose.orientation)
        _, sighting = _one_look(cell, models, {**tracks, 9: (c, believed)})
        assert sighting.source == "perception"
        if moves:  # in the rig's view, on empty table: refuted, and given the cylinder
            err = np.linalg.norm(sighting.poses[9].position_array - truth.position_array)
            assert err < 0.004, err
        else:  # beyond the rig's region: not judged, so no reason to move it
            assert sighting.poses[9] == believed
