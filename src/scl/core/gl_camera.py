"""The pinhole camera in PyBullet's (OpenGL's) terms, shared by both sides of the boundary.

The simulated rig renders what the cameras see (``scl.sim.camera``); the robot renders what it
expects them to see (``scl.execution.expected_view``). Both derive PyBullet's view and
projection matrices from the same intrinsics ``K`` and extrinsics ``T_world_camera`` (OpenCV
frame: x right, y down, z forward) here, so a render and a back-projection always agree. Pure
numpy: nothing here talks to PyBullet.
"""

from __future__ import annotations

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike, NDArray

from scl.core.observation import CameraView

NEAR_M = 0.01
"""Near clipping distance (m) used when rendering."""

FAR_M = 3.0
"""Far clipping distance (m) used when rendering."""

DEPTH_BUFFER_MISS = 0.9999
"""Depth-buffer values at or above this count as "nothing hit" (≈ 2.91 m with the defaults)."""


GL_SAMPLE_OFFSET_PX = (0.5, 0.5)
"""Where standard OpenGL rasterisation samples pixel ``(u, v)``: at its centre."""

TINY_SAMPLE_OFFSET_PX = (0.0, 1.0)
"""Where PyBullet's TinyRenderer samples pixel ``(u, v)`` (top-down image coordinates): at the
integer corners of its bottom-up framebuffer, i.e. half a pixel left of and half a pixel below the
pixel centre. Measured, not documented upstream: with the OpenGL (0.5, 0.5) offset, back-projected
points of a rendered box sit up to a pixel's footprint off its faces; with this one they sit on
them to float precision. :func:`render_frame` compensates, so rendered images match ``K``
exactly."""

_GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])
"""OpenCV camera frame (x right, y down, z forward) → OpenGL eye frame (x right, y up, z back)."""


def pybullet_view_matrix(T_world_camera: ArrayLike) -> tuple[float, ...]:
    """PyBullet/OpenGL view matrix (16 floats, column-major) of an OpenCV-frame camera pose."""
    T = np.asarray(T_world_camera, dtype=np.float64).reshape(4, 4)
    R = T[:3, :3]
    T_camera_world = np.eye(4)
    T_camera_world[:3, :3] = R.T
    T_camera_world[:3, 3] = -R.T @ T[:3, 3]
    view = _GL_FROM_CV @ T_camera_world
    return tuple(float(x) for x in view.flatten(order="F"))


def pybullet_projection_matrix(
    K: ArrayLike,
    width: int,
    height: int,
    near_m: float = NEAR_M,
    far_m: float = FAR_M,
    *,
    sample_offset_px: tuple[float, float] = GL_SAMPLE_OFFSET_PX,
) -> tuple[float, ...]:
    """PyBullet/OpenGL projection matrix (16 floats, column-major) that renders exactly the
    pinhole model ``K`` (zero skew) into a ``width x height`` image, clipping at
    ``near_m``/``far_m``.

    ``sample_offset_px`` says where the rasteriser samples pixel ``(u, v)``: at continuous
    top-down image coordinates ``(u + sx, v + sy)`` with (0, 0) the image's top-left corner. With
    the OpenGL default (0.5, 0.5) and a centred principal point the matrix equals PyBullet's
    ``computeProjectionMatrixFOV(vfov, W/H, near, far)``; see :data:`TINY_SAMPLE_OFFSET_PX`.
    """
    K = np.asarray(K, dtype=np.float64).reshape(3, 3)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    sx, sy = sample_offset_px
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * fx / width
    P[0, 2] = 1.0 - 2.0 * (cx + sx) / width
    P[1, 1] = 2.0 * fy / height
    P[1, 2] = 2.0 * (cy + sy) / height - 1.0
    P[2, 2] = -(far_m + near_m) / (far_m - near_m)
    P[2, 3] = -2.0 * far_m * near_m / (far_m - near_m)
    P[3, 2] = -1.0
    return tuple(float(x) for x in P.flatten(order="F"))


def depth_buffer_to_metric(
    depth_buffer: ArrayLike, near_m: float = NEAR_M, far_m: float = FAR_M
) -> NDArray[np.float32]:
    """Metric depth (m, along the camera z axis) of an OpenGL depth buffer in [0, 1].

    ``z = far·near / (far - (far - near)·d)``; buffer values ``≥ DEPTH_BUFFER_MISS`` (nothing hit,
    or beyond the far plane) become 0, meaning "no reading".
    """
    d = np.asarray(depth_buffer, dtype=np.float64)
    z = far_m * near_m / (far_m - (far_m - near_m) * d)
    miss = ~np.isfinite(d) | (d >= DEPTH_BUFFER_MISS) | (d < 0.0)
    return np.where(miss, 0.0, z).astype(np.float32)


def camera_image(
    client_id: int,
    view: CameraView,
    *,
    renderer: int,
    sample_offset_px: tuple[float, float],
    near_m: float = NEAR_M,
    far_m: float = FAR_M,
    flags: int = 0,
) -> tuple[NDArray[np.uint8], NDArray[np.float32], NDArray[np.int64]]:
    """RGB (H, W, 3), metric depth (H, W; 0 where nothing is hit) and PyBullet's segmentation
    (H, W; body ids, or with ``flags`` body and link; negative: nothing) of PyBullet client
    ``client_id`` seen by ``view``, with ``renderer`` (a PyBullet renderer flag) sampling
    pixels at ``sample_offset_px`` (see :func:`pybullet_projection_matrix`)."""
    width, height = int(view.width), int(view.height)
    projection = pybullet_projection_matrix(
        view.K, width, height, near_m, far_m, sample_offset_px=sample_offset_px
    )
    _, _, rgba, depth_buffer, segmentation = p.getCameraImage(
        width,
        height,
        viewMatrix=pybullet_view_matrix(view.T_world_camera),
        projectionMatrix=projection,
        renderer=renderer,
        flags=flags,
        physicsClientId=client_id,
    )
    # PyBullet returns numpy arrays or flat tuples depending on how it was built.
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()
    depth_m = depth_buffer_to_metric(
        np.asarray(depth_buffer, dtype=np.float64).reshape(height, width), near_m, far_m
    )
    return rgb, depth_m, np.asarray(segmentation, dtype=np.int64).reshape(height, width)
