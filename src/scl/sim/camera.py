"""The simulated RGB-D camera rig: pinhole models, PyBullet rendering, sensor noise, point clouds.

What it is for: every observation the pipeline perceives in simulation comes from here. A rig is a
tuple of :class:`~scl.core.observation.CameraView` (intrinsics ``K`` and extrinsics
``T_world_camera`` in the OpenCV camera frame: x right, y down, z forward). The PyBullet view and
projection matrices are *derived* from ``K`` and ``T_world_camera`` (never set up separately), so
renders and back-projection always agree.

Conventions used throughout:

- Pixel ``(u, v)`` is column ``u``, row ``v`` (row 0 at the top of the image); integer pixel
  coordinates are pixel *centres* (OpenCV convention), so a centred principal point of a
  ``W x H`` image is ``((W - 1) / 2, (H - 1) / 2)``.
- ``depth_m`` is metric depth along the camera z axis (not the length of the ray), float32,
  0 where the sensor has no reading.
- Instance masks hold scene object ids; everything else (table, plane, robot, nothing at all) is
  :data:`~scl.core.observation.BACKGROUND_ID`.

The default rig reproduces the reference release's cameras (see
``shared/reference/original-release-facts.md``, "Cameras"). PyBullet is imported only under
``scl.sim``; this module never touches PyBullet's global state except through the client id it is
given.
"""

from __future__ import annotations

import functools
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike, NDArray

from scl.core.gl_camera import (  # noqa: F401  (re-exported)
    DEPTH_BUFFER_MISS,
    FAR_M,
    GL_SAMPLE_OFFSET_PX,
    NEAR_M,
    TINY_SAMPLE_OFFSET_PX,
    camera_image,
    depth_buffer_to_metric,
    pybullet_projection_matrix,
    pybullet_view_matrix,
)
from scl.core.observation import BACKGROUND_ID, CameraFrame, CameraView, Observation, PointCloud
from scl.core.rig import (  # noqa: F401  (re-exported: the rig is the simulated cameras too)
    RIG_EYES_WORLD,
    RIG_RESOLUTION_PX,
    RIG_VFOV_DEG,
    SIDE_UP_WORLD,
    TOP_UP_WORLD,
    default_rig,
    intrinsics_from_fov,
    look_at,
)

_LOW_24_BITS = (1 << 24) - 1


# ----------------------------------------------------------------------------------------------
# Sensor noise (the pinhole models are in scl.core.gl_camera)
# ----------------------------------------------------------------------------------------------


class SensorNoise(Protocol):
    """What a noise model does to a clean render (:class:`DepthNoise`,
    :class:`scl.sim.sensors.StereoDepthNoise`)."""

    def apply_depth(
        self,
        depth_m: NDArray[np.floating],
        rng: np.random.Generator,
        K: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float32]: ...

    def apply_rgb(self, rgb: NDArray[np.uint8], rng: np.random.Generator) -> NDArray[np.uint8]: ...


