"""Rigid-body maths in the contract's conventions: quaternions are ``[x, y, z, w]`` (PyBullet
order), rotations act on column vectors, ``T_a_b`` maps coordinates in frame b to frame a."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

QUAT_UNIT_TOLERANCE = 1e-6
"""A quaternion whose norm differs from 1 by more than this is rejected, not normalised."""


def quat_normalize(q: ArrayLike) -> FloatArray:
    """Return ``q`` scaled to unit norm with a non-negative ``w`` (a canonical sign)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0, -q, q)


def quat_multiply(q1: ArrayLike, q2: ArrayLike) -> FloatArray:
    """Hamilton product ``q1 ⊗ q2`` (apply q2 first, then q1); broadcasts over leading axes."""
    x1, y1, z1, w1 = np.moveaxis(np.asarray(q1, dtype=np.float64), -1, 0)
    x2, y2, z2, w2 = np.moveaxis(np.asarray(q2, dtype=np.float64), -1, 0)
    return np.stack(
        [
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        ],
        axis=-1,
    )


def quat_conjugate(q: ArrayLike) -> FloatArray:
    """Inverse of a unit quaternion."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_from_axis_angle(axis: ArrayLike, angle_rad: float) -> FloatArray:
    """Rotation of ``angle_rad`` about ``axis`` (need not be unit length)."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    half = 0.5 * angle_rad
    return np.concatenate([axis * np.sin(half), [np.cos(half)]])


def quat_to_matrix(q: ArrayLike) -> FloatArray:
    """3×3 rotation matrix of a unit quaternion (or ``(..., 3, 3)`` for a batch)."""
    x, y, z, w = np.moveaxis(np.asarray(q, dtype=np.float64), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def matrix_to_quat(R: ArrayLike) -> FloatArray:
    """Unit quaternion (``w >= 0``) of a 3×3 rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=np.float64)
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    return quat_normalize(q)


def quat_distance(q1: ArrayLike, q2: ArrayLike) -> FloatArray:
    """The contract's orientation error: ``min(‖q1 − q2‖, ‖q1 + q2‖) / √2`` in [0, 1]."""
    q1 = np.asarray(q1, dtype=np.float64)
    q2 = np.asarray(q2, dtype=np.float64)
    d_minus = np.linalg.norm(q1 - q2, axis=-1)
    d_plus = np.linalg.norm(q1 + q2, axis=-1)
    return np.minimum(d_minus, d_plus) / np.sqrt(2.0)


def distance_from_abs_dot(abs_dot: ArrayLike) -> FloatArray:
    """``quat_distance`` expressed through ``|q1 · q2|`` (for unit quaternions)."""
    abs_dot = np.clip(np.asarray(abs_dot, dtype=np.float64), 0.0, 1.0)
    return np.sqrt(np.maximum(2.0 - 2.0 * abs_dot, 0.0)) / np.sqrt(2.0)


def rotation_angle(q: ArrayLike) -> FloatArray:
    """Angle (rad, in [0, π]) of the rotation a unit quaternion represents."""
    w = np.abs(np.asarray(q, dtype=np.float64)[..., 3])
    return 2.0 * np.arccos(np.clip(w, 0.0, 1.0))


@dataclass(frozen=True)
class Pose:
    """A rigid transform: ``position`` (m) and unit ``orientation`` quaternion ``[x, y, z, w]``."""

    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    @staticmethod
    def from_arrays(position: ArrayLike, orientation: ArrayLike) -> Pose:
        p = np.asarray(position, dtype=np.float64).reshape(3)
        q = quat_normalize(np.asarray(orientation, dtype=np.float64).reshape(4))
        return Pose(
            (float(p[0]), float(p[1]), float(p[2])),
            (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
        )

    @staticmethod
    def from_matrix(T: ArrayLike) -> Pose:
        T = np.asarray(T, dtype=np.float64)
        return Pose.from_arrays(T[:3, 3], matrix_to_quat(T[:3, :3]))

    @property
    def position_array(self) -> FloatArray:
        return np.asarray(self.position, dtype=np.float64)

    @property
    def orientation_array(self) -> FloatArray:
        return np.asarray(self.orientation, dtype=np.float64)

    @property
    def rotation_matrix(self) -> FloatArray:
        return quat_to_matrix(self.orientation_array)

    def as_matrix(self) -> FloatArray:
        """4×4 homogeneous matrix ``T_parent_self``."""
        T = np.eye(4)
        T[:3, :3] = self.rotation_matrix
        T[:3, 3] = self.position_array
        return T

    def compose(self, other: Pose) -> Pose:
        """``self ∘ other``: ``other`` is expressed in this pose's frame."""
        return Pose.from_matrix(self.as_matrix() @ other.as_matrix())

    def inverse(self) -> Pose:
        return Pose.from_matrix(np.linalg.inv(self.as_matrix()))

    def transform_points(self, points: ArrayLike) -> FloatArray:
        """Map ``(N, 3)`` points from this pose's frame to its parent frame."""
        points = np.asarray(points, dtype=np.float64)
        return points @ self.rotation_matrix.T + self.position_array


def transform_points(T_a_b: ArrayLike, points_b: ArrayLike) -> FloatArray:
    """Apply a 4×4 transform to ``(N, 3)`` points."""
    T_a_b = np.asarray(T_a_b, dtype=np.float64)
    points_b = np.asarray(points_b, dtype=np.float64)
    return points_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def yaw_quat(yaw_rad: float) -> FloatArray:
    """Rotation about world z."""
    return quat_from_axis_angle([0.0, 0.0, 1.0], yaw_rad)
