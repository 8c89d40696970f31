"""Helpers for tests: tiny hand-made scenes, and reading what a command printed."""

from __future__ import annotations

from scl.core.geometry import Pose
from scl.core.scene import ObjectSpec, SceneSpec


def obj(oid: int, shape: str, xyz, quat=(0.0, 0.0, 0.0, 1.0)) -> ObjectSpec:
    return ObjectSpec(oid, shape, Pose.from_arrays(xyz, quat))


def scene(*objects: ObjectSpec, deps=()) -> SceneSpec:
    return SceneSpec(tuple(objects), tuple(deps))


def without_progress(stderr: str) -> str:
    """A command's stderr without its progress lines (``... stage``, tqdm bars, PyBullet's
    banner): what is left is its warnings and errors."""
    kept = [
        line
        for line in stderr.replace("\r", "\n").splitlines()
        if line.strip()
        and not line.startswith("... ")
        and "pybullet build time" not in line
        and "it/s]" not in line
        and "scene/s]" not in line
        and "s/scene]" not in line
    ]
    return "\n".join(kept)
