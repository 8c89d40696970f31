"""Benchmark: inference time of graph + plan for one scene (the scene with the most objects).

For every scene of the given graph cache (``DIR/cache/graphs-*.npz`` written by ``scl train
dependency`` / ``scl evaluate-graph``), picks the largest one, then times, with one CPU thread:

- ``graph``: node features → 511-d input → GATv2 encoder → all-pairs decoder → probabilities →
  threshold, cycle repair, levels, components (:meth:`DependencyPredictor.graph`);
- ``planning``: graph + correspondences → plan (:func:`scl.planning.plan_from_graph`);

as the median (and p95) of ``--repeats`` runs after a warm-up. Perception is not included (it
has its own timing in ``scl evaluate-perception``).

Usage:
    .venv/bin/python benchmarks/dependency_inference.py --cache DIR/cache/graphs-....npz \
        --weights src/scl/weights/dependency.safetensors [--weights other.safetensors ...] \
        --out docs/results/dependency_inference.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from scl.core.geometry import Pose
from scl.planning import DependencyPredictor, plan_from_graph
from scl.training.graph_data import load_graph_cache


def _time(fn, repeats: int) -> tuple[float, float, float]:
    """(median wall s, p95 wall s, median process CPU s) of ``fn`` after a warm-up call. On a
    machine shared with other jobs the wall time includes waiting for a core; the CPU time is
    what the call needs (one thread)."""
    fn()
    ts, cs = [], []
    for _ in range(repeats):
        c, t = time.process_time(), time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
        cs.append(time.process_time() - c)
    return float(np.median(ts)), float(np.percentile(ts, 95)), float(np.median(cs))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", required=True, type=Path)
    ap.add_argument("--weights", action="append", required=True)
    ap.add_argument("--repeats", type=int, default=100)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    torch.set_num_threads(1)
    graphs, _ = load_graph_cache(args.cache)
    g = max(graphs, key=lambda s: s.num_nodes)
    ids = [int(i) if i >= 0 else 10_000 + k for k, i in enumerate(g.node_ids)]
    poses = {i: Pose(tuple(float(v) for v in c)) for i, c in zip(ids, g.centroids, strict=True)}

    report = {"scene": g.name, "objects": g.num_nodes, "threads": 1, "models": {}}
    for w in args.weights:
        pred = DependencyPredictor.load(w)

        def run(p=pred):
            return p.graph(p.node_features(g.centroids, g.embeddings), ids)

        graph_s, graph_p95, graph_cpu = _time(run, args.repeats)
        graph = run()
        plan_s, plan_p95, plan_cpu = _time(
            lambda gr=graph: plan_from_graph(gr, poses, poses, {i: i for i in ids}), args.repeats
        )
        report["models"][w] = {
            "parameters": sum(p.numel() for p in pred.model.parameters()),
            "file_bytes": Path(w).stat().st_size,
            "graph_s_median": graph_s,
            "graph_s_p95": graph_p95,
            "planning_s_median": plan_s,
            "planning_s_p95": plan_p95,
            "total_s_median": graph_s + plan_s,
            "graph_cpu_s_median": graph_cpu,
            "planning_cpu_s_median": plan_cpu,
            "total_cpu_s_median": graph_cpu + plan_cpu,
        }
        print(
            f"{w}: {g.num_nodes} objects, graph {graph_s * 1e3:.2f} ms (p95 "
            f"{graph_p95 * 1e3:.2f}), plan {plan_s * 1e3:.3f} ms; CPU: graph "
            f"{graph_cpu * 1e3:.2f} ms, plan {plan_cpu * 1e3:.3f} ms"
        )
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
