"""The world-side oracles of the ablations: true poses and the true graph, on detections tied to
scene objects by hand."""

from __future__ import annotations

import numpy as np

from scl.core.geometry import Pose
from scl.core.scene import ObjectSpec, SceneSpec
from scl.evaluation.ablations import true_graph, true_poses
from scl.perception.pipeline import DetectedObject, PerceptionResult


def detection(index: int, source: int | None, class_index: int = 0) -> DetectedObject:
    pose = Pose.from_arrays([0.3, 0.3, 0.02], [0, 0, 0, 1])  # a wrong estimate
    return DetectedObject(
        index=index,
        points_world=np.zeros((1, 3)),
        class_index=class_index,
        class_probabilities=np.eye(8)[class_index],
        classifier_probabilities=np.eye(8)[class_index],
        embedding=np.zeros(256, np.float32),
        pose=pose,
        T_world_object=pose.as_matrix(),
        confidence=1.0,
        center_world=np.zeros(3),
        source_object_id=source,
    )


SCENE = SceneSpec(
    objects=(
        ObjectSpec(10, "cuboid", Pose.from_arrays([0.0, 0.0, 0.03], [0, 0, 0, 1])),
        ObjectSpec(11, "cube", Pose.from_arrays([0.0, 0.0, 0.075], [0, 0, 0, 1])),
    ),
    dependencies=((11, 10),),
)


def test_true_poses_replace_class_and_pose_of_tied_detections_only():
    result = PerceptionResult(
        [detection(0, 11), detection(1, 10), detection(2, None, 3)], None, [], {}
    )
    out = true_poses(result, SCENE)
    assert [d.class_index for d in out.objects] == [0, 7, 3]
    assert np.allclose(out.objects[1].pose.position_array, [0.0, 0.0, 0.03])
    assert np.allclose(out.objects[1].T_world_object[:3, 3], [0.0, 0.0, 0.03])
    assert out.objects[2] is result.objects[2]  # a false detection keeps its estimate


def test_true_graph_between_detections():
    targets = [detection(0, 11), detection(1, 10), detection(2, None)]
    graph = true_graph(targets, SCENE)
    assert graph.edges == ((0, 1),)
    assert graph.level_of == {0: 1, 1: 0, 2: 0}
