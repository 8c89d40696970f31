"""The robot's own model (scl.robot): the same kinematics and trajectories as the simulated arm
built on it, without a physics client; a shadow body whose joints are set (no motors)."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from scl.core.geometry import Pose
from scl.robot.body import ArmBody
from scl.robot.model import UR5eModel
from scl.robot.motion import DEFAULT_BASE_POSE, HOME_Q_RAD, tool_down_quat
from scl.robot.ur5e_model import ANGLED_SUCTION_TOOL, UR5eSpec
from scl.sim.robot.arm import UR5eArm

SPEC = UR5eSpec(tool=ANGLED_SUCTION_TOOL)


@pytest.fixture
def client():
    cid = p.connect(p.DIRECT)
    p.setTimeStep(1.0 / 240.0, physicsClientId=cid)
    yield cid
    p.disconnect(physicsClientId=cid)


def test_the_model_plans_as_the_simulated_arm_does(client: int) -> None:
    model = UR5eModel(DEFAULT_BASE_POSE, spec=SPEC)
    arm = UR5eArm(client, DEFAULT_BASE_POSE, spec=SPEC)
    goal = Pose.from_arrays((0.05, 0.1, 0.12), tool_down_quat(0.4))
    q_model = model.solve_ik(goal, HOME_Q_RAD)
    q_arm = arm.solve_ik(goal)  # the seed: its measured joints, HOME_Q_RAD
    assert q_model is not None and q_arm is not None
    assert q_model == pytest.approx(q_arm, abs=1e-9)
    assert model.fk(q_model).position == pytest.approx(goal.position, abs=1e-6)
    line_model = model.plan_linear_trajectory(goal, 0.2, start_q_rad=HOME_Q_RAD)
    line_arm = arm.plan_linear_trajectory(goal, 0.2)
    assert not isinstance(line_model, str) and not isinstance(line_arm, str)
    assert line_model[0].shape == line_arm[0].shape
    assert np.max(np.abs(line_model[0] - line_arm[0])) < 1e-9
    assert model.dt_s == pytest.approx(arm.dt_s)


def test_a_model_without_encoders_asks_for_the_joints() -> None:
    model = UR5eModel(DEFAULT_BASE_POSE, spec=SPEC)
    goal = Pose.from_arrays((0.05, 0.1, 0.12), tool_down_quat(0.0))
    with pytest.raises(ValueError, match="no encoders"):
        model.solve_ik(goal)
    with pytest.raises(ValueError, match="no encoders"):
        model.plan_linear_trajectory(goal, 0.2)


def test_a_shadow_body_takes_the_joints_it_is_set_to(client: int) -> None:
    body = ArmBody(client, DEFAULT_BASE_POSE, spec=SPEC)
    assert body.joint_positions() == pytest.approx(HOME_Q_RAD, abs=1e-12)
    q = np.array(HOME_Q_RAD) + np.array([0.3, 0.1, -0.2, 0.0, 0.1, math.pi / 4])
    body.set_joint_positions(q)
    assert body.joint_positions() == pytest.approx(q, abs=1e-9)
    assert body.tool_pose().position == pytest.approx(body.fk(q).position, abs=1e-6)
    with pytest.raises(ValueError, match="outside the limits"):
        body.set_joint_positions([0.0, 0.0, 4.0, 0.0, 0.0, 0.0])
