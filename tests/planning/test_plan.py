"""plan.json (CONTRACT.md §5): round trip, strict validation, the SCL planner."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import torch

from scl.core.geometry import Pose
from scl.models.dependency import DependencyModel, DependencyModelConfig
from scl.planning import (
    DependencyPredictor,
    Plan,
    PlanFormatError,
    build_dependency_graph,
    graph_from_edges,
    plan_from_dict,
    plan_from_graph,
    plan_scene,
    plan_to_dict,
    read_plan,
    write_plan,
)


def _pose(x: float, z: float = 0.015) -> Pose:
    return Pose((x, 0.0, z), (0.0, 0.0, 0.0, 1.0))


def _example_plan() -> Plan:
    graph = graph_from_edges([3, 5, 8, 9], [(8, 3), (8, 5)])  # 8 bridges 3 and 5; 9 alone
    target = {3: _pose(0.0), 5: _pose(0.05), 8: _pose(0.025, 0.04), 9: _pose(-0.08)}
    initial = {10 + t: _pose(0.3 + 0.01 * t) for t in target}
    corr = {t: 10 + t for t in target}
    return plan_from_graph(graph, target, initial, corr, timing_s={"graph": 0.001})


def test_planner_orders_by_level_component_id():
    plan = _example_plan()
    assert [s.target_object for s in plan.steps] == [3, 5, 9, 8]
    assert [s.level for s in plan.steps] == [0, 0, 0, 1]
    assert [s.component for s in plan.steps] == [0, 0, 1, 0]
    assert [s.initial_object for s in plan.steps] == [13, 15, 19, 18]
    assert plan.steps[3].place_pose == _pose(0.025, 0.04)
    assert plan.steps[0].pick_pose == _pose(0.3 + 0.01 * 3)
    assert plan.extra["graph"]["repaired"] is False
    assert plan.num_levels == 2


def test_round_trip(tmp_path):
    plan = _example_plan()
    path = write_plan(plan, tmp_path / "plan.json")
    back = read_plan(path)
    assert back == plan
    data = json.loads(path.read_text())
    assert data["format"] == "scl.plan/1"
    assert set(data["steps"][0]) >= {
        "step",
        "level",
        "target_object",
        "initial_object",
        "pick_pose",
        "place_pose",
    }
    assert data["dependencies"] == [[8, 3], [8, 5]]


def _mutated(path, value):
    data = plan_to_dict(_example_plan())
    target = data
    for key in path[:-1]:
        target = target[key]
    if value is KeyError:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return data


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        (("format",), "scl.plan/2", "format"),
        (("planner",), "", "planner"),
        (("steps",), {}, "steps"),
        (("steps", 0, "step"), 1, r"steps\[0\].step"),
        (("steps", 0, "level"), -1, r"steps\[0\].level"),
        (("steps", 0, "level"), 1.0, r"steps\[0\].level"),
        (("steps", 3, "level"), 0, "dependencies"),
        (("steps", 1, "level"), 1, r"steps\[2\].level"),
        (("steps", 1, "target_object"), 3, "appears twice"),
        (("steps", 1, "initial_object"), 13, "appears twice"),
        (("steps", 0, "pick_pose"), KeyError, "pick_pose"),
        (("steps", 0, "pick_pose", "position"), [0, 0], "position"),
        (("steps", 0, "pick_pose", "position"), [0, float("nan"), 0], "non-finite"),
        (("steps", 0, "place_pose", "orientation"), [0, 0, 0, 2], "unit quaternion"),
        (("steps", 0, "component"), 1, "different components"),
        (("dependencies",), [[8, 4]], "object 4"),
        (("dependencies",), [[8, 8]], "itself"),
        (("dependencies",), [[8, 3], [8, 3]], "duplicate"),
        (("dependencies",), [[3, 8]], "higher level"),
        (("dependencies",), [[8]], "pair"),
        (("timing_s",), {"graph": -1.0}, "negative"),
        (("timing_s",), [], "timing_s"),
    ],
)
def test_rejects_malformed(path, value, match):
    data = _mutated(path, value)
    with pytest.raises(PlanFormatError, match=match) as info:
        plan_from_dict(data, "p.json")
    assert "\n" not in str(info.value)
    assert str(info.value).startswith("p.json: ")


def test_read_errors_are_one_line(tmp_path):
    with pytest.raises(PlanFormatError, match="no such file"):
        read_plan(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(PlanFormatError, match="not valid JSON"):
        read_plan(bad)
    bad.write_text(json.dumps([1, 2]))
    with pytest.raises(PlanFormatError, match="top level"):
        read_plan(bad)


def test_extra_keys_kept_and_minimal_plan_accepted():
    data = plan_to_dict(_example_plan())
    data["note"] = {"a": 1}
    assert plan_from_dict(data).extra["note"] == {"a": 1}
    minimal = copy.deepcopy(data)
    for step in minimal["steps"]:
        del step["component"]
    del minimal["timing_s"], minimal["dependencies"]
    plan = plan_from_dict(minimal)
    assert plan.dependencies == () and plan.timing_s == {}


def test_planner_rejects_missing_correspondence():
    graph = graph_from_edges([1, 2], [(2, 1)])
    poses = {1: _pose(0), 2: _pose(0, 0.05)}
    with pytest.raises(PlanFormatError, match="no initial correspondence"):
        plan_from_graph(graph, poses, {7: _pose(1)}, {1: 7})
    with pytest.raises(PlanFormatError, match="corresponds to target objects"):
        plan_from_graph(graph, poses, {7: _pose(1)}, {1: 7, 2: 7})


def test_planner_can_skip_unmatched_targets():
    graph = graph_from_edges([3, 5, 8, 9], [(8, 3), (8, 5)])
    target = {3: _pose(0.0), 5: _pose(0.05), 8: _pose(0.025, 0.04), 9: _pose(-0.08)}
    initial = {13: _pose(0.3), 18: _pose(0.4), 19: _pose(0.5)}
    plan = plan_from_graph(graph, target, initial, {3: 13, 8: 18, 9: 19}, skip_unmatched=True)
    assert [s.target_object for s in plan.steps] == [3, 9, 8]
    assert [s.level for s in plan.steps] == [0, 0, 1]
    assert plan.dependencies == ((8, 3),)
    assert plan.extra["unmatched_targets"] == [5]
    plan.validate()


def test_repair_is_reported_in_the_plan():
    p = np.full((3, 3), 0.01)
    p[1, 0], p[2, 1], p[0, 2] = 0.9, 0.9, 0.7
    graph = build_dependency_graph(p, ids=[0, 1, 2], threshold=0.5)
    poses = {i: _pose(0.0, 0.015 + 0.03 * i) for i in range(3)}
    plan = plan_from_graph(graph, poses, poses, {i: i for i in range(3)})
    assert plan.extra["graph"]["repaired"] is True
    assert plan.extra["graph"]["dropped_edges"] == [[0, 2, 0.7]]
    assert [s.target_object for s in plan.steps] == [0, 1, 2]


def test_plan_scene_with_a_model_times_stages():
    torch.manual_seed(0)
    model = DependencyModel(DependencyModelConfig(heads=1)).eval()
    predictor = DependencyPredictor(model, threshold=0.5)
    x = torch.randn(4, 511)
    poses = {10 + i: _pose(0.05 * i) for i in range(4)}
    plan = plan_scene(predictor, x, poses, poses, {t: t for t in poses})
    assert {"graph", "planning"} <= set(plan.timing_s)
    assert sorted(s.target_object for s in plan.steps) == [10, 11, 12, 13]
    plan.validate()
    prob = predictor.probabilities(x)
    assert prob.shape == (4, 4) and np.all(np.diag(prob) == 0)


def test_plan_from_detections_uses_estimated_poses_and_centroids():
    from dataclasses import dataclass

    from scl.planning import object_centroid, plan_from_detections

    @dataclass
    class Det:
        class_index: int
        T_world_object: np.ndarray
        embedding: np.ndarray

    def det(x, z):
        T = np.eye(4)
        T[:3, 3] = [x, 0.0, z]
        return Det(7, T, np.zeros(256, np.float32))

    torch.manual_seed(0)
    predictor = DependencyPredictor(DependencyModel(DependencyModelConfig(heads=1)).eval())
    targets = [det(0.0, 0.03), det(0.0, 0.09)]
    initials = [det(0.3, 0.03), det(0.4, 0.03)]
    plan = plan_from_detections(predictor, targets, initials, {0: 1, 1: 0})
    by_target = {s.target_object: s for s in plan.steps}
    assert by_target[0].initial_object == 1
    assert by_target[0].pick_pose.position == (0.4, 0.0, 0.03)
    assert by_target[1].place_pose.position == (0.0, 0.0, 0.09)
    np.testing.assert_allclose(object_centroid(7, targets[0].T_world_object), [0, 0, 0.03])
    plan.validate()


def test_shapes_and_obstacles_round_trip_and_are_checked(tmp_path):
    """Every step may carry its perceived class, and the plan the blocks seen and not moved;
    an unknown class or an obstacle that a step moves is a one-line error."""
    from scl.planning.plan import obstacle_entries, plan_obstacles

    graph = graph_from_edges([3, 5], [(5, 3)])
    target = {3: _pose(0.0), 5: _pose(0.0, 0.045)}
    plan = plan_from_graph(
        graph,
        target,
        {13: _pose(0.3), 15: _pose(0.4)},
        {3: 13, 5: 15},
        shapes={3: "cube", 5: "roof"},
    )
    assert [s.shape for s in plan.steps] == ["cube", "roof"]
    seen = {17: ("cylinder", _pose(0.5))}
    plan = Plan(
        plan.planner, plan.steps, plan.dependencies, {}, {"obstacles": obstacle_entries(seen)}
    )
    back = read_plan(write_plan(plan, tmp_path / "plan.json"))
    assert [s.shape for s in back.steps] == ["cube", "roof"]
    assert plan_obstacles(back) == seen
    data = plan_to_dict(plan)
    data["steps"][0]["shape"] = "sphere"
    with pytest.raises(PlanFormatError, match=r"steps\[0\]\.shape: unknown class 'sphere'"):
        plan_from_dict(data)
    moved = Plan(plan.planner, plan.steps, (), {}, {"obstacles": obstacle_entries({13: seen[17]})})
    with pytest.raises(PlanFormatError, match="moved by a step"):
        plan_obstacles(moved)
