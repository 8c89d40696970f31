"""Motor-driven motions: targets reached, no teleporting, straight lines, bounded failures."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from scl.core.geometry import Pose
from scl.robot.motion import HOME_Q_RAD, tool_down_quat, trapezoid_profile
from scl.sim.robot.arm import UR5eArm


class Recorder:
    """A step function that steps the client and records the measured joints and tool pose."""

    def __init__(self, client: int, arm: UR5eArm) -> None:
        self.client, self.arm = client, arm
        self.q: list[np.ndarray] = [arm.joint_positions()]
        self.tool: list[np.ndarray] = [arm.tool_pose().position_array]

    def __call__(self) -> None:
        p.stepSimulation(physicsClientId=self.client)
        self.q.append(self.arm.joint_positions())
        self.tool.append(self.arm.tool_pose().position_array)


def test_trapezoid_profile_respects_caps() -> None:
    dt = 1.0 / 240.0
    for speed, accel in ((0.5, 2.0), (10.0, 3.0), (0.2, 100.0)):
        s, ds = trapezoid_profile(speed, accel, dt)
        assert s[-1] == 1.0 and ds[-1] == 0.0
        assert np.all(np.diff(s) >= -1e-12)
        assert np.max(ds) <= speed + 1e-9
        assert np.max(np.abs(np.diff(ds))) <= accel * dt + 1e-9
        assert np.max(np.abs(np.diff(s))) <= speed * dt + 1e-9


def test_move_to_joint_reaches_target_without_teleporting(client: int, arm: UR5eArm) -> None:
    target = np.array(HOME_Q_RAD) + np.array([0.6, 0.3, -0.4, 0.5, 0.2, -1.0])
    recorder = Recorder(client, arm)
    result = arm.move_to_joint(target, max_joint_speed_rad_s=1.5, step_fn=recorder)
    assert result.success and result.reason == "reached", result
    assert result.joint_error_rad < 2e-4
    assert np.max(np.abs(arm.joint_positions() - target)) < 2e-4
    assert result.sim_time_s == pytest.approx(result.steps / 240.0)
    q = np.array(recorder.q)
    per_step = np.max(np.abs(np.diff(q, axis=0)), axis=0)
    assert np.all(per_step <= 1.5 / 240.0 * 1.15)  # speed cap, with a little servo overshoot
    assert result.steps == len(recorder.q) - 1


def test_move_linear_follows_a_straight_line(client: int, arm: UR5eArm) -> None:
    start = Pose.from_arrays([0.05, 0.25, 0.20], tool_down_quat(0.3))
    arm.set_joint_positions(arm.solve_ik(start, HOME_Q_RAD))
    goal = Pose.from_arrays([-0.05, -0.05, 0.08], tool_down_quat(-0.9))
    recorder = Recorder(client, arm)
    result = arm.move_linear(goal, 0.25, recorder, angular_speed_rad_s=1.5)
    assert result.success, result
    assert result.position_error_m < 2e-4 and result.orientation_error_rad < 1e-3
    points = np.array(recorder.tool)
    direction = goal.position_array - start.position_array
    direction /= np.linalg.norm(direction)
    offsets = points - start.position_array
    off_line = np.linalg.norm(offsets - np.outer(offsets @ direction, direction), axis=1)
    assert np.max(off_line) < 5e-4
    speeds = np.linalg.norm(np.diff(points, axis=0), axis=1) * 240.0
    assert np.max(speeds) < 0.25 * 1.1


def test_step_budget_ends_a_move_with_a_failure(arm: UR5eArm) -> None:
    result = arm.move_to_joint(np.array(HOME_Q_RAD) + 0.5, step_budget=20)
    assert not result.success
    assert "budget" in result.reason
    assert result.steps == 20


def test_blocked_motion_reports_failure_instead_of_hanging(arm: UR5eArm) -> None:
    above = Pose.from_arrays([0.0, 0.0, 0.05], tool_down_quat(0.0))
    arm.set_joint_positions(arm.solve_ik(above, HOME_Q_RAD))
    into_table = Pose.from_arrays([0.0, 0.0, -0.05], tool_down_quat(0.0))
    result = arm.move_linear(into_table, 0.1)
    assert not result.success
    assert "tracking error" in result.reason or "not reached" in result.reason
    assert arm.tool_pose().position[2] > -0.003  # the table stopped the cup
    assert result.steps < 2000


def test_unreachable_target_is_refused_without_motion(arm: UR5eArm) -> None:
    q_before = arm.joint_positions()
    result = arm.move_linear(Pose.from_arrays([1.2, 0.0, 0.1], tool_down_quat(0.0)), 0.2)
    assert not result.success and result.steps == 0
    assert "IK" in result.reason
    result = arm.move_to_joint(np.array([0.0, 0.0, 4.0, 0.0, 0.0, 0.0]))
    assert not result.success and "limits" in result.reason
    assert arm.joint_positions() == pytest.approx(q_before, abs=1e-9)


def test_set_joint_positions_rejects_out_of_limit_angles(arm: UR5eArm) -> None:
    with pytest.raises(ValueError, match="limits"):
        arm.set_joint_positions([0.0, 0.0, math.pi + 0.1, 0.0, 0.0, 0.0])
