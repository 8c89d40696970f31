"""Suction grips only what touches the cup face, holds it rigidly, and notices a lost grip."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from scl.core.geometry import Pose
from scl.robot.motion import HOME_Q_RAD, tool_down_quat
from scl.sim.robot.arm import UR5eArm
from scl.sim.robot.suction import SuctionGripper

HALF = 0.015  # a 3 cm cube
SPOT = (0.05, 0.30)


def put_tool(arm: UR5eArm, x: float, y: float, z: float, yaw: float = 0.0) -> None:
    """Test set-up only: reset the arm so the tool tip is at (x, y, z), pointing down."""
    q = arm.solve_ik(Pose.from_arrays([x, y, z], tool_down_quat(yaw)), HOME_Q_RAD)
    assert q is not None
    arm.set_joint_positions(q)


def descend_until_contact(arm: UR5eArm, gripper: SuctionGripper, z_end: float) -> None:
    x, y, _ = arm.tool_pose().position
    result = arm.move_linear(
        Pose.from_arrays([x, y, z_end], tool_down_quat(0.0)),
        0.02,
        stop_condition=gripper.cup_in_contact,
    )
    assert result.success and result.stopped_early, result


def body_pose(client: int, body: int) -> Pose:
    return Pose.from_arrays(*p.getBasePositionAndOrientation(body, physicsClientId=client))


def test_attaches_to_a_touching_box_and_holds_it(client, arm, gripper, make_box, step) -> None:
    box = make_box((HALF, HALF, HALF), (*SPOT, HALF), yaw_rad=0.3)
    step(30)
    put_tool(arm, *SPOT, 2 * HALF + 0.02)
    descend_until_contact(arm, gripper, 2 * HALF - 0.005)
    gap = arm.tool_pose().position[2] - 2 * HALF
    assert -5e-4 < gap < 5e-4  # the cup stopped at the face, not before or through it
    activation = gripper.activate()
    assert activation.success and activation.body_id == box
    assert gripper.holding() and gripper.held_body() == box
    attached = gripper.T_tool_object
    assert attached is not None and abs(attached.position[2] - HALF) < 1e-3  # no snapping

    x, y, z = arm.tool_pose().position
    lift = arm.move_linear(Pose.from_arrays([x, y, z + 0.08], tool_down_quat(0.0)), 0.1)
    assert lift.success
    status = gripper.check_grip()
    assert status.holding and not status.lost and status.drift_position_m < 1e-3
    assert body_pose(client, box).position[2] > HALF + 0.075

    assert gripper.release()
    assert not gripper.holding() and gripper.held_body() is None
    step(240)
    assert body_pose(client, box).position[2] == pytest.approx(HALF, abs=1e-3)


def test_never_grips_the_table(arm: UR5eArm, gripper: SuctionGripper) -> None:
    put_tool(arm, 0.0, 0.0, 0.02)
    descend_until_contact(arm, gripper, -0.005)
    activation = gripper.activate()
    assert not activation.success and activation.body_id is None
    assert "nothing grippable" in activation.reason
    assert not gripper.holding()


def test_does_not_grip_a_box_one_centimetre_away(client, arm, gripper, make_box, step) -> None:
    make_box((HALF, HALF, HALF), (*SPOT, HALF))
    step(30)
    put_tool(arm, *SPOT, 2 * HALF + 0.01)
    step(5)
    assert not gripper.cup_in_contact()
    activation = gripper.activate()
    assert not activation.success and not gripper.holding()


def test_does_not_grip_a_box_touching_only_the_side_of_the_cup(
    arm, gripper, make_box, step
) -> None:
    cup_radius = arm.spec.tool.cup_radius_m
    x, y = SPOT
    put_tool(arm, x, y, 2 * HALF - 0.012)  # cup face 12 mm below the box top
    box = make_box((HALF, HALF, HALF), (x + cup_radius + HALF - 2e-4, y, HALF))
    assert gripper.touching() == []
    activation = gripper.activate()
    assert not activation.success
    assert box not in {c.body_id for c in activation.candidates}


def test_prefers_the_body_under_the_cup_axis(arm, gripper, make_box, step) -> None:
    x, y = SPOT
    centred = make_box((HALF, HALF, HALF), (x + 0.006, y, HALF))  # under the axis and lip
    beside = make_box((HALF, HALF, HALF), (x - 0.0245, y, HALF))  # under the cup rim only
    step(30)
    put_tool(arm, x, y, 2 * HALF + 0.01)
    descend_until_contact(arm, gripper, 2 * HALF - 0.005)
    activation = gripper.activate()
    assert activation.success and activation.body_id == centred
    assert {c.body_id for c in activation.candidates} == {centred, beside}
    assert activation.candidates[0].radial_offset_m == 0.0
    assert "other body" in activation.reason


def test_drop_is_detected_as_a_lost_grip(client, arm, gripper, make_box, step) -> None:
    box = make_box((HALF, HALF, HALF), (*SPOT, HALF))
    step(30)
    put_tool(arm, *SPOT, 2 * HALF + 0.01)
    descend_until_contact(arm, gripper, 2 * HALF - 0.005)
    assert gripper.activate().success
    x, y, z = arm.tool_pose().position
    assert arm.move_linear(Pose.from_arrays([x, y, z + 0.05], tool_down_quat(0.0)), 0.1).success
    gripper.drop()
    assert gripper.holding()  # the gripper does not know yet …
    status = gripper.check_grip()  # … until it checks
    assert not status.holding and status.lost and "constraint gone" in status.reason
    assert not gripper.holding()
    assert not gripper.check_grip().lost  # reported once
    step(240)
    assert body_pose(client, box).position[2] == pytest.approx(HALF, abs=2e-3)


def test_too_heavy_a_body_drifts_and_the_grip_is_reported_lost(
    client, arm, gripper, make_box, step
) -> None:
    heavy = make_box((HALF, HALF, HALF), (*SPOT, HALF), mass_kg=3.0)  # 29 N > the 20 N cap
    step(30)
    put_tool(arm, *SPOT, 2 * HALF + 0.01)
    descend_until_contact(arm, gripper, 2 * HALF - 0.005)
    assert gripper.activate().success
    x, y, z = arm.tool_pose().position
    lift = arm.move_linear(
        Pose.from_arrays([x, y, z + 0.05], tool_down_quat(0.0)),
        0.1,
        stop_condition=lambda: not gripper.check_grip().holding,
    )
    assert lift.stopped_early
    assert not gripper.holding()
    assert body_pose(client, heavy).position[2] < HALF + 0.01
    assert np.isfinite(lift.sim_time_s)


def test_the_load_reading_rises_when_the_held_box_sets_down_not_beside_a_neighbour(
    client, arm, gripper, make_box, step
) -> None:
    """The wrist's load (:meth:`SuctionGripper.held_body_load_n`, the force-limited final
    descent's stop signal) stays near zero while the held box slides down past a neighbour
    touching it (the contact signal fires there), and rises once it sets down on the
    table."""
    box = make_box((HALF, HALF, HALF), (*SPOT, HALF))
    neighbour = make_box((HALF, HALF, HALF), (SPOT[0] + 2 * HALF, SPOT[1], HALF))
    step(30)
    put_tool(arm, *SPOT, 2 * HALF + 0.02)
    descend_until_contact(arm, gripper, 2 * HALF - 0.005)
    assert gripper.activate().success
    x, y, z = arm.tool_pose().position
    assert arm.move_linear(Pose.from_arrays([x, y, z + 0.005], tool_down_quat(0.0)), 0.02).success
    step(10)
    assert gripper.held_body_load_n() < 0.01  # lifted off the table: nothing pushes it up
    beside: list[tuple[bool, float]] = []

    def set_down() -> bool:
        load = gripper.held_body_load_n()
        if body_pose(client, box).position[2] > HALF + 0.0008:
            beside.append((gripper.held_body_in_contact(), load))
        return load >= 0.05

    result = arm.move_linear(
        Pose.from_arrays([x, y, z - 0.004], tool_down_quat(0.0)), 0.01, stop_condition=set_down
    )
    assert result.success and result.stopped_early
    assert body_pose(client, box).position[2] == pytest.approx(HALF, abs=5e-4)
    assert beside and max(load for _, load in beside) < 0.05
    assert any(touching for touching, _ in beside)  # the neighbour was touched on the way
    assert body_pose(client, neighbour).position[0] == pytest.approx(SPOT[0] + 2 * HALF, abs=1e-3)
