"""Tiny hand-made scene pairs for the executor tests (targets at the origin, staging on +y)."""

from __future__ import annotations

import math

import pytest

from scl.core.geometry import Pose, quat_from_axis_angle, quat_multiply, yaw_quat
from scl.core.scene import ObjectSpec, SceneSpec

ARM_BASE = Pose.from_arrays([-0.5, 0.0, 0.0], tuple(float(v) for v in yaw_quat(math.pi)))
"""The arm's base in the planning tests: at x = −0.5 m, facing the structure at the origin."""

LYING_X = tuple(float(v) for v in quat_from_axis_angle([0.0, 1.0, 0.0], math.pi / 2))
"""A cuboid lying on its side (its long z axis along world x)."""


def obj(oid: int, shape: str, xyz, quat=(0.0, 0.0, 0.0, 1.0)) -> ObjectSpec:
    return ObjectSpec(oid, shape, Pose.from_arrays(xyz, quat))


def pair(targets: list[ObjectSpec], initials: list[ObjectSpec], deps=(), target_ids=None):
    """(target, initial) with ``meta.target_ids`` (initial k ↔ target ``target_ids[k]``)."""
    ids = target_ids if target_ids is not None else [o.id for o in targets]
    target = SceneSpec(tuple(targets), tuple(deps))
    initial = SceneSpec(tuple(initials), (), {"target_ids": list(ids)})
    return target, initial


@pytest.fixture
def stack_pair():
    """Two cubes: one on the table, one on top of it (yawed), from the staging area."""
    return pair(
        [
            obj(0, "cube", (0.0, 0.0, 0.015), tuple(yaw_quat(0.3))),
            obj(1, "cube", (0.0, 0.0, 0.045), tuple(yaw_quat(0.9))),
        ],
        [
            obj(0, "cube", (-0.05, 0.32, 0.015)),
            obj(1, "cube", (0.05, 0.34, 0.015), tuple(yaw_quat(-1.0))),
        ],
        deps=[(1, 0)],
    )


@pytest.fixture
def flip_pair():
    """A cuboid lying in the staging area that must stand upright at the origin."""
    lying = tuple(quat_multiply(yaw_quat(0.4), LYING_X))
    return pair(
        [obj(0, "cuboid", (0.0, 0.0, 0.03), tuple(yaw_quat(0.2)))],
        [obj(0, "cuboid", (0.0, 0.33, 0.015), lying)],
    )


@pytest.fixture
def two_towers_pair():
    """Two independent cubes, one on each side of the build area."""
    return pair(
        [obj(0, "cube", (-0.08, 0.0, 0.015)), obj(1, "cube", (0.08, 0.0, 0.015))],
        [obj(0, "cube", (-0.08, 0.33, 0.015)), obj(1, "cube", (0.08, 0.33, 0.015))],
    )


@pytest.fixture
def roll_pair():
    """A ccuboid lying on one long side that must lie on the opposite one: a half roll, which
    one suction grasp cannot do (the cup turns a face at most from up to sideways), so the
    route puts it down once on the table and picks it again by another face."""
    on_minus_x = tuple(quat_multiply(yaw_quat(0.4), quat_from_axis_angle([0, 1, 0], math.pi / 2)))
    on_plus_x = tuple(quat_multiply(yaw_quat(0.2), quat_from_axis_angle([0, 1, 0], -math.pi / 2)))
    return pair(
        [obj(0, "ccuboid", (0.0, 0.0, 0.015), on_plus_x)],
        [obj(0, "ccuboid", (0.0, 0.33, 0.015), on_minus_x)],
    )


@pytest.fixture
def arm_and_scene():
    """A UR5e with the angled suction tool at :data:`ARM_BASE` (its own PyBullet client), posed
    above the workspace, and an empty planning scene for it; both closed afterwards."""
    import pybullet as p

    from scl.execution.planning_scene import PlanningScene
    from scl.robot.ur5e_model import ANGLED_SUCTION_TOOL, UR5eSpec
    from scl.sim.robot.arm import UR5eArm

    spec = UR5eSpec(tool=ANGLED_SUCTION_TOOL)
    client = p.connect(p.DIRECT)
    arm = UR5eArm(client, ARM_BASE, spec=spec)
    scene = PlanningScene(spec, (ARM_BASE,))
    q = arm.solve_ik(
        Pose.from_arrays([-0.1, 0.0, 0.3], (1.0, 0.0, 0.0, 0.0)), arm.joint_positions()
    )
    assert q is not None
    arm.set_joint_positions(q)
    yield arm, scene
    scene.close()
    p.disconnect(physicsClientId=client)
