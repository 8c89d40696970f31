"""Node features of the dependency model from objects (perceived or known).

A node is ``[b(c) || w]``: the positional encoding :math:`b` of the object's centroid :math:`c`
and its 256-d PointNet++ embedding :math:`w`. As in the paper, :math:`c` is the centroid of the
known mesh's surface (the mean of uniform surface samples; computed exactly as the area-weighted
mean of the triangle centroids) transformed to the object's (estimated) pose.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

__all__ = ["PosedEmbeddedObject", "detection_centroids", "mesh_surface_centroid", "object_centroid"]


class PosedEmbeddedObject(Protocol):
    """What the planner needs of a detected object (``scl.perception.DetectedObject`` fits)."""

    class_index: int
    T_world_object: NDArray[np.float64]
    embedding: NDArray[np.float32]


@cache
def mesh_surface_centroid(class_index: int) -> NDArray[np.float64]:
    """Object-frame centroid of the class mesh's surface (limit of uniform surface samples)."""
    from scl.objects.catalog import get_class

    mesh = get_class(class_index).mesh
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    area = np.asarray(mesh.area_faces, dtype=np.float64)
    return (tri.mean(axis=1) * area[:, None]).sum(axis=0) / area.sum()


def object_centroid(class_index: int, T_world_object: NDArray[np.float64]) -> NDArray[np.float64]:
    """World-frame surface centroid of a class mesh at a pose (4×4)."""
    T = np.asarray(T_world_object, dtype=np.float64)
    return T[:3, :3] @ mesh_surface_centroid(int(class_index)) + T[:3, 3]


def detection_centroids(
    objects: Sequence[PosedEmbeddedObject],
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """``(centroids (N, 3), embeddings (N, 256))`` of perceived objects."""
    c = np.array([object_centroid(o.class_index, o.T_world_object) for o in objects], np.float32)
    e = np.array([np.asarray(o.embedding, np.float32) for o in objects], np.float32)
    return c.reshape(-1, 3), e.reshape(len(objects), -1)
