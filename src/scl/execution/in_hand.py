"""The in-hand look: where the held block sits in the cup, measured with the cameras.

After the cup seals and lifts, the executor can bring the held block into the middle of a camera
rig (:func:`look_tool_pose`), look, and refit the block's known mesh to what the cameras see of
it, starting from the estimated in-hand pose (``ExecutorConfig.in_hand_pose="look"``). A real
cell can do the same with its calibrated cameras. What is used of an image:

* the cameras' poses corrected against the table first, as perception does
  (:func:`scl.perception.selfcal.table_calibrated`);
* the depth pixels whose points lie within the block's reach of its estimated centre and in
  front of the cup's face: the robot's own pixels (arm, tube, cup) carry no depth already (the
  cell's self-filter), and anything behind the cup's face is not the block;
* those points voxelised and cleaned as fusion does, then a local fit of the class mesh
  (:func:`scl.perception.pose.refine_pose`, visibility-aware, trimmed ICP with the free-space
  check against the look's depth images).

The fit is used only when it is good (enough points, most of them on the fitted surface, the
cameras not seeing through it) and stays near the estimate (a fit that moves it further is
more likely wrong than the estimate); otherwise the estimate is kept and the reason is given.
Orientations are compared and returned up to the class's symmetry, as the member nearest the
estimate, so a symmetric block never makes the wrist turn round.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from scl.core.geometry import Pose
from scl.core.observation import CameraFrame, Observation
from scl.core.rig import RIG_RESOLUTION_PX
from scl.objects.catalog import get_class
from scl.objects.symmetry import canonicalize_orientation
from scl.perception.fusion import statistical_outliers, voxel_downsample
from scl.perception.pose import DepthView, PoseConfig, refine_pose
from scl.perception.selfcal import SelfCalibrationConfig, table_calibrated

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class InHandLookConfig:
    """Where the robot looks at a held block, and when it trusts the fit (lengths in metres).

    Attributes:
        rig_center_xy: Centre of the camera rig the look uses: by default the re-grasp area's
            (the closed loop's second rig; nothing stands high there).
        center_height_m: Height of the held block's centre at the look: well inside the
            three cameras' common view (they stand 0.2 and 0.3 m high).
        resolution_px: Image size of each camera.
        settle_s: Wait after arriving at the viewing pose before the look.
        reach_margin_m: Points within the block's largest radius plus this of its estimated
            centre are the block's.
        cup_face_margin_m: Points more than this behind the cup's face plane are dropped.
        voxel_m: Voxel pitch of the held block's cloud.
        min_points: Fewer voxels than this: no fit.
        min_inlier_fraction: A fit with fewer points on its surface is not used.
        max_free_space_violation: A fit the cameras see through more than this is not used.
        max_shift_m, max_turn_rad: A fit that moves the estimate further is not used.
        iterations: ICP steps of the fit.
        self_calibration: The cameras' correction against the table (``None``: none).
        pose: Settings of the mesh fit.
    """

    rig_center_xy: tuple[float, float] = (0.0, -0.31)
    center_height_m: float = 0.11
    resolution_px: int = RIG_RESOLUTION_PX
    settle_s: float = 0.2
    reach_margin_m: float = 0.006
    cup_face_margin_m: float = 0.001
    voxel_m: float = 0.002
    min_points: int = 60
    min_inlier_fraction: float = 0.7
    max_free_space_violation: float = 0.1
    max_shift_m: float = 0.012
    max_turn_rad: float = math.radians(12.0)
    iterations: int = 15
    self_calibration: SelfCalibrationConfig | None = field(default_factory=SelfCalibrationConfig)
    pose: PoseConfig = field(
        default_factory=lambda: PoseConfig(gate_start_m=0.012, gate_end_m=0.003)
    )


@dataclass(frozen=True)
class InHandFit:
    """What one look found.

    ``used``: whether ``T_tool_object`` is the look's (else it is the estimate it started
    from); ``reason``: why not, or ``"used"``; ``shift_m`` / ``turn_rad``: how far the fit
    moved the estimate (NaN without a fit); the fit's quality when there was one.
    """

    used: bool
    reason: str
    T_tool_object: FloatArray
    points: int
    shift_m: float = math.nan
    turn_rad: float = math.nan
    inlier_fraction: float = math.nan
    rmse_m: float = math.nan
    free_space_violation: float = math.nan


def object_center(shape: str) -> FloatArray:
    """The centre of the class's bounding box, object frame (m)."""
    lo, hi = get_class(shape).mesh.bounds
    return 0.5 * (np.asarray(lo) + np.asarray(hi))


def look_tool_pose(
    tool_world: Pose, T_tool_object: FloatArray, shape: str, center_world: FloatArray
) -> Pose:
    """The tool at ``tool_world``'s orientation, moved so that the held block's centre (as
    ``T_tool_object`` has it) lies at ``center_world``."""
    T_world_object = tool_world.as_matrix() @ T_tool_object
    centre = T_world_object[:3, :3] @ object_center(shape) + T_world_object[:3, 3]
    offset = np.asarray(center_world, dtype=np.float64) - centre
    return Pose.from_arrays(tool_world.position_array + offset, tool_world.orientation_array)


