"""Planning: dependency graph → structured multi-level plan (CONTRACT.md §5).

* :mod:`scl.planning.plan` — ``Plan`` / ``PlanStep`` and strict ``plan.json`` I/O;
* :mod:`scl.planning.graph` — threshold, cycle repair, hierarchy levels, independent
  substructures;
* :mod:`scl.planning.planner` — the SCL planner (graph + correspondences → plan) and the
  trained-model wrapper ``DependencyPredictor``.
"""

from scl.planning.features import detection_centroids, mesh_surface_centroid, object_centroid
from scl.planning.graph import (
    CircularDependencyError,
    CycleRepair,
    DependencyGraph,
    break_cycles,
    build_dependency_graph,
    find_cycle,
    graph_from_edges,
    threshold_edges,
    topological_levels,
    weak_components,
)
from scl.planning.plan import (
    PLAN_FORMAT,
    Plan,
    PlanFormatError,
    PlanStep,
    plan_from_dict,
    plan_to_dict,
    plan_to_json,
    read_plan,
    write_plan,
)
from scl.planning.planner import (
    DependencyPredictor,
    plan_from_detections,
    plan_from_graph,
    plan_scene,
)

__all__ = [
    "PLAN_FORMAT",
    "CircularDependencyError",
    "CycleRepair",
    "DependencyGraph",
    "DependencyPredictor",
    "Plan",
    "PlanFormatError",
    "PlanStep",
    "break_cycles",
    "build_dependency_graph",
    "detection_centroids",
    "find_cycle",
    "graph_from_edges",
    "mesh_surface_centroid",
    "object_centroid",
    "plan_from_detections",
    "plan_from_dict",
    "plan_from_graph",
    "plan_scene",
    "plan_to_dict",
    "plan_to_json",
    "read_plan",
    "threshold_edges",
    "topological_levels",
    "weak_components",
    "write_plan",
]
