"""Closed-form IK: exact round trips, the whole task workspace reachable, limits respected."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scl.core.geometry import Pose, quat_from_axis_angle, quat_multiply
from scl.robot.kinematics import (
    ik_candidates,
    ik_solutions,
    nearest_within_limits,
    pose_error,
    solve_ik_analytic,
)
from scl.robot.motion import HOME_Q_RAD, tool_down_quat
from scl.robot.ur5e_model import UR5E_SPEC, UR5eSpec, forward_kinematics
from scl.sim.robot.arm import UR5eArm


def test_every_candidate_reproduces_the_pose_and_the_original_is_among_them() -> None:
    rng = np.random.default_rng(7)
    for _ in range(300):
        q = rng.uniform(-math.pi, math.pi, 6)
        T = forward_kinematics(q)
        candidates = ik_candidates(T)
        assert 1 <= len(candidates) <= 8
        for c in candidates:
            dp, dr = pose_error(forward_kinematics(c), T)
            assert dp < 1e-9 and dr < 1e-9
        wrapped = np.remainder(np.array(candidates) - q + math.pi, 2 * math.pi) - math.pi
        assert np.min(np.max(np.abs(wrapped), axis=1)) < 1e-7


def test_generic_pose_has_eight_solutions() -> None:
    T = forward_kinematics([0.3, -1.2, 1.4, -1.8, -1.5, 0.4])
    assert len(ik_candidates(T)) == 8


def test_solution_nearest_to_the_seed_is_returned() -> None:
    rng = np.random.default_rng(8)
    for _ in range(200):
        q = rng.uniform(-2.0, 2.0, 6)
        q[4] = rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 2.8)  # away from the wrist singularity
        seed = q + rng.normal(0.0, 0.02, 6)
        solution = solve_ik_analytic(forward_kinematics(q), seed)
        assert solution is not None
        assert solution == pytest.approx(q, abs=1e-7)


def test_ik_solutions_are_every_branch_nearest_first() -> None:
    q = np.array([0.3, -1.2, 1.4, -1.8, -1.5, 0.4])
    T = forward_kinematics(q)
    seed = q + 0.05
    solutions = list(ik_solutions(T, seed))
    assert len(solutions) == 8  # the generic pose's eight branches, all within the limits
    distances = [float(np.sum((s - seed) ** 2)) for s in solutions]
    assert distances == sorted(distances)
    np.testing.assert_allclose(solutions[0], q, atol=1e-9)
    np.testing.assert_allclose(solve_ik_analytic(T, seed), solutions[0])
    elbow_up = list(ik_solutions(T, seed, accept=lambda c: c[2] > 0))
    assert 0 < len(elbow_up) < 8 and all(c[2] > 0 for c in elbow_up)


def test_wrist_singularity_keeps_the_seed_wrist_3_angle() -> None:
    q = np.array([0.2, -1.3, 1.2, -0.9, 0.0, 0.7])  # θ5 = 0: wrist 1 and wrist 3 axes aligned
    solution = solve_ik_analytic(forward_kinematics(q), q)
    assert solution is not None
    dp, dr = pose_error(forward_kinematics(solution), forward_kinematics(q))
    assert dp < 1e-9 and dr < 1e-9
    assert solution[5] == pytest.approx(0.7)


def test_joint_limits_are_respected() -> None:
    # A 7 rad equivalent of 0.717 rad is outside ±2π; the elbow must stay within ±π.
    q = nearest_within_limits([7.0, 0.0, 3.0, 0.0, 0.0, -7.0], np.zeros(6))
    assert q is not None
    assert q == pytest.approx([7.0 - 2 * math.pi, 0.0, 3.0, 0.0, 0.0, -7.0 + 2 * math.pi])
    q = nearest_within_limits([0, 0, 3.0, 0, 0, 0], [0, 0, 3.1, 0, 0, 6.0])
    assert q is not None and q[2] == pytest.approx(3.0) and q[5] == pytest.approx(2 * math.pi)
    # With a narrow elbow range, configurations outside it are rejected.
    narrow = UR5eSpec(lower_rad=(-6.3, -6.3, 0.0, -6.3, -6.3, -6.3))
    q_elbow_negative = np.array([0.2, -1.0, -1.2, -1.0, -1.5, 0.0])
    solution = solve_ik_analytic(forward_kinematics(q_elbow_negative), q_elbow_negative, narrow)
    assert solution is not None and solution[2] >= 0.0
    assert np.all(solution >= narrow.lower_array) and np.all(solution <= narrow.upper_array)


def _task_poses(rng: np.random.Generator, n: int) -> list[tuple[str, Pose]]:
    """Tool poses over the build area (radius 0.15 m around the origin, z up to 0.25 m) and the
    staging areas beside it (x ∈ [−0.2, 0.2], |y| ∈ [0.2, 0.4]): tool down, any yaw, plus
    tilts of up to 0.3 rad."""
    poses = []
    for i in range(n):
        region = ("build", "staging +y", "staging -y")[i % 3]
        if region == "build":
            r, a = 0.15 * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi)
            xyz = [r * math.cos(a), r * math.sin(a), rng.uniform(0.015, 0.25)]
        else:
            sign = 1.0 if region == "staging +y" else -1.0
            xyz = [rng.uniform(-0.2, 0.2), sign * rng.uniform(0.2, 0.4), rng.uniform(0.015, 0.2)]
        orientation = tool_down_quat(rng.uniform(-math.pi, math.pi))
        if i % 2:
            tilt_axis = [rng.normal(), rng.normal(), 0.0]
            orientation = quat_multiply(
                quat_from_axis_angle(tilt_axis, rng.uniform(0.0, 0.3)), orientation
            )
        poses.append((region, Pose.from_arrays(xyz, orientation)))
    return poses


def test_task_workspace_is_reachable_from_the_default_base(arm: UR5eArm) -> None:
    rng = np.random.default_rng(11)
    for region, pose in _task_poses(rng, 600):
        q = arm.solve_ik(pose, HOME_Q_RAD)
        assert q is not None, f"{region} pose {pose} unreachable"
        assert arm.within_limits(q)
        dp, dr = pose_error(arm.fk_matrix(q), pose.as_matrix())
        assert dp < 1e-9 and dr < 1e-9
        # Elbow up, wrist down: the configuration family reachable from home without flips.
        assert q[2] > 0.0 and q[4] < 0.0


def test_unreachable_pose_returns_none(arm: UR5eArm) -> None:
    assert arm.solve_ik(Pose.from_arrays([1.0, 0.0, 0.05], tool_down_quat(0.0))) is None
    assert arm.solve_ik(Pose.from_arrays([-0.5, 0.0, 1.2], tool_down_quat(0.0))) is None


def test_pybullet_numeric_ik_agrees_with_closed_form(arm: UR5eArm) -> None:
    rng = np.random.default_rng(12)
    for _, pose in _task_poses(rng, 12):
        q_closed = arm.solve_ik(pose, HOME_Q_RAD)
        q_numeric = arm.solve_ik_pybullet(pose, HOME_Q_RAD)
        assert q_closed is not None and q_numeric is not None
        dp, dr = pose_error(arm.fk_matrix(q_numeric), pose.as_matrix())
        assert dp < 1e-4 and dr < 1e-3
        assert q_numeric == pytest.approx(q_closed, abs=1e-3)
    assert arm.joint_positions() == pytest.approx(HOME_Q_RAD, abs=1e-9)  # arm untouched


def test_spec_limits_shape() -> None:
    assert UR5E_SPEC.lower_array.shape == (6,)
    assert np.all(UR5E_SPEC.lower_array < UR5E_SPEC.upper_array)
