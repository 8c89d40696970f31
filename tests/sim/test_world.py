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


def _in_place(world, target) -> list[bool]:
    from scl.execution.result import object_errors

    return [object_errors(o.shape, world.pose(o.id), o.pose)[3] for o in target.objects]


def test_friction_anchors_keep_a_dense_structure_in_place_where_plain_contacts_creep():
    # The exact 24-object target of the closed-large benchmark's scene 2. Plain PyBullet
    # contacts tilt a bridge past the contract's 0.03 within 30 s; with friction anchors it
    # stands for 60 s awake (the executor's arm keeps structures awake), and asleep too.
    from scl.data.seeds import scene_seed
    from scl.scenes.generator import GeneratorConfig, StructureGenerator

    generator = StructureGenerator(GeneratorConfig(objects=(20, 25), levels=(3, 3)))
    target = generator.generate(scene_seed(7, "test", 2)).scene
    with (
        World() as plain,
        World(friction_anchors=True) as anchored,
        World(sleeping=True) as asleep,
    ):
        for world in (plain, anchored, asleep):
            world.spawn_scene(target)
        plain.step(30 * 240)
        anchored.step(60 * 240)
        asleep.step(60 * 240)
        assert not all(_in_place(plain, target))
        assert all(_in_place(anchored, target))
        assert all(_in_place(asleep, target))


def test_sleeping_objects_fall_and_topple_as_awake_ones_do():
    tilted = quat_from_axis_angle([0, 1, 0], np.radians(30))
    falling = scene(obj(0, "cube", [0, 0, 0.2]), obj(1, "cuboid", [0.2, 0, 0.04], tilted))
    with (
        World(friction_anchors=True) as awake,
        World(sleeping=True, friction_anchors=True) as asleep,
    ):
        for world in (awake, asleep):
            world.spawn_scene(falling)
            world.step(3 * 240)
        assert asleep.pose(0).position[2] == pytest.approx(0.015, abs=5e-4)
        assert asleep.pose(1).position[2] < 0.03  # toppled from its edge
        for oid in (0, 1):
            gap = np.linalg.norm(asleep.pose(oid).position_array - awake.pose(oid).position_array)
            assert gap < 1e-3


def test_a_contact_wakes_a_sleeping_object():
    import pybullet as p

    with World(sleeping=True) as world:
        world.spawn_scene(scene(obj(0, "cube", [0, 0, 0.015])))
        world.step(4 * 240)  # asleep by now
        hit = world.spawn_object(obj(1, "cube", [-0.1, 0, 0.015]))
        p.resetBaseVelocity(hit.body_id, [1.0, 0, 0], [0, 0, 0], physicsClientId=world.client_id)
        world.step(240)
        assert world.pose(0).position[0] > 0.01


def _lying_cylinder_travel_m(world: World, speed_m_s: float, seconds: float) -> float:
    """Horizontal distance a cylinder lying on its side (axis along y) travels in ``seconds``
    when set rolling along x at ``speed_m_s``."""
    import pybullet as p

    lying = quat_from_axis_angle([1, 0, 0], np.pi / 2)
    body = world.spawn_object(obj(0, "cylinder", [0, 0, 0.015], lying)).body_id
    p.resetBaseVelocity(
        body, [speed_m_s, 0, 0], [0, speed_m_s / 0.015, 0], physicsClientId=world.client_id
    )
    world.step(round(seconds * 240))
    return float(np.linalg.norm(world.pose(0).position_array[:2]))


def test_without_rolling_resistance_a_lying_cylinder_rolls_off_by_itself():
    # The engine defect the executor's rolling resistance is for: at rest on its side, a
    # cylinder starts rolling and speeds up (0.2 m/s after 10 s).
    with World(friction_anchors=True) as world:
        assert _lying_cylinder_travel_m(world, 0.0, 10.0) > 0.3


@pytest.mark.parametrize("speed_m_s, most_m", [(0.0, 0.001), (0.05, 0.03), (0.3, 0.35)])
def test_rolling_resistance_stops_a_lying_cylinder(speed_m_s, most_m):
    # b = 0.5 mm (wood on wood): still at rest; set rolling at 0.3 m/s it stops within about
    # 0.25 m (an ideal cylinder: v² / (2 g b / (1.5 r)) = 0.21 m).
    with World(friction_anchors=True, rolling_resistance_m=0.0005) as world:
        assert _lying_cylinder_travel_m(world, speed_m_s, 10.0) < most_m


def test_a_negative_rolling_resistance_is_refused():
    with pytest.raises(ValueError, match="rolling resistance"):
        World(rolling_resistance_m=-0.001)
