"""Scaling benchmark (issue 23; not a timed test): ``scl generate`` and ``scl evaluate
--planner oracle`` at 1 and 2 workers, on local processes and on a local Ray instance.

For every configuration it measures the wall time of the call, the part spent starting the
workers (spawning them, importing, building generators / loading models; Ray: creating the
actors on an instance started once beforehand, as on a cluster) and the rest, the work. It
checks that every configuration produced the same scenes (hashes of the scene files and the
renders) and the same episode records (every field but the clocks' ones), and derives the
per-scene and per-episode costs that ``docs/scale.md`` projects from: worker-seconds (wall
time × workers) and the CPU seconds the workers' processes used, which other jobs on the same
cores do not inflate.

The configurations run interleaved, ``--repeats`` times, and the best run of each is kept:
the machine's cores may be shared with other jobs (the load average before and after each run
is recorded), which only ever slows a run down.

Usage::

    nice -n 10 .venv/bin/python benchmarks/scaling.py --scenes 20 --episodes 4 --repeats 2 \\
        --out docs/results/scaling.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

from scl.core.provenance import git_commit, portable_command
from scl.data.generate import DatasetSettings, generate_dataset
from scl.data.storage import DatasetPaths, read_record
from scl.evaluation.episodes import without_wall_clock
from scl.evaluation.records import EpisodeRecords
from scl.run import evaluate_planner

CONFIGS = (("local", 1), ("local", 2), ("ray", 1), ("ray", 2))
OBJECTS, LEVELS = (8, 10), (3, 3)


def _load() -> float:
    return round(os.getloadavg()[0], 2)


def dataset_hash(root: Path, count: int) -> str:
    """One hash over every index's scene files and renders (HDF5 bytes hold timestamps)."""
    paths, h = DatasetPaths(root), hashlib.sha256()
    for i in range(count):
        h.update(paths.scene(i).read_bytes() + paths.initial(i).read_bytes())
        record = read_record(paths, i)
        for obs in (record.target_observation, record.initial_observation):
            for frame in obs.frames:
                h.update(frame.rgb.tobytes() + frame.depth_m.tobytes())
    return h.hexdigest()


def run_generate(backend: str, workers: int, scenes: int, seed: int) -> dict:
    folder = Path(tempfile.mkdtemp(prefix="scl-scaling-"))
    try:
        load = _load()
        s = generate_dataset(
            folder,
            DatasetSettings(num_scenes=scenes, seed=seed, objects=OBJECTS, levels=LEVELS),
            workers=workers,
            progress=False,
            backend=backend,
        )
        digest = dataset_hash(folder, scenes)
        size = sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    work = s.wall_s - s.startup_s
    return {
        "backend": backend,
        "workers": s.workers,
        "scenes": s.generated,
        "wall_s": round(s.wall_s, 2),
        "startup_s": round(s.startup_s, 2),
        "work_s": round(work, 2),
        "scenes_per_s": round(s.generated / work, 3),
        "scenes_per_s_with_startup": round(s.scenes_per_s, 3),
        "worker_s_per_scene": round(s.workers * work / s.generated, 3),
        "cpu_s_per_scene": round(s.cpu_s / s.generated, 3),
        "bytes_per_scene": size // s.generated,
        "load_before": load,
        "load_after": _load(),
        "hash": digest,
    }


def run_evaluate(backend: str, workers: int, episodes: int, seed: int) -> dict:
    folder = Path(tempfile.mkdtemp(prefix="scl-scaling-"))
    try:
        load, timing = _load(), {}
        t0 = time.perf_counter()
        summary = evaluate_planner(
            "oracle", episodes, OBJECTS, LEVELS, seed, progress=False, out=folder,
            workers=workers, backend=backend, timing=timing,
        )  # fmt: skip
        wall = time.perf_counter() - t0
        records = EpisodeRecords(folder, {k: v for k, v in summary.items() if k in _SETTINGS})
        rows = records.rows(episodes)
        digest = hashlib.sha256(
            json.dumps([without_wall_clock(r) for r in rows]).encode()
        ).hexdigest()
        cpu = sum(r["episode_cpu_s"] for r in rows) / episodes
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    work = timing["wall_s"] - timing["startup_s"]
    return {
        "backend": backend,
        "workers": timing["workers"],
        "episodes": episodes,
        "wall_s": round(wall, 2),
        "startup_s": round(timing["startup_s"], 2),
        "work_s": round(work, 2),
        "episodes_per_s": round(episodes / work, 4),
        "episodes_per_s_with_startup": round(episodes / wall, 4),
        "worker_s_per_episode": round(timing["workers"] * work / episodes, 2),
        "cpu_s_per_episode": round(cpu, 2),
        "success_rate": summary["success_rate"],
        "load_before": load,
        "load_after": _load(),
        "hash": digest,
    }


