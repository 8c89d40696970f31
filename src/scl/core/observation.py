"""RGB-D observations: what cameras saw, in the frames of CONTRACT.md §4.

Camera frame convention (OpenCV): x right, y down, z forward; ``K`` is the 3×3 pinhole matrix;
``T_world_camera`` maps camera-frame points to world-frame points. Depth is metric along the
camera z axis, 0 meaning "no reading".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

BACKGROUND_ID = -1
"""Instance-mask and point-label value for the table/background (no object)."""


@dataclass(frozen=True)
class CameraView:
    """Where a camera is and how it projects: intrinsics ``K`` and extrinsics ``T_world_camera``."""

    name: str
    width: int
    height: int
    K: NDArray[np.float64]
    T_world_camera: NDArray[np.float64]


@dataclass(frozen=True)
class CameraFrame:
    """One camera's images.

    Shapes: ``rgb`` (H, W, 3) uint8; ``depth_m`` (H, W) float32 metres, 0 = no reading;
    ``instance_ids`` (H, W) int32 scene object id per pixel, ``BACKGROUND_ID`` elsewhere — known
    only in simulation (``None`` for real captures).
    """

    view: CameraView
    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    instance_ids: NDArray[np.int32] | None = None


@dataclass(frozen=True)
class Observation:
    """A multi-view RGB-D observation of one scene."""

    frames: tuple[CameraFrame, ...]


@dataclass(frozen=True)
class PointCloud:
    """A world-frame point cloud with optional per-point labels.

    Shapes: ``points_world`` (N, 3) float32 metres; ``colors`` (N, 3) uint8; ``object_ids`` (N,)
    int32 (scene object id, ``BACKGROUND_ID`` for none; simulation ground truth only);
    ``class_ids`` (N,) int32 catalog class index (-1 for none).
    """

    points_world: NDArray[np.float32]
    colors: NDArray[np.uint8]
    object_ids: NDArray[np.int32] | None = None
    class_ids: NDArray[np.int32] | None = None

    def __len__(self) -> int:
        return int(self.points_world.shape[0])

    def select(self, mask: NDArray[np.bool_]) -> PointCloud:
        """The points where ``mask`` holds (labels kept aligned)."""
        return PointCloud(
            self.points_world[mask],
            self.colors[mask],
            None if self.object_ids is None else self.object_ids[mask],
            None if self.class_ids is None else self.class_ids[mask],
        )
