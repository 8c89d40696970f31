"""The seal model: suction holds only with the cup's lip on one flat face."""

from __future__ import annotations

import math

import pybullet as p

from scl.core.geometry import Pose, quat_from_axis_angle
from scl.objects.assets import urdf_path
from scl.robot.motion import HOME_Q_RAD, tool_down_quat
from scl.sim.robot.arm import UR5eArm
from scl.sim.robot.suction import SuctionGripper

HALF = 0.015
SPOT = (0.05, 0.30)


def put_tool(arm: UR5eArm, x: float, y: float, z: float) -> None:
    q = arm.solve_ik(Pose.from_arrays([x, y, z], tool_down_quat(0.0)), HOME_Q_RAD)
    assert q is not None
    arm.set_joint_positions(q)


def touch_down(arm: UR5eArm, gripper: SuctionGripper, z_end: float) -> None:
    x, y, _ = arm.tool_pose().position
    result = arm.move_linear(
        Pose.from_arrays([x, y, z_end], tool_down_quat(0.0)),
        0.02,
        stop_condition=gripper.cup_in_contact,
    )
    assert result.success and result.stopped_early, result


def test_flat_face_seals(arm, gripper, make_box, step) -> None:
    box = make_box((HALF, HALF, HALF), (*SPOT, HALF))
    step(30)
    put_tool(arm, *SPOT, 2 * HALF + 0.01)
    touch_down(arm, gripper, 2 * HALF - 0.005)
    assert gripper.seal(box) == (True, "sealed")
    assert gripper.activate().success


def test_two_flush_boxes_under_the_lip_leak(arm, gripper, make_box, step) -> None:
    x, y = SPOT
    make_box((HALF, HALF, HALF), (x + HALF + 0.0005, y, HALF))
    make_box((HALF, HALF, HALF), (x - HALF - 0.0005, y, HALF))
    step(30)
    put_tool(arm, x + 0.001, y, 2 * HALF + 0.01)
    touch_down(arm, gripper, 2 * HALF - 0.005)
    activation = gripper.activate()
    assert not activation.success and "no seal" in activation.reason
    assert not gripper.holding()


def test_pyramid_ridge_does_not_seal(client, arm, gripper, step) -> None:
    x, y = SPOT
    pyramid = p.loadURDF(
        str(urdf_path("pyramid")), basePosition=[x, y, 0.0155], physicsClientId=client
    )
    step(60)
    top = p.getAABB(pyramid, physicsClientId=client)[1][2]
    put_tool(arm, x, y, top + 0.01)
    touch_down(arm, gripper, top - 0.005)
    activation = gripper.activate()
    assert not activation.success and "no seal" in activation.reason


def test_tilted_box_face_seals_only_when_the_cup_is_aligned(arm, gripper, client, step) -> None:
    """A box face tilted 20° from the cup axis leaks under a straight-down cup."""
    x, y = SPOT
    shape = p.createCollisionShape(
        p.GEOM_BOX, halfExtents=[0.03, 0.03, 0.01], physicsClientId=client
    )
    tilt = quat_from_axis_angle([1.0, 0.0, 0.0], math.radians(20.0))
    box = p.createMultiBody(
        0.0, shape, basePosition=[x, y, 0.03], baseOrientation=tilt.tolist(), physicsClientId=client
    )
    put_tool(arm, x, y, 0.07)
    touch_down(arm, gripper, 0.0)
    sealed, _ = gripper.seal(box)
    assert not sealed