_SETTINGS = (
    "format", "planner", "num_scenes", "objects", "levels", "seed", "split", "sensors",
    "colors", "robots", "closed_loop", "wall_budget_s", "weights",
)  # fmt: skip


def best(runs: list[dict], rate: str) -> dict:
    """The fastest run of each configuration (others only lost time to other jobs)."""
    out = {}
    for r in runs:
        key = f"{r['backend']}-{r['workers']}"
        if key not in out or r[rate] > out[key][rate]:
            out[key] = r
    return out


def cpu_means(results: dict) -> dict:
    """CPU seconds per scene / episode of each configuration, averaged over its runs, and Ray's
    over local processes' at 2 workers: the cost that other jobs on the cores do not inflate."""
    out: dict = {}
    for kind, key in (("generate", "cpu_s_per_scene"), ("evaluate", "cpu_s_per_episode")):
        means = {}
        for backend, workers in CONFIGS:
            runs = [
                r[key]
                for r in results["all_runs"][kind]
                if r["backend"] == backend and r["workers"] == workers
            ]
            means[f"{backend}-{workers}"] = round(sum(runs) / len(runs), 3)
        out[kind] = {
            **means,
            "ray_vs_local_at_2_workers": round(means["ray-2"] / means["local-2"], 3),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--seed", type=int, default=2024, help="test-stream base seed")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument(
        "--derive-only",
        action="store_true",
        help="recompute the derived figures of an existing --out from its all_runs",
    )
    args = parser.parse_args(argv)
    if args.derive_only:
        results = json.loads(args.out.read_text())
        results["cpu_mean"] = cpu_means(results)
        args.out.write_text(json.dumps(results, indent=1) + "\n")
        return 0
    command = portable_command("benchmarks/scaling.py", argv if argv is not None else sys.argv[1:])
    commit = git_commit()  # of the code measured (a commit made meanwhile must not count)

    import ray

    t0 = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, configure_logging=False, log_to_driver=False,
             object_store_memory=256 * 1024**2)  # fmt: skip
    ray_init_s = time.perf_counter() - t0
    gen_runs, eval_runs = [], []
    try:
        for _ in range(args.repeats):
            for backend, workers in CONFIGS:
                r = run_generate(backend, workers, args.scenes, args.seed)
                print("generate", json.dumps(r), flush=True)
                gen_runs.append(r)
            for backend, workers in CONFIGS:
                r = run_evaluate(backend, workers, args.episodes, args.seed)
                print("evaluate", json.dumps(r), flush=True)
                eval_runs.append(r)
    finally:
        ray.shutdown()
    gen, ev = best(gen_runs, "scenes_per_s"), best(eval_runs, "episodes_per_s")
    results = {
        "command": command,
        "commit": commit,
        "machine": f"{os.cpu_count()}-core {platform.processor() or platform.machine()}, no GPU",
        "development_figures": True,
        "settings": {
            "objects": list(OBJECTS),
            "levels": list(LEVELS),
            "generate": "scl generate defaults: target + initial layout, 512 px renders",
            "evaluate": "scl evaluate --planner oracle, realistic sensors, open loop, test split",
            "seed": args.seed,
        },
        "ray_init_s": round(ray_init_s, 2),
        "identical": {
            "scenes": len({r["hash"] for r in gen_runs}) == 1,
            "episodes": len({r["hash"] for r in eval_runs}) == 1,
        },
        "generate": gen,
        "evaluate": ev,
        "ray_vs_local_at_2_workers": {
            "generate": round(gen["ray-2"]["scenes_per_s"] / gen["local-2"]["scenes_per_s"], 3),
            "evaluate": round(ev["ray-2"]["episodes_per_s"] / ev["local-2"]["episodes_per_s"], 3),
        },
        "speedup_2_vs_1_local": {
            "generate": round(gen["local-2"]["scenes_per_s"] / gen["local-1"]["scenes_per_s"], 3),
            "evaluate": round(ev["local-2"]["episodes_per_s"] / ev["local-1"]["episodes_per_s"], 3),
        },
        "all_runs": {"generate": gen_runs, "evaluate": eval_runs},
    }
    results["cpu_mean"] = cpu_means(results)
    print(json.dumps({k: results[k] for k in ("identical", "ray_vs_local_at_2_workers",
                                              "speedup_2_vs_1_local")}))  # fmt: skip
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
