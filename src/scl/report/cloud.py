"""The data of the interactive 3-D view: perception's fused cloud (subsampled) in the colour of
each detection, and each detected block's mesh at its estimated pose as a wireframe."""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache

import numpy as np
from numpy.typing import NDArray

from scl.objects.catalog import SHAPE_NAMES, get_class
from scl.report.overlay import detection_colour

#: mesh edges between faces meeting at more than this are drawn (a cylinder's rims, not its
#: side facets)
FEATURE_EDGE_ANGLE_RAD = np.radians(20.0)


@cache
def feature_edges_object(class_index: int) -> NDArray[np.float64]:
    """``(E, 2, 3)`` the feature edges of a class's mesh, in its object frame (m)."""
    mesh = get_class(class_index).mesh
    edges = mesh.face_adjacency_edges[mesh.face_adjacency_angles > FEATURE_EDGE_ANGLE_RAD]
    return np.asarray(mesh.vertices)[edges]


def view_data(
    detections: Sequence,
    background_world: NDArray[np.float64] | None = None,
    max_points: int = 6000,
    seed: int = 0,
) -> dict:
    """JSON-ready data for ``viewer.js``: ``points`` (mm, ints), their ``colors``, and a
    ``blocks`` list (label, colour, wireframe ``segments`` in mm). ``detections``: perception's
    detected objects (``points_world``, ``class_index``, ``T_world_object``);
    ``background_world``: other fused points (the table around), drawn grey."""
    rng = np.random.default_rng(seed)
    clouds = [np.asarray(d.points_world, dtype=np.float64) for d in detections]
    colours = [np.tile(detection_colour(k), (len(c), 1)) for k, c in enumerate(clouds)]
    if background_world is not None and len(background_world):
        clouds.append(np.asarray(background_world, dtype=np.float64))
        colours.append(np.full((len(background_world), 3), 150))
    points = np.concatenate(clouds) if clouds else np.zeros((0, 3))
    rgb = np.concatenate(colours) if colours else np.zeros((0, 3))
    if len(points) > max_points:
        keep = rng.choice(len(points), max_points, replace=False)
        points, rgb = points[keep], rgb[keep]
    blocks = []
    for k, d in enumerate(detections):
        T = np.asarray(d.T_world_object)
        edges = feature_edges_object(d.class_index) @ T[:3, :3].T + T[:3, 3]
        blocks.append(
            {
                "label": f"{k}: {SHAPE_NAMES[d.class_index]}",
                "colour": list(detection_colour(k)),
                "segments": np.round(1000 * edges.reshape(-1, 6), 1).tolist(),
            }
        )
    return {
        "points": np.round(1000 * points).astype(int).tolist(),
        "colors": rgb.astype(int).tolist(),
        "blocks": blocks,
    }
