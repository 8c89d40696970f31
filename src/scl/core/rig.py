"""The cameras' calibration as the robot knows it: pinhole models and the project's rig.

A rig is a tuple of :class:`~scl.core.observation.CameraView` (intrinsics ``K`` and extrinsics
``T_world_camera`` in the OpenCV camera frame: x right, y down, z forward). Both sides of the
robot/world boundary use it: the simulator renders through it (:mod:`scl.sim.camera`), and the
robot back-projects and aims its looks with it, as a real cell's calibration file gives it.
The default rig reproduces the reference release's cameras (see
``shared/reference/original-release-facts.md``, "Cameras").
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from scl.core.observation import CameraView

RIG_EYES_WORLD: tuple[tuple[float, float, float], ...] = (
    (0.15, 0.15, 0.20),
    (0.15, -0.15, 0.20),
    (0.0, 0.0, 0.30),
)
"""Camera positions (m, world frame) of the default rig, relative to its centre on the table."""
RIG_RESOLUTION_PX = 512
"""Default image width and height (pixels) of each rig camera."""
RIG_VFOV_DEG = 70.25
"""Vertical field of view (degrees) of each rig camera."""
SIDE_UP_WORLD = (0.0, 0.0, 1.0)
"""Up vector of the two oblique rig cameras: world +z."""
TOP_UP_WORLD = (1.0, 0.0, 0.0)
"""Up vector of the straight-down rig camera: world +x (world +z would be degenerate there).

With it, the top image shows world +x towards the top of the image and world -y towards the right
(the view of someone standing at the robot's side, -x, looking across the table from above)."""


def intrinsics_from_fov(width: int, height: int, vfov_deg: float) -> NDArray[np.float64]:
    """3x3 pinhole matrix ``K`` of a camera with square pixels and a centred principal point.

    ``vfov_deg`` is the full vertical field of view; the horizontal one follows from the aspect
    ratio, as in OpenGL/PyBullet's ``computeProjectionMatrixFOV``.
    """
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    if not 0.0 < vfov_deg < 180.0:
        raise ValueError(f"vertical field of view must be in (0, 180) degrees, got {vfov_deg}")
    f_px = 0.5 * height / math.tan(math.radians(vfov_deg) / 2.0)
    return np.array(
        [[f_px, 0.0, (width - 1) / 2.0], [0.0, f_px, (height - 1) / 2.0], [0.0, 0.0, 1.0]],
        dtype=np.float64,
    )


def look_at(eye_world: ArrayLike, target_world: ArrayLike, up_world: ArrayLike) -> NDArray:
    """``T_world_camera`` (4x4, OpenCV camera frame) of a camera at ``eye_world`` looking at
    ``target_world``, rolled so that ``up_world`` points towards the top of the image."""
    eye = np.asarray(eye_world, dtype=np.float64).reshape(3)
    forward = np.asarray(target_world, dtype=np.float64).reshape(3) - eye
    norm = np.linalg.norm(forward)
    if norm < 1e-12:
        raise ValueError("camera eye and look-at point coincide")
    forward /= norm
    right = np.cross(forward, np.asarray(up_world, dtype=np.float64).reshape(3))
    norm = np.linalg.norm(right)
    if norm < 1e-9:
        raise ValueError("camera up vector is parallel to the viewing direction")
    right /= norm
    down = np.cross(forward, right)
    T_world_camera = np.eye(4)
    T_world_camera[:3, 0] = right
    T_world_camera[:3, 1] = down
    T_world_camera[:3, 2] = forward
    T_world_camera[:3, 3] = eye
    return T_world_camera


def default_rig(
    center_xy: tuple[float, float] = (0.0, 0.0),
    *,
    resolution: int = RIG_RESOLUTION_PX,
) -> tuple[CameraView, ...]:
    """The project's three cameras (names ``camera_0`` … ``camera_2``), all aimed at the rig centre.

    ``center_xy`` (m) shifts the whole rig — eyes and look-at point — over the table, e.g. to
    observe the robot's staging area with the same intrinsics. ``resolution`` (pixels, square
    images) changes the image size but keeps the field of view, so smaller images (e.g. 256 for
    fast tests) see the same scene more coarsely.
    """
    cx, cy = float(center_xy[0]), float(center_xy[1])
    target = np.array([cx, cy, 0.0])
    K = intrinsics_from_fov(resolution, resolution, RIG_VFOV_DEG)
    views = []
    for k, eye in enumerate(RIG_EYES_WORLD):
        eye_world = np.asarray(eye) + np.array([cx, cy, 0.0])
        straight_down = abs(eye[0]) < 1e-12 and abs(eye[1]) < 1e-12
        up = TOP_UP_WORLD if straight_down else SIDE_UP_WORLD
        views.append(
            CameraView(
                name=f"camera_{k}",
                width=resolution,
                height=resolution,
                K=K.copy(),
                T_world_camera=look_at(eye_world, target, up),
            )
        )
    return tuple(views)
