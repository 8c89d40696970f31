"""Two arms: where an arm waits between its tasks, out of the other arm's way.

Two arms facing each other across the build area share the space between their bases; an arm
that waits there (between tasks, or holding an object while the other places) blocks the other
one's approaches. The parked configuration is the cup pointing down in front of the base, the
candidate (of a few reaches and cup headings) whose links keep furthest (horizontally) from
every point the arms work at — the objects where they lie and their goals — measured on the
links' bounding boxes in a private PyBullet client.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p

from scl.core.geometry import Pose, quat_multiply, yaw_quat
from scl.execution.legs import upright
from scl.robot.body import ArmBody
from scl.robot.motion import HOME_Q_RAD
from scl.robot.ur5e_model import UR5eSpec

PARK_REACHES_M = (0.10, 0.15, 0.20)
"""Horizontal distances of the cup from the base (towards the build area) that are tried."""
PARK_HEIGHT_M = 0.3
PARK_HEADINGS_RAD = (0.0, math.pi / 2, math.pi, -math.pi / 2)
"""Cup headings tried, relative to the direction from the base to the build area."""


def forward_of(base: Pose) -> np.ndarray:
    """Unit horizontal direction from the base towards the build area (the DH chain stretches
    along the base's −x axis at zero joint angles)."""
    return base.rotation_matrix @ np.array([-1.0, 0.0, 0.0])


def cup_down_pose(base: Pose, reach_m: float, height_m: float, heading_rad: float = 0.0) -> Pose:
    """The tool with the cup straight down ``reach_m`` in front of the base (towards the build
    area), ``height_m`` above it, turned ``heading_rad`` from the direction to the build area."""
    forward = forward_of(base)
    position = base.position_array + reach_m * forward + np.array([0.0, 0.0, height_m])
    yaw = math.atan2(forward[1], forward[0]) + heading_rad
    return Pose.from_arrays(position, quat_multiply(yaw_quat(yaw), [1.0, 0.0, 0.0, 0.0]))


def reach_m(arm: ArmBody, client_id: int) -> float:
    """How far the arm's links reach past its base towards the build area (m), over the
    corners of every link's bounding box in its present configuration."""
    forward = forward_of(arm.base_pose)
    base = arm.base_pose.position_array
    out = -math.inf
    for lo, hi in _link_boxes(arm, client_id):
        # The box's furthest corner along ``forward``: per axis the bound on that side.
        corner = np.where(forward >= 0.0, hi, lo)
        out = max(out, float((corner - base) @ forward))
    return out


def clearance_m(arm: ArmBody, client_id: int, work_xy: np.ndarray) -> float:
    """The smallest horizontal distance (m) from any point of ``work_xy`` (K, 2) to the
    bounding box of any of the arm's links in its present configuration."""
    out = math.inf
    for lo, hi in _link_boxes(arm, client_id):
        gap = np.maximum(np.maximum(lo[:2] - work_xy, work_xy - hi[:2]), 0.0)
        out = min(out, float(np.min(np.linalg.norm(gap, axis=1))))
    return out


def _link_boxes(arm: ArmBody, client_id: int) -> list[tuple[np.ndarray, np.ndarray]]:
    links = range(-1, p.getNumJoints(arm.body_id, physicsClientId=client_id))
    return [
        tuple(np.asarray(v) for v in p.getAABB(arm.body_id, k, physicsClientId=client_id))
        for k in links
    ]


def parked_q(base: Pose, spec: UR5eSpec, work_xy) -> np.ndarray:
    """The waiting configuration of an arm at ``base`` (see the module docstring);
    ``work_xy`` (K, 2): where the arms will work (m, world)."""
    work_xy = np.asarray(work_xy, dtype=np.float64).reshape(-1, 2)
    client = p.connect(p.DIRECT)
    try:
        arm = ArmBody(client, base, spec=spec)
        accept = upright(arm)
        best: tuple[float, np.ndarray] | None = None
        for reach in PARK_REACHES_M:
            for heading in PARK_HEADINGS_RAD:
                tool = cup_down_pose(base, reach, PARK_HEIGHT_M, heading)
                q = arm.solve_ik(tool, HOME_Q_RAD, accept=accept)
                if q is None:
                    continue
                arm.set_joint_positions(q)
                gap = clearance_m(arm, client, work_xy)
                if best is None or gap > best[0] + 1e-3:
                    best = (gap, q)
        if best is None:
            raise ValueError(f"no parking configuration for a base at {base.position}")
        return best[1]
    finally:
        p.disconnect(physicsClientId=client)
