"""The whole method behind the robot/world boundary (issue 19), on held-out scenes.

Images → perception → graph → plan → robot, with the settings of the issue's "Must show":

* ``realistic-closed``  realistic sensors, random colours, closed loop (the main figure);
* ``ideal-closed``      the same scenes with the ideal sensors (and random colours);
* ``realistic-open``    the same scenes in open loop;
* ``ideal-open``        open loop with the ideal sensors;
* ``simulator-hand``    realistic, closed loop, with the in-hand pose read from the simulator
                        (the leak before issue 19, kept switchable to measure it);
* ``realistic-open-simulator-hand``  the same in open loop.

Each setting appends one JSON line per episode to ``OUT/<setting>.jsonl`` as it goes (partial
results survive; a rerun skips finished indices) and writes ``OUT/summary.json`` with 95 %
Wilson intervals for the success rate and a normal interval for the completion. Seeds come
from the ``heldout`` stream (``docs/held-out.md``) unless ``--split`` says otherwise.

Usage::

    .venv/bin/python benchmarks/boundary.py --setting realistic-closed --scenes 20 --seed 1 \\
        --workers 2 --out docs/results/boundary
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from scl.core.provenance import git_commit, portable_command
from scl.core.stats import mean_interval, wilson_interval

SETTINGS = {
    "realistic-closed": {"sensors": "realistic", "closed_loop": True, "executor": {}},
    "realistic-closed-perceive-every-look": {
        "sensors": "realistic",
        "closed_loop": True,
        "executor": {"check_looks_first": False},
    },
    "ideal-closed": {"sensors": "ideal", "closed_loop": True, "executor": {}},
    "realistic-open": {"sensors": "realistic", "closed_loop": False, "executor": {}},
    "ideal-open": {"sensors": "ideal", "closed_loop": False, "executor": {}},
    "simulator-hand": {
        "sensors": "realistic",
        "closed_loop": True,
        "executor": {"in_hand_pose": "simulator"},
    },
    "realistic-open-simulator-hand": {
        "sensors": "realistic",
        "closed_loop": False,
        "executor": {"in_hand_pose": "simulator"},
    },
}
OBJECTS, LEVELS = (8, 10), (3, 3)


def episode_task(
    setting: str,
    seed: int,
    split: str,
    colors: str,
    weights: str | None,
    wall_budget_s: float | None = None,
):
    """The episodes of one setting as shards (:class:`scl.evaluation.episodes.EpisodeTask`):
    the learned method, models loaded once per worker; a crash is recorded, not raised."""
    from scl.evaluation.episodes import EpisodeTask

    spec = SETTINGS[setting]
    return EpisodeTask(
        "scl",
        seed,
        split,
        OBJECTS,
        LEVELS,
        spec["sensors"],
        colors,
        1,
        spec["closed_loop"],
        weights,
        wall_budget_s,
        tuple(spec["executor"].items()),
        record_crashes=True,
    )


def summarize(records: list[dict]) -> dict:
    ok = [r for r in records if "error" not in r]
    n = len(records)
    wins = sum(bool(r.get("success")) for r in ok)
    completion = [r["completion"] for r in ok] + [0.0] * (n - len(ok))  # a crash builds nothing
    good = [r for r in ok if r["success"]]

    def errors(rows, key):
        return [v for r in rows for v, placed in zip(r[key], r["in_place"], strict=True) if placed]

    return {
        "episodes": n,
        "crashed": n - len(ok),
        "success_rate": wins / n if n else math.nan,
        "success_ci95": wilson_interval(wins, n),
        "completion_rate": float(np.mean(completion)) if completion else math.nan,
        "completion_ci95": mean_interval(completion),
        "planned_share": float(np.mean([r["planned"] / r["objects"] for r in ok])) if ok else None,
        "steps_per_object": float(np.mean([r["steps_per_object"] for r in ok])) if ok else None,
        "position_error_mm_in_place": 1000 * float(np.mean(errors(ok, "position_error")))
        if any(r["in_place"] for r in ok)
        else None,
        "position_error_mm_successful": 1000 * float(np.mean(errors(good, "position_error")))
        if good
        else None,
        "orientation_error_sym_in_place": float(np.mean(errors(ok, "orientation_error_sym")))
        if any(r["in_place"] for r in ok)
        else None,
        "planning_s": float(np.mean([r["planning_s"] for r in ok])) if ok else None,
        "episode_wall_s": float(np.mean([r.get("episode_wall_s", 0.0) for r in records]))
        if n
        else None,
        "failures": [
            {"index": r["index"], "failure": r.get("failure") or r.get("error")}
            for r in records
            if not r.get("success")
        ],
    }


def _done(path: Path) -> set[int]:
    if not path.exists():
        return set()
    return {json.loads(line)["index"] for line in path.read_text().splitlines() if line.strip()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--setting", choices=sorted(SETTINGS), required=True, action="append")
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--split", choices=("heldout", "test"), default="heldout")
    parser.add_argument("--colors", choices=("random", "single", "class"), default="random")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    parser.add_argument("--address", default=None, help="with --backend ray: a cluster")
    parser.add_argument("--weights", help="folder with the weights (default: shipped)")
    parser.add_argument(
        "--wall-budget", type=float, default=None, help="wall seconds per episode (default 1800)"
    )
    parser.add_argument("--out", type=Path, default=Path("docs/results/boundary"))
    args = parser.parse_args(argv)
    command = portable_command("benchmarks/boundary.py", argv if argv is not None else sys.argv[1:])
    args.out.mkdir(parents=True, exist_ok=True)
    from scl.distributed.backends import BackendSpec, make_shards, open_runner

    # One episode = one shard, tried once: a crash, or a worker that dies, is a finding and is
    # recorded as such (scl.distributed.backends; the same executor as `scl evaluate`).
    backend = BackendSpec(args.backend, args.workers, args.address, max_attempts=1)
    for setting in args.setting:
        path = args.out / f"{setting}.jsonl"
        done = _done(path)
        shards = make_shards(i for i in range(args.scenes) if i not in done)
        if not shards:
            continue
        task = episode_task(
            setting, args.seed, args.split, args.colors, args.weights, args.wall_budget
        )
        with open_runner(backend, task, len(shards)) as runner:
            for outcome in runner.run(shards):
                rows = outcome.result if outcome.ok else [
                    {"index": i, "error": outcome.error, "traceback": outcome.detail or ""}
                    for i in outcome.shard.items
                ]  # fmt: skip
                for row in rows:
                    record = {"setting": setting, "seed": args.seed, "split": args.split, **row}
                    with path.open("a") as f:
                        f.write(json.dumps(record, allow_nan=False) + "\n")
                    print(
                        f"{setting} {record['index']}: success {record.get('success')}, "
                        f"completion {record.get('completion', 0):.2f}, "
                        f"{record.get('episode_wall_s', 0):.0f} s"
                        + (f" ({record['error']})" if "error" in record else ""),
                        flush=True,
                    )
    summary_path = args.out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    for setting in args.setting:
        path = args.out / f"{setting}.jsonl"
        records = [json.loads(line) for line in path.read_text().splitlines() if line]
        summary[setting] = {
            "command": command,
            "commit": git_commit(),
            "split": args.split,
            "seed": args.seed,
            "colors": args.colors,
            **summarize(records),
        }
    summary_path.write_text(json.dumps(summary, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
