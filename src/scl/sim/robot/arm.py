"""The simulated UR5e: loading, joint I/O, inverse kinematics and motor-driven motions.

Motions never teleport the arm: every move turns into per-step position targets (with
velocity feed-forward) for PyBullet's joint motors, capped at the real joint torques, while the
simulation is stepped at its fixed time step (1/240 s by the project's contract). Each move has
a step budget and returns a :class:`MotionResult` saying whether the target was reached, instead
of looping until it is. :meth:`UR5eArm.set_joint_positions` (a reset) is for start-up only.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike

from scl.core.geometry import Pose, quat_from_axis_angle, quat_multiply, yaw_quat
from scl.sim.robot.kinematics import (
    ik_solutions,
    nearest_within_limits,
    pose_error,
    solve_ik_analytic,
)
from scl.sim.robot.ur5e_model import (
    ARM_JOINT_NAMES,
    SUCTION_BODY_LINK,
    SUCTION_CUP_LINK,
    TOOL_TIP_LINK,
    UR5E_SPEC,
    FloatArray,
    T_flange_tool,
    UR5eSpec,
    forward_kinematics,
    forward_kinematics_tool,
    write_urdf,
)

StepFn = Callable[[], None]
"""Advances the simulation by one fixed time step."""

StopCondition = Callable[[], bool]
"""Checked after every step of a motion; ``True`` stops the motion where it is."""

HOME_Q_RAD: tuple[float, ...] = (0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)
"""Elbow up, wrist down: the tool points down 0.49 m in front of the base (0.13 m to the side),
0.41 m above it; with :data:`DEFAULT_BASE_POSE` that is above the build area."""

DEFAULT_BASE_POSE = Pose((-0.5, 0.0, 0.0), tuple(float(v) for v in yaw_quat(math.pi)))
"""The release's base position, turned so that ``q1 = 0`` faces +x (the build area): the DH
chain stretches along the base's −x axis at zero angles. Both the build area (radius 0.15 m
around the origin) and a staging area at ``y ∈ [0.2, 0.4]`` lie within reach from here."""

IK_POSITION_TOLERANCE_M = 1e-3
IK_ORIENTATION_TOLERANCE_RAD = 0.01


def tool_down_quat(yaw_rad: float) -> FloatArray:
    """Tool orientation with the tool z axis pointing straight down (world −z) and the tool x
    axis at ``yaw_rad`` about world z."""
    return quat_multiply(yaw_quat(yaw_rad), quat_from_axis_angle([1.0, 0.0, 0.0], math.pi))


def quat_slerp(q0: ArrayLike, q1: ArrayLike, s: float) -> FloatArray:
    """Spherical interpolation along the shorter arc; ``s`` in [0, 1]."""
    a = np.asarray(q0, dtype=np.float64)
    b = np.asarray(q1, dtype=np.float64)
    dot = float(a @ b)
    if dot < 0.0:
        b, dot = -b, -dot
    if dot > 0.9995:
        out = a + s * (b - a)
        return out / np.linalg.norm(out)
    omega = math.acos(min(1.0, dot))
    return (math.sin((1 - s) * omega) * a + math.sin(s * omega) * b) / math.sin(omega)


def trapezoid_profile(
    speed_per_s: float, accel_per_s2: float, dt_s: float
) -> tuple[FloatArray, FloatArray]:
    """Time scaling of a path parameter ``s`` from 0 to 1 with a speed cap and an acceleration
    cap (both in units of ``s``): ``(s, ds/dt)`` sampled at ``t = dt, 2·dt, …`` until ``s = 1``
    (the last sample is exactly 1 with zero speed)."""
    v, a = float(speed_per_s), float(accel_per_s2)
    if v * v >= a:  # never reaches the speed cap: accelerate, then decelerate
        t_ramp = math.sqrt(1.0 / a)
        v_peak = a * t_ramp
        duration = 2.0 * t_ramp
    else:
        t_ramp = v / a
        v_peak = v
        duration = 1.0 / v + t_ramp
    n = max(1, math.ceil(duration / dt_s - 1e-9))
    t = np.minimum(np.arange(1, n + 1) * dt_s, duration)
    s = np.where(
        t < t_ramp,
        0.5 * a * t**2,
        np.where(
            t <= duration - t_ramp,
            0.5 * a * t_ramp**2 + v_peak * (t - t_ramp),
            1.0 - 0.5 * a * (duration - t) ** 2,
        ),
    )
    ds = np.where(t < t_ramp, a * t, np.where(t <= duration - t_ramp, v_peak, a * (duration - t)))
    s[-1], ds[-1] = 1.0, 0.0
    return np.clip(s, 0.0, 1.0), ds


@dataclass(frozen=True)
class MotionConfig:
    """Tolerances, gains and budgets of motions. With these defaults a 0.4 m/s straight line
    stays within 0.02 mm of the line (the tool trails its target by one step, ≈ 1.7 mm) and
    moves end within ~0.02 mm of their target."""

    position_gain: float = 0.3
    velocity_gain: float = 1.0
    joint_tolerance_rad: float = 2e-4
    """Final |q − q_target| for a move to count as reached (≈ 0.16 mm at 0.8 m reach)."""
    settle_velocity_rad_s: float = 0.01
    max_settle_time_s: float = 1.0
    """Extra time allowed after the trajectory ends for the arm to come within tolerance."""
    max_tracking_error_rad: float = 0.05
    """A larger lag between the commanded and the measured joints means the arm is blocked."""
    max_joint_acceleration_rad_s2: float = 3.0
    max_linear_acceleration_m_s2: float = 1.0
    max_angular_acceleration_rad_s2: float = 3.0
    waypoint_spacing_m: float = 0.002
    waypoint_spacing_rad: float = 0.02
    """Straight lines are solved by IK at points this close and interpolated in joint space
    between them (the deviation from the line is far below a micrometre)."""
    max_waypoint_jump_rad: float = 0.1
    """Largest joint change between two neighbouring IK waypoints before the straight line is
    declared infeasible (an IK branch switch or a singularity)."""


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


class UR5eArm:
    """A UR5e with a suction tool in one PyBullet client.

    ``base_pose`` is ``T_world_base`` of ``base_link`` (DH frame 0). All poses in and out are in
    the world frame; the tool frame is the suction cup's contact face, z pointing out of the
    tool.

    The URDF is loaded with ``URDF_USE_INERTIA_FROM_FILE`` (the written masses and inertias, not
    PyBullet's estimate from the collision shapes) and ``URDF_USE_IMPLICIT_CYLINDER`` (exact
    cylinders: PyBullet's default convex-hull cylinders carry a ~1 mm collision margin, which
    made the cup stop 1 mm short of a face).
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
        self.client_id = client_id
        self.base_pose = base_pose
        self.spec = spec
        self.motion = motion if motion is not None else MotionConfig()
        self._step_fn = step_fn
        self.urdf_path = write_urdf(spec, urdf_dir)
        self._shadow_ids: tuple[int, int] | None = None
        self.body_id: int = p.loadURDF(
            str(self.urdf_path),
            basePosition=base_pose.position,
            baseOrientation=base_pose.orientation,
            useFixedBase=True,
            flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER,
            physicsClientId=client_id,
        )
        joints_by_name: dict[str, int] = {}
        links_by_name: dict[str, int] = {}
        for j in range(p.getNumJoints(self.body_id, physicsClientId=client_id)):
            info = p.getJointInfo(self.body_id, j, physicsClientId=client_id)
            joints_by_name[info[1].decode()] = j
            links_by_name[info[12].decode()] = j
        self.joint_indices: tuple[int, ...] = tuple(joints_by_name[n] for n in ARM_JOINT_NAMES)
        self.tool_link: int = links_by_name[TOOL_TIP_LINK]
        self.cup_link: int = links_by_name[SUCTION_CUP_LINK]
        self.suction_body_link: int = links_by_name[SUCTION_BODY_LINK]
        self.link_indices: dict[str, int] = links_by_name
        for link in range(-1, p.getNumJoints(self.body_id, physicsClientId=client_id)):
            p.changeDynamics(
                self.body_id,
                link,
                linearDamping=0.0,
                angularDamping=0.0,
                physicsClientId=client_id,
            )
        self.dt_s: float = float(
            p.getPhysicsEngineParameters(physicsClientId=client_id)["fixedTimeStep"]
        )
        self.T_world_base = base_pose.as_matrix()
        self._T_base_world = np.linalg.inv(self.T_world_base)
        self._T_tool_flange = np.linalg.inv(T_flange_tool(spec))
        self._q_command = np.asarray(initial_q_rad, dtype=np.float64).copy()
        self.set_joint_positions(initial_q_rad)

    # ---------------------------------------------------------------- state

    def joint_positions(self) -> FloatArray:
        """Measured joint angles (rad), shape (6,)."""
        states = p.getJointStates(self.body_id, self.joint_indices, physicsClientId=self.client_id)
        return np.array([s[0] for s in states])

    def joint_velocities(self) -> FloatArray:
        """Measured joint speeds (rad/s), shape (6,)."""
        states = p.getJointStates(self.body_id, self.joint_indices, physicsClientId=self.client_id)
        return np.array([s[1] for s in states])

    def set_joint_positions(self, q_rad: ArrayLike) -> None:
        """Reset (teleport) the joints, at rest, and hold them there. Start-up only: motions
        must go through :meth:`move_to_joint` / :meth:`move_linear`."""
        q = np.asarray(q_rad, dtype=np.float64).reshape(6)
        if not self.within_limits(q):
            raise ValueError(f"joint angles outside the limits: {q.tolist()}")
        for joint, angle in zip(self.joint_indices, q, strict=True):
            p.resetJointState(
                self.body_id, joint, float(angle), 0.0, physicsClientId=self.client_id
            )
        self._q_command = q.copy()
        self.command_joint_positions(q)

    def within_limits(self, q_rad: ArrayLike) -> bool:
        q = np.asarray(q_rad, dtype=np.float64)
        return bool(np.all(q >= self.spec.lower_array) and np.all(q <= self.spec.upper_array))

    def tool_pose(self) -> Pose:
        """``T_world_tool`` as PyBullet reports it (the tool-tip link frame)."""
        state = p.getLinkState(
            self.body_id,
            self.tool_link,
            computeForwardKinematics=True,
            physicsClientId=self.client_id,
        )
        return Pose.from_arrays(state[4], state[5])

    def fk(self, q_rad: ArrayLike) -> Pose:
        """``T_world_tool`` for joint angles ``q_rad`` from the DH model (no simulation)."""
        return Pose.from_matrix(self.T_world_base @ forward_kinematics_tool(q_rad, self.spec))

    def fk_matrix(self, q_rad: ArrayLike) -> FloatArray:
        """``T_world_tool`` (4×4) for ``q_rad``."""
        return self.T_world_base @ forward_kinematics_tool(q_rad, self.spec)

    # ---------------------------------------------------------------- inverse kinematics

    def solve_ik(
        self,
        target_pose: Pose,
        seed_q_rad: ArrayLike | None = None,
        *,
        max_position_error_m: float = IK_POSITION_TOLERANCE_M,
        max_orientation_error_rad: float = IK_ORIENTATION_TOLERANCE_RAD,
        accept: Callable[[FloatArray], bool] | None = None,
    ) -> FloatArray | None:
        """Joint angles putting the tool at ``target_pose`` (world), closest to ``seed_q_rad``
        (default: the measured joints) among the up-to-8 closed-form solutions, within the joint
        limits (and accepted by ``accept``, when given); ``None`` when unreachable. The answer is
        checked by forward kinematics against the given tolerances (closed-form solutions are
        exact to ~1e-12 m)."""
        seed = self.joint_positions() if seed_q_rad is None else np.asarray(seed_q_rad, float)
        T_base_flange = self._T_base_world @ target_pose.as_matrix() @ self._T_tool_flange
        return solve_ik_analytic(
            T_base_flange,
            seed,
            self.spec,
            max_position_error_m=max_position_error_m,
            max_orientation_error_rad=max_orientation_error_rad,
            accept=accept,
        )

    def ik_solutions(
        self,
        target_pose: Pose,
        seed_q_rad: ArrayLike,
        *,
        accept: Callable[[FloatArray], bool] | None = None,
    ) -> Iterator[FloatArray]:
        """Every closed-form solution of :meth:`solve_ik` (each IK branch), nearest to the seed
        first: for searches that pick the branch from a constrained pose."""
        T_base_flange = self._T_base_world @ target_pose.as_matrix() @ self._T_tool_flange
        return ik_solutions(
            T_base_flange,
            np.asarray(seed_q_rad, float),
            self.spec,
            max_position_error_m=IK_POSITION_TOLERANCE_M,
            max_orientation_error_rad=IK_ORIENTATION_TOLERANCE_RAD,
            accept=accept,
        )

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

    def plan_joint_trajectory(
        self, q_start_rad: ArrayLike, q_target_rad: ArrayLike, max_joint_speed_rad_s: float
    ) -> tuple[FloatArray, FloatArray]:
        """Straight joint-space interpolation with a trapezoidal speed profile, sampled at every
        time step: ``(q (N, 6), qd (N, 6))``. The slowest joint sets the pace: no joint exceeds
        ``max_joint_speed_rad_s``, its own speed limit or the acceleration cap."""
        q0 = np.asarray(q_start_rad, dtype=np.float64)
        q1 = np.asarray(q_target_rad, dtype=np.float64)
        delta = q1 - q0
        span = np.maximum(np.abs(delta), 1e-12)
        speed = np.minimum(max_joint_speed_rad_s, np.asarray(self.spec.max_velocity_rad_s))
        s, ds = trapezoid_profile(
            float(np.min(speed / span)),
            float(np.min(self.motion.max_joint_acceleration_rad_s2 / span)),
            self.dt_s,
        )
        return q0 + s[:, None] * delta, ds[:, None] * delta

    def plan_linear_trajectory(
        self,
        target_pose: Pose,
        speed_m_s: float,
        *,
        angular_speed_rad_s: float = 1.0,
        start_q_rad: ArrayLike | None = None,
    ) -> tuple[FloatArray, FloatArray] | str:
        """A straight tool path: position along the line, orientation by slerp, one shared
        trapezoidal timing. IK is solved at waypoints ``waypoint_spacing_*`` apart (each seeded
        by the previous one) and interpolated in joint space between them; the timing is slowed
        down where the joints would exceed their speed limits. Returns ``(q, qd)`` per time step
        or why the line is infeasible."""
        cfg = self.motion
        q_start = self.joint_positions() if start_q_rad is None else np.asarray(start_q_rad, float)
        T_start = self.fk_matrix(q_start)
        start = Pose.from_matrix(T_start)
        p0, p1 = start.position_array, target_pose.position_array
        distance = float(np.linalg.norm(p1 - p0))
        angle = pose_error(T_start, target_pose.as_matrix())[1]
        m = max(
            1,
            math.ceil(distance / cfg.waypoint_spacing_m),
            math.ceil(angle / cfg.waypoint_spacing_rad),
        )
        grid = np.linspace(0.0, 1.0, m + 1)
        q_grid = np.empty((m + 1, 6))
        q_grid[0] = q_start
        for k in range(1, m + 1):
            pose = Pose.from_arrays(
                p0 + grid[k] * (p1 - p0),
                quat_slerp(start.orientation_array, target_pose.orientation_array, grid[k]),
            )
            q = self.solve_ik(pose, q_grid[k - 1])
            if q is None:
                return f"no IK solution at {100 * grid[k]:.0f}% of the straight line"
            if float(np.max(np.abs(q - q_grid[k - 1]))) > cfg.max_waypoint_jump_rad:
                return (
                    f"IK branch switch or singularity at {100 * grid[k]:.0f}% of the straight line"
                )
            q_grid[k] = q
        dq_ds = np.diff(q_grid, axis=0) * m  # (m, 6): joint rate per unit of s on each segment
        peak_dq_ds = np.maximum(np.max(np.abs(dq_ds), axis=0), 1e-12)
        speed = min(
            speed_m_s / max(distance, 1e-12),
            angular_speed_rad_s / max(angle, 1e-12),
            float(np.min(np.asarray(self.spec.max_velocity_rad_s) / peak_dq_ds)),
        )
        accel = min(
            cfg.max_linear_acceleration_m_s2 / max(distance, 1e-12),
            cfg.max_angular_acceleration_rad_s2 / max(angle, 1e-12),
            float(np.min(cfg.max_joint_acceleration_rad_s2 / peak_dq_ds)),
        )
        s, ds = trapezoid_profile(speed, accel, self.dt_s)
        segment = np.minimum((s * m).astype(int), m - 1)
        q = q_grid[segment] + (s - grid[segment])[:, None] * dq_ds[segment]
        qd = ds[:, None] * dq_ds[segment]
        return q, qd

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

    def flange_pose_from_q(self, q_rad: ArrayLike) -> Pose:
        """``T_world_flange`` for ``q_rad`` (UR's ``tool0``)."""
        return Pose.from_matrix(self.T_world_base @ forward_kinematics(q_rad, self.spec))
