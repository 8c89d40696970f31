"""Graph metrics of a dependency model on held-out scenes.

Per scene, the model's edge probabilities are thresholded at :math:`t^*` and cycle-repaired
exactly as the planner does (:func:`scl.planning.build_dependency_graph`); the predicted pairs
are mapped to ground-truth object ids (a pair touching a false detection is a false positive; a
ground-truth pair touching a missed object is a false negative) and compared with the truth:

- **edge precision / recall / F1**, micro-averaged over all scenes;
- **exact-graph rate**: share of scenes whose predicted edge set equals the truth (and whose
  objects were all detected, with no false detection);
- **exact-levels rate**: share of scenes whose hierarchy id of every object (longest-path
  layers, :func:`scl.planning.topological_levels`) equals the one of the true graph;
- **cycle rate**: share of scenes whose thresholded graph had a cycle (repaired);
- the same edge figures and exact rate *before* the repair, for reference.

:func:`sweep_thresholds` computes the raw (pre-repair) F1 and exact rate for a grid of
thresholds in one vectorised pass; the trainer uses it to choose :math:`t^*` on validation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from scl.planning.graph import build_dependency_graph, graph_from_edges
from scl.training.graph_data import SceneGraph

__all__ = ["GraphMetrics", "evaluate_graphs", "sweep_thresholds", "threshold_grid"]


@dataclass(frozen=True)
class GraphMetrics:
    """Graph metrics over a set of scenes (see the module docstring)."""

    scenes: int
    threshold: float
    edge_precision: float
    edge_recall: float
    edge_f1: float
    exact_graph_rate: float
    exact_levels_rate: float
    cycle_rate: float
    raw_edge_f1: float
    raw_exact_graph_rate: float
    true_edges: int
    predicted_edges: int
    missed_objects: int
    false_detections: int

    def to_dict(self) -> dict[str, float | int]:
        return asdict(self)


def threshold_grid() -> NDArray[np.float64]:
    """Candidate thresholds: 0.02 … 0.98 in steps of 0.01."""
    return np.round(np.arange(0.02, 0.985, 0.01), 2)


def _prf(tp: int, fp: int, fn: int) -> tuple[float, float, float]:
    p = tp / (tp + fp) if tp + fp else 1.0
    r = tp / (tp + fn) if tp + fn else 1.0
    f = 2 * p * r / (p + r) if p + r else 0.0
    return p, r, f


def _pairs(p: NDArray[np.float64]) -> NDArray[np.bool_]:
    return ~np.eye(p.shape[0], dtype=bool)


def sweep_thresholds(
    graphs: Sequence[SceneGraph],
    probs: Sequence[NDArray[np.float64]],
    thresholds: NDArray[np.float64] | None = None,
) -> dict[str, NDArray[np.float64]]:
    """Raw (before cycle repair) edge F1 and exact-graph rate for every threshold.

    Returns:
        ``{"threshold": (T,), "f1": (T,), "exact": (T,)}``.
    """
    ts = threshold_grid() if thresholds is None else np.asarray(thresholds, dtype=np.float64)
    values, labels, scene_of = [], [], []
    extra_fn = 0
    imperfect = np.zeros(len(graphs), dtype=bool)
    for k, (g, p) in enumerate(zip(graphs, probs, strict=True)):
        mask = _pairs(p)
        values.append(p[mask])
        labels.append(g.adjacency()[mask])
        scene_of.append(np.full(int(mask.sum()), k))
        known = set(g.node_ids[g.node_ids >= 0].tolist())
        missed_edges = sum(1 for a, b in g.gt_edges if a not in known or b not in known)
        extra_fn += missed_edges
        imperfect[k] = g.missed > 0 or g.false_nodes > 0
    v = np.concatenate(values) if values else np.zeros(0)
    y = np.concatenate(labels).astype(bool) if labels else np.zeros(0, bool)
    s = np.concatenate(scene_of) if scene_of else np.zeros(0, int)
    f1 = np.zeros(len(ts))
    exact = np.zeros(len(ts))
    for k, t in enumerate(ts):
        pred = v > t
        tp = int(np.sum(pred & y))
        fp = int(np.sum(pred & ~y))
        fn = int(np.sum(~pred & y)) + extra_fn
        f1[k] = _prf(tp, fp, fn)[2]
        wrong = np.bincount(s[pred != y], minlength=len(graphs)) > 0
        exact[k] = float(np.mean(~(wrong | imperfect))) if len(graphs) else 0.0
    return {"threshold": ts, "f1": f1, "exact": exact}


def choose_threshold(sweep: dict[str, NDArray[np.float64]]) -> float:
    """The threshold of highest raw F1; ties: higher exact rate, then closest to 0.5."""
    ts, f1, ex = sweep["threshold"], sweep["f1"], sweep["exact"]
    order = sorted(range(len(ts)), key=lambda k: (-f1[k], -ex[k], abs(ts[k] - 0.5)))
    return float(ts[order[0]])


def evaluate_graphs(
    graphs: Sequence[SceneGraph],
    probs: Sequence[NDArray[np.float64]],
    threshold: float,
    repair: bool = True,
) -> GraphMetrics:
    """Metrics of the planner's graphs (threshold + cycle repair) against the truth."""
    tp = fp = fn = 0
    rtp = rfp = rfn = 0
    exact = exact_levels = cycles = raw_exact = 0
    true_edges = pred_edges = missed = false = 0
    for g, p in zip(graphs, probs, strict=True):
        node_keys = [int(i) if i >= 0 else -(k + 1) for k, i in enumerate(g.node_ids)]
        graph = build_dependency_graph(p, node_keys, threshold, repair=True)
        truth = {(int(a), int(b)) for a, b in g.gt_edges}
        pred = set(graph.edges) if repair else None
        above = np.argwhere((p > threshold) & _pairs(p))
        raw = {(node_keys[i], node_keys[j]) for i, j in above}
        if pred is None:
            pred = raw
        t = len(pred & truth)
        tp, fp, fn = tp + t, fp + len(pred) - t, fn + len(truth) - t
        rt = len(raw & truth)
        rtp, rfp, rfn = rtp + rt, rfp + len(raw) - rt, rfn + len(truth) - rt
        complete = g.missed == 0 and g.false_nodes == 0
        exact += int(complete and pred == truth)
        raw_exact += int(complete and raw == truth)
        cycles += int(graph.repair.repaired)
        if complete:
            true_levels = graph_from_edges(g.gt_ids.tolist(), sorted(truth)).level_of
            exact_levels += int(all(graph.level_of[k] == true_levels[k] for k in true_levels))
        true_edges += len(truth)
        pred_edges += len(pred)
        missed += g.missed
        false += g.false_nodes
    m = max(len(graphs), 1)
    p_, r_, f_ = _prf(tp, fp, fn)
    return GraphMetrics(
        scenes=len(graphs),
        threshold=float(threshold),
        edge_precision=p_,
        edge_recall=r_,
        edge_f1=f_,
        exact_graph_rate=exact / m,
        exact_levels_rate=exact_levels / m,
        cycle_rate=cycles / m,
        raw_edge_f1=_prf(rtp, rfp, rfn)[2],
        raw_exact_graph_rate=raw_exact / m,
        true_edges=true_edges,
        predicted_edges=pred_edges,
        missed_objects=missed,
        false_detections=false,
    )
