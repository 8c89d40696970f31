"""How a catalog block rests: the orientations it stands still in on a flat table, and the pose
that rests it in one of its orientations on a surface point. Catalog knowledge, shared by the
scene generators (world side) and the executor's re-grasps and put-downs (robot side)."""

from __future__ import annotations

from functools import cache

import numpy as np
from numpy.typing import NDArray

from scl.core.geometry import Pose, matrix_to_quat
from scl.objects.catalog import FLAT_FACE_MIN_AREA_M2, ObjectClass, RestingOrientation, get_class


def table_orientations(shape: str) -> list[RestingOrientation]:
    """Resting orientations that stand still on a flat table: a flat face down, not a line
    (a lying cylinder rolls away at the slightest disturbance)."""
    cls = get_class(shape)
    return [r for r in cls.resting if cls.rested(r).bottom_area_m2 >= FLAT_FACE_MIN_AREA_M2]


@cache
def bottom_face_centroid(shape: str, resting_name: str) -> NDArray[np.float64]:
    """Centroid of the resting face in the rested frame (x, y, −bottom_offset)."""
    cls = get_class(shape)
    rest = next(r for r in cls.resting if r.name == resting_name)
    rested = cls.rested(rest)
    if len(rested.bottom_face_points):
        c = rested.bottom_face_points.mean(axis=0)
        return np.array([c[0], c[1], -rested.bottom_offset_m])
    return np.array([0.0, 0.0, -rested.bottom_offset_m])


def rot_z(angle_rad: float) -> NDArray[np.float64]:
    """The 3×3 rotation by ``angle_rad`` about z."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rested_pose(
    cls: ObjectClass,
    resting: RestingOrientation,
    yaw_rad: float,
    bottom_center_world: NDArray[np.float64],
    R_tilt: NDArray[np.float64] | None = None,
) -> Pose:
    """Pose that rests ``cls`` in ``resting`` with its resting-face centroid at the given point.

    Orientation: ``R_tilt · Rz(yaw) · R_rest`` (tilt defaults to none, i.e. a horizontal plane).
    """
    R_tilt = np.eye(3) if R_tilt is None else R_tilt
    R_world_rested = R_tilt @ rot_z(yaw_rad)
    R = R_world_rested @ resting.R_rest
    centroid_rested = bottom_face_centroid(cls.name, resting.name)
    position = bottom_center_world - R_world_rested @ centroid_rested
    return Pose.from_arrays(position, matrix_to_quat(R))
