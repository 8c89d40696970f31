"""Where an episode's time goes (issue 21; a benchmark, not a timed test).

Runs ``--episodes`` episodes of the learned method (``scl evaluate``'s own
:func:`scl.run.evaluate_episode`, realistic sensors, random colours) one after another in this
process, each under :mod:`cProfile`, and charges the episode's wall time to its stages by the
cumulative time of the functions that do them:

- ``scene``: generating the target and its initial layout (world side);
- ``render``: the simulated cameras (world side: every image of the episode);
- ``perception``: perceiving the target and the initial scene, and every closed-loop look
  that was perceived;
- ``look check``: the closed loop's render-and-compare of the belief
  (:mod:`scl.execution.expected_view`);
- ``graph and plan``: the dependency graph, correspondence and plan;
- ``physics``: PyBullet's simulation steps;
- ``routes``: the executor's route search (IK, collision checks in its planning scene);
- ``other``: the rest (Python around them).

The stages can nest (a look renders images), so the shares are computed from exclusive
charges: a function's cumulative time minus what nested charged functions already took.
Models are loaded once, before the first episode (as each worker of ``scl evaluate`` does), and
the first episode warms up PyTorch and perception's lookup grids: it is reported apart.

Usage::

    .venv/bin/python benchmarks/episode_time.py --episodes 5 --seed 7 --out runs/episode_time.json
    .venv/bin/python benchmarks/episode_time.py --episodes 3 --seed 7 --closed-loop \\
        --out runs/episode_time_closed.json
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import sys
import time
from pathlib import Path

from scl.core.provenance import git_commit, portable_command

STAGES: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    (
        "scene",
        (("scenes/generator.py", "generate"), ("scenes/initial.py", "generate_initial_layout")),
    ),
    ("render", (("sim/camera.py", "render_observation"),)),
    ("perception", (("perception/pipeline.py", "perceive_detailed"),)),
    ("look check", (("execution/expected_view.py", "check"),)),
    ("graph and plan", (("scl/pipeline.py", "plan_from_front_end"),)),
    ("physics", (("~", "<built-in method pybullet.stepSimulation>"),)),
    ("routes", (("execution/regrasp.py", "find"),)),
)
"""Stage → the (file suffix, function name) of the functions whose cumulative time it is."""


def _charges(stats: pstats.Stats) -> dict[str, float]:
    """Cumulative seconds of every stage's functions, exclusive of nested stages: a stage's
    time minus the time its own calls spent in other stages' functions (one level of nesting
    is enough here: renders inside looks, physics inside route searches does not happen)."""
    raw = stats.stats  # type: ignore[attr-defined]
    keys: dict[str, list[tuple]] = {name: [] for name, _ in STAGES}
    for key in raw:
        file, _, func = key
        for name, matches in STAGES:
            if any(file.endswith(f) and func == fn for f, fn in matches):
                keys[name].append(key)
    cumulative = {name: sum(raw[k][3] for k in ks) for name, ks in keys.items()}
    charged_by = {k: name for name, ks in keys.items() for k in ks}
    nested = {name: 0.0 for name in keys}
    for key, entry in raw.items():  # time a stage's function spent directly in another's
        inner = charged_by.get(key)
        if inner is None:
            continue
        for caller, (_, _, _, cum) in entry[4].items():
            outer = charged_by.get(caller)
            if outer is not None and outer != inner:
                nested[outer] += cum
    return {name: max(0.0, cumulative[name] - nested[name]) for name in keys}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--start", type=int, default=0, help="first scene index")
    parser.add_argument("--closed-loop", action="store_true")
    parser.add_argument(
        "--perceive-every-look",
        action="store_true",
        help="closed loop: perceive every look (no render-and-compare check first; the closed "
        "loop before ed5233f)",
    )
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)

    import torch

    from scl.pipeline import MethodModels
    from scl.run import EpisodeSpec, evaluate_episode
    from scl.scenes.compact import make_generator

    torch.set_num_threads(1)
    models = MethodModels.load()
    gen = make_generator("algorithm1")
    rows = []
    for index in range(args.start, args.start + args.episodes):
        spec = EpisodeSpec("scl", args.seed, "test", index, closed_loop=args.closed_loop)
        profile = cProfile.Profile()
        t0, cpu0 = time.perf_counter(), time.process_time()
        profile.enable()
        executor = {"check_looks_first": False} if args.perceive_every_look else None
        row = evaluate_episode(gen, spec, models, executor=executor)
        profile.disable()
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        charges = _charges(pstats.Stats(profile))
        charges["other"] = max(0.0, wall - sum(charges.values()))
        rows.append(
            {
                "index": index,
                "wall_s": wall,
                "cpu_s": cpu,
                "stages_s": charges,
                "success": row["success"],
                "looks": row.get("looks"),
                "looks_confirmed": row.get("looks_confirmed"),
            }
        )
        print(
            f"episode {index}: {wall:.1f} s wall, {cpu:.1f} s CPU ("
            + ", ".join(f"{k} {v:.1f}" for k, v in charges.items())
            + ")",
            flush=True,
        )
    warm = rows[1:] if len(rows) > 1 else rows
    mean = {k: sum(r["stages_s"][k] for r in warm) / len(warm) for k in warm[0]["stages_s"]}
    summary = {
        "command": portable_command("benchmarks/episode_time.py", argv or sys.argv[1:]),
        "commit": git_commit(),
        "split": "test",
        "seed": args.seed,
        "closed_loop": args.closed_loop,
        "check_looks_first": not args.perceive_every_look,
        "note": "seconds under cProfile (which adds its own overhead); on a shared machine the "
        "wall time includes waiting for a core, the CPU time does not; the first episode warms "
        "up and is left out of the means",
        "first_episode": rows[0],
        "mean_wall_s": sum(r["wall_s"] for r in warm) / len(warm),
        "mean_cpu_s": sum(r["cpu_s"] for r in warm) / len(warm),
        "mean_stages_s": mean,
        "episodes": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=1) + "\n")
    print(
        f"mean over {len(warm)} warm episodes: {summary['mean_wall_s']:.1f} s wall, "
        f"{summary['mean_cpu_s']:.1f} s CPU"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
