"""One UR5e at its base, as the robot knows itself: forward and inverse kinematics and the
trajectory planners, from the DH model alone (no physics, no encoders).

:class:`UR5eModel` is what the robot side plans with where no arm is at hand (checking a plan's
reach before an episode, the start configuration); :class:`~scl.robot.body.ArmBody` adds a
body in a PyBullet client, and the simulator's driven arm (:class:`scl.sim.robot.arm.UR5eArm`)
adds joint motors on top of that.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np
from numpy.typing import ArrayLike

from scl.core.geometry import Pose
from scl.robot.kinematics import ik_solutions, pose_error, solve_ik_analytic
from scl.robot.motion import (
    DEFAULT_BASE_POSE,
    IK_ORIENTATION_TOLERANCE_RAD,
    IK_POSITION_TOLERANCE_M,
    MotionConfig,
    quat_slerp,
    trapezoid_profile,
)
from scl.robot.ur5e_model import (
    UR5E_SPEC,
    FloatArray,
    T_flange_tool,
    UR5eSpec,
    forward_kinematics,
    forward_kinematics_tool,
)

CONTROL_PERIOD_S = 1.0 / 240.0
"""The control period trajectories are sampled at by default (the contract's 240 Hz)."""


class UR5eModel:
    """The kinematic model of one UR5e with a suction tool at ``base_pose`` (``T_world_base``
    of DH frame 0). All poses in and out are in the world frame; the tool frame is the suction
    cup's contact face, z pointing out of the tool. Trajectories are sampled every ``dt_s``.

    A seed or start configuration left out (``None``) means the arm's present joints, which a
    model alone does not have: it raises ``ValueError``; an arm with encoders (subclasses)
    fills them in.
    """

    def __init__(
        self,
        base_pose: Pose = DEFAULT_BASE_POSE,
        *,
        spec: UR5eSpec = UR5E_SPEC,
        motion: MotionConfig | None = None,
        dt_s: float = CONTROL_PERIOD_S,
    ) -> None:
        self.base_pose = base_pose
        self.spec = spec
        self.motion = motion if motion is not None else MotionConfig()
        self.dt_s = float(dt_s)
        self.T_world_base = base_pose.as_matrix()
        self._T_base_world = np.linalg.inv(self.T_world_base)
        self._T_tool_flange = np.linalg.inv(T_flange_tool(spec))

    def _present_q(self, q_rad: ArrayLike | None) -> FloatArray:
        """``q_rad`` as an array, or the present joints when it is ``None``."""
        if q_rad is None:
            raise ValueError("a kinematic model has no encoders: give the joint angles")
        return np.asarray(q_rad, dtype=np.float64)

    # ---------------------------------------------------------------- forward kinematics

    def within_limits(self, q_rad: ArrayLike) -> bool:
        q = np.asarray(q_rad, dtype=np.float64)
        return bool(np.all(q >= self.spec.lower_array) and np.all(q <= self.spec.upper_array))

    def fk(self, q_rad: ArrayLike) -> Pose:
        """``T_world_tool`` for joint angles ``q_rad`` from the DH model (no simulation)."""
        return Pose.from_matrix(self.T_world_base @ forward_kinematics_tool(q_rad, self.spec))

    def fk_matrix(self, q_rad: ArrayLike) -> FloatArray:
        """``T_world_tool`` (4×4) for ``q_rad``."""
        return self.T_world_base @ forward_kinematics_tool(q_rad, self.spec)

    def flange_pose_from_q(self, q_rad: ArrayLike) -> Pose:
        """``T_world_flange`` for ``q_rad`` (UR's ``tool0``)."""
        return Pose.from_matrix(self.T_world_base @ forward_kinematics(q_rad, self.spec))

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
        (default: the present joints) among the up-to-8 closed-form solutions, within the joint
        limits (and accepted by ``accept``, when given); ``None`` when unreachable. The answer is
        checked by forward kinematics against the given tolerances (closed-form solutions are
        exact to ~1e-12 m)."""
        seed = self._present_q(seed_q_rad)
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

    # ---------------------------------------------------------------- trajectories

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
        q_start = self._present_q(start_q_rad)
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
