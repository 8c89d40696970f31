"""The simulated UR5e: the robot's model (:mod:`scl.robot`) driven by PyBullet's joint motors.

Motions never teleport the arm: every move turns into per-step position targets (with
velocity feed-forward) for PyBullet's joint motors, capped at the real joint torques, while the
simulation is stepped at its fixed time step (1/240 s by the project's contract). Each move has
a step budget and returns a :class:`MotionResult` saying whether the target was reached, instead
of looping until it is. :meth:`UR5eArm.set_joint_positions` (a reset) is for start-up only.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike

from scl.core.geometry import Pose
from scl.robot.body import ArmBody
from scl.robot.kinematics import nearest_within_limits, pose_error
from scl.robot.motion import (
    DEFAULT_BASE_POSE,
    HOME_Q_RAD,
    IK_ORIENTATION_TOLERANCE_RAD,
    IK_POSITION_TOLERANCE_M,
    MotionConfig,
)
from scl.robot.ur5e_model import UR5E_SPEC, FloatArray, UR5eSpec

StepFn = Callable[[], None]
"""Advances the simulation by one fixed time step."""

StopCondition = Callable[[], bool]
"""Checked after every step of a motion; ``True`` stops the motion where it is."""


@dataclass(frozen=True)
class MotionResult:
    """Outcome of one motion."""

    success: bool
    reason: str
    """``"reached"``, ``"stopped by condition"`` or why it failed."""
    steps: int
    sim_time_s: float
    stopped_early: bool
    final_q_rad: tuple[float, ...]
    joint_error_rad: float
    """max |q − q_target| over the joints at the end (for a stopped motion: to the final
    target it was heading for)."""
    position_error_m: float
    """Tool-tip distance from the motion's final target pose at the end."""
    orientation_error_rad: float


