"""Benchmark: cost of the compact family (issue 20) per template, single process.

For each template, ``--seeds`` scenes of that template alone (object and level ranges that fit
one structure), then the default bucket (8–10 objects, 3 levels, all templates with companions):
attempts and seconds per kept scene (structure + physics), rejection reasons, and how many kept
scenes also pass ``robust_stability`` (``--robust-trials`` perturbed rebuilds, timed apart).

Usage:
    .venv/bin/python benchmarks/compact_family.py --seeds 50 --out docs/results/compact_family.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scl.data.seeds import scene_seed
from scl.scenes.compact import KINDS, CompactConfig, CompactGenerator
from scl.scenes.generator import GenerationError
from scl.sim.robustness import robust_stability

SINGLE_RANGES = {
    "row": ((2, 6), (1, 1)),
    "wall": ((4, 16), (2, 4)),
    "pyramid": ((3, 15), (2, 5)),
    "colonnade": ((5, 12), (2, 3)),
    "arch": ((3, 4), (2, 3)),
    "tower": ((2, 6), (2, 6)),
    "split_level": ((4, 6), (3, 5)),
}
"""Object and level ranges in which each template builds one structure per scene."""


@dataclass(frozen=True)
class Bucket:
    """One benchmarked configuration."""

    name: str
    config: CompactConfig


def buckets() -> list[Bucket]:
    out = []
    for kind in KINDS:
        objects, levels = SINGLE_RANGES[kind]
        out.append(Bucket(kind, CompactConfig(objects=objects, levels=levels, kinds=(kind,))))
    out.append(Bucket("all (8-10 objects, 3 levels)", CompactConfig()))
    return out


def run_bucket(bucket: Bucket, seeds: int, base_seed: int, robust_trials: int) -> dict:
    attempts, rejections, objects, levels = [], Counter(), [], Counter()
    kinds: Counter[str] = Counter()
    failures, robust_passed, robust_s = 0, 0, 0.0
    start = time.perf_counter()
    generate_s = 0.0
    with CompactGenerator(bucket.config) as gen:
        for i in range(seeds):
            seed = scene_seed(base_seed, "test", i)
            t0 = time.perf_counter()
            try:
                result = gen.generate(seed)
            except GenerationError:
                failures += 1
                generate_s += time.perf_counter() - t0
                continue
            generate_s += time.perf_counter() - t0
            scene = result.scene
            attempts.append(result.attempts)
            rejections.update(result.rejections)
            objects.append(len(scene.objects))
            levels[scene.meta["num_levels"]] += 1
            kinds.update(scene.meta["kinds"])
            if robust_trials:
                t1 = time.perf_counter()
                report = robust_stability(scene, trials=robust_trials, seed=(seed, 1))
                robust_s += time.perf_counter() - t1
                robust_passed += int(report.passed)
    kept = len(attempts)
    return {
        "bucket": bucket.name,
        "objects": list(bucket.config.objects),
        "levels": list(bucket.config.levels),
        "seeds": seeds,
        "kept": kept,
        "failed_seeds": failures,
        "attempts_per_scene": float(np.mean(attempts)) if kept else None,
        "max_attempts": int(max(attempts)) if kept else None,
        "seconds_per_scene": generate_s / seeds,
        "rejections": dict(rejections),
        "mean_objects": float(np.mean(objects)) if kept else None,
        "num_levels": {str(k): v for k, v in sorted(levels.items())},
        "structures": dict(kinds),
        "robust_trials": robust_trials,
        "robust_passed": robust_passed if robust_trials else None,
        "robust_seconds_per_scene": robust_s / kept if robust_trials and kept else None,
        "wall_s": time.perf_counter() - start,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--robust-trials", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    rows = []
    print("| structures | kept | attempts/scene | s/scene | robust | rejections |")
    print("|---|---|---|---|---|---|")
    for bucket in buckets():
        row = run_bucket(bucket, args.seeds, args.seed, args.robust_trials)
        rows.append(row)
        attempts = row["attempts_per_scene"]
        robust = f"{row['robust_passed']}/{row['kept']}" if args.robust_trials else "-"
        print(
            f"| {row['bucket']} | {row['kept']}/{row['seeds']} | "
            f"{attempts if attempts is None else round(attempts, 2)} | "
            f"{row['seconds_per_scene']:.2f} | {robust} | {row['rejections']} |",
            flush=True,
        )
    if args.out is not None:
        doc = {
            "benchmark": "benchmarks/compact_family.py",
            "command": f"benchmarks/compact_family.py --seeds {args.seeds} --seed {args.seed} "
            f"--robust-trials {args.robust_trials}",
            "machine": platform.processor() or platform.machine(),
            "seed_stream": "scene_seed(seed, 'test', i)",
            "rows": rows,
        }
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
