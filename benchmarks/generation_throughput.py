"""Benchmark: dataset generation throughput (scenes/s) with 1 and 2 worker processes.

Measures the real ``scl generate`` code path (structure + physics checks + renders + HDF5 writes)
for 8–10-object, 3-level scenes, in two configurations:
  * ``full``:   target observation + initial layout + its observation (what ``scl generate``
                writes by default),
  * ``target``: target observation only (``--no-initial``).

Usage:
    .venv/bin/python benchmarks/generation_throughput.py --scenes 100 \
        --out docs/results/generation_throughput.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
from pathlib import Path

from scl.data.generate import DatasetSettings, generate_dataset


def run(num_scenes: int, workers: int, initial: bool, seed: int) -> dict:
    folder = Path(tempfile.mkdtemp(prefix="scl-bench-"))
    try:
        settings = DatasetSettings(num_scenes=num_scenes, seed=seed, initial=initial)
        summary = generate_dataset(folder, settings, workers=workers, progress=False)
        size = sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    rate = summary.scenes_per_s
    return {
        "workers": workers,
        "scenes": summary.generated,
        "wall_s": round(summary.wall_s, 2),
        "scenes_per_s": round(rate, 3),
        "scenes_per_s_per_worker": round(rate / workers, 3),
        "attempts": summary.attempts,
        "rejected_attempts": sum(summary.rejections.values()),
        "bytes_per_scene": size // max(summary.generated, 1),
        "minutes_for_10000": round(10000 / rate / 60, 1) if rate else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=120)
    parser.add_argument("--seed", type=int, default=2024)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    results = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version()}}
    for config, initial in (("target", False), ("full", True)):
        rows = [run(args.scenes, w, initial, args.seed) for w in (1, 2)]
        rows[1]["scaling_vs_1_worker"] = round(rows[1]["scenes_per_s"] / rows[0]["scenes_per_s"], 2)
        results[config] = rows
        for r in rows:
            print(config, json.dumps(r))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
