"""Re-observation for closed-loop execution.

The closed-loop executor asks an :class:`Observer` where the objects are after each place. The
perception pipeline (issue 3) is meant to answer from the cameras; until a perception-backed
observer is plugged in, :class:`OracleObserver` answers from the **simulator's poses** (an
oracle), optionally rendering the camera rig each time so that the camera path is exercised and
its cost is measured. Results measured with it isolate the robot layer; they are not
perception-in-the-loop results.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from scl.core.geometry import Pose, quat_from_axis_angle, quat_multiply
from scl.core.observation import CameraView, Observation
from scl.sim.world import World


@dataclass(frozen=True)
class Sighting:
    """What one observation says: object id (initial-scene id) → object-frame pose."""

    poses: dict[int, Pose]
    observation: Observation | None = None
    source: str = "oracle"


class Observer(Protocol):
    """Anything that can tell where the world's objects are now."""

    def observe(self, world: World) -> Sighting: ...

    def expect(self, object_id: int, pose: Pose) -> None:
        """The executor released ``object_id`` at ``pose``: a tracker's motion model (where to
        look for it next)."""
        ...


class OracleObserver:
    """Simulator poses (an oracle), with optional Gaussian noise and optional renders.

    Args:
        views: cameras to render on every observation (``None``: no renders).
        position_noise_m: σ of the noise added to every position (per axis).
        rotation_noise_rad: σ of a random-axis rotation added to every orientation.
        rng: generator for the noise (required when any noise is set).
    """

    def __init__(
        self,
        views: Sequence[CameraView] | None = None,
        position_noise_m: float = 0.0,
        rotation_noise_rad: float = 0.0,
        rng: np.random.Generator | None = None,
    ) -> None:
        if (position_noise_m > 0 or rotation_noise_rad > 0) and rng is None:
            raise ValueError("a noisy oracle needs an rng")
        self.views = tuple(views) if views is not None else None
        self.position_noise_m = position_noise_m
        self.rotation_noise_rad = rotation_noise_rad
        self.rng = rng
        self.calls = 0

    def expect(self, object_id: int, pose: Pose) -> None:
        """Nothing to do: the oracle reads the simulator."""

    def observe(self, world: World) -> Sighting:
        self.calls += 1
        observation = world.observe(self.views) if self.views else None
        poses = world.poses()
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
