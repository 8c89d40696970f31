"""The in-hand look (``in_hand_pose="look"``): the held block refitted from the cameras.

A belief 3 mm off puts the estimated in-hand pose 3 mm off, and the estimate places the block
3 mm off its goal (``test_executor``); the look sees where the block really hangs in the cup
and places it close to its goal. The fit is only used when it is good: with the block out of
the cameras' view the estimate is kept, and the fit says why.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from scl.core.geometry import Pose
from scl.core.rig import default_rig
from scl.execution.config import ExecutionError, ExecutorConfig
from scl.execution.gt_plan import ground_truth_plan
from scl.execution.in_hand import InHandLookConfig, fit_in_hand, look_tool_pose
from scl.sim.episode import execute_plan, run_set_up, sim_episode


def _off_plan(stack_pair, dx_m: float):
    target, initial = stack_pair
    plan = ground_truth_plan(target, initial)
    first = plan.steps[0]
    off = Pose.from_arrays(
        first.pick_pose.position_array + np.array([dx_m, 0.0, 0.0]), first.pick_pose.orientation
    )
    return replace(plan, steps=(replace(first, pick_pose=off), *plan.steps[1:])), first, target


def test_the_look_finds_where_the_block_hangs_in_the_cup(stack_pair) -> None:
    """At the viewing pose, the refit in-hand pose is within a millimetre of the held body's
    true one (read on the world side, for the check only), the 3 mm estimate is not; the
    block is placed within 1.5 mm of its goal (the estimate alone: 3 mm, ``test_executor``),
    and both looks are in the episode's log."""
    plan, first, target = _off_plan(stack_pair, 0.003)
    _, initial = stack_pair
    episode = sim_episode(plan, initial, ExecutorConfig(in_hand_pose="look"))
    seen: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    original = episode._look_in_hand

    def look_and_compare(i, leg_plan, lost):
        T_before = episode.holding[i][1]
        out = yield from original(i, leg_plan, lost)
        seen.append((T_before, episode.holding[i][1], episode.cell.true_T_tool_object(i)))
        return out

    episode._look_in_hand = look_and_compare
    episode._setup()
    result = run_set_up(episode, target)
    assert result.success, result.events
    notes = [e for e in result.events if "in-hand look" in e]
    assert len(notes) == 2 and all("fit used" in e for e in notes), notes
    bottom = next(o for o in result.objects if o.initial_object == first.initial_object)
    assert bottom.position_error < 0.0015
    T_estimate, T_look, T_true = seen[0]
    assert np.linalg.norm(T_estimate[:3, 3] - T_true[:3, 3]) == pytest.approx(0.003, abs=5e-4)
    assert np.linalg.norm(T_look[:3, 3] - T_true[:3, 3]) < 0.001


def test_a_look_that_sees_nothing_keeps_the_estimate(stack_pair) -> None:
    """A look whose rig does not see where the block is believed to hang (the cup empty, at
    the start pose; the rig over a corner of the table): no points, the estimate is kept and
    the fit says why. The viewing pose puts the block's centre where it was asked to."""
    _, initial = stack_pair
    target, _ = stack_pair
    plan = ground_truth_plan(target, initial)
    episode = sim_episode(plan, initial, ExecutorConfig(in_hand_pose="look"))
    try:
        episode._setup()
        arm = episode.arms[0]
        T_tool_object = np.eye(4)
        T_tool_object[2, 3] = 0.015
        centre = np.array([0.0, -0.31, 0.11])
        tool = look_tool_pose(arm.tool_pose(), T_tool_object, "cube", centre)
        assert tool.transform_points(np.array([[0.0, 0.0, 0.015]]))[0] == pytest.approx(
            centre, abs=1e-9
        )
        far = InHandLookConfig(rig_center_xy=(0.3, 0.3))
        obs = episode.cell.look(default_rig(far.rig_center_xy, resolution=128))
        fit = fit_in_hand(obs, arm.tool_pose().as_matrix(), T_tool_object, "cube", far)
        assert not fit.used and "points of the held block seen" in fit.reason
        assert np.array_equal(fit.T_tool_object, T_tool_object)
    finally:
        episode._close()
        episode.cell.close()


def test_an_unknown_in_hand_setting_is_refused(stack_pair) -> None:
    target, initial = stack_pair
    plan = ground_truth_plan(target, initial)
    with pytest.raises(ExecutionError, match="estimated, look, simulator"):
        execute_plan(plan, initial, target, ExecutorConfig(in_hand_pose="camera"))


def test_the_command_lines_offer_every_in_hand_setting() -> None:
    from scl.cli import build_parser
    from scl.execution.config import IN_HAND_POSES

    parser = build_parser()
    for command in (["run", "--target", "t", "--out", "o"], ["evaluate", "--num-scenes", "1"]):
        args = parser.parse_args([*command, "--seed", "0", "--in-hand", "look"])
        assert args.in_hand == "look"
    sub = next(a for a in parser._actions if a.dest == "command")
    for name in ("run", "evaluate"):
        option = next(a for a in sub.choices[name]._actions if a.dest == "in_hand")
        assert tuple(option.choices) == IN_HAND_POSES
