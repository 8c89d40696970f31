"""Robot-execution benchmarks (issue 5): ground-truth plans with ground-truth poses, so that the
robot layer alone is measured.

Suites (each appends one JSON line per episode to ``OUT/<suite>.jsonl`` as it goes, so partial
results survive, resumes by skipping finished indices, and writes ``OUT/<suite>_summary.json``):

* ``open``          open loop, 8–10 objects, 3 levels;
* ``closed-large``  closed loop, 20–25 objects, 3 levels;
* ``closed-levels`` closed loop, 10–14 objects, 5 levels;
* ``faults``        closed loop, 8–10 objects, 3 levels, grip loss p = 0.05 per transport, one
                    nudge per episode, 2 mm / 1° placement noise;
* ``two-arm``       the same scene with one arm and with two (open loop): makespan ratio and the
                    ideal bound from the plan's levels.

Usage::

    nice -n 19 .venv/bin/python benchmarks/execution.py --suite open --scenes 200 --workers 2
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import traceback
from pathlib import Path

import numpy as np

from scl.core.provenance import git_commit, portable_command

SUITES = {
    "open": {"objects": (8, 10), "levels": (3, 3), "closed": False, "faults": False, "arms": 1},
    "closed-large": {
        "objects": (20, 25),
        "levels": (3, 3),
        "closed": True,
        "faults": False,
        "arms": 1,
    },
    "closed-levels": {
        "objects": (10, 14),
        "levels": (5, 5),
        "closed": True,
        "faults": False,
        "arms": 1,
    },
    "faults": {"objects": (8, 10), "levels": (3, 3), "closed": True, "faults": True, "arms": 1},
    "two-arm": {"objects": (8, 10), "levels": (3, 3), "closed": False, "faults": False, "arms": 2},
}

_GENERATORS: dict = {}


def _scene_pair(suite: str, seed: int, index: int):
    from scl.data.seeds import scene_seed
    from scl.scenes.generator import GeneratorConfig, StructureGenerator
    from scl.scenes.initial import generate_initial_layout

    spec = SUITES[suite]
    key = (spec["objects"], spec["levels"])
    if key not in _GENERATORS:
        _GENERATORS[key] = StructureGenerator(
            GeneratorConfig(objects=spec["objects"], levels=spec["levels"])
        )
    target = _GENERATORS[key].generate(scene_seed(seed, "test", index)).scene
    initial = generate_initial_layout(target, scene_seed(seed, "test", index, "layout"))
    return target, initial


def static_control(target, seconds: float) -> dict:
    """The target structure spawned exactly and left to physics for ``seconds``: how many of its
    objects are still in place (CONTRACT §7)? Bounds what any executor can reach, since the
    structure stands that long in an episode. Same physics as the executor's world (without
    its friction anchors PyBullet's solver lets some stacks creep)."""
    from scl.execution.executor import ExecutorConfig
    from scl.execution.result import object_errors
    from scl.sim.episode import executor_world

    world = executor_world(ExecutorConfig())
    try:
        world.spawn_scene(target)
        world.step(round(seconds * 240))
        flags = []
        for o in target.objects:
            flags.append(object_errors(o.shape, world.pose(o.id), o.pose)[3])
        return {"success": all(flags), "completion": sum(flags) / len(flags), "seconds": seconds}
    finally:
        world.close()


