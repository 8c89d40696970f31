"""The stability test and the contact-based ground truth, on hand-built structures."""

import numpy as np

from helpers import obj, scene
from scl.core.geometry import quat_from_axis_angle
from scl.objects import get_class
from scl.objects.resting import rested_pose
from scl.scenes.placement import fit_plane, rotation_z_to
from scl.sim.physics_checks import check_stability, drop, support_graph, topological_levels

LYING_X = quat_from_axis_angle([0, 1, 0], np.pi / 2)  # cuboid lying along x


def settle_and_graph(world, s):
    world.spawn_scene(s)
    report = check_stability(world)
    return report, sorted(support_graph(world))


def test_tower(world):
    s = scene(
        obj(0, "cuboid", [0, 0, 0.03]),
        obj(1, "cube", [0, 0, 0.0755]),
        obj(2, "scuboid", [0, 0, 0.0985]),
    )
    report, deps = settle_and_graph(world, s)
    assert report.stable
    assert deps == [(1, 0), (2, 1)]
    assert topological_levels([0, 1, 2], deps) == {0: 0, 1: 1, 2: 2}


def test_bridge_over_two_supports(world):
    s = scene(
        obj(0, "cuboid", [-0.022, 0, 0.03]),
        obj(1, "cuboid", [0.022, 0, 0.03]),
        obj(2, "cuboid", [0, 0, 0.0755], LYING_X),
    )
    report, deps = settle_and_graph(world, s)
    assert report.stable
    assert deps == [(2, 0), (2, 1)]


def test_side_by_side_touching_objects_do_not_depend(world):
    s = scene(
        obj(0, "cube", [0, 0, 0.015]),
        obj(1, "cube", [0.0301, 0, 0.015]),
        obj(2, "cuboid", [0.0, 0.0301, 0.03]),
    )
    report, deps = settle_and_graph(world, s)
    assert report.stable
    assert deps == []


def test_tilted_bridge(world):
    # Supports of different heights: an upright cuboid (6 cm) and a cube topped by a slab
    # (4.5 cm). The bridge is placed with the generator's plane fit through the supports' inner
    # top edges and rests tilted by ~18° on both; the slab rests on the cube.
    supports = [
        obj(0, "cuboid", [-0.03, 0, 0.03]),
        obj(1, "cube", [0.045, 0, 0.015]),
        obj(2, "scuboid", [0.045, 0, 0.0375]),
    ]
    ys = (-0.01, 0.0, 0.01)
    inner_a = np.array([[-0.015, y, 0.06] for y in ys])
    inner_b = np.array([[0.03, y, 0.045] for y in ys])
    centre, normal = fit_plane(np.vstack([inner_a, inner_b]))
    cls = get_class("tcuboid")
    rest = next(r for r in cls.resting if r.name == "flat")
    bridge = rested_pose(cls, rest, np.pi / 2, centre + 0.0005 * normal, rotation_z_to(normal))
    s = scene(*supports, obj(3, "tcuboid", bridge.position, bridge.orientation))
    # The plane fit is approximate: the bridge drops onto its true contacts, re-tilting by a few
    # degrees; from those rest poses the structure is stable.
    world.spawn_scene(s)
    dropped = drop(world)
    assert dropped.ok and dropped.max_rotation > 0.005
    world.reset()
    report, deps = settle_and_graph(world, s.with_poses(dropped.poses))
    assert report.stable, report.reason
    assert deps == [(2, 1), (3, 0), (3, 2)]
    up = world.pose(3).rotation_matrix @ -np.asarray(rest.down_normal)  # the bridge's top normal
    tilt = np.degrees(np.arccos(up[2]))
    assert 12 < tilt < 25


def test_toppling_scene_is_unstable(world):
    # A cuboid standing on the edge of a cube, its centre of mass beyond the support.
    s = scene(obj(0, "cube", [0, 0, 0.015]), obj(1, "cuboid", [0.02, 0, 0.0605]))
    report, _ = settle_and_graph(world, s)
    assert not report.stable
    assert "moved" in report.reason


def test_unsupported_object_is_unstable(world):
    s = scene(obj(0, "cube", [0, 0, 0.05]))
    report = check_stability(world) if world.spawn_scene(s) is not None else None
    assert report is not None and not report.stable
