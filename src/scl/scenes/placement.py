"""Geometry for building structures: posed catalog objects, support faces, plane fits and FCL
collision checks. Pure geometry (numpy, trimesh + python-fcl); physics comes later in ``sim``."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import trimesh
from numpy.typing import NDArray

from scl.core.geometry import Pose
from scl.objects.catalog import ObjectClass, RestingOrientation, get_class

FACE_NORMAL_TOL = 1e-3
"""A face counts as horizontal when its unit normal is within this of ±z (facts file)."""


@dataclass(frozen=True)
class Placement:
    """A catalog object at a pose, with the resting orientation and level it was placed with."""

    object_id: int
    cls: ObjectClass
    resting: RestingOrientation
    pose: Pose
    level: int
    supports: tuple[int, ...] = ()

    @property
    def transform(self) -> NDArray[np.float64]:
        return self.pose.as_matrix()

    def top_points_world(self) -> NDArray[np.float64]:
        """Area-uniform samples of the face opposite the resting face (its top), world frame."""
        return self.pose.transform_points(top_face_points(self.cls.name, self.resting.name))

    def top_normal_world(self) -> NDArray[np.float64]:
        return self.pose.rotation_matrix @ -np.asarray(self.resting.down_normal, dtype=np.float64)


@cache
def top_face_points(shape: str, resting_name: str, count: int = 100) -> NDArray[np.float64]:
    """Samples (object frame) of the face whose outward normal is ``-down_normal``."""
    cls = get_class(shape)
    rest = next(r for r in cls.resting if r.name == resting_name)
    rested = cls.rested(rest)
    pts = rested.top_face_points[:count]
    return pts @ rest.R_rest  # rested → canonical frame (R_restᵀ applied to column vectors)


def rotation_z_to(normal: NDArray[np.float64]) -> NDArray[np.float64]:
    """Minimal rotation taking +z to the unit vector ``normal``."""
    n = normal / np.linalg.norm(normal)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, n)
    s, c = np.linalg.norm(axis), float(z @ n)
    if s < 1e-12:
        return np.eye(3)
    axis = axis / s
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    angle = np.arctan2(s, c)
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def fit_plane(points: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares plane through points (SVD): (centroid, unit normal with +z component)."""
    centroid = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centroid)
    normal = vt[-1]
    if normal[2] < 0:
        normal = -normal
    return centroid, normal / np.linalg.norm(normal)


class CollisionWorld:
    """FCL collision checks of a candidate object against the objects placed so far."""

    def __init__(self) -> None:
        self._manager = trimesh.collision.CollisionManager()
        self._placed: dict[int, Placement] = {}

    def add(self, placement: Placement) -> None:
        self._placed[placement.object_id] = placement
        self._manager.add_object(
            str(placement.object_id), placement.cls.mesh, transform=placement.transform
        )

    def min_distance(
        self, cls: ObjectClass, pose: Pose, exclude: frozenset[int] = frozenset()
    ) -> float:
        """Smallest mesh distance from ``cls`` at ``pose`` to the placed objects not excluded
        (≤ 0 when touching or penetrating; ``inf`` when there is nothing to compare with)."""
        excluded = [oid for oid in exclude if oid in self._placed]
        if len(excluded) == len(self._placed):
            return float("inf")
        for oid in excluded:
            self._manager.remove_object(str(oid))
        try:
            T = pose.as_matrix()
            if self._manager.in_collision_single(cls.mesh, transform=T):
                return 0.0
            return float(self._manager.min_distance_single(cls.mesh, transform=T))
        finally:
            for oid in excluded:
                other = self._placed[oid]
                self._manager.add_object(str(oid), other.cls.mesh, transform=other.transform)

    def penetration_depth(self, cls: ObjectClass, pose: Pose, only: frozenset[int]) -> float:
        """Deepest penetration (m; 0 if none) of ``cls`` at ``pose`` into the objects ``only``."""
        deepest = 0.0
        for oid in only:
            other = self._placed[oid]
            pair = trimesh.collision.CollisionManager()
            pair.add_object("other", other.cls.mesh, transform=other.transform)
            hit, contacts = pair.in_collision_single(
                cls.mesh, transform=pose.as_matrix(), return_data=True
            )
            if hit:
                deepest = max(deepest, *(c.depth for c in contacts))
        return deepest
