"""Pick and place of a 3 cm wooden cube with the simulated UR5e, in real physics."""

from __future__ import annotations

import math
import time

import numpy as np
import pybullet as p
import pytest

from scl.core.geometry import Pose, quat_distance, yaw_quat
from scl.sim.robot.primitives import PickPlaceConfig, pick, place

HALF = 0.015
CUBE_MASS_KG = 0.0162  # 600 kg/m³ × (3 cm)³


def make_cube(client: int, position: tuple[float, float, float], yaw_rad: float) -> int:
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[HALF] * 3, physicsClientId=client)
    body = p.createMultiBody(
        CUBE_MASS_KG,
        shape,
        basePosition=position,
        baseOrientation=yaw_quat(yaw_rad).tolist(),
        physicsClientId=client,
    )
    p.changeDynamics(body, -1, lateralFriction=0.5, restitution=0.0, physicsClientId=client)
    return body


def body_pose(client: int, body: int) -> Pose:
    return Pose.from_arrays(*p.getBasePositionAndOrientation(body, physicsClientId=client))


def top_face(client: int, body: int) -> Pose:
    pose = body_pose(client, body)
    return Pose.from_arrays(
        pose.position_array + np.array([0.0, 0.0, HALF]), pose.orientation_array
    )


class Watch:
    """Step function that records the cube's position after every step (to catch teleports)."""

    def __init__(self, client: int, body: int) -> None:
        self.client, self.body = client, body
        self.positions = [body_pose(client, body).position_array]
        self.hook: tuple[int, object] | None = None

    def __call__(self) -> None:
        p.stepSimulation(physicsClientId=self.client)
        self.positions.append(body_pose(self.client, self.body).position_array)
        if self.hook is not None and len(self.positions) == self.hook[0]:
            self.hook[1]()


def test_pick_and_place_cube_from_staging_to_goal(client, table, arm, gripper, step) -> None:
    cube = make_cube(client, (0.12, 0.30, HALF), yaw_rad=0.4)
    step(60)
    goal = Pose.from_arrays([0.0, 0.0, HALF], yaw_quat(-0.7))
    watch = Watch(client, cube)
    wall_start = time.perf_counter()

    picked = pick(arm, gripper, cube, top_face(client, cube), step_fn=watch)
    assert picked.success, picked
    assert gripper.held_body() == cube
    assert picked.object_pose is not None and picked.object_pose.position[2] > 0.15

    placed = place(arm, gripper, goal, step_fn=watch)
    wall_s = time.perf_counter() - wall_start
    assert placed.success, placed
    assert not gripper.holding()
    final = body_pose(client, cube)
    position_error = float(np.linalg.norm(final.position_array - goal.position_array))
    orientation_error = float(quat_distance(final.orientation_array, goal.orientation_array))
    assert position_error < 0.005
    assert orientation_error < 0.03
    assert placed.position_error_m == position_error
    # The arm went back up and the cube is resting on the table.
    assert arm.tool_pose().position[2] > 0.15
    assert final.position[2] == HALF or abs(final.position[2] - HALF) < 5e-4
    # No teleporting: the cube never moved faster than the tool's transport speed allows.
    per_step = np.linalg.norm(np.diff(np.array(watch.positions), axis=0), axis=1)
    assert np.max(per_step) < 0.3 / 240.0 * 1.5
    total_sim_s = picked.sim_time_s + placed.sim_time_s
    assert total_sim_s == (len(watch.positions) - 1) / 240.0 or math.isclose(
        total_sim_s, (len(watch.positions) - 1) / 240.0
    )
    assert total_sim_s < 20.0 and wall_s < 15.0


def test_pick_without_an_object_under_the_cup_fails_cleanly(client, table, arm, gripper, step):
    cube = make_cube(client, (0.10, 0.30, HALF), yaw_rad=0.0)
    step(30)
    # The face is wrongly estimated 10 cm off the cube, 5 mm above the table: the cup meets the
    # table, which suction must refuse.
    wrong_face = Pose.from_arrays([0.0, 0.30, 0.005], yaw_quat(0.0))
    result = pick(arm, gripper, cube, wrong_face)
    assert not result.success
    assert result.phase == "suction" and "nothing grippable" in result.reason
    assert not gripper.holding()
    assert arm.tool_pose().position[2] > 0.15  # backed off to the hover height
    # Estimated 2 cm too high over an empty spot: the descent runs out before any contact.
    result = pick(arm, gripper, cube, Pose.from_arrays([0.0, 0.30, 0.03], yaw_quat(0.0)))
    assert not result.success
    assert result.phase == "touch" and "no contact" in result.reason
    assert arm.tool_pose().position[2] > 0.15
    assert body_pose(client, cube).position == pytest.approx((0.10, 0.30, HALF), abs=1e-3)


def test_grip_lost_during_transport_is_reported(client, table, arm, gripper, step) -> None:
    cube = make_cube(client, (0.10, 0.30, HALF), yaw_rad=0.0)
    step(30)
    assert pick(arm, gripper, cube, top_face(client, cube)).success
    watch = Watch(client, cube)
    watch.hook = (60, gripper.drop)  # the vacuum fails a quarter second into the transport
    result = place(arm, gripper, Pose((0.0, 0.0, HALF)), PickPlaceConfig(), watch)
    assert not result.success
    assert result.phase == "transport"
    assert "grip lost" in result.reason
    assert not gripper.holding()
    assert len(watch.positions) < 200  # stopped promptly
    step(480)
    assert body_pose(client, cube).position[2] < 2 * HALF  # it fell back to the table


def test_place_in_object_frame_of_a_body_with_an_offset_centre_of_mass(
    client, table, arm, gripper, step
) -> None:
    # A notched block's centre of mass is off its object frame: PyBullet reports the base
    # (inertial) frame, and place() converts with T_object_base (World's T_object_com).
    com_offset = (0.006, 0.0, 0.0)
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[HALF] * 3, physicsClientId=client)
    body = p.createMultiBody(
        CUBE_MASS_KG,
        shape,
        basePosition=(0.08, -0.30, HALF),
        baseInertialFramePosition=com_offset,
        physicsClientId=client,
    )
    p.changeDynamics(body, -1, lateralFriction=0.5, restitution=0.0, physicsClientId=client)
    step(30)
    info = p.getDynamicsInfo(body, -1, physicsClientId=client)
    T_object_base = Pose.from_arrays(info[3], info[4])
    assert T_object_base.position == pytest.approx(com_offset)

    def object_pose() -> Pose:
        return body_pose(client, body).compose(T_object_base.inverse())

    start = object_pose()
    face = Pose.from_arrays(start.position_array + np.array([0.0, 0.0, HALF]), start.orientation)
    assert pick(arm, gripper, body, face).success
    goal = Pose.from_arrays([0.03, 0.02, HALF], yaw_quat(1.2))
    placed = place(arm, gripper, goal, T_object_base=T_object_base)
    assert placed.success, placed
    final = object_pose()
    assert placed.object_pose is not None
    assert placed.object_pose.position == pytest.approx(final.position, abs=1e-9)
    assert float(np.linalg.norm(final.position_array - goal.position_array)) < 0.005
    assert float(quat_distance(final.orientation_array, goal.orientation_array)) < 0.03
