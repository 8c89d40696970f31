"""Benchmark: generation cost per evaluation bucket (objects and levels), single process.

Usage:
    .venv/bin/python benchmarks/generator_buckets.py --scenes 8
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

from scl.data.seeds import scene_seed
from scl.scenes.generator import GeneratorConfig, StructureGenerator

BUCKETS = [
    ((8, 10), (3, 3)),
    ((10, 14), (3, 3)),
    ((15, 19), (3, 3)),
    ((20, 24), (3, 3)),
    ((8, 12), (1, 1)),
    ((8, 12), (2, 2)),
    ((10, 14), (4, 4)),
    ((10, 14), (5, 5)),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print("| objects | levels | s/scene | attempts/scene | mean objects | rejections |")
    print("|---|---|---|---|---|---|")
    for objects, levels in BUCKETS:
        with StructureGenerator(GeneratorConfig(objects=objects, levels=levels)) as gen:
            start, attempts, count, rejections = time.perf_counter(), 0, 0, Counter()
            for i in range(args.scenes):
                result = gen.generate(scene_seed(args.seed, "test", i))
                attempts += result.attempts
                count += len(result.scene.objects)
                rejections.update(result.rejections)
            dt = (time.perf_counter() - start) / args.scenes
        print(
            f"| {objects[0]}–{objects[1]} | {levels[0]} | {dt:.2f} | {attempts / args.scenes:.2f} "
            f"| {count / args.scenes:.1f} | {dict(rejections)} |"
        )


if __name__ == "__main__":
    main()
