"""Estimated in-hand pose against the in-hand look (issue 19): position error of the placed blocks.

Every scene is perceived and planned once (the whole method: realistic sensors unless
``--sensors ideal``, random colours, the shipped models), and the same plan is executed in open
loop with every setting of ``ExecutorConfig.in_hand_pose``

* ``estimated``  — the held block's pose in the cup from its estimated pick pose and the tool's
  pose at attach (the default);
* ``look``       — that estimate refined by a look at the held block with the cameras after the
  lift (:mod:`scl.execution.in_hand`; the estimate is kept where the fit is not good);
* ``simulator``  — the held body's true pose read from the simulator (the reference: the leak
  before issue 19).

One JSON line per episode goes to ``OUT/episodes.jsonl`` as it ends (a rerun skips the episodes
done); ``OUT/summary.json`` gets, per setting, the success and completion rates, the position
error of the placed blocks (mean, median, 95th percentile, over every target block the scorer
matched and over the blocks in place), the wall and simulated time per episode and what the
looks did. Development figures: the ``test`` stream by default (``docs/held-out.md``).

Usage::

    nice -n 10 .venv/bin/python benchmarks/in_hand.py --scenes 10 --seed 7 --out OUT
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from pathlib import Path

import numpy as np

from scl.core.provenance import git_commit, portable_command

SETTINGS = ("estimated", "look", "simulator")
_SHIFT = re.compile(r"moved the estimate ([0-9.]+) mm, ([0-9.]+)°")


def _looks(events: list[str]) -> dict:
    """What the in-hand looks of one episode did, from its event log."""
    notes = [e for e in events if "in-hand look:" in e]
    shifts = [float(m.group(1)) for e in notes if "fit used" in e and (m := _SHIFT.search(e))]
    return {
        "looks": len(notes),
        "fits_used": sum("fit used" in e for e in notes),
        "fits_not_used": sum("fit not used" in e for e in notes),
        "skipped": sum("skipped" in e for e in notes),
        "shift_mm": shifts,
        "notes": [e for e in notes if "fit used" not in e],
    }


def run_scene(index: int, args, gen, models) -> list[dict]:
    """Plan scene ``index`` once and execute it with every in-hand setting."""
    from scl.data.seeds import scene_seed
    from scl.execution.executor import ExecutionError
    from scl.pipeline import plan_from_observations
    from scl.run import Sensing, build, render_scene
    from scl.scenes.initial import generate_initial_layout

    seed, split = args.seed, args.split
    target = gen.generate(scene_seed(seed, split, index)).scene
    initial = generate_initial_layout(target, scene_seed(seed, split, index, "layout"))
    sensing = Sensing(args.sensors, "random", scene_seed(seed, split, index, "sensing"))
    obs_t = render_scene(target, scene_seed(seed, split, index, "noise-target"), sensing)
    obs_i = render_scene(initial, scene_seed(seed, split, index, "noise-initial"), sensing)
    plan = plan_from_observations(obs_t, obs_i, models).plan
    rows = []
    for setting in args.setting:
        row: dict = {"index": index, "setting": setting, "objects": len(target.objects)}
        t0 = time.perf_counter()
        try:
            result = build(
                plan,
                target,
                initial,
                seed=scene_seed(seed, split, index, "observer"),
                sensing=sensing,
                executor={"in_hand_pose": setting},
            ).result
        except ExecutionError as exc:
            row.update(success=False, completion=0.0, failure=f"plan refused: {exc}")
            row.update(position_error=[], in_place=[], sim_time_s=0.0)
            row.update(episode_wall_s=time.perf_counter() - t0, **_looks([]))
            rows.append(row)
            continue
        row.update(
            success=result.success,
            completion=result.completion,
            failure=result.failure,
            position_error=[o.position_error for o in result.objects],
            in_place=[o.in_place for o in result.objects],
            sim_time_s=result.sim_time_s,
            episode_wall_s=time.perf_counter() - t0,
            **_looks(result.events),
        )
        rows.append(row)
    return rows


def _stats_mm(values_m: list[float]) -> dict:
    finite = [v for v in values_m if math.isfinite(v)]
    if not finite:
        return {"n": 0}
    mm = 1000 * np.asarray(finite)
    return {
        "n": len(finite),
        "mean": float(mm.mean()),
        "median": float(np.median(mm)),
        "p95": float(np.percentile(mm, 95)),
    }


def summarize(rows: list[dict]) -> dict:
    """The figures of one setting over its episodes."""
    errors = [e for r in rows for e in r["position_error"]]
    placed = [
        e for r in rows for e, ok in zip(r["position_error"], r["in_place"], strict=True) if ok
    ]
    shifts = [s for r in rows for s in r["shift_mm"]]
    return {
        "episodes": len(rows),
        "success_rate": float(np.mean([r["success"] for r in rows])),
        "completion_rate": float(np.mean([r["completion"] for r in rows])),
        "position_error_mm_all_blocks": _stats_mm(errors),
        "position_error_mm_in_place": _stats_mm(placed),
        "wall_s_per_episode": float(np.mean([r["episode_wall_s"] for r in rows])),
        "sim_s_per_episode": float(np.mean([r["sim_time_s"] for r in rows])),
        "looks": sum(r["looks"] for r in rows),
        "fits_used": sum(r["fits_used"] for r in rows),
        "fits_not_used": sum(r["fits_not_used"] for r in rows),
        "looks_skipped": sum(r["skipped"] for r in rows),
        "look_shift_mm_median": float(np.median(shifts)) if shifts else None,
        "failures": [
            {"index": r["index"], "failure": r["failure"]} for r in rows if not r["success"]
        ],
    }


def per_scene(rows: list[dict]) -> dict:
    """Scene → setting → mean position error (mm) over the target blocks the scorer matched:
    the same plan under each setting, compared scene by scene."""
    out: dict = {}
    for r in rows:
        finite = [e for e in r["position_error"] if math.isfinite(e)]
        mean = 1000 * float(np.mean(finite)) if finite else None
        out.setdefault(str(r["index"]), {})[r["setting"]] = mean
    return out


def paired(rows: list[dict], setting: str, reference: str = "estimated") -> dict | None:
    """Block by block against ``reference``: the change of the position error (mm) of every
    target block in place under both settings (the same plan, the same block)."""
    by = {(r["index"], r["setting"]): r for r in rows}
    diffs = []
    for (index, name), row in by.items():
        base = by.get((index, reference))
        if name != setting or base is None:
            continue
        for e, ok, e0, ok0 in zip(
            row["position_error"],
            row["in_place"],
            base["position_error"],
            base["in_place"],
            strict=True,
        ):
            if ok and ok0:
                diffs.append(1000 * (e - e0))
    if not diffs:
        return None
    d = np.asarray(diffs)
    return {
        "blocks": len(d),
        "mean_change_mm": float(d.mean()),
        "median_change_mm": float(np.median(d)),
        "better": int(np.count_nonzero(d < 0)),
        "worse": int(np.count_nonzero(d > 0)),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--split", choices=("test", "heldout"), default="test")
    parser.add_argument("--setting", choices=SETTINGS, action="append")
    parser.add_argument("--sensors", choices=("realistic", "ideal"), default="realistic")
    parser.add_argument("--weights", help="folder with the weights (default: shipped)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    args.setting = args.setting or list(SETTINGS)
    command = portable_command("benchmarks/in_hand.py", argv if argv is not None else sys.argv[1:])
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "episodes.jsonl"
    done = (
        {json.loads(line)["index"] for line in path.read_text().splitlines() if line.strip()}
        if path.exists()
        else set()
    )

    import torch

    from scl.pipeline import MethodModels
    from scl.scenes.generator import GeneratorConfig, StructureGenerator

    torch.set_num_threads(1)
    models = MethodModels.load(args.weights)
    with StructureGenerator(GeneratorConfig(objects=(8, 10), levels=(3, 3))) as gen:
        for index in range(args.scenes):
            if index in done:
                continue
            rows = run_scene(index, args, gen, models)
            with path.open("a") as f:
                for row in rows:
                    f.write(json.dumps(row, allow_nan=False) + "\n")
            for row in rows:
                print(
                    f"scene {index} {row['setting']}: success {row['success']}, completion "
                    f"{row['completion']:.2f}, {row['episode_wall_s']:.0f} s, looks "
                    f"{row['fits_used']}/{row['looks']} used",
                    flush=True,
                )
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    summary = {
        "command": command,
        "commit": git_commit(),
        "split": args.split,
        "seed": args.seed,
        "scenes": sorted({r["index"] for r in rows}),
        "objects": [8, 10],
        "levels": [3, 3],
        "sensors": args.sensors,
        "colors": "random",
        "loop": "open",
        "development_figures": args.split == "test",
        "settings": {
            s: summarize([r for r in rows if r["setting"] == s])
            for s in args.setting
            if any(r["setting"] == s for r in rows)
        },
        "per_scene_mean_position_error_mm": per_scene(rows),
        "paired_in_place_against_estimated": {
            s: paired(rows, s) for s in args.setting if s != "estimated"
        },
    }
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
