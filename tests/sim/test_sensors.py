"""The sensor presets: stereo depth error, calibration error, block colours."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from helpers import obj
from scl.core.rig import default_rig
from scl.core.scene import SceneSpec
from scl.objects.assets import CLASS_COLORS_RGBA
from scl.sim.sensors import (
    Appearance,
    Calibration,
    CalibrationError,
    StereoDepthNoise,
    sensor_preset,
)
from scl.sim.world import World

VIEW = default_rig()[2]  # the top camera, 512 px, 0.3 m above the table


def test_stereo_depth_error_grows_as_z_squared_and_is_quantised() -> None:
    noise = StereoDepthNoise(dropout_fraction=0.0)
    rng = np.random.default_rng(0)
    for z_m, sigma_m in ((0.3, 0.74e-3), (0.6, 2.96e-3)):
        clean = np.full((256, 256), z_m)
        noisy = noise.apply_depth(clean, rng)  # no K: the native focal length
        ok = noisy > 0
        assert ok.mean() > 0.99
        err = noisy[ok] - z_m
        assert np.std(err) == pytest.approx(sigma_m, rel=0.25)
        assert np.allclose(noisy[ok] * 1000.0, np.round(noisy[ok] * 1000.0), atol=1e-3)


def test_stereo_depth_error_is_correlated_over_patches() -> None:
    noise = StereoDepthNoise(dropout_fraction=0.0, depth_unit_m=0.0)
    err = noise.apply_depth(np.full((256, 256), 0.5), np.random.default_rng(1)) - 0.5
    a, b = err[:, :-1].ravel(), err[:, 1:].ravel()
    assert np.corrcoef(a, b)[0, 1] > 0.3  # neighbours share half the variance inside a patch
    indep = StereoDepthNoise(dropout_fraction=0.0, depth_unit_m=0.0, correlated_share=0.0)
    err = indep.apply_depth(np.full((256, 256), 0.5), np.random.default_rng(1)) - 0.5
    assert abs(np.corrcoef(err[:, :-1].ravel(), err[:, 1:].ravel())[0, 1]) < 0.05


def test_readings_are_lost_at_grazing_angles_and_occluding_edges() -> None:
    noise = StereoDepthNoise(dropout_fraction=0.0)
    K = VIEW.K
    h = w = VIEW.width
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    # a plane whose normal is tilted 80 degrees from the optical axis (towards -y)
    tilt = math.radians(80.0)
    facing = np.cos(tilt) - y * np.sin(tilt)
    z = 0.3 / facing
    steep = np.where(facing > 0.01, z, 0.0)
    incidence = np.degrees(np.arccos(np.abs(facing) / np.sqrt(x * x + y * y + 1.0)))
    kept = noise.apply_depth(steep, np.random.default_rng(2), K) > 0
    grazing = (steep > 0) & (incidence > 85.5)
    facing_camera = (steep > 0) & (incidence < 65.0)
    assert grazing.sum() > 1000 and facing_camera.sum() > 1000
    assert kept[grazing].mean() < 0.05
    assert kept[facing_camera].mean() > 0.95
    step = np.full((h, w), 0.3)
    step[:, w // 2 :] = 0.35  # an occluding edge down the middle
    kept = noise.apply_depth(step, np.random.default_rng(3), K) > 0
    assert not kept[:, w // 2 - 2 : w // 2 + 2].any()
    assert kept[:, : w // 2 - 3].mean() > 0.99


def test_calibration_error_is_one_to_two_mm_and_a_fifth_of_a_degree_per_camera() -> None:
    calibration = Calibration(CalibrationError(), seed=5)
    for view in default_rig():
        seen = calibration.calibrated(view)
        shift = np.linalg.norm(seen.T_world_camera[:3, 3] - view.T_world_camera[:3, 3])
        assert 0.001 <= shift <= 0.002
        R = view.T_world_camera[:3, :3].T @ seen.T_world_camera[:3, :3]
        angle = math.acos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
        assert angle == pytest.approx(math.radians(0.2), rel=1e-6)
        assert np.array_equal(calibration.calibrated(view).T_world_camera, seen.T_world_camera)
    other = Calibration(CalibrationError(), seed=6).calibrated(VIEW)
    assert not np.allclose(other.T_world_camera, calibration.calibrated(VIEW).T_world_camera)
    assert sensor_preset("ideal").calibration is None
    with pytest.raises(ValueError, match="unknown sensor preset 'noisy'"):
        sensor_preset("noisy")


def _rgba(world: World, oid: int) -> tuple[float, ...]:
    with world.truth("test"):
        body = world.objects[oid].body_id
    return tuple(p.getVisualShapeData(body, physicsClientId=world.client_id)[0][7])


def test_a_block_keeps_its_random_colour_in_its_initial_layout() -> None:
    target = SceneSpec((obj(0, "cube", (0.0, 0.0, 0.015)), obj(1, "cube", (0.05, 0.0, 0.015))))
    initial = SceneSpec(
        (obj(0, "cube", (0.0, -0.3, 0.015)), obj(1, "cube", (0.05, -0.3, 0.015))),
        meta={"target_ids": [1, 0]},
    )
    colours = {}
    for name, scene in (("target", target), ("initial", initial)):
        with World(appearance=Appearance("random", seed=3)) as world:
            world.spawn_scene(scene)
            colours[name] = [_rgba(world, k) for k in (0, 1)]
    assert colours["target"][0] != colours["target"][1]  # like blocks, different colours
    assert np.allclose(colours["initial"][0], colours["target"][1], atol=1e-6)
    assert np.allclose(colours["initial"][1], colours["target"][0], atol=1e-6)
    with World(appearance=Appearance("class")) as world:
        world.spawn_scene(target)
        assert np.allclose(_rgba(world, 0), CLASS_COLORS_RGBA["cube"], atol=1e-6)
    with pytest.raises(ValueError, match="colour mode"):
        Appearance("rainbow")
