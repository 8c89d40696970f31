"""Ground-truth plans: the plan an oracle planner would write for a generated scene pair.

Levels come from the target scene's ground-truth dependencies (topological levels, bottom
first), the correspondence from the initial layout's ``meta["target_ids"]`` (initial object k is
the target object ``target_ids[k]``), pick poses are the initial scene's poses and place poses
the target scene's. This isolates the robot layer: nothing here is estimated.
"""

from __future__ import annotations

from scl.core.errors import SclError
from scl.core.scene import SceneSpec
from scl.planning.graph import CircularDependencyError, graph_from_edges
from scl.planning.plan import Plan
from scl.planning.planner import plan_from_graph

GT_PLANNER_NAME = "oracle"


class GroundTruthPlanError(SclError):
    """The scene pair carries no usable ground truth (no correspondence, a cycle, ...)."""


def ground_truth_correspondence(target: SceneSpec, initial: SceneSpec) -> dict[int, int]:
    """Target id → initial id from ``initial.meta["target_ids"]``.

    ``target_ids`` is indexed by the initial scene's object id (the layout writes ids
    0 … N−1); every target object must appear exactly once.
    """
    raw = initial.meta.get("target_ids") if initial.meta else None
    if not isinstance(raw, list):
        raise GroundTruthPlanError(
            "initial scene: meta.target_ids missing (not a generated layout)"
        )
    initial_ids = set(initial.ids)
    target_ids = set(target.ids)
    out: dict[int, int] = {}
    for iid, tid in enumerate(raw):
        if iid not in initial_ids:
            raise GroundTruthPlanError(f"initial scene: meta.target_ids[{iid}]: no object {iid}")
        if not isinstance(tid, int) or tid not in target_ids:
            raise GroundTruthPlanError(f"initial scene: meta.target_ids[{iid}]: unknown {tid!r}")
        if tid in out:
            raise GroundTruthPlanError(f"initial scene: meta.target_ids: {tid} appears twice")
        if initial.object(iid).shape != target.object(tid).shape:
            raise GroundTruthPlanError(
                f"initial object {iid} is a {initial.object(iid).shape}, its target {tid} a "
                f"{target.object(tid).shape}"
            )
        out[tid] = iid
    missing = sorted(target_ids - set(out))
    if missing:
        raise GroundTruthPlanError(f"initial scene: no initial object for target {missing[0]}")
    return out


def ground_truth_plan(target: SceneSpec, initial: SceneSpec) -> Plan:
    """The oracle plan of a scene pair: GT levels, GT correspondence, GT poses."""
    try:
        graph = graph_from_edges(target.ids, target.dependencies)
    except CircularDependencyError as exc:
        raise GroundTruthPlanError(f"target scene: {exc}") from None
    correspondence = ground_truth_correspondence(target, initial)
    return plan_from_graph(
        graph,
        {o.id: o.pose for o in target.objects},
        {o.id: o.pose for o in initial.objects},
        correspondence,
        planner=GT_PLANNER_NAME,
        timing_s={"perception": 0.0, "graph": 0.0, "planning": 0.0},
        shapes={o.id: o.shape for o in target.objects},
    )
