"""Every planner that perceives, behind one call: the order of the steps from the same perceived
objects and correspondences (CONTRACT.md §6's planner names).

:func:`plan_perceived` is what :func:`scl.pipeline.plan_from_observations` calls after the shared
front end (perception, classes against the inventory, correspondence). The ``oracle`` planner
does not perceive and is not here: it reads the scene files, on the world side
(:mod:`scl.execution.gt_plan`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from scl.core.geometry import Pose
from scl.planning.baselines import MLPSelector, classical_plan, mlp_plan
from scl.planning.features import PosedEmbeddedObject, detection_centroids
from scl.planning.geometric import geometric_graph
from scl.planning.graph import DependencyGraph
from scl.planning.plan import Plan
from scl.planning.planner import DependencyPredictor, plan_from_graph
from scl.planning.support import BlockBelief, RayConfig

__all__ = [
    "PERCEIVING_PLANNERS",
    "PLANNERS",
    "PlanRequest",
    "PlannerUnavailableError",
    "plan_perceived",
]

PERCEIVING_PLANNERS = ("scl", "mlp", "classical-random", "classical-iterative", "geometric")
"""The planners that plan from the cameras' images."""
PLANNERS = (*PERCEIVING_PLANNERS, "oracle")
"""Every planner name (``oracle``: the scene files' ground truth, an upper bound)."""


class PlannerUnavailableError(ValueError):
    """A planner that cannot plan this input (weights missing, too many objects for its slots)."""


@dataclass(frozen=True)
class PlanRequest:
    """What every perceiving planner starts from (perception's ids throughout).

    Attributes:
        targets: The target detections (class, estimated pose, embedding), index = target id.
        initial_classes: Initial id → perceived class.
        target_poses: Target id → place pose (the plan's estimate).
        initial_poses: Initial id → pick pose.
        correspondence: Target id → initial id (targets without a partner are left out).
        shapes: Target id → class name written to the steps.
    """

    targets: Sequence[PosedEmbeddedObject]
    initial_classes: Mapping[int, int]
    target_poses: Mapping[int, Pose]
    initial_poses: Mapping[int, Pose]
    correspondence: Mapping[int, int]
    shapes: Mapping[int, str]

    def target_blocks(self) -> dict[int, BlockBelief]:
        return {
            k: BlockBelief(int(o.class_index), self.target_poses[k])
            for k, o in enumerate(self.targets)
        }

    def initial_blocks(self) -> dict[int, BlockBelief]:
        return {
            i: BlockBelief(int(c), self.initial_poses[i]) for i, c in self.initial_classes.items()
        }


def plan_perceived(
    planner: str,
    request: PlanRequest,
    *,
    predictor: DependencyPredictor | None = None,
    mlp: MLPSelector | None = None,
    graph: DependencyGraph | None = None,
    seed: int = 0,
    repair: bool = True,
    rays: RayConfig | None = None,
) -> Plan:
    """The plan of ``planner`` (one of :data:`PERCEIVING_PLANNERS`).

    Args:
        planner: The planner's name.
        request: The shared inputs.
        predictor: The learned graph model (``scl``).
        mlp: The selection network (``mlp``).
        graph: A dependency graph over the target ids to plan from instead of the learned one
            (``scl`` only; the graph-oracle ablation, given by the world side).
        seed: The random planner's seed.
        repair: Repair cycles of a learned or geometric graph.
        rays: The ray test's tolerances (classical and geometric planners).
    """
    if planner not in PERCEIVING_PLANNERS:
        raise PlannerUnavailableError(
            f"unknown planner {planner!r} (available: {', '.join(PERCEIVING_PLANNERS)})"
        )
    if graph is not None and planner != "scl":
        raise PlannerUnavailableError(f"a given graph replaces the learned one; {planner} has none")
    ids = list(range(len(request.targets)))
    common = (request.target_poses, request.initial_poses, request.correspondence)
    if planner in ("scl", "geometric"):
        if graph is None and planner == "scl":
            if predictor is None:
                raise PlannerUnavailableError("the scl planner needs the dependency model")
            centroids, embeddings = detection_centroids(request.targets)
            x = predictor.node_features(centroids, embeddings)
            graph = predictor.graph(x, ids, repair)
        elif graph is None:
            graph = geometric_graph(request.target_blocks(), rays, repair)
        return plan_from_graph(
            graph, *common, planner=planner, skip_unmatched=True, shapes=request.shapes
        )
    if planner == "mlp":
        if mlp is None:
            raise PlannerUnavailableError(
                "the mlp planner needs its weights (mlp_baseline.safetensors in the weights "
                "folder; `scl train mlp-baseline`)"
            )
        if len(request.correspondence) > mlp.max_objects:
            raise PlannerUnavailableError(
                f"the MLP baseline has {mlp.max_objects} object slots; "
                f"{len(request.correspondence)} objects to plan"
            )
        embeddings = {k: np.asarray(o.embedding, np.float32) for k, o in enumerate(request.targets)}
        return _with_unmatched(
            mlp_plan(
                mlp,
                request.target_blocks(),
                embeddings,
                request.initial_blocks(),
                request.correspondence,
                request.shapes,
            ),
            ids,
            request.correspondence,
        )
    mode = planner.removeprefix("classical-")
    plan = classical_plan(
        mode,
        request.target_blocks(),
        request.initial_poses,
        request.correspondence,
        request.shapes,
        seed,
        rays,
    )
    return _with_unmatched(plan, ids, request.correspondence)


def _with_unmatched(plan: Plan, ids: Sequence[int], correspondence: Mapping[int, int]) -> Plan:
    """``plan`` with ``extra["unmatched_targets"]`` (as :func:`plan_from_graph` writes it)."""
    unmatched = [t for t in ids if t not in correspondence]
    if not unmatched:
        return plan
    from dataclasses import replace

    return replace(plan, extra={**plan.extra, "unmatched_targets": unmatched})
