"""The generated URDF encodes the UR5e DH chain: PyBullet's tool frame equals numpy FK."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pybullet as p
import pytest

from scl.core.geometry import Pose, quat_from_axis_angle, quat_multiply, yaw_quat
from scl.robot.kinematics import pose_error, rotation_error_rad
from scl.robot.ur5e_model import (
    ANGLED_SUCTION_TOOL,
    ARM_JOINT_NAMES,
    UR5E_DH,
    UR5E_SPEC,
    UR5eSpec,
    forward_kinematics,
    forward_kinematics_tool,
    urdf_text,
    write_urdf,
)
from scl.sim.robot.arm import UR5eArm


def test_dh_table_is_the_published_ur5e_table() -> None:
    assert [r.d_m for r in UR5E_DH] == [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996]
    assert [r.a_m for r in UR5E_DH] == [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0]
    expected_alpha = [math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0]
    assert [r.alpha_rad for r in UR5E_DH] == pytest.approx(expected_alpha)


def test_zero_configuration_matches_hand_computed_flange_position() -> None:
    # At q = 0 the arm stretches along −x0: x = a2 + a3, y = −(d4 + d6), z = d1 − d5,
    # and the flange z axis points along −y0.
    T = forward_kinematics(np.zeros(6))
    assert T[:3, 3] == pytest.approx([-0.425 - 0.3922, -(0.1333 + 0.0996), 0.1625 - 0.0997])
    assert T[:3, 2] == pytest.approx([0.0, -1.0, 0.0], abs=1e-12)


def test_urdf_joints_limits_and_masses() -> None:
    root = ET.fromstring(urdf_text())
    joints = {j.get("name"): j for j in root.iter("joint")}
    revolute = [name for name, j in joints.items() if j.get("type") == "revolute"]
    assert revolute == list(ARM_JOINT_NAMES)
    for i, name in enumerate(ARM_JOINT_NAMES):
        limit = joints[name].find("limit")
        assert limit is not None
        assert float(limit.get("lower")) == pytest.approx(UR5E_SPEC.lower_rad[i])
        assert float(limit.get("upper")) == pytest.approx(UR5E_SPEC.upper_rad[i])
        assert float(limit.get("velocity")) == pytest.approx(math.pi)  # 180°/s
    assert float(joints["elbow_joint"].find("limit").get("upper")) == pytest.approx(math.pi)
    arm_mass = sum(
        float(link.find("inertial/mass").get("value"))
        for link in root.iter("link")
        if link.get("name") in {"base_link", "shoulder_link", "upper_arm_link", "forearm_link"}
        or link.get("name", "").startswith("wrist_")
    )
    assert arm_mass == pytest.approx(20.6, abs=0.05)


def test_write_urdf_is_idempotent(tmp_path) -> None:
    first = write_urdf(directory=tmp_path)
    second = write_urdf(directory=tmp_path)
    assert first == second
    assert first.read_text() == urdf_text()
    assert [f.name for f in tmp_path.iterdir()] == [first.name]


def test_pybullet_tool_frame_matches_numpy_fk(client: int) -> None:
    base = Pose.from_arrays(
        [0.3, -0.2, 0.05],
        quat_multiply(yaw_quat(0.7), quat_from_axis_angle([1.0, 0.0, 0.0], 0.2)),
    )
    arm = UR5eArm(client, base)
    rng = np.random.default_rng(1234)
    worst_position_m, worst_rotation_rad = 0.0, 0.0
    for _ in range(200):
        q = rng.uniform(UR5E_SPEC.lower_array, UR5E_SPEC.upper_array)
        arm.set_joint_positions(q)
        assert arm.joint_positions() == pytest.approx(q, abs=1e-12)
        dp, dr = pose_error(
            arm.tool_pose().as_matrix(), base.as_matrix() @ forward_kinematics_tool(q)
        )
        worst_position_m, worst_rotation_rad = (
            max(worst_position_m, dp),
            max(worst_rotation_rad, dr),
        )
    assert worst_position_m < 1e-4
    assert worst_rotation_rad < 1e-4
    # Every intermediate link frame is the corresponding DH frame too (flange here).
    state = p.getLinkState(
        arm.body_id,
        arm.link_indices["flange"],
        computeForwardKinematics=True,
        physicsClientId=client,
    )
    flange = Pose.from_arrays(state[4], state[5]).as_matrix()
    dp, dr = pose_error(flange, base.as_matrix() @ forward_kinematics(q))
    assert dp < 1e-6 and dr < 1e-5


def test_rotation_error_is_accurate_for_tiny_angles() -> None:
    R = Pose.from_arrays([0, 0, 0], quat_from_axis_angle([0.3, -0.2, 0.9], 1e-7)).rotation_matrix
    assert rotation_error_rad(np.eye(3), R) == pytest.approx(1e-7, rel=1e-3)
    R = Pose.from_arrays([0, 0, 0], quat_from_axis_angle([0.3, -0.2, 0.9], 3.0)).rotation_matrix
    assert rotation_error_rad(np.eye(3), R) == pytest.approx(3.0, rel=1e-9)


def test_angled_tool_frame_matches_numpy_fk(client: int) -> None:
    """The 45° angled suction tool: PyBullet's tool-tip link is the numpy tool frame, and the
    cup axis makes 45° with the flange axis."""
    spec = UR5eSpec(tool=ANGLED_SUCTION_TOOL)
    arm = UR5eArm(client, spec=spec)
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = rng.uniform(spec.lower_array, spec.upper_array)
        arm.set_joint_positions(q)
        dp, dr = pose_error(arm.tool_pose().as_matrix(), arm.fk_matrix(q))
        assert dp < 1e-4 and dr < 1e-4
    T = ANGLED_SUCTION_TOOL.T_flange_tool
    assert float(T[:3, 2] @ np.array([0.0, 0.0, 1.0])) == pytest.approx(np.cos(np.pi / 4))
    pose = Pose.from_arrays([0.0, 0.3, 0.05], [1.0, 0.0, 0.0, 0.0])  # cup straight down
    q = arm.solve_ik(pose)
    assert q is not None
    dp, dr = pose_error(arm.fk_matrix(q), pose.as_matrix())
    assert dp < 1e-9 and dr < 1e-9
