"""Small rendered scenes for the perception tests."""

from __future__ import annotations

import dataclasses

import numpy as np

from scl.core.geometry import Pose, quat_from_axis_angle, quat_multiply
from scl.core.observation import Observation
from scl.core.scene import ObjectSpec, SceneSpec
from scl.objects.catalog import get_class
from scl.sim.camera import DepthNoise, default_rig
from scl.sim.world import World

RESOLUTION = 256


def _rested(shape: str, rest_name: str, xy, yaw: float, z_base: float = 0.0) -> Pose:
    cls = get_class(shape)
    rest = next(r for r in cls.resting if r.name == rest_name)
    geo = cls.rested(rest)
    q = quat_multiply(quat_from_axis_angle([0, 0, 1], yaw), rest.q_rest)
    return Pose.from_arrays([xy[0], xy[1], z_base + geo.bottom_offset_m], q)


def small_scene() -> SceneSpec:
    """Six objects, two of them stacked, several classes and resting orientations."""
    objects = (
        ObjectSpec(0, "cuboid", _rested("cuboid", "upright", (0.0, 0.0), 0.3)),
        ObjectSpec(1, "cube", _rested("cube", "upright", (0.0, 0.0), 0.5, z_base=0.06)),
        ObjectSpec(2, "cylinder", _rested("cylinder", "upright", (0.07, 0.03), 0.0)),
        ObjectSpec(3, "ccuboid", _rested("ccuboid", "side", (-0.06, 0.05), 1.1)),
        ObjectSpec(4, "tcuboid", _rested("tcuboid", "flat", (0.05, -0.07), -0.7)),
        ObjectSpec(5, "pyramid", _rested("pyramid", "lying", (-0.06, -0.05), 2.0)),
    )
    return SceneSpec(objects, ((1, 0),))


def render(scene: SceneSpec, seed: int, noise: DepthNoise | None) -> Observation:
    world = World()
    try:
        world.spawn_scene(scene)
        rng = np.random.default_rng(seed)
        return world.observe(default_rig(resolution=RESOLUTION), rng=rng, noise=noise)
    finally:
        world.close()


def with_depth(obs: Observation, k: int, depth) -> Observation:
    frames = list(obs.frames)
    frames[k] = dataclasses.replace(frames[k], depth_m=depth)
    return Observation(tuple(frames))
