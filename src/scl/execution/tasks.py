"""The small values the parts of an episode pass each other: a task, a leg's outcome, an arm's
committed trajectory, and two pose helpers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scl.core.geometry import Pose
from scl.execution.motion import (
    Trajectory,
)
from scl.execution.planning_scene import Held


@dataclass
class Commit:
    start_tick: int
    trajectory: Trajectory
    held: Held | None

    def q_at(self, tick: int) -> np.ndarray:
        k = min(max(tick - self.start_tick, 0), len(self.trajectory) - 1)
        return self.trajectory.q_rad[k]


@dataclass
class Task:
    object_id: int
    kind: str  # place | correction | clear
    goal: Pose
    goal_on_table: bool
    supports: tuple[int, ...]


@dataclass
class LegOutcome:
    picked: bool
    placed: bool
    lost: bool
    reason: str
    deferred: bool = False
    """Two arms: the leg gave way to an arm with a place claim before touching anything."""


GAVE_WAY = "gave way to the arm placing"


HANDED_OVER = "handed the place claim to the arm waiting for it"


def translated(pose: Pose, offset) -> Pose:
    return Pose.from_arrays(
        pose.position_array + np.asarray(offset, dtype=np.float64), pose.orientation_array
    )


def at_height(pose: Pose, z_m: float) -> Pose:
    position = pose.position_array.copy()
    position[2] = z_m
    return Pose.from_arrays(position, pose.orientation_array)
