"""Helpers for building tiny hand-made scenes in tests."""

from __future__ import annotations

from scl.core.geometry import Pose
from scl.core.scene import ObjectSpec, SceneSpec


def obj(oid: int, shape: str, xyz, quat=(0.0, 0.0, 0.0, 1.0)) -> ObjectSpec:
    return ObjectSpec(oid, shape, Pose.from_arrays(xyz, quat))


def scene(*objects: ObjectSpec, deps=()) -> SceneSpec:
    return SceneSpec(tuple(objects), tuple(deps))
