"""Multi-camera fusion: RGB-D frames → one filtered, voxel-downsampled world-frame cloud.

Steps, in order (all in the world frame, metres):

1. **Validation** of every frame (image sizes against the view, finite intrinsics/extrinsics);
   NaN/inf depth counts as "no reading" and is reported with a warning.
2. **Back-projection** of valid pixels (OpenCV pinhole, ``T_world_camera``), keeping for every
   point the unit direction towards the camera that saw it (used later for visibility checks).
3. **Table removal** with the *known* table plane z = 0 (CONTRACT.md §1) as a prior, refined
   locally: a plane is fitted robustly (Tukey-weighted least squares) to the points within
   ``table_search_m`` of z = 0, and points closer than ``k·σ`` (σ from the fit's residuals, clipped
   to [``table_min_tolerance_m``, ``table_max_tolerance_m``]) above it are dropped.
   Why not a free RANSAC plane: extrinsics are known and the contract fixes the table, so a
   global search could only go wrong (a block structure has many coplanar top faces at one
   level); the local refit still absorbs a few millimetres of calibration offset or tilt in real
   captures, and the measured residual sets a noise-aware threshold.
4. **Voxel downsampling** (``voxel_m`` grid): one point per occupied cell at the mean of its
   points (which also averages depth noise), mean view direction, majority instance label.
5. **Outlier removal**: a radius filter drops points with fewer than ``radius_min_neighbors``
   others within ``radius_m`` (isolated survivors of the table's noise tail: with ~10⁵ table
   pixels even a 4σ threshold lets a few dozen through, scattered and alone), then statistical
   outlier removal drops points whose mean distance to their ``sor_neighbors`` nearest
   neighbours exceeds the cloud's mean of that statistic by ``sor_std_ratio`` standard
   deviations.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from scl.core.observation import BACKGROUND_ID, CameraFrame, Observation
from scl.perception.errors import PerceptionError


@dataclass(frozen=True)
class FusionConfig:
    """Knobs of :func:`fuse_observation` (lengths in metres).

    Attributes:
        voxel_m: voxel grid pitch of the output cloud.
        max_range_m: depth readings beyond this are ignored.
        workspace_radius_m: points farther than this (horizontally) from the rig centre — where
            the cameras' optical axes meet the table, averaged — are dropped; ``None`` keeps all.
        max_height_m: points higher than this above the table are dropped.
        table_search_m: half-width of the band around z = 0 used to refit the table plane.
        table_sigma_factor: points within this many residual standard deviations above the
            refitted plane are table.
        table_min_tolerance_m, table_max_tolerance_m: clip of that threshold.
        radius_m, radius_min_neighbors: the radius filter (0 neighbours disables it).
        sor_neighbors: neighbours of the statistical outlier filter (0 disables it).
        sor_std_ratio: its threshold in standard deviations.
    """

    voxel_m: float = 0.002
    max_range_m: float = 2.0
    workspace_radius_m: float | None = 0.4
    max_height_m: float = 0.5
    table_search_m: float = 0.006
    table_sigma_factor: float = 4.0
    table_min_tolerance_m: float = 0.0015
    table_max_tolerance_m: float = 0.005
    radius_m: float = 0.006
    radius_min_neighbors: int = 4
    sor_neighbors: int = 8
    sor_std_ratio: float = 2.5

    def __post_init__(self) -> None:
        if not self.voxel_m > 0:
            raise ValueError(f"FusionConfig.voxel_m must be > 0, got {self.voxel_m}")
        if self.table_min_tolerance_m > self.table_max_tolerance_m:
            raise ValueError("FusionConfig: table_min_tolerance_m > table_max_tolerance_m")


@dataclass(frozen=True)
class TablePlane:
    """The refitted table plane ``z = a·x + b·y + c`` and its noise.

    ``residual_sigma_m``: robust (MAD) standard deviation of the table points about it;
    ``threshold_m``: height above it below which points count as table; ``fitted``: False when
    too few table points were seen and the prior z = 0 was used as is.
    """

    a: float
    b: float
    c: float
    residual_sigma_m: float
    threshold_m: float
    fitted: bool

    def height_m(self, points_world: NDArray[np.float64]) -> NDArray[np.float64]:
        """Signed height (m) of points above the plane (vertical distance, tilts are tiny)."""
        return points_world[:, 2] - (self.a * points_world[:, 0] + self.b * points_world[:, 1])


@dataclass(frozen=True)
class FusedCloud:
    """The output of fusion: a voxelised object cloud in the world frame.

    Shapes: ``points_world`` (N, 3) float64 m; ``view_dirs_world`` (N, 3) unit vectors from each
    point towards the camera(s) that saw it; ``colors`` (N, 3) uint8; ``support`` (N,) raw
    points per voxel; ``object_ids`` (N,) int32 majority simulator instance id (``None`` for real
    captures). ``rig_center_world`` (3,) is where the cameras look; ``stats`` holds counts and
    per-step seconds.
    """

    points_world: NDArray[np.float64]
    view_dirs_world: NDArray[np.float64]
    colors: NDArray[np.uint8]
    support: NDArray[np.int32]
    object_ids: NDArray[np.int32] | None
    table: TablePlane
    rig_center_world: NDArray[np.float64]
    stats: dict[str, float] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.points_world.shape[0])

    def select(self, index: NDArray[np.intp] | NDArray[np.bool_]) -> FusedCloud:
        """The cloud restricted to ``index`` (labels kept aligned)."""
        return FusedCloud(
            self.points_world[index],
            self.view_dirs_world[index],
            self.colors[index],
            self.support[index],
            None if self.object_ids is None else self.object_ids[index],
            self.table,
            self.rig_center_world,
            dict(self.stats),
        )


# ----------------------------------------------------------------------------------------------
# Validation and back-projection
# ----------------------------------------------------------------------------------------------


def validate_observation(obs: Observation) -> int:
    """Check every frame's shapes and camera numbers; returns the count of NaN/inf depths.

    Raises :class:`PerceptionError` (one line, naming the camera) on an empty observation,
    images whose size differs from the view, non-finite or degenerate ``K`` / ``T_world_camera``.
    """
    if not isinstance(obs, Observation) or not obs.frames:
        raise PerceptionError("observation has no camera frames")
    non_finite = 0
    for frame in obs.frames:
        view = frame.view
        name = view.name
        h, w = int(view.height), int(view.width)
        depth = np.asarray(frame.depth_m)
        if depth.shape != (h, w):
            raise PerceptionError(
                f"{name}: depth image is {depth.shape}, but the view is {w}x{h} (expected "
                f"({h}, {w}))"
            )
        rgb = np.asarray(frame.rgb)
        if rgb.shape != (h, w, 3):
            raise PerceptionError(f"{name}: colour image is {rgb.shape}, expected ({h}, {w}, 3)")
        if frame.instance_ids is not None and np.asarray(frame.instance_ids).shape != (h, w):
            raise PerceptionError(f"{name}: instance mask shape differs from the {w}x{h} view")
        K = np.asarray(view.K, dtype=np.float64)
        T = np.asarray(view.T_world_camera, dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise PerceptionError(f"{name}: intrinsics K must be a finite 3x3 with fx, fy > 0")
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise PerceptionError(f"{name}: T_world_camera must be a finite 4x4 matrix")
        R = T[:3, :3]
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or abs(np.linalg.det(R) - 1.0) > 1e-4:
            raise PerceptionError(f"{name}: T_world_camera rotation is not a proper rotation")
        non_finite += int(np.count_nonzero(~np.isfinite(depth)))
        if np.any(depth[np.isfinite(depth)] < 0):
            raise PerceptionError(f"{name}: negative depth readings")
    return non_finite


@dataclass(frozen=True)
class _FramePoints:
    points_world: NDArray[np.float64]
    view_dirs_world: NDArray[np.float64]
    colors: NDArray[np.uint8]
    object_ids: NDArray[np.int32] | None


class _FrameRays:
    """Valid pixels of one frame and their world height, computed without full back-projection
    (the world z of a pixel's ray is separable in u and v), so that most table pixels never have
    to be back-projected."""

    def __init__(self, frame: CameraFrame, max_range_m: float) -> None:
        self.frame = frame
        depth = np.asarray(frame.depth_m, dtype=np.float64)
        valid = np.isfinite(depth) & (depth > 0.0) & (depth <= max_range_m)
        self.v, self.u = np.nonzero(valid)
        self.z = depth[self.v, self.u]
        K = np.asarray(frame.view.K, dtype=np.float64)
        self.fx, self.fy, self.cx, self.cy, self.skew = K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]
        self.T = np.asarray(frame.view.T_world_camera, dtype=np.float64)
        R = self.T[:3, :3]
        h, w = depth.shape
        y_n = (np.arange(h) - self.cy) / self.fy
        x_n_u = (np.arange(w) - self.cx) / self.fx
        # z_world = t_z + depth * (R20 * x_n + R21 * y_n + R22), x_n = x_n_u - skew * y_n / fx.
        row_term = (R[2, 1] - R[2, 0] * self.skew / self.fx) * y_n + R[2, 2]
        self.z_world = self.T[2, 3] + self.z * (R[2, 0] * x_n_u[self.u] + row_term[self.v])

    def points(self, index: NDArray[np.intp]) -> _FramePoints:
        """Back-project the selected valid pixels."""
        v, u, z = self.v[index], self.u[index], self.z[index]
        y_cam = (v - self.cy) / self.fy
        x_cam = (u - self.cx - self.skew * y_cam) / self.fx
        points_camera = np.stack([x_cam * z, y_cam * z, z], axis=1)
        points_world = points_camera @ self.T[:3, :3].T + self.T[:3, 3]
        to_camera = self.T[:3, 3] - points_world
        to_camera /= np.linalg.norm(to_camera, axis=1, keepdims=True)
        colors = np.asarray(self.frame.rgb, dtype=np.uint8)[v, u]
        ids = None
        if self.frame.instance_ids is not None:
            ids = np.asarray(self.frame.instance_ids, dtype=np.int32)[v, u]
        return _FramePoints(points_world, to_camera, colors, ids)


def _band_points(rays: _FrameRays, band_m: float, max_points: int) -> NDArray[np.float64]:
    band = np.flatnonzero(np.abs(rays.z_world) < band_m)
    return rays.points(band[:: max(1, len(band) // max_points)]).points_world


def table_band_points(
    frame: CameraFrame, band_m: float, max_points: int, max_range_m: float = 2.0
) -> NDArray[np.float64]:
    """World points (m) of one frame's pixels whose ray meets the world within ``band_m`` of
    z = 0 (where the table is): a regular stride of them, about ``max_points`` or fewer
    (deterministic). What the table plane is fitted on."""
    return _band_points(_FrameRays(frame, max_range_m), band_m, max_points)


def backproject_frame(frame: CameraFrame, max_range_m: float) -> _FramePoints:
    """World points (m) of the frame's valid depth pixels, with unit directions to the camera."""
    rays = _FrameRays(frame, max_range_m)
    return rays.points(np.arange(len(rays.z)))


def rig_center(obs: Observation) -> NDArray[np.float64]:
    """Where the cameras look: the mean intersection of their optical axes with z = 0 (cameras
    looking away from the table contribute the point 0.3 m ahead of them instead)."""
    centers = []
    for frame in obs.frames:
        T = np.asarray(frame.view.T_world_camera, dtype=np.float64)
        eye, forward = T[:3, 3], T[:3, 2]
        t = -eye[2] / forward[2] if forward[2] < -1e-6 else 0.3
        centers.append(eye + t * forward)
    c = np.mean(centers, axis=0)
    c[2] = 0.0
    return c


# ----------------------------------------------------------------------------------------------
# Table, voxels, outliers
# ----------------------------------------------------------------------------------------------


def fit_table_plane(points_world: NDArray[np.float64], config: FusionConfig) -> TablePlane:
    """Refit the table plane near its known position z = 0 (see the module docstring)."""
    band = np.abs(points_world[:, 2]) < config.table_search_m
    candidates = points_world[band]
    if len(candidates) > 40000:  # a regular stride keeps it deterministic and fast
        candidates = candidates[:: len(candidates) // 40000 + 1]
    default_sigma = config.table_min_tolerance_m / config.table_sigma_factor
    if len(candidates) < 200:
        thr = float(
            np.clip(
                config.table_sigma_factor * default_sigma,
                config.table_min_tolerance_m,
                config.table_max_tolerance_m,
            )
        )
        return TablePlane(0.0, 0.0, 0.0, default_sigma, thr, False)
    A = np.column_stack([candidates[:, 0], candidates[:, 1], np.ones(len(candidates))])
    zs = candidates[:, 2]
    coef = np.zeros(3)
    weights = np.ones(len(zs))
    sigma = default_sigma
    for _ in range(6):
        r = zs - A @ coef
        sigma = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), 1e-5)
        u = r / (4.685 * sigma)
        weights = np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)
        sw = np.sqrt(weights)
        coef, *_ = np.linalg.lstsq(A * sw[:, None], zs * sw, rcond=None)
    thr = float(
        np.clip(
            config.table_sigma_factor * sigma,
            config.table_min_tolerance_m,
            config.table_max_tolerance_m,
        )
    )
    return TablePlane(float(coef[0]), float(coef[1]), float(coef[2]), sigma, thr, True)


