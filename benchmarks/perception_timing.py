"""Benchmark: seconds of the whole perception of one observation, on this CPU.

Runs :func:`scl.perception.pipeline.perceive_detailed` (shipped weights) on the noisy target
and initial observations of the first ``--limit`` scenes of a dataset, one torch thread, and
records per observation the wall seconds of every stage and the process CPU seconds of the
whole call. On a machine shared with other jobs the wall time includes waiting for a core; the
CPU seconds are what the call itself needs (equal to the wall time on an idle core, for this
single-threaded work). The first call (which builds the per-class model lookup grids and warms
PyTorch up) is reported apart as ``cold_start``.

Usage:
    .venv/bin/python benchmarks/perception_timing.py --data runs/data/test10 --limit 10 \
        --out docs/results/perception/timing.json
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import torch

from scl.data.seeds import EVAL_NOISE_SEED
from scl.data.storage import DatasetPaths, read_record
from scl.evaluation.perception import quantiles
from scl.perception.pipeline import PerceptionModels, perceive_detailed
from scl.training.data import noise_rng, noisy_observation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--limit", type=int, default=10)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    models = PerceptionModels.load()
    paths = DatasetPaths(Path(args.data))
    rows = []
    cold = None
    for index in range(args.limit):
        rec = read_record(paths, index)
        kinds = (("target", rec.target_observation), ("initial", rec.initial_observation))
        for which, obs in kinds:
            if obs is None:
                continue
            noisy = noisy_observation(obs, noise_rng(EVAL_NOISE_SEED, index, which))
            c0, w0 = time.process_time(), time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                result = perceive_detailed(noisy, models)
            row = {
                "index": index,
                "which": which,
                "objects": len(result.objects),
                "cpu_s": time.process_time() - c0,
                "wall_s": time.perf_counter() - w0,
                "stages_wall_s": dict(result.timings_s),
            }
            if cold is None:
                cold = row
            else:
                rows.append(row)
    summary = {
        "data": args.data,
        "observations": len(rows),
        "threads": 1,
        "cold_start": cold,
        "cpu_s": quantiles([r["cpu_s"] for r in rows]),
        "wall_s": quantiles([r["wall_s"] for r in rows]),
        "target_cpu_s": quantiles([r["cpu_s"] for r in rows if r["which"] == "target"]),
        "stages_wall_s": {
            k: quantiles([r["stages_wall_s"][k] for r in rows]) for k in rows[0]["stages_wall_s"]
        },
        "rows": rows,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps({k: v for k, v in summary.items() if k != "rows"}, indent=1))


if __name__ == "__main__":
    main()
