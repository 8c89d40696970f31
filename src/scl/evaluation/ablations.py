"""The oracles of ``scl evaluate --oracle poses|graph``: one stage of the learned method replaced
by the truth, so the loss of each stage can be seen (world side: it reads the scene files).

A detection is tied to the scene object most of its points were rendered from
(``DetectedObject.source_object_id``, from the renders' instance masks, which the robot side
never uses to plan). ``segmentation`` needs no code here: perception's own oracle mode segments
with the masks (:func:`scl.perception.pipeline.perceive_detailed`, ``oracle="masks"``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

from scl.core.scene import SceneSpec
from scl.perception.pipeline import DetectedObject, PerceptionResult
from scl.planning.graph import DependencyGraph, graph_from_edges

__all__ = ["true_graph", "true_poses", "true_poses_adjuster"]


def true_poses(result: PerceptionResult, scene: SceneSpec) -> PerceptionResult:
    """``result`` with every detection's class and pose those of its scene object (detections
    of no object, false ones, keep their estimates)."""
    truth = {o.id: o for o in scene.objects}
    objects = []
    for d in result.objects:
        o = truth.get(d.source_object_id) if d.source_object_id is not None else None
        if o is None:
            objects.append(d)
            continue
        objects.append(
            replace(d, class_index=o.class_index, pose=o.pose, T_world_object=o.pose.as_matrix())
        )
    return replace(result, objects=objects)


def true_poses_adjuster(
    target: SceneSpec, initial: SceneSpec
) -> Callable[[str, PerceptionResult], PerceptionResult]:
    """The ``adjust`` hook of :func:`scl.pipeline.perceive_front_end` for the poses oracle."""
    scenes = {"target": target, "initial": initial}
    return lambda which, result: true_poses(result, scenes[which])


def true_graph(targets: Sequence[DetectedObject], scene: SceneSpec) -> DependencyGraph:
    """The true dependency graph between the target detections: detection a rests on b when
    their scene objects do (a false detection, or a split one's parts, as its object)."""
    source = {k: d.source_object_id for k, d in enumerate(targets)}
    truth = set(map(tuple, scene.dependencies))
    edges = [
        (a, b)
        for a in source
        for b in source
        if a != b and source[a] is not None and (source[a], source[b]) in truth
    ]
    return graph_from_edges(list(range(len(targets))), edges)
