r"""The SCL structured planner: dependency graph + correspondences → plan (CONTRACT.md §5).

Given the (acyclic) structural dependency graph of the target scene, the estimated target pose
of every object and, through the initial↔target correspondences, its estimated pose in the
initial scene, the plan moves every object once: steps are sorted by hierarchy id :math:`k`
(levels), then by independent substructure (weakly connected component), then by target id, so
the order is a topological order of the graph and reproducible.

:class:`DependencyPredictor` wraps a trained :class:`~scl.models.dependency.DependencyModel`
with its validation-chosen threshold :math:`t^*` and produces the graph from node features;
:func:`plan_scene` chains both and records the stage timings.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scl.core.geometry import Pose
from scl.models.dependency import DependencyModel
from scl.models.io import config_from_dict, load_metadata, load_model
from scl.models.posenc import PositionalEncoder, PositionalEncoderConfig
from scl.planning.features import PosedEmbeddedObject, detection_centroids
from scl.planning.graph import DependencyGraph, build_dependency_graph
from scl.planning.plan import Plan, PlanFormatError, PlanStep

__all__ = ["DependencyPredictor", "plan_from_detections", "plan_from_graph", "plan_scene"]


def plan_from_graph(
    graph: DependencyGraph,
    target_poses: Mapping[int, Pose],
    initial_poses: Mapping[int, Pose],
    correspondence: Mapping[int, int],
    planner: str = "scl",
    timing_s: Mapping[str, float] | None = None,
    skip_unmatched: bool = False,
    shapes: Mapping[int, str] | None = None,
) -> Plan:
    """Build the plan of a dependency graph.

    Args:
        graph: Acyclic dependency graph over target ids.
        target_poses: Target id -> estimated pose in the target scene (place pose).
        initial_poses: Initial id -> estimated pose in the initial scene (pick pose).
        correspondence: Target id -> initial id of the same physical object.
        planner: Name written to the plan.
        timing_s: Stage seconds to record.
        skip_unmatched: Leave out the steps of target objects without a correspondence (and
            the dependencies that name them) instead of failing; they are listed in
            ``extra["unmatched_targets"]``. For perceived scenes, where a misclassified object
            can leave a target without a partner of its class.
        shapes: Target id -> catalog class name, written to every step (``None``: steps
            without a shape).

    Raises:
        PlanFormatError: an object of the graph lacks a pose or a correspondence (unless
            skipped), or two target objects map to the same initial object.
    """
    level = graph.level_of
    comp = graph.component_of
    order = sorted(graph.ids, key=lambda oid: (level[oid], comp[oid], oid))
    unmatched = [tid for tid in order if tid not in correspondence]
    if unmatched and not skip_unmatched:
        raise PlanFormatError(f"<plan>: target object {unmatched[0]}: no initial correspondence")
    order = [tid for tid in order if tid in correspondence]
    used: dict[int, int] = {}
    steps = []
    for k, tid in enumerate(order):
        iid = int(correspondence[tid])
        if iid in used:
            raise PlanFormatError(
                f"<plan>: initial object {iid} corresponds to target objects {used[iid]} and {tid}"
            )
        used[iid] = tid
        if tid not in target_poses:
            raise PlanFormatError(f"<plan>: target object {tid}: no target pose")
        if iid not in initial_poses:
            raise PlanFormatError(f"<plan>: initial object {iid}: no initial pose")
        steps.append(
            PlanStep(
                step=k,
                level=level[tid],
                target_object=tid,
                initial_object=iid,
                pick_pose=initial_poses[iid],
                place_pose=target_poses[tid],
                component=comp[tid],
                shape=None if shapes is None else shapes[tid],
            )
        )
    extra: dict[str, Any] = {
        "graph": {
            "threshold": None if np.isnan(graph.threshold) else graph.threshold,
            "num_levels": graph.num_levels,
            "num_components": len(graph.components),
            "edge_confidence": [
                [a, b, round(c, 6)] for (a, b), c in zip(graph.edges, graph.confidence, strict=True)
            ],
            **graph.repair.to_dict(),
        }
    }
    edges = graph.edges
    if unmatched:
        extra["unmatched_targets"] = unmatched
        kept = set(order)
        edges = tuple((a, b) for a, b in edges if a in kept and b in kept)
    return Plan(planner, tuple(steps), edges, dict(timing_s or {}), extra)


@dataclass
class DependencyPredictor:
    """A trained dependency model with its decision threshold.

    Attributes:
        model: The network (evaluation mode).
        threshold: :math:`t^*` chosen on validation data.
        metadata: The model sidecar (config, metrics, training provenance).
        encoder: Positional encoder of the centroids (as in training).
    """

    model: DependencyModel
    threshold: float = 0.5
    metadata: Mapping[str, Any] | None = None
    encoder: PositionalEncoder | None = None

    def node_features(self, centroids: np.ndarray, embeddings: np.ndarray) -> torch.Tensor:
        """``(N, 511)`` input features ``[b(centroid) || embedding]`` of one scene."""
        enc = self.encoder or PositionalEncoder()
        c = torch.as_tensor(np.asarray(centroids, dtype=np.float64).reshape(-1, 3))
        e = torch.as_tensor(np.asarray(embeddings, dtype=np.float32).reshape(c.shape[0], -1))
        return torch.cat([enc(c).float(), e], dim=1)

    @staticmethod
    def load(path: str | Path, device: str = "cpu") -> DependencyPredictor:
        """Load weights written by ``scl train dependency`` (threshold from the sidecar)."""
        model = load_model(path, device)
        if not isinstance(model, DependencyModel):
            raise PlanFormatError(f"{path}: not a dependency model")
        meta = load_metadata(path)
        extra = meta.get("extra", {})
        threshold = float(extra.get("threshold", 0.5))
        enc_cfg = config_from_dict(PositionalEncoderConfig, extra.get("positional_encoder", {}))
        return DependencyPredictor(model, threshold, meta, PositionalEncoder(enc_cfg))

    @torch.no_grad()
    def probabilities(self, x: np.ndarray | torch.Tensor) -> np.ndarray:
        """``(N, N)`` edge probabilities of one scene from its ``(N, 511)`` node features
        (diagonal 0)."""
        xt = torch.as_tensor(np.asarray(x, dtype=np.float32) if not torch.is_tensor(x) else x)
        device = next(self.model.parameters()).device
        n = xt.shape[0]
        if n < 2:
            return np.zeros((n, n))
        self.model.eval()
        pair_index, logits = self.model(xt.to(device).float())
        prob = np.zeros((n, n))
        i, j = pair_index.cpu().numpy()
        prob[i, j] = torch.sigmoid(logits).double().cpu().numpy()
        return prob

    def graph(
        self, x: np.ndarray | torch.Tensor, ids: list[int] | None = None, repair: bool = True
    ) -> DependencyGraph:
        """The thresholded, repaired dependency graph of one scene."""
        return build_dependency_graph(self.probabilities(x), ids, self.threshold, repair)


def plan_scene(
    predictor: DependencyPredictor,
    node_features: np.ndarray | torch.Tensor,
    target_poses: Mapping[int, Pose],
    initial_poses: Mapping[int, Pose],
    correspondence: Mapping[int, int],
    ids: list[int] | None = None,
    repair: bool = True,
    timing_s: Mapping[str, float] | None = None,
) -> Plan:
    """Node features of the target scene → graph → plan, with ``graph`` and ``planning``
    seconds added to ``timing_s``.

    ``ids`` are the target ids of the feature rows (default: the keys of ``target_poses`` in
    their order).
    """
    ids = list(target_poses) if ids is None else list(ids)
    t0 = time.perf_counter()
    graph = predictor.graph(node_features, ids, repair)
    t1 = time.perf_counter()
    timing = {**(timing_s or {}), "graph": t1 - t0}
    plan = plan_from_graph(graph, target_poses, initial_poses, correspondence, "scl", timing)
    timing["planning"] = time.perf_counter() - t1
    return Plan(plan.planner, plan.steps, plan.dependencies, timing, plan.extra)


def plan_from_detections(
    predictor: DependencyPredictor,
    target_objects: list[PosedEmbeddedObject],
    initial_objects: list[PosedEmbeddedObject],
    correspondence: Mapping[int, int],
    repair: bool = True,
    timing_s: Mapping[str, float] | None = None,
) -> Plan:
    """The SCL plan from perceived objects (``scl.perception.DetectedObject`` lists).

    Target and initial objects are named by their position in the lists (the project's
    detected-object indices, CONTRACT.md §5); ``correspondence`` maps target index → initial
    index. Place poses are the target objects' estimated poses, pick poses the initial ones'.
    """
    t0 = time.perf_counter()
    centroids, embeddings = detection_centroids(target_objects)
    x = predictor.node_features(centroids, embeddings)
    target_poses = {k: Pose.from_matrix(o.T_world_object) for k, o in enumerate(target_objects)}
    initial_poses = {k: Pose.from_matrix(o.T_world_object) for k, o in enumerate(initial_objects)}
    features_s = time.perf_counter() - t0
    plan = plan_scene(
        predictor,
        x,
        target_poses,
        initial_poses,
        correspondence,
        ids=list(range(len(target_objects))),
        repair=repair,
        timing_s=timing_s,
    )
    timing = dict(plan.timing_s)
    timing["graph"] = timing.get("graph", 0.0) + features_s
    return Plan(plan.planner, plan.steps, plan.dependencies, timing, plan.extra)