def voxel_downsample(
    points_world: NDArray[np.float64],
    view_dirs_world: NDArray[np.float64],
    colors: NDArray[np.uint8],
    object_ids: NDArray[np.int32] | None,
    voxel_m: float,
) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray | None]:
    """Mean point, mean view direction, mean colour, point count and majority label per voxel.

    Voxels are returned in ascending key order (deterministic)."""
    if len(points_world) == 0:
        empty_ids = None if object_ids is None else np.zeros(0, dtype=np.int32)
        return (
            np.zeros((0, 3)),
            np.zeros((0, 3)),
            np.zeros((0, 3), dtype=np.uint8),
            np.zeros(0, dtype=np.int32),
            empty_ids,
        )
    cells = np.floor(points_world / voxel_m).astype(np.int64)
    cells -= cells.min(axis=0)
    dims = cells.max(axis=0) + 1
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    m = len(counts)

    def mean_of(values: NDArray) -> NDArray:
        out = np.empty((m, values.shape[1]))
        for k in range(values.shape[1]):
            out[:, k] = np.bincount(inverse, weights=values[:, k], minlength=m)
        return out / counts[:, None]

    pts = mean_of(points_world)
    dirs = mean_of(view_dirs_world)
    dirs /= np.maximum(np.linalg.norm(dirs, axis=1, keepdims=True), 1e-12)
    cols = np.clip(np.rint(mean_of(colors.astype(np.float64))), 0, 255).astype(np.uint8)
    ids = None
    if object_ids is not None:
        labels = object_ids.astype(np.int64) - BACKGROUND_ID  # >= 0
        n_labels = int(labels.max()) + 1
        pair = inverse.astype(np.int64) * n_labels + labels
        upair, pair_counts = np.unique(pair, return_counts=True)
        voxel_of = upair // n_labels
        # Sort by voxel, then by count descending: the first entry per voxel is the majority.
        order = np.lexsort((-pair_counts, voxel_of))
        first = np.ones(len(order), dtype=bool)
        first[1:] = voxel_of[order][1:] != voxel_of[order][:-1]
        chosen = order[first]
        ids = (upair[chosen] % n_labels + BACKGROUND_ID).astype(np.int32)
    return pts, dirs, cols, counts.astype(np.int32), ids


