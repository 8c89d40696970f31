"""Each camera's extrinsics corrected against the table, from its own depth image.

Calibration drifts: a real cell's cameras are off by a millimetre or two and a fraction of a
degree from where the calibration says (the realistic sensor preset models that,
``scl.sim.sensors.CalibrationError``). Across three cameras these errors do not agree, so the
fused cloud shows each surface two or three times, millimetres apart: the ownership of points
(3 mm) and the fits suffer, and so does every stage after them.

The table is a plane the robot knows exactly (z = 0, CONTRACT.md §1), and every camera sees
much of it. So every camera's own table points are fitted with a plane (robust, in the band
around z = 0 where they fall), and the camera's pose is corrected by the smallest rigid motion
that puts that plane on z = 0: a rotation about a point of the plane and a vertical shift.
This removes each camera's height and tilt error (three of its six degrees of freedom); the
shift along the table and the turn about the vertical remain (the table cannot show them).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from scl.core.observation import CameraFrame, Observation
from scl.perception.fusion import FusionConfig, fit_table_plane, table_band_points


@dataclass(frozen=True)
class SelfCalibrationConfig:
    """Knobs of :func:`table_calibrated` (lengths in metres).

    Attributes:
        band_m: table points are sought within this of z = 0 (calibration errors of a few
            millimetres and tenths of a degree stay well inside).
        max_points: table points per camera fitted (a regular stride; deterministic).
        min_points: a camera that sees fewer table points keeps its calibration.
        max_tilt_rad, max_shift_m: corrections larger than these are not trusted (the plane
            found is not the table) and the calibration is kept.
    """

    band_m: float = 0.008
    max_points: int = 20000
    min_points: int = 2000
    max_tilt_rad: float = 0.02
    max_shift_m: float = 0.006


@dataclass(frozen=True)
class TableCorrection:
    """What one camera's table said: the world-frame correction ``T_fix`` (4×4) applied on
    the left of its pose, the tilt (rad) and the vertical shift (m) it removed, and whether it
    was applied."""

    T_fix: NDArray[np.float64]
    tilt_rad: float
    shift_m: float
    applied: bool


def _rotation_onto_z(n: NDArray[np.float64]) -> NDArray[np.float64]:
    """The smallest rotation taking the unit vector ``n`` onto +z (Rodrigues)."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(n, z)
    s, c = float(np.linalg.norm(axis)), float(np.dot(n, z))
    if s < 1e-12:
        return np.eye(3)
    k = axis / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def table_correction(
    frame: CameraFrame, config: SelfCalibrationConfig | None = None
) -> TableCorrection:
    """The correction that puts this camera's view of the table on z = 0 (see the module
    docstring)."""
    cfg = config or SelfCalibrationConfig()
    points = table_band_points(frame, cfg.band_m, cfg.max_points)
    none = TableCorrection(np.eye(4), 0.0, 0.0, False)
    if len(points) < cfg.min_points:
        return none
    plane = fit_table_plane(points, FusionConfig(table_search_m=cfg.band_m))
    if not plane.fitted:
        return none
    n = np.array([-plane.a, -plane.b, 1.0])
    n /= np.linalg.norm(n)
    R = _rotation_onto_z(n)
    centre = points.mean(axis=0)
    pivot = np.array([centre[0], centre[1], plane.a * centre[0] + plane.b * centre[1] + plane.c])
    T_fix = np.eye(4)
    T_fix[:3, :3] = R
    T_fix[:3, 3] = np.array([pivot[0], pivot[1], 0.0]) - R @ pivot
    tilt = float(np.arccos(np.clip(n[2], -1.0, 1.0)))
    shift = float(pivot[2])
    applied = tilt <= cfg.max_tilt_rad and abs(shift) <= cfg.max_shift_m
    return TableCorrection(T_fix if applied else np.eye(4), tilt, shift, applied)


def table_calibrated(
    observation: Observation, config: SelfCalibrationConfig | None = None
) -> Observation:
    """``observation`` with every camera's pose corrected against the table."""
    frames = []
    for frame in observation.frames:
        fix = table_correction(frame, config)
        if not fix.applied:
            frames.append(frame)
            continue
        T = fix.T_fix @ np.asarray(frame.view.T_world_camera, dtype=np.float64)
        frames.append(replace(frame, view=replace(frame.view, T_world_camera=T)))
    return Observation(tuple(frames))