class UR5eArm(ArmBody):
    """The simulated UR5e with a suction tool in the world's PyBullet client: the robot's model
    (:class:`~scl.robot.body.ArmBody`: kinematics, IK, trajectory planners, joint readings)
    driven by joint motors while the simulation steps.

    ``base_pose`` is ``T_world_base`` of ``base_link`` (DH frame 0). All poses in and out are in
    the world frame; the tool frame is the suction cup's contact face, z pointing out of the
    tool. Link damping is off.
    """

    def __init__(
        self,
        client_id: int,
        base_pose: Pose = DEFAULT_BASE_POSE,
        *,
        spec: UR5eSpec = UR5E_SPEC,
        initial_q_rad: ArrayLike = HOME_Q_RAD,
        step_fn: StepFn | None = None,
        motion: MotionConfig | None = None,
        urdf_dir: str | None = None,
    ) -> None:
        self._step_fn = step_fn
        self._shadow_ids: tuple[int, int] | None = None
        self._q_command = np.asarray(initial_q_rad, dtype=np.float64).copy()
        super().__init__(
            client_id,
            base_pose,
            spec=spec,
            initial_q_rad=initial_q_rad,
            motion=motion,
            urdf_dir=urdf_dir,
        )

    def _prepare_body(self) -> None:
        for link in range(-1, p.getNumJoints(self.body_id, physicsClientId=self.client_id)):
            p.changeDynamics(
                self.body_id,
                link,
                linearDamping=0.0,
                angularDamping=0.0,
                physicsClientId=self.client_id,
            )

    # ---------------------------------------------------------------- state

    def set_joint_positions(self, q_rad: ArrayLike) -> None:
        """Reset (teleport) the joints, at rest, and hold them there. Start-up only: motions
        must go through :meth:`move_to_joint` / :meth:`move_linear`."""
        super().set_joint_positions(q_rad)
        q = np.asarray(q_rad, dtype=np.float64).reshape(6)
        self._q_command = q.copy()
        self.command_joint_positions(q)

    # ---------------------------------------------------------------- inverse kinematics

    def solve_ik_pybullet(
        self,
        target_pose: Pose,
        seed_q_rad: ArrayLike | None = None,
        *,
        max_rounds: int = 30,
        max_position_error_m: float = IK_POSITION_TOLERANCE_M,
        max_orientation_error_rad: float = IK_ORIENTATION_TOLERANCE_RAD,
    ) -> FloatArray | None:
        """The numerical alternative: PyBullet's damped-least-squares IK (first null-space IK
        with the seed as rest pose and the joint limits, then plain iterations from its answer
        until the FK residual converges), checked by FK and the joint limits.

        PyBullet's IK starts from the body's *current* joint state (its ``currentPositions``
        argument does not move the end-effector estimate in 3.2.7), so the iterations run on a
        private copy of the robot in a separate DIRECT client: the simulated arm is never
        touched. Kept for comparison; :meth:`solve_ik` (closed form) is exact and faster."""
        seed = self.joint_positions() if seed_q_rad is None else np.asarray(seed_q_rad, float)
        shadow_client, shadow_body = self._shadow()
        lower, upper = self.spec.lower_array, self.spec.upper_array
        target = target_pose.as_matrix()
        q = seed.copy()
        best, best_err = None, math.inf
        for _ in range(max_rounds):
            for joint, angle in zip(self.joint_indices, q, strict=True):
                p.resetJointState(shadow_body, joint, float(angle), physicsClientId=shadow_client)
            # First round: null-space IK pulled towards the seed (picks the seed's branch);
            # later rounds: plain damped least squares from there, which converges tightly.
            null_space = (
                {
                    "lowerLimits": lower.tolist(),
                    "upperLimits": upper.tolist(),
                    "jointRanges": (upper - lower).tolist(),
                    "restPoses": seed.tolist(),
                }
                if best is None
                else {}
            )
            answer = p.calculateInverseKinematics(
                shadow_body,
                self.tool_link,
                target_pose.position,
                target_pose.orientation,
                maxNumIterations=100,
                residualThreshold=1e-9,
                physicsClientId=shadow_client,
                **null_space,
            )
            # Equivalent angles (±2π) nearest to the seed, within the limits.
            q = nearest_within_limits(np.asarray(answer[:6], dtype=np.float64), seed, self.spec)
            if q is None:
                return None
            dp, dr = pose_error(self.fk_matrix(q), target)
            err = dp + 0.1 * dr
            if err < best_err:
                best, best_err = q, err
            if err < 1e-10:
                break
        if best is None:
            return None
        dp, dr = pose_error(self.fk_matrix(best), target)
        if dp > max_position_error_m or dr > max_orientation_error_rad:
            return None
        return best

    def _shadow(self) -> tuple[int, int]:
        """A private DIRECT client holding a copy of this robot (for PyBullet's IK)."""
        if self._shadow_ids is None:
            client = p.connect(p.DIRECT)
            body = p.loadURDF(
                str(self.urdf_path),
                basePosition=self.base_pose.position,
                baseOrientation=self.base_pose.orientation,
                useFixedBase=True,
                flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER,
                physicsClientId=client,
            )
            self._shadow_ids = (client, body)
        return self._shadow_ids

    def close(self) -> None:
        """Disconnect the private IK client, if one was opened (the arm itself stays)."""
        if self._shadow_ids is not None:
            p.disconnect(physicsClientId=self._shadow_ids[0])
            self._shadow_ids = None

    # ---------------------------------------------------------------- motor commands

    def command_joint_positions(self, q_rad: ArrayLike, qd_rad_s: ArrayLike | None = None) -> None:
        """Set the joint motors' position (and velocity feed-forward) targets for the next steps,
        with the joints' real torque limits."""
        q = np.asarray(q_rad, dtype=np.float64)
        qd = np.zeros(6) if qd_rad_s is None else np.asarray(qd_rad_s, dtype=np.float64)
        p.setJointMotorControlArray(
            self.body_id,
            self.joint_indices,
            p.POSITION_CONTROL,
            targetPositions=q.tolist(),
            targetVelocities=qd.tolist(),
            forces=list(self.spec.max_effort_nm),
            positionGains=[self.motion.position_gain] * 6,
            velocityGains=[self.motion.velocity_gain] * 6,
            physicsClientId=self.client_id,
        )
        self._q_command = q.copy()

    def hold(self) -> None:
        """Hold the measured joint angles (zero velocity)."""
        self.command_joint_positions(self.joint_positions())

    def _step(self, step_fn: StepFn | None) -> None:
        fn = step_fn if step_fn is not None else self._step_fn
        if fn is None:
            p.stepSimulation(physicsClientId=self.client_id)
        else:
            fn()

    # ---------------------------------------------------------------- motions

    def move_to_joint(
        self,
        q_target_rad: ArrayLike,
        max_joint_speed_rad_s: float = 1.0,
        step_fn: StepFn | None = None,
        *,
        stop_condition: StopCondition | None = None,
        step_budget: int | None = None,
    ) -> MotionResult:
        """Move in joint space (minimum-jerk) to ``q_target_rad``, stepping the simulation."""
        q_target = np.asarray(q_target_rad, dtype=np.float64).reshape(6)
        if not self.within_limits(q_target):
            return self._refused("target outside the joint limits", q_target)
        q, qd = self.plan_joint_trajectory(self.joint_positions(), q_target, max_joint_speed_rad_s)
        return self.execute_trajectory(
            q, qd, step_fn, stop_condition=stop_condition, step_budget=step_budget
        )

    def move_to_pose(
        self,
        target_pose: Pose,
        max_joint_speed_rad_s: float = 1.0,
        step_fn: StepFn | None = None,
        *,
        stop_condition: StopCondition | None = None,
        step_budget: int | None = None,
    ) -> MotionResult:
        """Joint-space move to the IK solution of ``target_pose`` nearest the current joints."""
        q_target = self.solve_ik(target_pose)
        if q_target is None:
            return self._refused("target pose unreachable (no IK solution within limits)")
        return self.move_to_joint(
            q_target,
            max_joint_speed_rad_s,
            step_fn,
            stop_condition=stop_condition,
            step_budget=step_budget,
        )

    def move_linear(
        self,
        target_pose: Pose,
        speed_m_s: float = 0.1,
        step_fn: StepFn | None = None,
        *,
        angular_speed_rad_s: float = 1.0,
        stop_condition: StopCondition | None = None,
        step_budget: int | None = None,
    ) -> MotionResult:
        """Move the tool along a straight line (orientation by slerp) to ``target_pose``.

        The whole path is solved by IK before the arm moves, so an infeasible line fails
        without motion."""
        plan = self.plan_linear_trajectory(
            target_pose, speed_m_s, angular_speed_rad_s=angular_speed_rad_s
        )
        if isinstance(plan, str):
            return self._refused(plan)
        q, qd = plan
        return self.execute_trajectory(
            q,
            qd,
            step_fn,
            stop_condition=stop_condition,
            step_budget=step_budget,
            target_pose=target_pose,
        )

    def execute_trajectory(
        self,
        q_rad: FloatArray,
        qd_rad_s: FloatArray,
        step_fn: StepFn | None = None,
        *,
        stop_condition: StopCondition | None = None,
        step_budget: int | None = None,
        target_pose: Pose | None = None,
    ) -> MotionResult:
        """Feed per-step joint targets to the motors, then wait for the arm to settle on the last
        one. Fails (without hanging) when the arm lags by more than the tracking limit, when it
        does not settle within the settle time, or when the step budget runs out."""
        cfg = self.motion
        n = len(q_rad)
        q_final = q_rad[-1]
        settle_steps = math.ceil(cfg.max_settle_time_s / self.dt_s)
        budget = n + settle_steps if step_budget is None else step_budget
        T_target = self.fk_matrix(q_final) if target_pose is None else target_pose.as_matrix()
        steps = 0

        def finish(success: bool, reason: str, stopped: bool = False) -> MotionResult:
            q_now = self.joint_positions()
            dp, dr = pose_error(self.fk_matrix(q_now), T_target)
            return MotionResult(
                success=success,
                reason=reason,
                steps=steps,
                sim_time_s=steps * self.dt_s,
                stopped_early=stopped,
                final_q_rad=tuple(float(v) for v in q_now),
                joint_error_rad=float(np.max(np.abs(q_now - q_final))),
                position_error_m=dp,
                orientation_error_rad=dr,
            )

        for k in range(n):
            if steps >= budget:
                self.hold()
                return finish(False, "step budget exhausted during the motion")
            self.command_joint_positions(q_rad[k], qd_rad_s[k])
            self._step(step_fn)
            steps += 1
            if stop_condition is not None and stop_condition():
                self.hold()
                return finish(True, "stopped by condition", stopped=True)
            lag = float(np.max(np.abs(self.joint_positions() - q_rad[k])))
            if lag > cfg.max_tracking_error_rad:
                self.hold()
                return finish(False, f"tracking error {lag:.3f} rad (arm blocked?)")
        self.command_joint_positions(q_final)
        while True:
            q_now = self.joint_positions()
            if (
                float(np.max(np.abs(q_now - q_final))) <= cfg.joint_tolerance_rad
                and float(np.max(np.abs(self.joint_velocities()))) <= cfg.settle_velocity_rad_s
            ):
                return finish(True, "reached")
            if steps >= budget:
                return finish(False, "not reached within tolerance before the step budget ran out")
            self._step(step_fn)
            steps += 1
            if stop_condition is not None and stop_condition():
                self.hold()
                return finish(True, "stopped by condition", stopped=True)

    def _refused(self, reason: str, q_target: FloatArray | None = None) -> MotionResult:
        q_now = self.joint_positions()
        return MotionResult(
            success=False,
            reason=reason,
            steps=0,
            sim_time_s=0.0,
            stopped_early=False,
            final_q_rad=tuple(float(v) for v in q_now),
            joint_error_rad=float("nan")
            if q_target is None
            else float(np.max(np.abs(q_now - q_target))),
            position_error_m=float("nan"),
            orientation_error_rad=float("nan"),
        )
