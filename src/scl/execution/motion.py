"""Arm motions as *programs*: generators that command one simulation step and then yield.

A program never steps the simulation itself; the executor's scheduler advances every active
program by one command, then steps the world once (at the contract's 240 Hz). One arm or two
arms therefore share one physical clock, and an episode's time budget is enforced in one place.

The trajectories come from the arm model's planners (:class:`scl.robot.model.UR5eModel`:
trapezoidal joint moves, IK-sampled straight tool lines) and are followed by the arm's joint
motors exactly as the simulator's ``UR5eArm.execute_trajectory`` does (position targets with
velocity feed-forward, torque limits, a tracking-error guard and a settle phase), but one step
per ``yield``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scl.core.geometry import Pose
from scl.execution.hardware import Arm
from scl.robot.kinematics import pose_error

FloatArray = NDArray[np.float64]
Program = Generator[None, None, "MotionOutcome"]
"""A motion program: yields once per simulation step, returns its outcome."""


@dataclass(frozen=True)
class MotionOutcome:
    """How a followed trajectory ended."""

    success: bool
    reason: str
    steps: int
    stopped_early: bool = False
    final_q_rad: tuple[float, ...] = ()

    @property
    def sim_time_s(self) -> float:
        return self.steps / 240.0


@dataclass(frozen=True)
class Trajectory:
    """Joint positions and speeds at every step, ``(N, 6)`` each."""

    q_rad: FloatArray
    qd_rad_s: FloatArray

    @property
    def final_q_rad(self) -> FloatArray:
        return self.q_rad[-1]

    def __len__(self) -> int:
        return len(self.q_rad)

    def samples(self, every: int) -> FloatArray:
        """Every ``every``-th configuration, always including the last one."""
        idx = list(range(0, len(self.q_rad), max(1, every)))
        if idx[-1] != len(self.q_rad) - 1:
            idx.append(len(self.q_rad) - 1)
        return self.q_rad[idx]


def joint_trajectory(
    arm: Arm, q_start_rad: FloatArray, q_goal_rad: FloatArray, speed_rad_s: float
) -> Trajectory:
    q, qd = arm.plan_joint_trajectory(q_start_rad, q_goal_rad, speed_rad_s)
    return Trajectory(q, qd)


def linear_trajectory(
    arm: Arm,
    q_start_rad: FloatArray,
    goal: Pose,
    speed_m_s: float,
    angular_speed_rad_s: float = 1.0,
) -> Trajectory | str:
    """A straight tool line from the configuration ``q_start_rad`` to ``goal`` (or why not)."""
    plan = arm.plan_linear_trajectory(
        goal, speed_m_s, angular_speed_rad_s=angular_speed_rad_s, start_q_rad=q_start_rad
    )
    if isinstance(plan, str):
        return plan
    return Trajectory(*plan)


def follow(
    arm: Arm,
    trajectory: Trajectory,
    *,
    stop: Callable[[], bool] | None = None,
    settle: bool = True,
) -> Program:
    """Follow ``trajectory``: one motor command per step. ``stop`` (checked after every step)
    ends the motion where it is; the arm then holds its measured joints."""
    cfg = arm.motion
    q_plan, qd_plan = trajectory.q_rad, trajectory.qd_rad_s
    steps = 0

    def done(success: bool, reason: str, stopped: bool = False) -> MotionOutcome:
        return MotionOutcome(
            success, reason, steps, stopped, tuple(float(v) for v in arm.joint_positions())
        )

    for k in range(len(q_plan)):
        arm.command_joint_positions(q_plan[k], qd_plan[k])
        yield
        steps += 1
        if stop is not None and stop():
            arm.hold()
            return done(True, "stopped by condition", True)
        lag = float(np.max(np.abs(arm.joint_positions() - q_plan[k])))
        if lag > cfg.max_tracking_error_rad:
            arm.hold()
            return done(False, f"tracking error {lag:.3f} rad (arm blocked?)")
    q_final = q_plan[-1]
    arm.command_joint_positions(q_final)
    if not settle:
        return done(True, "reached (not settled)")
    for _ in range(math.ceil(cfg.max_settle_time_s / arm.dt_s)):
        q_now = arm.joint_positions()
        if (
            float(np.max(np.abs(q_now - q_final))) <= cfg.joint_tolerance_rad
            and float(np.max(np.abs(arm.joint_velocities()))) <= cfg.settle_velocity_rad_s
        ):
            return done(True, "reached")
        yield
        steps += 1
        if stop is not None and stop():
            arm.hold()
            return done(True, "stopped by condition", True)
    return done(False, "did not settle on the final configuration")


def wait(arm: Arm, seconds: float, until: Callable[[], bool] | None = None) -> Program:
    """Hold the arm still for ``seconds`` (or until ``until()``)."""
    arm.hold()
    steps = 0
    for _ in range(max(1, math.ceil(seconds / arm.dt_s))):
        yield
        steps += 1
        if until is not None and until():
            break
    return MotionOutcome(
        True, "waited", steps, False, tuple(float(v) for v in arm.joint_positions())
    )


def tool_error(arm: Arm, q_rad: FloatArray, goal: Pose) -> tuple[float, float]:
    """(position m, rotation rad) error of the tool at ``q_rad`` against ``goal``."""
    return pose_error(arm.fk_matrix(q_rad), goal.as_matrix())
