"""Is anything still moving? A motion check from the cameras, as a real cell makes it.

Before the closed loop looks at the scene it waits until the blocks have come to rest. The
simulator knows every body's speed; a robot does not. :class:`RestProbe` asks the cell's top
camera for a small depth image every ``every_s`` seconds and calls the scene still when two
images in a row agree: no more than ``max_changed_pixels`` pixels, of those both images see
(the arms' pixels carry no depth), changed by more than ``change_m``. ``change_m`` is several
times the depth noise (σ ≈ 0.75 mm at the top camera's 0.3 m), so noise alone does not count
as motion; a block still sliding or rolling shifts its silhouette by millimetres between two
images and does.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from scl.core.observation import CameraView
from scl.core.rig import default_rig
from scl.execution.hardware import Cell


@dataclass(frozen=True)
class RestProbeConfig:
    """Where and how the motion check looks."""

    centers_xy: tuple[tuple[float, float], ...] = ((0.0, 0.0), (0.0, -0.31))
    """Rig centres watched when the whole scene is to be still (the build and re-grasp
    areas)."""
    resolution_px: int = 96
    every_s: float = 0.1
    change_m: float = 0.005
    max_changed_pixels: int = 2


def top_camera(center_xy: tuple[float, float], resolution_px: int) -> CameraView:
    """The rig's straight-down camera over ``center_xy``, at ``resolution_px``."""
    views = default_rig(center_xy, resolution=resolution_px)
    return min(views, key=lambda v: float(v.T_world_camera[2, 2]))  # optical axis down


class RestProbe:
    """Motion check from consecutive depth images (see the module docstring)."""

    def __init__(self, config: RestProbeConfig | None = None) -> None:
        self.config = config if config is not None else RestProbeConfig()
        self._views: tuple[CameraView, ...] = ()
        self._last: list[np.ndarray] | None = None
        self.images = 0
        """Depth images taken so far (their cost is rendering time in simulation)."""

    def start(self, centers_xy: Sequence[tuple[float, float]]) -> None:
        """Watch the areas around ``centers_xy`` from now on (forgets earlier images)."""
        res = self.config.resolution_px
        self._views = tuple(top_camera(c, res) for c in centers_xy)
        self._last = None

    def still(self, cell: Cell) -> bool:
        """Take one image per watched area; ``True`` when nothing moved since the last ones."""
        depths = [f.depth_m for f in cell.look(self._views).frames]
        self.images += len(depths)
        last, self._last = self._last, depths
        if last is None:
            return False
        cfg = self.config
        for a, b in zip(last, depths, strict=True):
            seen = (a > 0) & (b > 0)
            changed = int(np.count_nonzero(np.abs(a - b)[seen] > cfg.change_m))
            if changed > cfg.max_changed_pixels:
                return False
        return True
