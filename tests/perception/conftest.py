"""Shared fixtures for the perception tests: one small rendered scene (noisy), built once."""

from __future__ import annotations

import pytest

from perception.scenes import render, small_scene
from scl.core.observation import Observation
from scl.core.scene import SceneSpec
from scl.sim.camera import DepthNoise


@pytest.fixture(scope="session")
def scene_and_obs() -> tuple[SceneSpec, Observation]:
    scene = small_scene()
    return scene, render(scene, 0, DepthNoise.default())


@pytest.fixture(scope="session")
def empty_obs() -> Observation:
    return render(SceneSpec(()), 1, DepthNoise.default())
