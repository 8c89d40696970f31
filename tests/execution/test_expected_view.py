"""The belief rendered into the cameras and compared with their depth: it confirms a belief the
images show and refutes one that moved, lost or invented a block."""

from __future__ import annotations

import numpy as np
import pytest

from perception.scenes import small_scene
from scl.core.geometry import Pose
from scl.execution.expected_view import ExpectedView
from scl.sim.camera import default_rig
from scl.sim.sensors import Calibration, sensor_preset
from scl.sim.world import World


@pytest.fixture(scope="module")
def scene_and_look():
    """The small scene seen by the default rig with the realistic preset: stereo depth error
    and every camera off its calibration by 1-2 mm / 0.2 deg."""
    scene = small_scene()
    preset = sensor_preset("realistic")
    world = World()
    try:
        world.spawn_scene(scene)
        obs = world.observe(
            default_rig(resolution=256),
            rng=np.random.default_rng(3),
            noise=preset.noise,
            calibration=Calibration(preset.calibration, seed=5),
        )
    finally:
        world.close()
    return scene, obs


@pytest.fixture(scope="module")
def expected():
    with ExpectedView() as view:
        yield view


def _belief(scene):
    return {o.id: o.shape for o in scene.objects}, {o.id: o.pose for o in scene.objects}


def _moved(pose: Pose, dx_m: float, dy_m: float) -> Pose:
    return Pose.from_arrays(pose.position_array + np.array([dx_m, dy_m, 0.0]), pose.orientation)


def test_the_true_belief_is_confirmed(scene_and_look, expected):
    scene, obs = scene_and_look
    shapes, poses = _belief(scene)
    check = expected.check(obs, shapes, poses)
    assert check.confirms, (check.blocks, check.unexplained_px)
    assert sum(check.agrees(oid) is True for oid in poses) >= len(poses) - 1


def test_a_block_moved_by_a_centimetre_is_refuted(scene_and_look, expected):
    scene, obs = scene_and_look
    shapes, poses = _belief(scene)
    for oid in (2, 4):  # a cylinder and a flat cuboid on the table
        wrong = {**poses, oid: _moved(poses[oid], 0.010, -0.004)}
        check = expected.check(obs, shapes, wrong)
        assert not check.confirms and check.agrees(oid) is False, oid


def test_a_block_the_belief_lacks_is_unexplained(scene_and_look, expected):
    scene, obs = scene_and_look
    shapes, poses = _belief(scene)
    less = {k: v for k, v in poses.items() if k != 3}
    check = expected.check(obs, shapes, less)
    assert not check.confirms
    assert max(check.unexplained_px.values()) > check.config.max_unexplained_px


def test_a_block_believed_where_there_is_none_is_refuted(scene_and_look, expected):
    scene, obs = scene_and_look
    shapes, poses = _belief(scene)
    ghost = {**shapes, 9: "cube"}
    extra = {**poses, 9: _moved(poses[5], 0.0, 0.11)}  # on free table beside the pyramid
    check = expected.check(obs, ghost, extra)
    assert not check.confirms and check.agrees(9) is False


def test_a_block_out_of_every_view_is_not_judged(scene_and_look, expected):
    scene, obs = scene_and_look
    shapes, poses = _belief(scene)
    far = {**poses, 0: _moved(poses[0], 2.0, 0.0)}
    far.pop(1)  # the cube on top of it goes too
    check = expected.check(obs, shapes, far)
    assert check.agrees(0) is None


def test_a_block_beyond_the_watched_region_is_not_judged(scene_and_look, expected):
    scene, obs = scene_and_look
    shapes, poses = _belief(scene)
    ghost = {**shapes, 9: "cube"}
    extra = {**poses, 9: Pose((0.0, 0.3, 0.015), poses[1].orientation)}  # on empty table
    assert expected.check(obs, ghost, extra, [(0.0, 0.3)]).agrees(9) is False  # the rig sees it
    assert expected.check(obs, ghost, extra, [(0.0, 0.0)]).agrees(9) is None
