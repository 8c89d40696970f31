"""The robot on compact structures (issue 20): ground-truth plans (``--planner oracle``) on
generated compact scenes, so that placing in contact is measured by itself. Each episode is what
``scl evaluate --planner oracle --family compact`` runs (:func:`scl.run.evaluate_episode`: open
loop, realistic sensors, one arm); the benchmark adds the scene's templates, so that success,
completion and failure reasons are given per template, and the wall time.

Writes ``OUT.json`` (default ``docs/results/compact_execution.json``: settings, the command,
the commit, the summary and one row per episode) after every episode; a rerun with the same
settings resumes, skipping the episodes already there. Development figures: the ``test``
stream (the held-out compact stream, docs/held-out.md, is for the lead only).

Usage::

    nice -n 10 .venv/bin/python benchmarks/compact_execution.py --scenes 200 --workers 2
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from scl.core.outputs import write_text_atomic
from scl.core.provenance import git_commit, portable_command

_GENERATOR: dict = {}


def run_episode(job: tuple[str, int, int, tuple[int, int], tuple[int, int]]) -> dict:
    """One episode (``family, seed, index, objects, levels``): its evaluation row (without the
    per-object lists) with the scene's templates and which of its structures were built."""
    from scl.data.seeds import scene_seed
    from scl.run import EpisodeSpec, evaluate_episode
    from scl.scenes.compact import make_generator

    family, seed, index, objects, levels = job
    key = (family, objects, levels)
    if key not in _GENERATOR:
        _GENERATOR.clear()
        _GENERATOR[key] = make_generator(family, objects, levels)
    gen = _GENERATOR[key]
    meta = gen.generate(scene_seed(seed, "test", index)).scene.meta
    spec = EpisodeSpec("oracle", seed, "test", index, "realistic", "random", 1, False)
    t0 = time.perf_counter()
    row = evaluate_episode(gen, spec, None)
    kinds = list(meta.get("kinds", [meta.get("family", "algorithm1")]))
    structure_of = list(meta.get("structures", [0] * row["objects"]))
    built = [True] * len(kinds)
    for k, ok in zip(structure_of, row["in_place"], strict=True):
        built[k] = built[k] and bool(ok)
    return {
        "index": index,
        "kind": meta.get("kind", kinds[0]),
        "kinds": kinds,
        "structures_built": built,
        "objects": row["objects"],
        "in_place": int(sum(row["in_place"])),
        "success": bool(row["success"]),
        "completion": float(row["completion"]),
        "steps_per_object": float(row["steps_per_object"]),
        "failure": row["failure"],
        "sim_time_s": round(float(row["sim_time_s"]), 2),
        "wall_time_s": round(time.perf_counter() - t0, 2),
        "position_error_mm": (
            round(1000 * float(np.mean(row["position_error"])), 3)
            if row["position_error"]
            else None
        ),
    }


def failure_reason(row: dict) -> str | None:
    """A short, id-free reason for an unsuccessful episode (``None`` when it succeeded)."""
    if row["success"]:
        return None
    text = row["failure"]
    if text is None:
        return "every block placed, some out of place when scored"
    text = re.sub(r"\d+(\.\d+)?", "N", text)
    return text.split(";")[0][:120]


def summarize(rows: list[dict]) -> dict:
    """Success, completion and failure reasons, over all episodes and per template (of the
    scene's main structure; and, structure by structure, for every template in the scenes)."""
    n = len(rows)
    per_main: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        per_main[r["kind"]].append(r)
    structures: dict[str, list[bool]] = defaultdict(list)
    for r in rows:
        for kind, ok in zip(r["kinds"], r["structures_built"], strict=True):
            structures[kind].append(bool(ok))
    reasons = Counter(failure_reason(r) for r in rows if not r["success"])
    return {
        "episodes": n,
        "success": sum(r["success"] for r in rows),
        "success_rate": sum(r["success"] for r in rows) / max(1, n),
        "completion_rate": sum(r["in_place"] for r in rows)
        / max(1, sum(r["objects"] for r in rows)),
        "mean_episode_completion": float(np.mean([r["completion"] for r in rows])) if rows else 0.0,
        "steps_per_object": float(np.mean([r["steps_per_object"] for r in rows])) if rows else 0.0,
        "wall_time_s_mean": float(np.mean([r["wall_time_s"] for r in rows])) if rows else 0.0,
        "wall_time_s_total": float(sum(r["wall_time_s"] for r in rows)),
        "failure_reasons": dict(reasons.most_common()),
        "by_main_template": {
            kind: {
                "episodes": len(rs),
                "success": sum(r["success"] for r in rs),
                "completion_rate": sum(r["in_place"] for r in rs) / sum(r["objects"] for r in rs),
                "failure_reasons": dict(
                    Counter(failure_reason(r) for r in rs if not r["success"]).most_common()
                ),
            }
            for kind, rs in sorted(per_main.items())
        },
        "structures_built_by_template": {
            kind: {"structures": len(v), "built": sum(v)} for kind, v in sorted(structures.items())
        },
        "failed_indices": [r["index"] for r in rows if not r["success"]],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--family", choices=("compact", "mixed", "algorithm1"), default="compact")
    parser.add_argument("--objects", default="8-10")
    parser.add_argument("--levels", default="3-3")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("docs/results/compact_execution.json"))
    args = parser.parse_args(argv)
    objects = tuple(int(v) for v in args.objects.split("-"))
    levels = tuple(int(v) for v in args.levels.split("-"))
    settings = {
        "planner": "oracle",
        "family": args.family,
        "split": "test",
        "seed": args.seed,
        "objects": list(objects),
        "levels": list(levels),
        "sensors": "realistic",
        "closed_loop": False,
        "robots": 1,
    }
    command = portable_command(
        "benchmarks/compact_execution.py", argv if argv is not None else sys.argv[1:]
    )
    rows: dict[int, dict] = {}
    if args.out.exists():
        old = json.loads(args.out.read_text())
        if old.get("settings") == settings:
            rows = {r["index"]: r for r in old.get("rows", [])}
    jobs = [
        (args.family, args.seed, i, objects, levels) for i in range(args.scenes) if i not in rows
    ]
    print(f"{len(jobs)} episodes to run ({len(rows)} already in {args.out})", flush=True)
    t0 = time.perf_counter()

    def record(row: dict, k: int) -> None:
        rows[row["index"]] = row
        done = [rows[i] for i in sorted(rows)]
        doc = {
            "what": "the robot (oracle plans, open loop, one arm) on generated compact scenes",
            "development_figures": True,
            "settings": settings,
            "command": command,
            "commit": git_commit(),
            "machine": "2-core Xeon, no GPU (shared with other jobs: wall times inflated)",
            "summary": summarize(done),
            "rows": done,
        }
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(args.out, json.dumps(doc, indent=1) + "\n")
        print(
            f"{k}/{len(jobs)} scene {row['index']} {row['kinds']}: success {row['success']} "
            f"({row['in_place']}/{row['objects']}) {row['failure'] or ''} "
            f"[{row['wall_time_s']:.0f} s; {time.perf_counter() - t0:.0f} s]",
            flush=True,
        )

    if args.workers > 1:
        from multiprocessing import get_context

        with get_context("spawn").Pool(args.workers, maxtasksperchild=20) as pool:
            for k, row in enumerate(pool.imap_unordered(run_episode, jobs), 1):
                record(row, k)
    else:
        for k, job in enumerate(jobs, 1):
            record(run_episode(job), k)
    summary = summarize([rows[i] for i in sorted(rows)])
    print(json.dumps({k: v for k, v in summary.items() if k != "by_main_template"}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
