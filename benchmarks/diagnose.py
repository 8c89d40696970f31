"""Where the whole method loses its blocks: a per-block account on development scenes.

For each generated scene pair, the learned method plans from the renders (as ``scl evaluate``
does) and, with ``--execute``, the robot builds the plan in open loop. Afterwards every target
block of the scene file is followed through the stages and charged to the first one that
failed it:

1. ``target missed``      no target detection within ``--match-mm`` of it (detections and
                          blocks matched by a minimum-cost assignment on position);
2. ``target class``       its detection has another class;
3. ``target pose``        its detection is off by more than ``--pose-mm`` (position) or
                          turned by more than the scorer allows (symmetry-aware
                          orientation error, CONTRACT.md §7);
4. ``not planned``        no plan step places its detection (no initial partner of the class);
5. ``pick wrong``         the step's initial detection is not within ``--match-mm`` of a
                          block of its class in the initial scene;
6. ``order``              a block it rests on (ground truth) is placed after it, or not at all;
7. ``execution``          everything before was right and it is not in place after the episode;

and ``in place`` otherwise; with ``--execute`` a block the robot left in place is ``in place``
whatever went wrong before (the executor's own order may mend a wrong one). The counts say
which stage to work on. This is a development tool:
it reads the scene files' truth to judge, so run it on the ``test`` stream, never on the
held-out one (``docs/held-out.md``); it refuses ``heldout``.

Usage::

    .venv/bin/python benchmarks/diagnose.py --scenes 6 --seed 7 --execute --out diagnose.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from scl.core.provenance import git_commit, portable_command
from scl.execution.result import IN_PLACE_ORIENTATION
from scl.objects.symmetry import symmetric_orientation_error

STAGES = (
    "target missed",
    "target class",
    "target pose",
    "not planned",
    "pick wrong",
    "order",
    "execution",
    "in place",
)


def match_by_position(truth_xyz: np.ndarray, found_xyz: np.ndarray, max_m: float) -> dict:
    """Truth index → found index, a minimum-cost assignment on distance, pairs within
    ``max_m`` only."""
    if not len(truth_xyz) or not len(found_xyz):
        return {}
    cost = np.linalg.norm(truth_xyz[:, None, :] - found_xyz[None, :, :], axis=2)
    rows, cols = linear_sum_assignment(cost)
    return {int(r): int(c) for r, c in zip(rows, cols, strict=True) if cost[r, c] <= max_m}


def account(target, initial, outcome, in_place: list[bool] | None, match_m: float, pose_m: float):
    """Per target block of ``target`` (scene order): the stage charged, and the measures."""
    dets = outcome.target_objects
    t_xyz = np.array([o.pose.position_array for o in target.objects])
    i_xyz = np.array([o.pose.position_array for o in initial.objects])
    to_det = match_by_position(t_xyz, np.array([d.pose.position_array for d in dets]), match_m)
    steps = {s.target_object: s for s in outcome.plan.steps}
    order = {s.target_object: s.step for s in outcome.plan.steps}
    det_of = {target.objects[k].id: v for k, v in to_det.items()}
    supports: dict[int, list[int]] = {}
    for a, b in target.dependencies:
        supports.setdefault(a, []).append(b)
    rows = []
    for k, obj in enumerate(target.objects):
        row = {"id": obj.id, "shape": obj.shape}
        d = to_det.get(k)
        if d is None:
            row["stage"] = "target missed"
            rows.append(row)
            continue
        det = dets[d]
        row["position_error_mm"] = 1000 * float(np.linalg.norm(det.pose.position_array - t_xyz[k]))
        row["detected_as"] = det.class_index
        row["orientation_error_sym"] = symmetric_orientation_error(
            obj.shape, det.pose.orientation_array, obj.pose.orientation_array
        )
        turned = row["orientation_error_sym"] > IN_PLACE_ORIENTATION
        if det.class_index != obj.class_index:
            row["stage"] = "target class"
        elif row["position_error_mm"] > 1000 * pose_m or turned:
            row["stage"] = "target pose"
        elif d not in steps:
            row["stage"] = "not planned"
        else:
            pick = steps[d].pick_pose.position_array
            same = [j for j, o in enumerate(initial.objects) if o.shape == obj.shape]
            near = min((float(np.linalg.norm(i_xyz[j] - pick)) for j in same), default=np.inf)
            late = [
                b
                for b in supports.get(obj.id, [])
                if det_of.get(b) not in order or order[det_of[b]] > order[d]
            ]
            if near > match_m:
                row["stage"] = "pick wrong"
            elif late:
                row["stage"] = "order"
                row["late_supports"] = late
            elif in_place is not None and not in_place[k]:
                row["stage"] = "execution"
            else:
                row["stage"] = "in place" if in_place is not None else "planned right"
        if in_place is not None and in_place[k]:
            row["stage"] = "in place"  # what went wrong on the way did not lose it
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=6)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--split", default="test", choices=("test", "val", "train"))
    parser.add_argument("--start", type=int, default=0, help="first scene index")
    parser.add_argument("--sensors", default="realistic")
    parser.add_argument("--colors", default="random")
    parser.add_argument(
        "--family", default="algorithm1", choices=("algorithm1", "compact", "mixed")
    )
    parser.add_argument("--execute", action="store_true", help="also build in open loop")
    parser.add_argument("--match-mm", type=float, default=15.0)
    parser.add_argument("--pose-mm", type=float, default=4.0)
    parser.add_argument("--weights", default=None)
    parser.add_argument("--out", default=None, help="write the per-block account (JSON) here")
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    from scl.data.seeds import scene_seed
    from scl.pipeline import MethodModels, plan_from_observations
    from scl.run import Sensing, build, render_scene
    from scl.scenes.compact import make_generator
    from scl.scenes.initial import generate_initial_layout

    torch.set_num_threads(1)
    models = MethodModels.load(args.weights)
    scenes = []
    totals: Counter = Counter()
    with make_generator(args.family) as gen:
        for i in range(args.start, args.start + args.scenes):
            t0 = time.perf_counter()
            s, split = args.seed, args.split
            target = gen.generate(scene_seed(s, split, i)).scene
            initial = generate_initial_layout(target, scene_seed(s, split, i, "layout"))
            sensing = Sensing(args.sensors, args.colors, scene_seed(s, split, i, "sensing"))
            obs_t = render_scene(target, scene_seed(s, split, i, "noise-target"), sensing)
            obs_i = render_scene(initial, scene_seed(s, split, i, "noise-initial"), sensing)
            outcome = plan_from_observations(obs_t, obs_i, models)
            in_place = None
            if args.execute:
                try:
                    done = build(outcome.plan, target, initial, sensing=sensing)
                    in_place = [o.in_place for o in done.result.objects]
                except Exception as exc:  # a refused plan builds nothing
                    print(f"scene {i}: {type(exc).__name__}: {exc}", file=sys.stderr)
                    in_place = [False] * len(target.objects)
            rows = account(
                target, initial, outcome, in_place, args.match_mm / 1e3, args.pose_mm / 1e3
            )
            counts = Counter(r["stage"] for r in rows)
            totals.update(counts)
            scenes.append(
                {
                    "index": i,
                    "blocks": rows,
                    "detections": len(outcome.target_objects),
                    "initial_detections": len(outcome.initial_objects),
                    "steps": len(outcome.plan.steps),
                    "wall_s": round(time.perf_counter() - t0, 1),
                }
            )
            print(f"scene {i}: {dict(counts)}  ({scenes[-1]['wall_s']} s)", file=sys.stderr)
    n = sum(totals.values())
    summary = {
        "command": portable_command(
            "benchmarks/diagnose.py", argv if argv is not None else sys.argv[1:]
        ),
        "commit": git_commit(),
        "split": args.split,
        "seed": args.seed,
        "sensors": args.sensors,
        "colors": args.colors,
        "family": args.family,
        "blocks": n,
        "stages": {k: totals.get(k, 0) for k in (*STAGES, "planned right") if totals.get(k)},
        "scenes": scenes,
    }
    print(json.dumps({k: v for k, v in summary.items() if k != "scenes"}, indent=1))
    if args.out:
        Path(args.out).write_text(json.dumps(summary, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
