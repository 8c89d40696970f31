"""Leg planning's configurations (scl.execution.legs)."""

from __future__ import annotations

import math

import numpy as np

from scl.core.geometry import Pose, quat_from_axis_angle, quat_multiply
from scl.execution.config import ONE_ARM_BASES
from scl.execution.legs import (
    JOINT_LIMIT_MARGIN_RAD,
    _branch_chains,
    away_from_limits,
    other_branch,
)
from scl.robot.model import UR5eModel

TURN = 2 * math.pi


def test_a_joint_at_its_limit_is_turned_a_whole_turn_inwards_where_it_can_be():
    lower = np.array([-TURN, -TURN, -math.pi, -TURN, -TURN, -TURN])
    upper = -lower
    q = np.array([0.5, TURN - 0.1, math.pi - 0.05, -1.0, 2.0, -TURN + 1e-4])
    out = away_from_limits(q, lower, upper)
    assert abs(out[5] - 1e-4) < 1e-9
    assert abs(out[1] - (-0.1)) < 1e-9  # the upper limit too
    assert out[2] == q[2]  # the elbow has no whole turn to spare
    assert np.array_equal(out[[0, 3, 4]], q[[0, 3, 4]])


def test_a_planned_release_keeps_its_joints_off_their_limits():
    """The case of test seed 15, scene 12: the release's nearest solution had the last wrist
    joint at −2π; the chain starts from the same arm with that joint a turn inwards."""
    arm = UR5eModel(ONE_ARM_BASES[0])
    q_seed = np.array([3.217, -1.702, -2.373, -2.208, 4.355, -TURN + 1e-4])
    tool = arm.fk(q_seed)
    chain = next(c for c in _branch_chains(arm, None, q_seed, (("release", tool),)))
    q = chain[0]
    inside = np.minimum(q - arm.spec.lower_array, arm.spec.upper_array - q)
    assert np.all(inside[[0, 1, 3, 4, 5]] >= JOINT_LIMIT_MARGIN_RAD)
    assert np.linalg.norm(arm.fk(q).position_array - tool.position_array) < 1e-6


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
