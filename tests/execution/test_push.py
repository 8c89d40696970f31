"""Pushes towards the arm (scl.execution.push): the line, its checks and the expected pose."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scl.core.geometry import Pose, quat_from_axis_angle, quat_multiply, yaw_quat
from scl.execution.legs import LegConfig
from scl.execution.planning_scene import Margins
from scl.execution.push import PushConfig, PushPlan, plan_pushes, rests_on_a_face

from .conftest import ARM_BASE

NOTCH_UP = tuple(
    float(v) for v in quat_multiply(yaw_quat(0.3), quat_from_axis_angle([0, 1, 0], -math.pi / 2))
)


def _pushes(arm, scene, poses: dict[int, Pose], shapes: dict[int, str]):
    scene.sync_objects(shapes, poses)
    return list(
        plan_pushes(
            arm,
            0,
            scene,
            arm.joint_positions(),
            0,
            shapes[0],
            poses[0],
            PushConfig(),
            LegConfig(),
            Margins(),
        )
    )


def test_a_lone_block_is_pushed_straight_at_the_base(arm_and_scene) -> None:
    arm, scene = arm_and_scene
    block = Pose.from_arrays([0.15, 0.35, 0.015], NOTCH_UP)
    candidates = _pushes(arm, scene, {0: block}, {0: "ccuboid"})
    first = candidates[0]
    assert isinstance(first, PushPlan), first
    base_xy = ARM_BASE.position_array[:2]
    after = float(np.linalg.norm(first.expected_pose.position_array[:2] - base_xy))
    assert after == pytest.approx(PushConfig().reach_after_m, abs=1e-6)
    # The cup starts behind the block's far side, low, and moves at the base.
    start, end = first.tool_start.position_array, first.tool_end.position_array
    assert start[2] == pytest.approx(PushConfig().cup_height_m)
    assert np.linalg.norm(start[:2] - base_xy) > np.linalg.norm(block.position_array[:2] - base_xy)
    toward = (base_xy - block.position_array[:2]) / np.linalg.norm(
        base_xy - block.position_array[:2]
    )
    direction = (end[:2] - start[:2]) / np.linalg.norm(end[:2] - start[:2])
    assert float(direction @ toward) == pytest.approx(1.0, abs=1e-9)


def test_a_block_out_of_reach_is_pushed_only_towards_the_base(arm_and_scene) -> None:
    """Further than ``reach_after_m`` from the base, the candidates are the turned pushes
    towards it only (sideways or away would take it further out)."""
    arm, scene = arm_and_scene
    block = Pose.from_arrays([0.15, 0.35, 0.015], NOTCH_UP)
    candidates = _pushes(arm, scene, {0: block}, {0: "ccuboid"})
    config = PushConfig()
    assert len(candidates) == len(config.turns_rad) * len(config.fractions)
    base_xy = ARM_BASE.position_array[:2]
    before = float(np.linalg.norm(block.position_array[:2] - base_xy))
    for plan in (c for c in candidates if isinstance(c, PushPlan)):
        after = float(np.linalg.norm(plan.expected_pose.position_array[:2] - base_xy))
        assert after < before


def test_a_neighbour_on_the_line_turns_the_push(arm_and_scene) -> None:
    arm, scene = arm_and_scene
    block = Pose.from_arrays([0.15, 0.35, 0.015], NOTCH_UP)
    base_xy = ARM_BASE.position_array[:2]
    toward = (base_xy - block.position_array[:2]) / np.linalg.norm(
        base_xy - block.position_array[:2]
    )
    on_line = block.position_array[:2] + toward * 0.12
    cube = Pose.from_arrays([on_line[0], on_line[1], 0.015], (0.0, 0.0, 0.0, 1.0))
    candidates = _pushes(arm, scene, {0: block, 1: cube}, {0: "ccuboid", 1: "cube"})
    straight = candidates[: len(PushConfig().fractions)]
    assert all(isinstance(c, str) and "hits object 1" in c for c in straight), straight
    turned = next(c for c in candidates if isinstance(c, PushPlan))
    direction = turned.tool_end.position_array[:2] - turned.tool_start.position_array[:2]
    assert float(direction @ toward) / np.linalg.norm(direction) < 0.99


def test_a_block_in_reach_already_is_pushed_the_free_length(arm_and_scene) -> None:
    """Nearer the base than ``reach_after_m`` every fraction of the full push is shorter
    than ``min_push_m``: one push of ``free_push_m`` a direction is tried instead (it frees
    a block that is blocked where it stands)."""
    arm, scene = arm_and_scene
    near = Pose.from_arrays([-0.05, 0.1, 0.015], NOTCH_UP)
    candidates = _pushes(arm, scene, {0: near}, {0: "ccuboid"})
    config = PushConfig()
    assert len(candidates) == len(config.turns_rad) + len(config.away_turns_rad)
    plans = [c for c in candidates if isinstance(c, PushPlan)]
    assert plans, candidates
    for plan in plans:
        moved = plan.expected_pose.position_array[:2] - near.position_array[:2]
        assert float(np.linalg.norm(moved)) == pytest.approx(PushConfig().free_push_m)
        assert plan.expected_pose.position[2] == pytest.approx(near.position[2])


def test_a_block_walled_in_on_its_base_side_is_pushed_sideways_or_away(arm_and_scene) -> None:
    """Cubes across every push towards the base (straight and turned): the block is pushed
    ``free_push_m`` sideways or away from the base instead."""
    arm, scene = arm_and_scene
    block = Pose.from_arrays([-0.05, 0.1, 0.015], (0.0, 0.0, 0.0, 1.0))
    base_xy = ARM_BASE.position_array[:2]
    toward = base_xy - block.position_array[:2]
    toward /= np.linalg.norm(toward)
    poses, shapes = {0: block}, {0: "cube"}
    for k, turn in enumerate(PushConfig().turns_rad):
        c, s = math.cos(turn), math.sin(turn)
        u = np.array([c * toward[0] - s * toward[1], s * toward[0] + c * toward[1]])
        xy = block.position_array[:2] + u * 0.075
        poses[k + 1] = Pose.from_arrays([xy[0], xy[1], 0.015], (0.0, 0.0, 0.0, 1.0))
        shapes[k + 1] = "cube"
    candidates = _pushes(arm, scene, poses, shapes)
    towards_base = len(PushConfig().turns_rad)
    assert not any(isinstance(c, PushPlan) for c in candidates[:towards_base]), candidates
    plans = [c for c in candidates[towards_base:] if isinstance(c, PushPlan)]
    assert plans, candidates[towards_base:]
    moved = plans[0].expected_pose.position_array[:2] - block.position_array[:2]
    assert float(np.linalg.norm(moved)) == pytest.approx(PushConfig().free_push_m)
    assert float(moved @ toward) / np.linalg.norm(moved) < math.cos(1.0)


def test_an_object_that_would_roll_is_not_pushed(arm_and_scene) -> None:
    """A cylinder lying on its side touches the table along a line: pushed, it rolls away
    (in the faults suite's scene 24 one rolled into the arm's base)."""
    arm, scene = arm_and_scene
    lying = tuple(float(v) for v in quat_from_axis_angle([1, 0, 0], math.pi / 2))
    cylinder = Pose.from_arrays([0.15, 0.35, 0.015], lying)
    assert not rests_on_a_face("cylinder", cylinder)
    assert rests_on_a_face("cylinder", Pose.from_arrays([0.15, 0.35, 0.03], (0, 0, 0, 1)))
    assert rests_on_a_face("ccuboid", Pose.from_arrays([0.15, 0.35, 0.015], NOTCH_UP))
    candidates = _pushes(arm, scene, {0: cylinder}, {0: "cylinder"})
    assert len(candidates) == 1 and "roll" in candidates[0]
