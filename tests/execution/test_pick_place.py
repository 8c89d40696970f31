"""Pick and place legs as the executor runs them (scl.execution.pick_place)."""

from __future__ import annotations

import math

import numpy as np

from scl.core.geometry import Pose, quat_from_axis_angle, quat_multiply
from scl.execution.config import ONE_ARM_BASES
from scl.execution.pick_place import other_branch
from scl.robot.model import UR5eModel


def test_a_release_solved_again_at_a_wrist_limit_can_flip_branch_and_is_seen_to():
    """The case of test seed 15, scene 12: the planned release has the last wrist joint at its
    limit (−2π). The release solved again for an in-hand correction of a few milliradians finds
    that branch out of limits and flips the wrist, an arm that reaches down into the table; the
    executor sees the other branch and keeps the planned release."""
    arm = UR5eModel(ONE_ARM_BASES[0])
    q_planned = np.array([3.217, -1.702, -2.373, -2.208, 4.355, -2 * math.pi + 1e-4])
    tool = arm.fk(q_planned)
    again = arm.solve_ik(tool, q_planned)
    assert again is not None and not other_branch(again, q_planned)
    turned = quat_multiply(tool.orientation_array, quat_from_axis_angle([0, 0, 1], -0.003))
    flipped = arm.solve_ik(Pose.from_arrays(tool.position_array, turned), q_planned)
    assert flipped is not None and other_branch(flipped, q_planned)
    other_way = quat_multiply(tool.orientation_array, quat_from_axis_angle([0, 0, 1], 0.003))
    kept = arm.solve_ik(Pose.from_arrays(tool.position_array, other_way), q_planned)
    assert kept is not None and not other_branch(kept, q_planned)
