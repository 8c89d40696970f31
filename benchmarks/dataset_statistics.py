"""Benchmark: statistics of generated structures, and a reload-stability check of every scene.

Generates N scenes with ``scl generate --no-observations`` (observations do not change the
structures), then reports objects per scene, levels, the share of bridges (objects resting on two
or more supports), the share of non-axis-aligned placements, the share of tilted placements,
the rejection rate, and re-loads every kept scene file into a fresh world to test its stability.

Usage:
    .venv/bin/python benchmarks/dataset_statistics.py --scenes 1000 --workers 2 \
        --out docs/results/dataset_statistics.json
"""

from __future__ import annotations

import argparse
import json
import tempfile
from collections import Counter
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from scl.core.scene import read_scene
from scl.data.generate import DatasetSettings, generate_dataset
from scl.data.storage import DatasetPaths
from scl.objects import get_class

AXIS_TOL_RAD = np.radians(1.0)


def axis_aligned(R: np.ndarray) -> bool:
    """Whether each object axis is within 1° of a world axis (R ≈ a signed permutation)."""
    return bool(np.all(np.max(np.abs(R), axis=0) > np.cos(AXIS_TOL_RAD)))


def tilt_rad(shape: str, orientation_name: str, R: np.ndarray) -> float:
    """Angle between the object's resting-face normal (pointing up) and world +z."""
    rest = next(r for r in get_class(shape).resting if r.name == orientation_name)
    up = R @ -np.asarray(rest.down_normal, dtype=np.float64)
    return float(np.arccos(np.clip(up[2], -1, 1)))


def reload_stable(path: str) -> tuple[bool, float]:
    from scl.sim.physics_checks import check_stability
    from scl.sim.world import World

    scene = read_scene(path)
    with World() as world:
        world.spawn_scene(scene)
        report = check_stability(world)
    return report.stable, max(report.max_settle_displacement_m, report.max_hold_displacement_m)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--objects", default="8-10")
    parser.add_argument("--levels", default="3-3")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    lo, hi = (int(v) for v in args.objects.split("-"))
    klo, khi = (int(v) for v in args.levels.split("-"))
    folder = Path(tempfile.mkdtemp(prefix="scl-stats-"))
    settings = DatasetSettings(
        num_scenes=args.scenes,
        seed=args.seed,
        objects=(lo, hi),
        levels=(klo, khi),
        observations=False,
        initial=False,
    )
    summary = generate_dataset(folder, settings, workers=args.workers)
    paths = DatasetPaths(folder)
    counts, levels, deps = [], Counter(), []
    n_obj = n_bridge = n_aligned = n_tilted = n_upper = 0
    per_class = Counter()
    for i in range(args.scenes):
        scene = read_scene(paths.scene(i))
        counts.append(len(scene.objects))
        levels[1 + max(scene.meta["levels"])] += 1
        deps.append(len(scene.dependencies))
        n_bridge += len(scene.meta["bridges"])
        for o, orient, lvl in zip(
            scene.objects, scene.meta["orientations"], scene.meta["levels"], strict=True
        ):
            R = o.pose.rotation_matrix
            n_obj += 1
            per_class[o.shape] += 1
            n_aligned += axis_aligned(R)
            if lvl > 0:
                n_upper += 1
                n_tilted += tilt_rad(o.shape, orient, R) > np.radians(2.0)
    with get_context("spawn").Pool(args.workers) as pool:
        reload = pool.map(reload_stable, [str(paths.scene(i)) for i in range(args.scenes)])
    stable = sum(ok for ok, _ in reload)
    attempts = summary.attempts
    stats = {
        "command": f"benchmarks/dataset_statistics.py --scenes {args.scenes} --seed {args.seed} "
        f"--objects {args.objects} --levels {args.levels} --workers {args.workers}",
        "scenes": args.scenes,
        "objects_per_scene": {
            "mean": round(float(np.mean(counts)), 3),
            "std": round(float(np.std(counts)), 3),
            "histogram": dict(sorted(Counter(counts).items())),
        },
        "levels_histogram": dict(sorted(levels.items())),
        "dependencies_per_scene_mean": round(float(np.mean(deps)), 3),
        "bridge_share_of_objects": round(n_bridge / n_obj, 4),
        "scenes_with_a_bridge": None,
        "non_axis_aligned_share": round(1 - n_aligned / n_obj, 4),
        "tilted_share_of_upper_objects": round(n_tilted / max(n_upper, 1), 4),
        "class_share": {k: round(v / n_obj, 4) for k, v in sorted(per_class.items())},
        "attempts": attempts,
        "rejected_attempts": sum(summary.rejections.values()),
        "rejection_rate": round(sum(summary.rejections.values()) / attempts, 4),
        "rejections": summary.rejections,
        "reloaded_stable": stable,
        "reloaded_stable_share": round(stable / args.scenes, 4),
        "reload_max_motion_m": round(max(m for _, m in reload), 6),
        "generation_wall_s": round(summary.wall_s, 1),
    }
    with_bridge = sum(1 for i in range(args.scenes) if read_scene(paths.scene(i)).meta["bridges"])
    stats["scenes_with_a_bridge"] = round(with_bridge / args.scenes, 4)
    print(json.dumps(stats, indent=1))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(stats, indent=1) + "\n")


if __name__ == "__main__":
    main()