@dataclass(frozen=True)
class DepthNoise:
    """An RGB-D sensor noise model, loosely that of an Intel RealSense D4xx at short range.

    Applied to a clean render in this order: invalidate pixels at depth discontinuities (computed
    on the clean depth), add depth-dependent Gaussian noise, drop a random share of pixels, add
    Gaussian colour noise. All randomness comes from the ``np.random.Generator`` passed in.
    """

    sigma_base_m: float = 0.0003
    """Constant part ``a`` of the depth noise standard deviation ``sigma(z) = a + b·z²`` (m)."""

    sigma_quadratic_per_m: float = 0.005
    """Quadratic coefficient ``b`` (1/m) of ``sigma(z) = a + b·z²`` (stereo error grows with z²).
    The defaults give sigma ≈ 0.75 mm at 0.3 m and ≈ 0.8 mm at the oblique cameras' 0.32 m."""

    dropout_fraction: float = 0.005
    """Share of pixels (0-1) that randomly lose their reading (depth set to 0)."""

    edge_jump_ratio: float = 0.03
    """A pixel and its 4-neighbour both lose their reading when their depths differ by more than
    this fraction of the nearer depth (a one-pixel band on each side of every silhouette, like a
    flying-pixel filter). 0 disables it."""

    rgb_sigma: float = 2.0
    """Standard deviation of additive Gaussian colour noise, in 8-bit intensity levels."""

    def __post_init__(self) -> None:
        for name in ("sigma_base_m", "sigma_quadratic_per_m", "edge_jump_ratio", "rgb_sigma"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"DepthNoise.{name} must be finite and >= 0, got {value}")
        if not 0.0 <= self.dropout_fraction <= 1.0:
            raise ValueError(
                f"DepthNoise.dropout_fraction must be in [0, 1], got {self.dropout_fraction}"
            )

    @staticmethod
    def default() -> DepthNoise:
        """The project's default noise model (the field defaults)."""
        return DepthNoise()

    def sigma_m(self, depth_m: ArrayLike) -> NDArray[np.float64]:
        """Depth noise standard deviation (m) at metric depth ``depth_m``."""
        z = np.asarray(depth_m, dtype=np.float64)
        return self.sigma_base_m + self.sigma_quadratic_per_m * z * z

    def edge_mask(self, depth_m: NDArray[np.floating]) -> NDArray[np.bool_]:
        """Pixels on either side of a depth discontinuity (only pairs of valid readings count)."""
        z = np.asarray(depth_m, dtype=np.float64)
        mask = np.zeros(z.shape, dtype=bool)
        if self.edge_jump_ratio <= 0.0:
            return mask
        for axis in (0, 1):
            a = z[:-1, :] if axis == 0 else z[:, :-1]
            b = z[1:, :] if axis == 0 else z[:, 1:]
            jump = (a > 0) & (b > 0) & (np.abs(a - b) > self.edge_jump_ratio * np.minimum(a, b))
            if axis == 0:
                mask[:-1, :] |= jump
                mask[1:, :] |= jump
            else:
                mask[:, :-1] |= jump
                mask[:, 1:] |= jump
        return mask

    def apply_depth(
        self,
        depth_m: NDArray[np.floating],
        rng: np.random.Generator,
        K: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float32]:
        """A noisy copy of a clean ``(H, W)`` depth image (m, 0 = no reading); ``K`` is not
        needed by this model (see :class:`scl.sim.sensors.StereoDepthNoise`)."""
        clean = np.asarray(depth_m, dtype=np.float64)
        valid = clean > 0.0
        edges = self.edge_mask(clean)
        noisy = clean + rng.standard_normal(clean.shape) * self.sigma_m(clean)
        dropped = rng.random(clean.shape) < self.dropout_fraction
        keep = valid & ~edges & ~dropped & (noisy > 0.0)
        return np.where(keep, noisy, 0.0).astype(np.float32)

    def apply_rgb(self, rgb: NDArray[np.uint8], rng: np.random.Generator) -> NDArray[np.uint8]:
        """A noisy copy of an ``(H, W, 3)`` uint8 colour image."""
        if self.rgb_sigma <= 0.0:
            return np.array(rgb, dtype=np.uint8, copy=True)
        noisy = rgb.astype(np.float64) + rng.standard_normal(rgb.shape) * self.rgb_sigma
        return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


# ----------------------------------------------------------------------------------------------
# Rendering
# ----------------------------------------------------------------------------------------------

_RENDERERS = {
    "tiny": (p.ER_TINY_RENDERER, TINY_SAMPLE_OFFSET_PX),
    "opengl": (p.ER_BULLET_HARDWARE_OPENGL, GL_SAMPLE_OFFSET_PX),
}


