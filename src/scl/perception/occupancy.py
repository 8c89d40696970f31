"""What the cameras see that no detected block explains: occupied columns, from depth.

A block perception missed entirely (too few points, merged into the table's noise, hidden
behind another) is still seen by the depth cameras. The robot must not move through it, and it
must not invent its pose from anywhere but its sensors. :func:`occupied_columns` takes the fused
cloud of a scene and the detected blocks at their estimated poses, drops every point within
``explained_m`` of a detected block's surface, and bins the rest into a grid of ``cell_m``
columns on the table: a column with at least ``min_points`` unexplained points is occupied from
the table up to its highest one (the cameras see tops and sides; what lies under a seen surface
is taken as solid). The executor keeps its arms and what they hold clear of these columns.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from scl.core.geometry import Pose
from scl.objects.catalog import get_class

SURFACE_SAMPLES = 1500
"""Points sampled on a detected block's surface to measure what it explains."""


@dataclass(frozen=True)
class OccupancyConfig:
    """How unexplained depth becomes occupied columns."""

    cell_m: float = 0.01
    explained_m: float = 0.015
    min_points: int = 8
    min_height_m: float = 0.004
    """Points lower than this above the table are the table's noise, not an object."""


@dataclass(frozen=True)
class Column:
    """An occupied column: its cell's centre (x, y) and its top z (m, world)."""

    x_m: float
    y_m: float
    top_m: float

    def to_list(self) -> list[float]:
        return [round(self.x_m, 5), round(self.y_m, 5), round(self.top_m, 5)]


def _surface(class_index: int, pose: Pose) -> NDArray[np.float64]:
    mesh = get_class(class_index).mesh
    points, _ = trimesh.sample.sample_surface(mesh, SURFACE_SAMPLES, seed=class_index)
    return pose.transform_points(np.vstack([points, mesh.vertices]))


def occupied_columns(
    points_world: NDArray[np.floating],
    blocks: Sequence[tuple[int, Pose]],
    config: OccupancyConfig | None = None,
) -> list[Column]:
    """The occupied columns of a fused cloud ``points_world`` (N, 3) that the ``blocks``
    (catalog class index, estimated pose) do not explain (see the module docstring)."""
    cfg = config or OccupancyConfig()
    points = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    points = points[points[:, 2] >= cfg.min_height_m]
    if len(points) and blocks:
        surface = np.vstack([_surface(c, pose) for c, pose in blocks])
        distance, _ = cKDTree(surface).query(points, distance_upper_bound=cfg.explained_m)
        points = points[~np.isfinite(distance)]
    if len(points) == 0:
        return []
    cells = np.floor(points[:, :2] / cfg.cell_m).astype(np.int64)
    keys, inverse, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
    tops = np.full(len(keys), -np.inf)
    np.maximum.at(tops, inverse.ravel(), points[:, 2])
    return [
        Column(float((k[0] + 0.5) * cfg.cell_m), float((k[1] + 0.5) * cfg.cell_m), float(top))
        for k, n, top in zip(keys, counts, tops, strict=True)
        if n >= cfg.min_points
    ]
