"""Ground-truth plans from a (target, initial) pair: GT levels, GT correspondence, GT poses."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import obj, scene
from scl.core.geometry import quat_from_axis_angle
from scl.core.scene import SHAPE_NAMES, SceneSpec
from scl.execution.gt_plan import (
    GroundTruthPlanError,
    ground_truth_correspondence,
    ground_truth_plan,
)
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


def one_line_error(target: SceneSpec, initial: SceneSpec, **names: str) -> str:
    with pytest.raises(GroundTruthPlanError) as info:
        ground_truth_plan(target, initial, **names)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_inconsistent_target_ids_are_a_clear_error() -> None:
    target, initial = pair()
    for target_ids, expected in (
        ([0, 1, 2], "meta.target_ids[0]: initial object 0 is a cuboid, its target 0 a cube"),
        ([2, 2, 0], "meta.target_ids: target object 2 appears twice"),
        ([2, 1, 9], "meta.target_ids[2]: unknown target object 9"),
        ([2, 1, True], "meta.target_ids[2]: unknown target object True"),
        ([2, 1, 0, 0], "meta.target_ids[3]: no initial object 3"),
        ([2, 1], "meta.target_ids: no initial object for target object 0"),
        ("2 1 0", "meta.target_ids: expected a list of target ids"),
    ):
        bad = SceneSpec(initial.objects, (), {"target_ids": target_ids})
        assert one_line_error(target, bad) == f"the initial scene: {expected}"
        named = one_line_error(target, bad, target_name="t.json", initial_name="i.json")
        assert named == f"i.json: {expected}"


LYING_X = quat_from_axis_angle([0, 1, 0], np.pi / 2)


def test_a_hand_written_initial_scene_is_matched_by_shape() -> None:
    """No ``meta.target_ids`` (the contract's meta is free-form): blocks of one shape are paired
    by the least turning, then the shortest move. Each cuboid goes to the target it need not
    turn for, though the other target is nearer; cube 5 takes the nearest cube, 9."""
    target = scene(
        obj(0, "cube", (0.0, 0.0, 0.015)),
        obj(1, "cube", (0.0, 0.0, 0.045)),
        obj(5, "cube", (0.2, 0.0, 0.015)),
        obj(2, "cuboid", (0.06, 0.0, 0.03)),
        obj(3, "cuboid", (-0.2, 0.0, 0.015), LYING_X),
        deps=[(1, 0)],
    )
    initial = SceneSpec(
        (
            obj(7, "cuboid", (0.06, 0.2, 0.015), LYING_X),
            obj(8, "cuboid", (-0.2, 0.2, 0.03)),
            obj(4, "cube", (0.0, 0.2, 0.015)),
            obj(6, "cube", (0.0, 0.25, 0.015)),
            obj(9, "cube", (0.2, 0.2, 0.015)),
        ),
        (),
        {"seed": 3, "note": "written by hand"},
    )
    correspondence = ground_truth_correspondence(target, initial)
    assert correspondence[2] == 8 and correspondence[3] == 7 and correspondence[5] == 9
    assert sorted(correspondence.values()) == sorted(initial.ids)
    plan = ground_truth_plan(target, initial)
    assert {s.target_object: s.initial_object for s in plan.steps} == correspondence
    for s in plan.steps:
        assert s.pick_pose == initial.object(s.initial_object).pose
        assert s.place_pose == target.object(s.target_object).pose
    assert ground_truth_correspondence(target, SceneSpec(initial.objects)) == correspondence


def test_other_blocks_are_one_line_saying_what_differs() -> None:
    target, initial = pair()
    roofs = scene(
        *target.objects, obj(3, "roof", (0.2, 0, 0.0085)), obj(4, "roof", (0.3, 0, 0.0085))
    )
    assert one_line_error(roofs, SceneSpec(initial.objects[1:])) == (
        "the target needs 2 roof, 1 cuboid more than the initial scene has"
    )
    extra = SceneSpec((*initial.objects, obj(3, "cylinder", (0.1, 0.3, 0.03))), (), initial.meta)
    named = one_line_error(target, extra, target_name="t.json", initial_name="i.json")
    assert named == "i.json has 1 cylinder more than t.json needs"


shapes = st.lists(st.sampled_from(SHAPE_NAMES[:3]), max_size=6)


@settings(max_examples=60, deadline=None)
@given(target_shapes=shapes, initial_shapes=st.none() | shapes, seed=st.integers(0, 2**16))
def test_shape_matching_pairs_every_block_or_says_why_not(target_shapes, initial_shapes, seed):
    """Random inventories (``None``: the target's, shuffled): equal multisets give a
    one-to-one, shape-preserving correspondence over all objects; different ones a one-line
    error."""
    rng = np.random.default_rng(seed)
    if initial_shapes is None:  # the same blocks, in another order
        initial_shapes = [str(k) for k in rng.permutation(target_shapes)]

    def spread(kinds: list[str], first_id: int) -> SceneSpec:
        xy = rng.uniform(-0.2, 0.2, size=(len(kinds), 2))
        return scene(*(obj(first_id + k, s, (*xy[k], 0.03)) for k, s in enumerate(kinds)))

    target, initial = spread(target_shapes, 0), spread(initial_shapes, 10)
    if sorted(target_shapes) != sorted(initial_shapes):
        with pytest.raises(GroundTruthPlanError, match=r"^[^\n]* more than [^\n]*$"):
            ground_truth_correspondence(target, initial)
        return
    correspondence = ground_truth_correspondence(target, initial)
    assert sorted(correspondence) == sorted(target.ids)
    assert sorted(correspondence.values()) == sorted(initial.ids)
    for tid, iid in correspondence.items():
        assert target.object(tid).shape == initial.object(iid).shape
