"""Ground-truth plans: the plan an oracle planner writes for a (target, initial) scene pair.

Levels come from the target scene's ground-truth dependencies (topological levels, bottom
first), pick poses are the initial scene's poses and place poses the target scene's. The
correspondence is the generated layout's ``meta["target_ids"]`` when the initial scene has one
(initial object k is the target object ``target_ids[k]``), otherwise it is computed from the
shapes and poses (:func:`ground_truth_correspondence`). This isolates the robot layer: nothing
here is estimated.

Error messages name the scenes ``the target`` and ``the initial scene`` unless the caller passes
``target_name``/``initial_name`` (for instance the files the scenes came from).
"""

from __future__ import annotations

from scl.core.errors import SclError
from scl.core.scene import SceneSpec, inventory_difference
from scl.perception.correspondence import PosedObject, match_objects
from scl.planning.graph import CircularDependencyError, graph_from_edges
from scl.planning.plan import Plan
from scl.planning.planner import plan_from_graph

GT_PLANNER_NAME = "oracle"


class GroundTruthPlanError(SclError):
    """The scene pair cannot be planned by the oracle (other blocks, bad target ids, a cycle)."""


def ground_truth_correspondence(
    target: SceneSpec,
    initial: SceneSpec,
    *,
    target_name: str = "the target",
    initial_name: str = "the initial scene",
) -> dict[int, int]:
    """Target id → initial id of the block that goes there.

    Both scenes must hold the same multiset of shapes (else the error says what differs). A
    generated layout names its blocks in ``initial.meta["target_ids"]``, indexed by the initial
    object id (the layout writes ids 0 … N−1), and that is used as it is. Any other initial
    scene (a hand-written one: the contract's meta is free-form) is matched by
    :func:`_match_by_shape`.
    """
    difference = inventory_difference(
        target, initial, target_name=target_name, initial_name=initial_name
    )
    if difference is not None:
        raise GroundTruthPlanError(difference)
    if initial.meta and "target_ids" in initial.meta:
        return _from_target_ids(target, initial, f"{initial_name}: meta.target_ids")
    return _match_by_shape(target, initial)


def _from_target_ids(target: SceneSpec, initial: SceneSpec, where: str) -> dict[int, int]:
    """The correspondence a generated layout records; ``where`` prefixes every error."""
    raw = initial.meta["target_ids"]
    if not isinstance(raw, list):
        raise GroundTruthPlanError(f"{where}: expected a list of target ids")
    initial_ids = set(initial.ids)
    target_ids = set(target.ids)
    out: dict[int, int] = {}
    for iid, tid in enumerate(raw):
        if iid not in initial_ids:
            raise GroundTruthPlanError(f"{where}[{iid}]: no initial object {iid}")
        if isinstance(tid, bool) or not isinstance(tid, int) or tid not in target_ids:
            raise GroundTruthPlanError(f"{where}[{iid}]: unknown target object {tid!r}")
        if tid in out:
            raise GroundTruthPlanError(f"{where}: target object {tid} appears twice")
        if initial.object(iid).shape != target.object(tid).shape:
            raise GroundTruthPlanError(
                f"{where}[{iid}]: initial object {iid} is a {initial.object(iid).shape}, its "
                f"target {tid} a {target.object(tid).shape}"
            )
        out[tid] = iid
    missing = sorted(target_ids - set(out))
    if missing:
        raise GroundTruthPlanError(f"{where}: no initial object for target object {missing[0]}")
    return out


def _match_by_shape(target: SceneSpec, initial: SceneSpec) -> dict[int, int]:
    """Blocks of one shape are interchangeable, so each shape's target and initial objects are
    paired by the learned planner's own rule (:func:`scl.perception.correspondence.
    match_objects`): the minimum-cost one-to-one assignment (scipy's ``linear_sum_assignment``)
    of the symmetry-aware rotation each block needs plus a small distance term. The robot turns
    blocks as little as possible, ties go to the shorter move, and the oracle and the learned
    planner differ only in what they perceive. Deterministic: the costs depend only on the two
    scenes, and the assignment on the costs (exact ties between equally good pairings excepted).
    The inventories must be equal (checked by the caller), so every object is paired.
    """
    matching = match_objects(
        [PosedObject(o.class_index, o.pose) for o in target.objects],
        [PosedObject(o.class_index, o.pose) for o in initial.objects],
    )
    return {
        target.objects[c.target_index].id: initial.objects[c.initial_index].id
        for c in matching.pairs
    }


def ground_truth_plan(
    target: SceneSpec,
    initial: SceneSpec,
    *,
    target_name: str = "the target",
    initial_name: str = "the initial scene",
) -> Plan:
    """The oracle plan of a scene pair: GT levels, GT (or shape-matched) correspondence, GT
    poses. Raises :class:`GroundTruthPlanError` with a one-line message that names the scenes
    by ``target_name`` and ``initial_name``."""
    try:
        graph = graph_from_edges(target.ids, target.dependencies)
    except CircularDependencyError as exc:
        raise GroundTruthPlanError(f"{target_name}: {exc}") from None
    correspondence = ground_truth_correspondence(
        target, initial, target_name=target_name, initial_name=initial_name
    )
    return plan_from_graph(
        graph,
        {o.id: o.pose for o in target.objects},
        {o.id: o.pose for o in initial.objects},
        correspondence,
        planner=GT_PLANNER_NAME,
        timing_s={"perception": 0.0, "graph": 0.0, "planning": 0.0},
        shapes={o.id: o.shape for o in target.objects},
    )
