"""The world side's score: blocks of one class are interchangeable, after the episode."""

from __future__ import annotations

import pytest

from helpers import obj
from scl.core.geometry import Pose
from scl.core.scene import SceneSpec
from scl.sim.episode import ScoringError, score


def _at(x: float) -> Pose:
    return Pose.from_arrays((x, 0.0, 0.015), (0.0, 0.0, 0.0, 1.0))


def test_like_blocks_swapped_build_the_same_structure() -> None:
    target = SceneSpec((obj(0, "cube", (0.0, 0.0, 0.015)), obj(1, "cube", (0.05, 0.0, 0.015))))
    shapes = {7: "cube", 8: "cube", 9: "roof"}
    achieved = {7: _at(0.0502), 8: _at(0.0003), 9: _at(0.3)}  # 7 stands where 1 should
    results = score(target, shapes, achieved)
    assert [(r.target_object, r.initial_object) for r in results] == [(0, 8), (1, 7)]
    assert all(r.in_place for r in results)
    assert results[1].position_error == pytest.approx(0.0002)


def test_a_target_with_more_blocks_of_a_class_than_the_world_is_an_error() -> None:
    target = SceneSpec((obj(0, "cube", (0.0, 0.0, 0.015)), obj(1, "cube", (0.05, 0.0, 0.015))))
    with pytest.raises(ScoringError, match="the target has 2 cube"):
        score(target, {7: "cube"}, {7: _at(0.0)})