def statistical_outliers(
    points_world: NDArray[np.float64],
    neighbors: int,
    std_ratio: float,
    radius_m: float = 0.0,
    radius_min_neighbors: int = 0,
) -> NDArray[np.bool_]:
    """Boolean mask of the points to *keep* (see the module docstring, step 5)."""
    n = len(points_world)
    keep = np.ones(n, dtype=bool)
    if n == 0:
        return keep
    tree = cKDTree(points_world)
    if radius_min_neighbors > 0 and radius_m > 0:
        counts = tree.query_ball_point(points_world, radius_m, return_length=True) - 1
        keep &= counts >= radius_min_neighbors
    if neighbors <= 0 or np.count_nonzero(keep) <= neighbors + 1:
        return keep
    kept = np.flatnonzero(keep)
    dist, _ = cKDTree(points_world[kept]).query(points_world[kept], k=neighbors + 1)
    mean_dist = dist[:, 1:].mean(axis=1)
    limit = mean_dist.mean() + std_ratio * mean_dist.std()
    keep[kept[mean_dist > limit]] = False
    return keep


# ----------------------------------------------------------------------------------------------
# The whole fusion
# ----------------------------------------------------------------------------------------------


def fuse_observation(obs: Observation, config: FusionConfig | None = None) -> FusedCloud:
    """Fuse all frames of ``obs`` into one filtered object cloud (see the module docstring).

    Raises :class:`PerceptionError` for malformed observations; an observation that sees no
    object (empty, or table only) gives an empty cloud and a ``UserWarning``.
    """
    cfg = config or FusionConfig()
    t0 = time.perf_counter()
    non_finite = validate_observation(obs)
    if non_finite:
        warnings.warn(
            f"{non_finite} NaN/inf depth readings treated as 'no reading'",
            UserWarning,
            stacklevel=2,
        )
    rays = [_FrameRays(f, cfg.max_range_m) for f in obs.frames]
    raw_points = sum(len(r.z) for r in rays)
    center = rig_center(obs)
    # Table: refit on a regular subsample of the pixels near z = 0.
    band_parts = [_band_points(r, cfg.table_search_m, 15000) for r in rays]
    t1 = time.perf_counter()
    table = fit_table_plane(np.concatenate(band_parts), cfg)
    # Only pixels that can be above the threshold anywhere in the workspace are back-projected.
    reach = float(np.hypot(*center[:2])) + (cfg.workspace_radius_m or cfg.max_range_m)
    slack = (abs(table.a) + abs(table.b)) * reach
    parts = [
        r.points(np.flatnonzero(r.z_world > table.c + table.threshold_m - slack)) for r in rays
    ]
    points = np.concatenate([p.points_world for p in parts])
    dirs = np.concatenate([p.view_dirs_world for p in parts])
    colors = np.concatenate([p.colors for p in parts])
    ids = None
    if all(p.object_ids is not None for p in parts):
        ids = np.concatenate([p.object_ids for p in parts if p.object_ids is not None])
    height = points[:, 2] - (table.a * points[:, 0] + table.b * points[:, 1] + table.c)
    keep = (height > table.threshold_m) & (height < cfg.max_height_m)
    if cfg.workspace_radius_m is not None:
        d2 = (points[:, 0] - center[0]) ** 2 + (points[:, 1] - center[1]) ** 2
        keep &= d2 <= cfg.workspace_radius_m**2
    points, dirs, colors = points[keep], dirs[keep], colors[keep]
    ids = None if ids is None else ids[keep]
    t2 = time.perf_counter()

    v_points, v_dirs, v_colors, v_support, v_ids = voxel_downsample(
        points, dirs, colors, ids, cfg.voxel_m
    )
    t3 = time.perf_counter()
    inliers = statistical_outliers(
        v_points, cfg.sor_neighbors, cfg.sor_std_ratio, cfg.radius_m, cfg.radius_min_neighbors
    )
    t4 = time.perf_counter()
    stats = {
        "raw_points": float(raw_points),
        "non_finite_depth": float(non_finite),
        "above_table_points": float(len(points)),
        "voxels": float(len(v_points)),
        "outliers_removed": float(np.count_nonzero(~inliers)),
        "table_sigma_m": table.residual_sigma_m,
        "table_threshold_m": table.threshold_m,
        "seconds_table_fit": t1 - t0,
        "seconds_backproject": t2 - t1,
        "seconds_voxel": t3 - t2,
        "seconds_outliers": t4 - t3,
        "seconds_total": t4 - t0,
    }
    cloud = FusedCloud(
        v_points[inliers],
        v_dirs[inliers],
        v_colors[inliers],
        v_support[inliers],
        None if v_ids is None else v_ids[inliers],
        table,
        center,
        stats,
    )
    if len(cloud) == 0:
        warnings.warn(
            "no object points above the table in this observation", UserWarning, stacklevel=2
        )
    return cloud