def _object_id_lookup(
    segmentation: NDArray[np.int64], body_to_object: Mapping[int, int]
) -> NDArray[np.int32]:
    """Scene object id per pixel from a PyBullet segmentation mask (body id in the low 24 bits)."""
    body = np.where(segmentation >= 0, segmentation & _LOW_24_BITS, -1)
    if not body_to_object:
        return np.full(segmentation.shape, BACKGROUND_ID, dtype=np.int32)
    max_body = max(int(b) for b in body_to_object)
    lut = np.full(max_body + 2, BACKGROUND_ID, dtype=np.int32)  # last slot: unmapped bodies
    for body_id, object_id in body_to_object.items():
        if int(body_id) >= 0:
            lut[int(body_id)] = int(object_id)
    index = np.where((body >= 0) & (body <= max_body), body, max_body + 1)
    return lut[index]


@dataclass(frozen=True)
class TablePlane:
    """The table top, drawn analytically into renders instead of rasterised.

    TinyRenderer spends ~75% of a 512 × 512 frame shading the table that fills most pixels; the
    table is the plane z = ``height_m``, so its depth along every pixel ray is known in closed
    form. Pixels where no body was hit get that depth (within the table's square extent and the
    far plane) and the flat colour TinyRenderer gives it (measured: (186, 176, 162) for the
    world's table colour under the default light), which is what rasterising it produced.
    """

    height_m: float = 0.0
    half_size_m: float = 1.0
    rgb: tuple[int, int, int] = (186, 176, 162)

    def composite(
        self,
        view: CameraView,
        rgb: NDArray[np.uint8],
        depth_m: NDArray[np.float32],
        hit: NDArray[np.bool_],
        far_m: float,
    ) -> None:
        """Fill the pixels not in ``hit`` with the table (in place)."""
        table_depth_m = self.depth_image(view, far_m)
        fill = ~hit & (table_depth_m > 0)
        depth_m[fill] = table_depth_m[fill]
        rgb[fill] = self.rgb

    def depth_image(self, view: CameraView, far_m: float) -> NDArray[np.float32]:
        """(H, W) depth of the table along every pixel ray, 0 where the ray misses it (cached
        per view: the rig does not move)."""
        key = (
            view.width,
            view.height,
            view.K.tobytes(),
            view.T_world_camera.tobytes(),
            self.height_m,
            self.half_size_m,
            far_m,
        )
        return _table_depth_image(key)


