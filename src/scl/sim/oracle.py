"""The oracle observer: the closed loop's looks answered from the simulator (an ablation).

Results measured with it isolate the robot layer from perception; they are not
perception-in-the-loop results. It is the one observer that opens the world's truth
(:meth:`~scl.sim.world.World.truth`), and it says so.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from scl.core.geometry import Pose, quat_from_axis_angle, quat_multiply
from scl.core.observation import CameraView
from scl.execution.observer import Sighting
from scl.sim.cell import SimCell


class OracleObserver:
    """Simulator poses, with optional Gaussian noise and optional renders.

    Args:
        scene_ids: The plan's object id → the scene's object id of the same block (``None``:
            the same ids, as in the oracle planner's plans).
        views: cameras to render on every observation (``None``: no renders).
        position_noise_m: σ of the noise added to every position (per axis).
        rotation_noise_rad: σ of a random-axis rotation added to every orientation.
        rng: generator for the noise (required when any noise is set).
    """

    def __init__(
        self,
        scene_ids: Mapping[int, int] | None = None,
        views: Sequence[CameraView] | None = None,
        position_noise_m: float = 0.0,
        rotation_noise_rad: float = 0.0,
        rng: np.random.Generator | None = None,
    ) -> None:
        if (position_noise_m > 0 or rotation_noise_rad > 0) and rng is None:
            raise ValueError("a noisy oracle needs an rng")
        self.scene_ids = dict(scene_ids) if scene_ids is not None else None
        self.views = tuple(views) if views is not None else None
        self.position_noise_m = position_noise_m
        self.rotation_noise_rad = rotation_noise_rad
        self.rng = rng
        self.calls = 0

    def expect(self, object_id: int, pose: Pose) -> None:
        """Nothing to do: the oracle reads the simulator."""

    def observe(self, cell: SimCell) -> Sighting:
        self.calls += 1
        observation = cell.look(self.views) if self.views else None
        with cell.world.truth("ablation: oracle observer"):
            true = cell.world.poses()
        if self.scene_ids is None:
            poses = true
        else:
            poses = {k: true[v] for k, v in self.scene_ids.items() if v in true}
        if self.rng is not None and (self.position_noise_m > 0 or self.rotation_noise_rad > 0):
            noisy = {}
            for oid, pose in poses.items():
                dp = self.rng.normal(0.0, self.position_noise_m, 3)
                axis = self.rng.normal(size=3)
                axis /= max(float(np.linalg.norm(axis)), 1e-12)
                angle = float(self.rng.normal(0.0, self.rotation_noise_rad))
                q = quat_multiply(quat_from_axis_angle(axis, angle), pose.orientation_array)
                noisy[oid] = Pose.from_arrays(pose.position_array + dp, q)
            poses = noisy
        return Sighting(poses, observation, "oracle")
