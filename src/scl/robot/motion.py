"""How the UR5e times its motions, and where it rests: the home pose, the default base pose,
the IK tolerances, the motion settings and the trapezoidal time scaling."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from scl.core.geometry import Pose, quat_from_axis_angle, quat_multiply, yaw_quat
from scl.robot.ur5e_model import FloatArray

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