@functools.lru_cache(maxsize=64)
def _table_depth_image(key: tuple) -> NDArray[np.float32]:
    width, height, K_bytes, T_bytes, table_z_m, half_size_m, far_m = key
    K = np.frombuffer(K_bytes, dtype=np.float64).reshape(3, 3)
    T_world_camera = np.frombuffer(T_bytes, dtype=np.float64).reshape(4, 4)
    v, u = np.mgrid[0:height, 0:width]
    pixels = np.stack([u, v, np.ones_like(u)], axis=-1).reshape(-1, 3).astype(np.float64)
    rays_world = pixels @ np.linalg.inv(K).T @ T_world_camera[:3, :3].T
    eye = T_world_camera[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (table_z_m - eye[2]) / rays_world[:, 2]  # = camera-frame depth (rays have z = 1)
    xy = eye[:2] + t[:, None] * rays_world[:, :2]
    ok = (t > 0) & (t < far_m) & np.all(np.abs(xy) <= half_size_m, axis=1)
    depth = np.where(ok, t, 0.0).astype(np.float32).reshape(height, width)
    depth.setflags(write=False)
    return depth


def render_frame(
    client_id: int,
    view: CameraView,
    body_to_object: Mapping[int, int],
    *,
    renderer: str = "tiny",
    rng: np.random.Generator | None = None,
    noise: SensorNoise | None = None,
    near_m: float = NEAR_M,
    far_m: float = FAR_M,
    table: TablePlane | None = None,
) -> CameraFrame:
    """Render one RGB-D frame of PyBullet client ``client_id`` as seen by ``view``.

    ``body_to_object`` maps PyBullet body unique ids to scene object ids; pixels of any other body
    (plane, table, robot) or of nothing become ``BACKGROUND_ID``. ``renderer`` is ``"tiny"``
    (CPU TinyRenderer, headless, the default; verified to match ``K`` exactly) or ``"opengl"``
    (hardware OpenGL: needs a GUI connection or PyBullet's eglRenderer plugin loaded; assumed to
    sample pixel centres like any GL rasteriser, not verified here — in a plain DIRECT client
    PyBullet silently falls back to TinyRenderer, which then sits half a pixel off, so a warning is
    issued there). ``noise`` (with its ``rng``) perturbs depth and colour; ``None`` renders
    noise-free. The instance mask is always the renderer's ground truth (pixels that lose their
    depth reading keep their label).
    """
    if renderer not in _RENDERERS:
        raise ValueError(f"unknown renderer {renderer!r}; use one of {sorted(_RENDERERS)}")
    if noise is not None and rng is None:
        raise ValueError("render_frame: a noise model needs an explicit rng (np.random.Generator)")
    if not p.isConnected(physicsClientId=client_id):
        raise ValueError(f"render_frame: PyBullet client {client_id} is not connected")
    if renderer == "opengl":
        method = p.getConnectionInfo(physicsClientId=client_id).get("connectionMethod")
        if method == p.DIRECT:
            warnings.warn(
                "render_frame(renderer='opengl') on a DIRECT client: unless the eglRenderer "
                "plugin is loaded, PyBullet renders with TinyRenderer and the images sit half a "
                "pixel off K; use renderer='tiny' there",
                RuntimeWarning,
                stacklevel=2,
            )
    renderer_flag, sample_offset_px = _RENDERERS[renderer]
    rgb, depth_m, segmentation = camera_image(
        client_id,
        view,
        renderer=renderer_flag,
        sample_offset_px=sample_offset_px,
        near_m=near_m,
        far_m=far_m,
        flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
    )
    depth_m[segmentation < 0] = 0.0
    if table is not None:
        table.composite(view, rgb, depth_m, segmentation >= 0, far_m)
    instance_ids = _object_id_lookup(segmentation, body_to_object)
    if noise is not None:
        assert rng is not None
        depth_m = noise.apply_depth(depth_m, rng, view.K)
        rgb = noise.apply_rgb(rgb, rng)
    return CameraFrame(view=view, rgb=rgb, depth_m=depth_m, instance_ids=instance_ids)


def render_observation(
    client_id: int,
    views: Sequence[CameraView],
    body_to_object: Mapping[int, int],
    *,
    rng: np.random.Generator | None = None,
    noise: SensorNoise | None = None,
    renderer: str = "tiny",
    table: TablePlane | None = None,
) -> Observation:
    """Render every view in ``views`` (see :func:`render_frame`); the noise of all frames is drawn
    from the one ``rng``, in view order."""
    return Observation(
        frames=tuple(
            render_frame(
                client_id,
                view,
                body_to_object,
                renderer=renderer,
                rng=rng,
                noise=noise,
                table=table,
            )
            for view in views
        )
    )


# ----------------------------------------------------------------------------------------------
# Point clouds
# ----------------------------------------------------------------------------------------------


def frame_to_points(
    frame: CameraFrame,
) -> tuple[NDArray[np.float32], NDArray[np.uint8], NDArray[np.int32] | None]:
    """Back-project the valid depth pixels of ``frame`` to world-frame points.

    Returns ``(points_world (M, 3) float32 m, colors (M, 3) uint8, object_ids (M,) int32 or
    None)``, in row-major pixel order; ``object_ids`` is ``None`` when the frame has no instance
    mask.
    """
    depth_m = np.asarray(frame.depth_m)
    valid = np.isfinite(depth_m) & (depth_m > 0.0)
    v, u = np.nonzero(valid)
    z = depth_m[v, u].astype(np.float64)
    pixels = np.stack([u.astype(np.float64), v.astype(np.float64), np.ones_like(z)], axis=1)
    rays_camera = pixels @ np.linalg.inv(np.asarray(frame.view.K, dtype=np.float64)).T
    points_camera = rays_camera * (z / rays_camera[:, 2])[:, None]
    T = np.asarray(frame.view.T_world_camera, dtype=np.float64)
    points_world = points_camera @ T[:3, :3].T + T[:3, 3]
    colors = np.asarray(frame.rgb, dtype=np.uint8)[v, u]
    object_ids = None
    if frame.instance_ids is not None:
        object_ids = np.asarray(frame.instance_ids, dtype=np.int32)[v, u]
    return points_world.astype(np.float32), colors, object_ids


def _first_per_voxel(points_world: NDArray[np.float32], voxel_m: float) -> NDArray[np.intp]:
    """Indices (ascending) of the first point in each ``voxel_m`` grid cell."""
    cells = np.floor(points_world.astype(np.float64) / voxel_m).astype(np.int64)
    cells -= cells.min(axis=0)
    span = int(cells.max()) + 1 if len(cells) else 1
    if span < (1 << 21):  # pack three 21-bit cell indices into one int64 key
        keys = (cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2]
        _, first = np.unique(keys, return_index=True)
    else:
        _, first = np.unique(cells, axis=0, return_index=True)
    return np.sort(first)


def observation_to_cloud(
    obs: Observation,
    object_classes: Mapping[int, int] | None = None,
    *,
    drop_table: bool = True,
    table_z_m: float = 0.0015,
    dedup_voxel_m: float | None = 1e-4,
    workspace_world: tuple[ArrayLike, ArrayLike] | None = None,
) -> PointCloud:
    """Merge all frames of ``obs`` into one world-frame point cloud.

    - ``drop_table``: drop points with ``z < table_z_m`` (m) — the table top is z = 0, so this
      also drops the lowest ``table_z_m`` of every object's sides.
    - ``workspace_world``: optional ``(lower_xyz, upper_xyz)`` box (m, world frame, inclusive);
      points outside it are dropped.
    - ``dedup_voxel_m``: keep only the first point (in frame order) of each cell of a grid of this
      pitch (m); ``None`` or 0 keeps every point.

    ``object_ids`` are set when every frame has an instance mask (simulation), else ``None``.
    ``class_ids`` map object ids through ``object_classes`` (object id → catalog class index;
    -1 for background and unknown ids); ``None`` when ``object_classes`` or the object ids are.
    """
    parts = [frame_to_points(frame) for frame in obs.frames]
    if parts:
        points_world = np.concatenate([part[0] for part in parts], axis=0)
        colors = np.concatenate([part[1] for part in parts], axis=0)
    else:
        points_world = np.zeros((0, 3), dtype=np.float32)
        colors = np.zeros((0, 3), dtype=np.uint8)
    object_ids: NDArray[np.int32] | None = None
    if parts and all(part[2] is not None for part in parts):
        object_ids = np.concatenate([part[2] for part in parts if part[2] is not None])

    keep = np.ones(len(points_world), dtype=bool)
    if drop_table:
        keep &= points_world[:, 2] >= table_z_m
    if workspace_world is not None:
        lower = np.asarray(workspace_world[0], dtype=np.float64).reshape(3)
        upper = np.asarray(workspace_world[1], dtype=np.float64).reshape(3)
        keep &= np.all((points_world >= lower) & (points_world <= upper), axis=1)
    index = np.nonzero(keep)[0]
    if dedup_voxel_m and len(index):
        index = index[_first_per_voxel(points_world[index], float(dedup_voxel_m))]

    points_world = points_world[index]
    colors = colors[index]
    class_ids: NDArray[np.int32] | None = None
    if object_ids is not None:
        object_ids = object_ids[index]
        if object_classes is not None:
            unique_ids, inverse = np.unique(object_ids, return_inverse=True)
            unique_classes = np.array(
                [
                    -1 if int(i) == BACKGROUND_ID else int(object_classes.get(int(i), -1))
                    for i in unique_ids
                ],
                dtype=np.int32,
            )
            class_ids = unique_classes[inverse.reshape(-1)]
    return PointCloud(
        points_world=points_world, colors=colors, object_ids=object_ids, class_ids=class_ids
    )