def _points_near(
    frame: CameraFrame, centre_world: FloatArray, radius_m: float
) -> tuple[FloatArray, FloatArray]:
    """World points of ``frame``'s depth pixels within ``radius_m`` of ``centre_world``, and
    their unit directions to the camera; only the pixels of the sphere's image square are
    back-projected."""
    T = np.asarray(frame.view.T_world_camera, dtype=np.float64)
    K = np.asarray(frame.view.K, dtype=np.float64)
    c_cam = T[:3, :3].T @ (centre_world - T[:3, 3])
    empty = np.zeros((0, 3)), np.zeros((0, 3))
    if c_cam[2] <= radius_m:
        return empty  # behind the camera or around it
    depth = np.asarray(frame.depth_m, dtype=np.float64)
    h, w = depth.shape
    u_c = K[0, 0] * c_cam[0] / c_cam[2] + K[0, 2]
    v_c = K[1, 1] * c_cam[1] / c_cam[2] + K[1, 2]
    r_px = K[0, 0] * radius_m / (c_cam[2] - radius_m) + 1.0
    u0, u1 = max(0, int(u_c - r_px)), min(w, int(u_c + r_px) + 1)
    v0, v1 = max(0, int(v_c - r_px)), min(h, int(v_c + r_px) + 1)
    if u0 >= u1 or v0 >= v1:
        return empty
    z = depth[v0:v1, u0:u1]
    v, u = np.nonzero(np.isfinite(z) & (z > 0.0))
    z = z[v, u]
    y_cam = (v + v0 - K[1, 2]) / K[1, 1]
    x_cam = (u + u0 - K[0, 2] - K[0, 1] * y_cam) / K[0, 0]
    points = np.stack([x_cam * z, y_cam * z, z], axis=1) @ T[:3, :3].T + T[:3, 3]
    near = np.linalg.norm(points - centre_world, axis=1) <= radius_m
    points = points[near]
    dirs = T[:3, 3] - points
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    return points, dirs


def held_points(
    observation: Observation,
    T_world_tool: FloatArray,
    T_world_object: FloatArray,
    shape: str,
    config: InHandLookConfig,
) -> tuple[FloatArray, FloatArray]:
    """World points (N, 3) of the held block and the unit directions to the cameras that saw
    them (see the module docstring), voxelised and cleaned."""
    vertices = get_class(shape).mesh.vertices
    radius = float(np.max(np.linalg.norm(vertices - object_center(shape), axis=1)))
    centre = T_world_object[:3, :3] @ object_center(shape) + T_world_object[:3, 3]
    T_tool_world = np.linalg.inv(T_world_tool)
    points, dirs = [], []
    for frame in observation.frames:
        p, d = _points_near(frame, centre, radius + config.reach_margin_m)
        in_front = p @ T_tool_world[2, :3] + T_tool_world[2, 3] > -config.cup_face_margin_m
        points.append(p[in_front])
        dirs.append(d[in_front])
    p, d = np.concatenate(points), np.concatenate(dirs)
    colours = np.zeros((len(p), 3), dtype=np.uint8)
    v_points, v_dirs, _, _, _ = voxel_downsample(p, d, colours, None, config.voxel_m)
    keep = statistical_outliers(v_points, 8, 2.5, 0.006, 4)
    return v_points[keep], v_dirs[keep]


def _turn_rad(R_a: FloatArray, R_b: FloatArray) -> float:
    cos = (float(np.trace(R_a.T @ R_b)) - 1.0) / 2.0
    return math.acos(min(1.0, max(-1.0, cos)))


def fit_in_hand(
    observation: Observation,
    T_world_tool: FloatArray,
    T_tool_object: FloatArray,
    shape: str,
    config: InHandLookConfig | None = None,
) -> InHandFit:
    """Refit the held block (class ``shape``, estimated in the tool frame at
    ``T_tool_object``) to ``observation``, taken with the tool at ``T_world_tool`` (from the
    encoders); see the module docstring."""
    cfg = config or InHandLookConfig()
    T_tool_object = np.asarray(T_tool_object, dtype=np.float64)
    T_world_tool = np.asarray(T_world_tool, dtype=np.float64)
    obs = observation
    if cfg.self_calibration is not None:
        obs = table_calibrated(observation, cfg.self_calibration)
    T_start = T_world_tool @ T_tool_object
    points, dirs = held_points(obs, T_world_tool, T_start, shape, cfg)

    def keep(reason: str, **fit) -> InHandFit:
        return InHandFit(False, reason, T_tool_object, len(points), **fit)

    if len(points) < cfg.min_points:
        return keep(f"{len(points)} points of the held block seen (fewer than {cfg.min_points})")
    cls = get_class(shape)
    fit = refine_pose(
        points,
        dirs,
        cls.index,
        T_start,
        views=DepthView.from_observation(obs),
        config=cfg.pose,
        iterations=cfg.iterations,
    )
    start_pose = Pose.from_matrix(T_start)
    q = canonicalize_orientation(shape, fit.pose.orientation_array, start_pose.orientation_array)
    T_fit = Pose.from_arrays(fit.pose.position_array, q).as_matrix()
    quality = {
        "shift_m": float(np.linalg.norm(T_fit[:3, 3] - T_start[:3, 3])),
        "turn_rad": _turn_rad(T_start[:3, :3], T_fit[:3, :3]),
        "inlier_fraction": fit.inlier_fraction,
        "rmse_m": fit.rmse_m,
        "free_space_violation": fit.free_space_violation,
    }
    if fit.inlier_fraction < cfg.min_inlier_fraction:
        return keep(f"{100 * fit.inlier_fraction:.0f} % of the points on the fit", **quality)
    if fit.free_space_violation > cfg.max_free_space_violation:
        return keep(
            f"the cameras see through {100 * fit.free_space_violation:.0f} % of the fit",
            **quality,
        )
    if quality["shift_m"] > cfg.max_shift_m or quality["turn_rad"] > cfg.max_turn_rad:
        return keep(
            f"the fit moved the estimate {1000 * quality['shift_m']:.1f} mm, "
            f"{math.degrees(quality['turn_rad']):.1f}°",
            **quality,
        )
    return InHandFit(True, "used", np.linalg.inv(T_world_tool) @ T_fit, len(points), **quality)
