import numpy as np
import pytest

from helpers import obj, scene
from scl.core.geometry import quat_distance, quat_from_axis_angle
from scl.core.scene import SHAPE_NAMES
from scl.objects import get_class
from scl.sim.world import World


@pytest.mark.parametrize("name", SHAPE_NAMES)
def test_spawned_pose_reads_back_as_the_object_frame(world, name):
    # Shapes whose centre of mass is off the object frame (ccuboid, roof, pyramid) included.
    q = quat_from_axis_angle([0.2, 0.4, 1.0], 0.9)
    world.spawn_scene(scene(obj(3, name, [0.05, -0.02, 0.2], q)))
    pose = world.pose(3)
    np.testing.assert_allclose(pose.position, [0.05, -0.02, 0.2], atol=1e-9)
    assert quat_distance(pose.orientation, q) < 1e-9


@pytest.mark.parametrize("name", SHAPE_NAMES)
def test_objects_rest_at_their_true_height(world, name):
    # Exact collision geometry: no 1 mm margin left under meshes or cylinders.
    cls = get_class(name)
    rest = cls.resting[0]
    z = cls.rested(rest).bottom_offset_m
    world.spawn_scene(scene(obj(0, name, [0, 0, z], rest.q_rest)))
    world.step(240)
    assert world.pose(0).position[2] == pytest.approx(z, abs=2e-4)


def test_two_worlds_in_one_process_are_independent():
    with World() as a, World() as b:
        a.spawn_scene(scene(obj(0, "cube", [0, 0, 0.3])))
        b.spawn_scene(scene(obj(0, "cube", [0, 0, 0.015])))
        a.step(24)
        assert a.pose(0).position[2] < 0.3 - 0.005
        assert b.pose(0).position[2] == pytest.approx(0.015, abs=1e-4)
        assert a.client_id != b.client_id


def test_scene_mass_override(world):
    from dataclasses import replace

    import pybullet as p

    spec = replace(obj(0, "cube", [0, 0, 0.015]), mass_kg=0.25)
    world.spawn_object(spec)
    mass = p.getDynamicsInfo(world.objects[0].body_id, -1, physicsClientId=world.client_id)[0]
    assert mass == pytest.approx(0.25)
