"""Benchmark: how many of today's Algorithm 1 scenes pass the robust-stability test (issue 20),
what fails, and what ``GeneratorConfig(robust_trials=K)`` costs.

Part 1 generates N scenes with the default settings (8–10 objects, 3 levels, robust test off)
on the ``test`` split's seed stream (``scene_seed(seed, "test", i)``, as ``scl generate`` derives
them; never the held-out stream) and runs ``robust_stability(scene, trials=K)`` on each, seeded
as the generator seeds it (``(structure seed, attempt)``), so a scene passes here exactly when
the generator with ``robust_trials=K`` keeps it at the same attempt. Failing scenes are rebuilt
once more in their first failing trial with the tolerances lifted, to tell a block that fell
(the contact graph changed, or it ended > 10 mm away) from one that only moved past 5 mm /
0.05 rad and stayed. Optionally (``--contact-friction``) the same scenes are also tested with
the friction range read as the contacts' coefficient rather than PyBullet's per-body value.

Part 2 generates the same N seeds with ``robust_trials=K`` and reports attempts, rejections and
seconds per kept scene against part 1's.

Usage:
    .venv/bin/python benchmarks/robust_stability.py --scenes 100 --trials 5 \
        --out docs/results/robust_stability.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from collections import Counter
from pathlib import Path

import numpy as np

from scl.core.scene import SceneSpec
from scl.data.seeds import scene_seed
from scl.objects import get_class
from scl.scenes.generator import GeneratorConfig, StructureGenerator
from scl.sim.robustness import RobustStabilityReport, RobustTrial, robust_stability

FELL_M = 0.01
"""A block that ends further than this (the contract's in-place threshold) has fallen."""


def tilt_deg(scene: SceneSpec, index: int) -> float:
    """How far object ``index``'s resting face is from horizontal (degrees)."""
    o = scene.objects[index]
    name = scene.meta["orientations"][index]
    rest = next(r for r in get_class(o.shape).resting if r.name == name)
    down = o.pose.rotation_matrix @ np.asarray(rest.down_normal)
    return math.degrees(math.acos(float(np.clip(-down[2], -1.0, 1.0))))


def describe(scene: SceneSpec) -> dict:
    """What a scene is made of: classes, bridges, tilted blocks, cylinders."""
    meta = scene.meta
    tilts = [tilt_deg(scene, i) for i in range(len(scene.objects))]
    shapes = [o.shape for o in scene.objects]
    return {
        "objects": len(scene.objects),
        "bridges": len(meta["bridges"]),
        "max_tilt_deg": round(max(tilts), 2),
        "tilted_over_5deg": sum(t > 5.0 for t in tilts),
        "cylinders": shapes.count("cylinder"),
        "lying_cylinders": sum(
            s == "cylinder" and r == "lying"
            for s, r in zip(shapes, meta["orientations"], strict=True)
        ),
        "classes": dict(sorted(Counter(shapes).items())),
    }


def describe_block(scene: SceneSpec, object_id: int | None) -> dict | None:
    """The block that moved first: class, orientation, level, bridge or not, tilt."""
    if object_id is None:
        return None
    i = scene.ids.index(object_id)
    return {
        "id": object_id,
        "class": scene.objects[i].shape,
        "orientation": scene.meta["orientations"][i],
        "level": scene.meta["levels"][i],
        "bridge": object_id in scene.meta["bridges"],
        "tilt_deg": round(tilt_deg(scene, i), 2),
    }


def outcome_of_failure(scene: SceneSpec, trial: RobustTrial, seed: tuple[int, int]) -> str:
    """Rebuild the first failing trial with the tolerances lifted: ``fell`` or ``moved``."""
    free = robust_stability(
        scene, trials=trial.index + 1, seed=seed, position_tol_m=1.0, rotation_tol_rad=10.0
    ).trials[trial.index]
    if free.reason or free.max_displacement_m > FELL_M or free.seat_displacement_m > FELL_M:
        return "fell"
    return "moved"


def summarise_motion(values: list[float], scale: float, digits: int) -> dict:
    a = np.asarray(values) * scale
    return {
        q: round(float(np.quantile(a, v)), digits)
        for q, v in (("p50", 0.5), ("p90", 0.9), ("p99", 0.99), ("max", 1.0))
    }


def test_today(num: int, trials: int, base_seed: int, contact_friction: bool) -> dict:
    rows = []
    gen_s = robust_s = 0.0
    with StructureGenerator(GeneratorConfig()) as gen:
        for i in range(num):
            seed = scene_seed(base_seed, "test", i)
            t0 = time.process_time()
            result = gen.generate(seed)
            t1 = time.process_time()
            scene = result.scene
            robust_seed = (seed, scene.meta["attempt"])
            report = robust_stability(scene, trials=trials, seed=robust_seed)
            t2 = time.process_time()
            gen_s += t1 - t0
            robust_s += t2 - t1
            rows.append(row_for(i, scene, report, robust_seed, t2 - t1))
            if contact_friction:
                alt = robust_stability(
                    scene, trials=trials, seed=robust_seed, friction_model="contact"
                )
                rows[-1]["contact_friction_passed_trials"] = alt.passed_trials
            print(f"scene {i}: {report.passed_trials}/{trials}", flush=True)
    return summarise(rows, trials, gen_s, robust_s, contact_friction)


def row_for(
    i: int, scene: SceneSpec, report: RobustStabilityReport, seed: tuple[int, int], cpu_s: float
) -> dict:
    row = {
        "index": i,
        **describe(scene),
        "passed_trials": report.passed_trials,
        "worst_displacement_mm": round(report.worst_displacement_m * 1000, 3),
        "worst_rotation_rad": round(report.worst_rotation_rad, 4),
        "worst_seat_displacement_mm": round(
            max(t.seat_displacement_m for t in report.trials) * 1000, 3
        ),
        "worst_seat_rotation_rad": round(max(t.seat_rotation_rad for t in report.trials), 4),
        "robust_cpu_s": round(cpu_s, 3),
    }
    first = report.first_failure
    if first is not None:
        row["failure"] = {
            "trial": first.index,
            "reason": first.reason,
            "phase": first.phase,
            "first_mover": describe_block(scene, first.first_mover),
            "outcome": outcome_of_failure(scene, first, seed),
        }
    return row


def summarise(rows: list[dict], trials: int, gen_s: float, robust_s: float, contact: bool) -> dict:
    failed = [r for r in rows if r["passed_trials"] < trials]
    passing = [r for r in rows if r["passed_trials"] == trials]

    def share(pred) -> str:
        a = sum(1 for r in failed if pred(r))
        b = sum(1 for r in rows if pred(r))
        return f"{a}/{b} fail"

    movers = [r["failure"]["first_mover"] for r in failed if r["failure"]["first_mover"]]
    out = {
        "scenes": len(rows),
        "passed_all_trials": len(passing),
        "failed": len(failed),
        "failed_trials_total": sum(trials - r["passed_trials"] for r in rows),
        "by_configuration": {
            "with_bridges": share(lambda r: r["bridges"] > 0),
            "without_bridges": share(lambda r: r["bridges"] == 0),
            "with_block_tilted_over_5deg": share(lambda r: r["tilted_over_5deg"] > 0),
            "with_cylinders": share(lambda r: r["cylinders"] > 0),
            "with_lying_cylinders": share(lambda r: r["lying_cylinders"] > 0),
        },
        "first_movers": {
            "class": dict(Counter(m["class"] for m in movers)),
            "class_orientation": dict(Counter(f"{m['class']} {m['orientation']}" for m in movers)),
            "level": dict(Counter(str(m["level"]) for m in movers)),
            "bridges": sum(m["bridge"] for m in movers),
            "tilted_over_5deg": sum(m["tilt_deg"] > 5.0 for m in movers),
        },
        "failure_outcomes": dict(Counter(r["failure"]["outcome"] for r in failed)),
        "failure_phases": dict(
            Counter("hold" if r["failure"]["phase"] == "hold" else "release" for r in failed)
        ),
        "worst_motion_of_passing_scenes": {
            "displacement_mm": summarise_motion(
                [r["worst_displacement_mm"] for r in passing], 1, 3
            ),
            "rotation_rad": summarise_motion([r["worst_rotation_rad"] for r in passing], 1, 4),
            "seat_displacement_mm": summarise_motion(
                [r["worst_seat_displacement_mm"] for r in passing], 1, 3
            ),
            "seat_rotation_rad": summarise_motion(
                [r["worst_seat_rotation_rad"] for r in passing], 1, 4
            ),
        },
        "cpu_s_per_scene": {
            "generate": round(gen_s / len(rows), 3),
            "robust_test": round(robust_s / len(rows), 3),
        },
        "rows": rows,
    }
    if contact:
        out["contact_friction_passed_all_trials"] = sum(
            r["contact_friction_passed_trials"] == trials for r in rows
        )
    return out


def generator_cost(num: int, trials: int, base_seed: int) -> dict:
    """Attempts, rejections and CPU seconds per kept scene with and without the robust test."""
    out = {}
    for k in (0, trials):
        attempts, rejections, cpu = 0, Counter(), 0.0
        with StructureGenerator(GeneratorConfig(robust_trials=k)) as gen:
            for i in range(num):
                t0 = time.process_time()
                result = gen.generate(scene_seed(base_seed, "test", i))
                cpu += time.process_time() - t0
                attempts += result.attempts
                rejections.update(result.rejections)
        out[f"robust_trials={k}"] = {
            "kept": num,
            "attempts_per_kept_scene": round(attempts / num, 3),
            "rejections": dict(sorted(rejections.items())),
            "cpu_s_per_kept_scene": round(cpu / num, 3),
        }
        print(f"robust_trials={k}: {out[f'robust_trials={k}']}", flush=True)
    base, robust = out["robust_trials=0"], out[f"robust_trials={trials}"]
    out["extra_cpu_factor"] = round(
        robust["cpu_s_per_kept_scene"] / base["cpu_s_per_kept_scene"], 2
    )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=100)
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--seed", type=int, default=2024)
    parser.add_argument("--contact-friction", action="store_true")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    started = time.perf_counter()
    results = {
        "command": "benchmarks/robust_stability.py "
        f"--scenes {args.scenes} --trials {args.trials} --seed {args.seed}"
        + (" --contact-friction" if args.contact_friction else ""),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "split": "test",
        "model": {
            "position_noise_m": 0.001,
            "angle_noise_rad": round(math.radians(0.5), 6),
            "friction_range": [0.4, 0.6],
            "position_tol_m": 0.005,
            "rotation_tol_rad": 0.05,
        },
        "today": test_today(args.scenes, args.trials, args.seed, args.contact_friction),
        "generator": generator_cost(args.scenes, args.trials, args.seed),
    }
    results["wall_s"] = round(time.perf_counter() - started, 1)
    today = results["today"]
    print(
        f"{today['passed_all_trials']}/{today['scenes']} scenes pass {args.trials} trials; "
        f"generator: {results['generator']}"
    )
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