def run_episode(job: tuple[str, int, int]) -> dict:
    """One benchmark episode → a JSON-able record."""
    suite, seed, index = job
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from scl.execution.executor import ExecutorConfig, FaultConfig, ideal_two_arm_ratio
    from scl.execution.gt_plan import ground_truth_plan
    from scl.sim.episode import execute_plan
    from scl.sim.oracle import OracleObserver

    spec = SUITES[suite]
    record: dict = {"suite": suite, "index": index, "seed": seed}
    try:
        t0 = time.perf_counter()
        target, initial = _scene_pair(suite, seed, index)
        plan = ground_truth_plan(target, initial)
        record["generation_wall_s"] = round(time.perf_counter() - t0, 3)
        record["levels"] = [s.level for s in plan.steps]
        faults = None
        if spec["faults"]:
            faults = FaultConfig.issue_setting(index)
        if spec["arms"] == 2:
            one = execute_plan(plan, initial, target, ExecutorConfig(arms=1))
            two = execute_plan(plan, initial, target, ExecutorConfig(arms=2))
            record["one_arm"] = one.summary()
            record["two_arm"] = two.summary()
            record["makespan_ratio"] = two.sim_time_s / one.sim_time_s if one.sim_time_s else None
            record["ideal_ratio"] = ideal_two_arm_ratio(record["levels"])
            record["two_arm_wait_events"] = sum("waited" in e for e in two.events)
            return record
        cpu0 = time.process_time()
        observer = OracleObserver() if spec["closed"] else None  # the robot layer's ceiling
        result = execute_plan(
            plan,
            initial,
            target,
            ExecutorConfig(closed_loop=spec["closed"]),
            faults=faults,
            observer=observer,
        )
        record.update(result.summary())
        record["cpu_time_s"] = round(time.process_time() - cpu0, 3)
        if suite == "open":
            record["static_control"] = static_control(target, result.sim_time_s)
        record["events"] = result.events[:40]
        record["failed_action_reasons"] = [a.reason for a in result.actions if not a.success][:10]
    except Exception as exc:  # a crash is a finding: record it, keep going
        record["error"] = f"{type(exc).__name__}: {exc}"
        record["traceback"] = traceback.format_exc()[-2000:]
    return record


def _done(path: Path) -> set[int]:
    if not path.exists():
        return set()
    out = set()
    for line in path.read_text().splitlines():
        try:
            out.add(int(json.loads(line)["index"]))
        except (ValueError, KeyError):
            continue
    return out


def _ms(values) -> dict:
    values = [
        float(v) for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))
    ]
    if not values:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(np.mean(values)), "std": float(np.std(values)), "n": len(values)}


