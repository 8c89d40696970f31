"""Camera extrinsics corrected against the table plane."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from scl.core.geometry import Pose, quat_from_axis_angle
from scl.core.observation import Observation
from scl.perception.fusion import FusionConfig, fit_table_plane, table_band_points
from scl.perception.selfcal import table_calibrated, table_correction


def _table_plane(frame):
    pts = table_band_points(frame, 0.008, 20000)
    return fit_table_plane(pts, FusionConfig(table_search_m=0.008))


def _miscalibrated(obs: Observation, tilt_rad: float, lift_m: float) -> Observation:
    """Every camera believed tilted about a horizontal axis and lifted (world frame)."""
    delta = Pose.from_arrays([0.0, 0.0, lift_m], quat_from_axis_angle([1, 0, 0], tilt_rad))
    frames = tuple(
        replace(f, view=replace(f.view, T_world_camera=delta.as_matrix() @ f.view.T_world_camera))
        for f in obs.frames
    )
    return Observation(frames)


def test_a_tilted_and_lifted_camera_is_put_back_on_the_table(scene_and_obs):
    _, obs = scene_and_obs
    wrong = _miscalibrated(obs, math.radians(0.3), 0.002)
    before = [_table_plane(f) for f in wrong.frames]
    assert all(abs(p.c) > 0.0015 or math.hypot(p.a, p.b) > 0.003 for p in before)
    fixed = table_calibrated(wrong)
    for f_true, f_fixed in zip(obs.frames, fixed.frames, strict=True):
        plane = _table_plane(f_fixed)
        assert math.hypot(plane.a, plane.b) < 0.0015  # tilt below 0.09 degrees
        assert abs(plane.c) < 0.0005
        # The camera is back where it truly is in height and tilt.
        T_true, T_fixed = np.asarray(f_true.view.T_world_camera), f_fixed.view.T_world_camera
        assert abs(T_fixed[2, 3] - T_true[2, 3]) < 0.001
        cos = np.clip(np.dot(T_true[:3, 2], np.asarray(T_fixed)[:3, 2]), -1, 1)
        assert math.acos(cos) < math.radians(0.1)


def test_a_camera_that_sees_no_table_keeps_its_calibration(scene_and_obs):
    _, obs = scene_and_obs
    frame = obs.frames[0]
    blank = replace(frame, depth_m=np.zeros_like(frame.depth_m))
    fix = table_correction(blank)
    assert not fix.applied and np.array_equal(fix.T_fix, np.eye(4))
    assert table_calibrated(Observation((blank,))).frames[0] is blank
