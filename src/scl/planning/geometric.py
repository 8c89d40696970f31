"""The ``geometric`` planner's dependency graph: no learning, only the estimated target poses and
the catalog meshes.

Block *a* rests on block *b* when the vertical rays under *a*'s footprint meet *b*'s surface just
below *a*'s underside (:func:`scl.planning.support.resting_on`: enough of *a*'s lines, within
millimetres). The graph then goes through the same thresholding, cycle repair, levels and
planner as the learned one (:func:`scl.planning.planner.plan_from_graph`), so the comparison with
``scl`` asks one question: does learning the graph help over reading it off the estimated
geometry?
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from scl.planning.graph import DependencyGraph, build_dependency_graph
from scl.planning.support import BlockBelief, RayConfig, resting_on

__all__ = ["geometric_graph"]


def geometric_graph(
    blocks: Mapping[int, BlockBelief], config: RayConfig | None = None, repair: bool = True
) -> DependencyGraph:
    """The dependency graph of ``blocks`` (target id → class and estimated pose): an edge
    ``(a, b)`` for every support the ray test finds, confidence 1 (cycles, which
    interpenetrating estimates can make, repaired as for the learned graph)."""
    ids = sorted(blocks)
    index = {oid: k for k, oid in enumerate(ids)}
    prob = np.zeros((len(ids), len(ids)))
    for a, below in resting_on(blocks, config).items():
        for b in below:
            prob[index[a], index[b]] = 1.0
    return build_dependency_graph(prob, ids, threshold=0.5, repair=repair)