def summarize(suite: str, records: list[dict], command: str) -> dict:
    ok = [r for r in records if "error" not in r]
    out: dict = {
        "suite": suite,
        "command": command,
        "commit": git_commit(),
        "settings": {k: v for k, v in SUITES[suite].items()},
        "episodes": len(records),
        "crashed": len(records) - len(ok),
    }
    if suite == "two-arm":
        pairs = [r for r in ok if r.get("makespan_ratio") is not None]
        out["makespan_ratio"] = _ms([r["makespan_ratio"] for r in pairs])
        out["ideal_ratio"] = _ms([r["ideal_ratio"] for r in pairs])
        out["speedup"] = _ms([1.0 / r["makespan_ratio"] for r in pairs])
        out["one_arm_success_rate"] = (
            float(np.mean([r["one_arm"]["success"] for r in pairs])) if pairs else None
        )
        out["two_arm_success_rate"] = (
            float(np.mean([r["two_arm"]["success"] for r in pairs])) if pairs else None
        )
        out["two_arm_completion_rate"] = (
            float(np.mean([r["two_arm"]["completion"] for r in pairs])) if pairs else None
        )
        out["one_arm_makespan_s"] = _ms([r["one_arm"]["sim_time_s"] for r in pairs])
        out["two_arm_makespan_s"] = _ms([r["two_arm"]["sim_time_s"] for r in pairs])
        both = [r for r in pairs if r["one_arm"]["success"] and r["two_arm"]["success"]]
        out["makespan_ratio_both_succeeded"] = _ms([r["makespan_ratio"] for r in both])
        return out
    objects = sum(r["num_objects"] for r in ok)
    out["success_rate"] = float(np.mean([r["success"] for r in ok])) if ok else None
    out["completion_rate"] = float(np.mean([r["completion"] for r in ok])) if ok else None
    out["steps_per_object"] = _ms([r["steps_per_object"] for r in ok])
    out["position_error_m"] = _ms([r["position_error_mean"] for r in ok])
    out["orientation_error"] = _ms([r["orientation_error_mean"] for r in ok])
    out["orientation_error_sym"] = _ms([r["orientation_error_sym_mean"] for r in ok])
    good = [r for r in ok if r["success"]]
    out["position_error_m_successful"] = _ms([r["position_error_mean"] for r in good])
    out["orientation_error_sym_successful"] = _ms([r["orientation_error_sym_mean"] for r in good])
    out["objects"] = objects
    kinds = sorted({k for r in ok for k in r["actions"]})
    out["actions"] = {k: int(sum(r["actions"].get(k, 0) for r in ok)) for k in kinds}
    out["sim_s_per_object"] = sum(r["sim_time_s"] for r in ok) / max(1, objects)
    out["wall_s_per_object"] = sum(r["wall_time_s"] for r in ok) / max(1, objects)
    timed = [r for r in ok if "cpu_time_s" in r]
    if timed:  # CPU seconds of the episode's process: wall time without the other jobs' share
        out["cpu_s_per_object"] = sum(r["cpu_time_s"] for r in timed) / max(
            1, sum(r["num_objects"] for r in timed)
        )
    controls = [r["static_control"] for r in ok if "static_control" in r]
    if controls:
        out["static_control_success_rate"] = float(np.mean([c["success"] for c in controls]))
        out["static_control_completion_rate"] = float(np.mean([c["completion"] for c in controls]))
    out["unintended_contacts"] = int(sum(r["faults"].get("unintended_contacts", 0) for r in ok))
    out["failures"] = [
        {"index": r["index"], "failure": r["failure"], "not_in_place": r["not_in_place"]}
        for r in ok
        if not r["success"]
    ]
    if suite == "faults":
        out["grip_losses"] = int(sum(r["faults"].get("grip_losses", 0) for r in ok))
        out["nudges"] = int(sum(r["faults"].get("nudges", 0) for r in ok))
        out["extra_steps_per_object"] = _ms([r["steps_per_object"] - 1.0 for r in ok])
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", choices=sorted(SUITES), required=True)
    parser.add_argument("--scenes", type=int, default=200)
    parser.add_argument("--start", type=int, default=0)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("docs/results/execution"))
    args = parser.parse_args(argv)
    command = portable_command(
        "benchmarks/execution.py", argv if argv is not None else sys.argv[1:]
    )
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"{args.suite}.jsonl"
    done = _done(path)
    jobs = [
        (args.suite, args.seed, i)
        for i in range(args.start, args.start + args.scenes)
        if i not in done
    ]
    print(f"{args.suite}: {len(jobs)} episodes to run ({len(done)} already in {path})", flush=True)
    t0 = time.perf_counter()
    with path.open("a") as handle:
        if args.workers > 1:
            from multiprocessing import get_context

            with get_context("spawn").Pool(args.workers, maxtasksperchild=20) as pool:
                for k, record in enumerate(pool.imap_unordered(run_episode, jobs), 1):
                    handle.write(json.dumps(record) + "\n")
                    handle.flush()
                    _progress(args.suite, k, len(jobs), record, t0)
        else:
            for k, job in enumerate(jobs, 1):
                record = run_episode(job)
                handle.write(json.dumps(record) + "\n")
                handle.flush()
                _progress(args.suite, k, len(jobs), record, t0)
    records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    records = [r for r in records if args.start <= r["index"] < args.start + args.scenes]
    summary = summarize(args.suite, records, command)
    (args.out / f"{args.suite}_summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps({k: v for k, v in summary.items() if k != "failures"}, indent=1))
    return 0


def _progress(suite: str, k: int, n: int, record: dict, t0: float) -> None:
    status = record.get("error") or (
        f"ratio {record['makespan_ratio']:.3f}"
        if record.get("makespan_ratio")
        else f"success {record.get('success')} completion {record.get('completion')}"
    )
    print(
        f"[{suite}] {k}/{n} scene {record['index']}: {status} ({time.perf_counter() - t0:.0f} s)",
        flush=True,
    )


if __name__ == "__main__":
    raise SystemExit(main())
