"""Ground-truth plans from a (target, initial) pair: GT levels, GT correspondence, GT poses."""

from __future__ import annotations

import pytest

from helpers import obj, scene
from scl.core.scene import SceneSpec
from scl.execution.gt_plan import GroundTruthPlanError, ground_truth_plan
from scl.planning.plan import PlanFormatError, plan_from_dict, plan_to_dict, read_plan, write_plan


def pair() -> tuple[SceneSpec, SceneSpec]:
    target = scene(
        obj(0, "cube", (0.0, 0.0, 0.015)),
        obj(1, "cube", (0.0, 0.0, 0.045)),
        obj(2, "cuboid", (0.06, 0.0, 0.03)),
        deps=[(1, 0)],
    )
    initial = SceneSpec(
        (
            obj(0, "cuboid", (0.0, 0.3, 0.03)),
            obj(1, "cube", (0.05, 0.3, 0.015)),
            obj(2, "cube", (-0.05, 0.3, 0.015)),
        ),
        (),
        {"target_ids": [2, 1, 0]},
    )
    return target, initial


def test_levels_correspondence_and_poses() -> None:
    target, initial = pair()
    plan = ground_truth_plan(target, initial)
    assert plan.planner == "oracle"
    by_target = {s.target_object: s for s in plan.steps}
    assert {t: s.level for t, s in by_target.items()} == {0: 0, 1: 1, 2: 0}
    assert {t: s.initial_object for t, s in by_target.items()} == {0: 2, 1: 1, 2: 0}
    assert [s.level for s in plan.steps] == sorted(s.level for s in plan.steps)
    for s in plan.steps:
        assert s.place_pose == target.object(s.target_object).pose
        assert s.pick_pose == initial.object(s.initial_object).pose
    assert plan.dependencies == ((1, 0),)


def test_plan_file_round_trip(tmp_path) -> None:
    plan = ground_truth_plan(*pair())
    path = write_plan(plan, tmp_path / "plan.json")
    again = read_plan(path)
    assert plan_to_dict(again) == plan_to_dict(plan)


def test_out_of_order_plan_file_is_rejected() -> None:
    doc = plan_to_dict(ground_truth_plan(*pair()))
    doc["steps"][0]["level"], doc["steps"][-1]["level"] = 1, 0
    with pytest.raises(PlanFormatError):
        plan_from_dict(doc)


def test_missing_or_inconsistent_ground_truth_is_a_clear_error() -> None:
    target, initial = pair()
    with pytest.raises(GroundTruthPlanError, match="target_ids"):
        ground_truth_plan(target, SceneSpec(initial.objects, (), {}))
    with pytest.raises(GroundTruthPlanError, match="cuboid"):
        ground_truth_plan(target, SceneSpec(initial.objects, (), {"target_ids": [0, 1, 2]}))
    with pytest.raises(GroundTruthPlanError, match="twice"):
        ground_truth_plan(target, SceneSpec(initial.objects, (), {"target_ids": [2, 2, 0]}))
