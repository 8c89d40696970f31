"""``scl plan`` and ``scl run`` (CONTRACT.md §6): plan from scene files or capture folders, and
execute with the simulated robot.

Inputs are scene files (``*.json``, rendered here with the three-camera rig and the default
sensor noise, then perceived from the renders only) or capture folders (CONTRACT.md §4, real or
simulated images). Planners:

- ``scl`` — the learned method (:mod:`scl.pipeline`): perception, correspondence, GATv2
  dependency graph, plan;
- ``oracle`` — the ground-truth graph, correspondence and poses of the scene files (an upper
  bound: what the robot layer achieves when everything before it is right).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scl.core.capture import read_capture
from scl.core.errors import SclError
from scl.core.observation import Observation
from scl.core.scene import SceneSpec, read_scene

PLANNERS = ("scl", "oracle")


class RunInputError(SclError):
    """Inputs that cannot be planned or executed (one-line message)."""


@dataclass(frozen=True)
class SceneInput:
    """One input: its observation, and its scene file when it came as one."""

    observation: Observation | None
    scene: SceneSpec | None


def _rig_center(scene: SceneSpec) -> tuple[float, float]:
    center = scene.meta.get("staging_center_xy", (0.0, 0.0)) if scene.meta else (0.0, 0.0)
    return float(center[0]), float(center[1])


def render_scene(scene: SceneSpec, seed: int) -> Observation:
    """The scene as the project's cameras see it (default noise, rig at the staging centre when
    the scene has one, else at the table centre)."""
    from scl.sim.camera import DepthNoise, default_rig
    from scl.sim.world import World

    with World() as world:
        world.spawn_scene(scene)
        return world.observe(
            default_rig(_rig_center(scene)),
            rng=np.random.default_rng(seed),
            noise=DepthNoise.default(),
        )


def load_input(path: str | Path, seed: int, render: bool = True) -> SceneInput:
    """A scene file (rendered unless ``render`` is false) or a capture folder."""
    path = Path(path)
    if path.is_dir():
        return SceneInput(read_capture(path), None)
    if not path.exists():
        raise RunInputError(f"{path}: no such scene file or capture folder")
    scene = read_scene(path)
    return SceneInput(render_scene(scene, seed) if render else None, scene)


def make_plan(
    target_path: str | Path,
    initial_path: str | Path | None,
    planner: str = "scl",
    seed: int = 0,
    weights: str | Path | None = None,
):
    """``(plan, target scene or None, initial scene or None, notes)`` for the command line."""
    from scl.execution.gt_plan import ground_truth_plan
    from scl.pipeline import MethodModels, name_plan, plan_from_observations
    from scl.scenes.initial import generate_initial_layout

    if planner not in PLANNERS:
        raise RunInputError(f"unknown planner {planner!r} (available: {', '.join(PLANNERS)})")
    need_images = planner == "scl"
    target = load_input(target_path, seed, need_images)
    if initial_path is None:
        if target.scene is None:
            raise RunInputError("--initial is required when the target is a capture folder")
        layout = generate_initial_layout(target.scene, seed)
        initial = SceneInput(render_scene(layout, seed + 1) if need_images else None, layout)
    else:
        initial = load_input(initial_path, seed + 1, need_images)
    if planner == "oracle":
        if target.scene is None or initial.scene is None:
            raise RunInputError("the oracle planner needs scene files, not capture folders")
        return ground_truth_plan(target.scene, initial.scene), target.scene, initial.scene, []
    models = MethodModels.load(weights)
    assert target.observation is not None and initial.observation is not None
    outcome = plan_from_observations(target.observation, initial.observation, models)
    if target.scene is not None and initial.scene is not None:
        plan, notes = name_plan(outcome, target.scene, initial.scene)
        return plan, target.scene, initial.scene, notes
    return outcome.plan, target.scene, initial.scene, []


def cmd_plan(args: argparse.Namespace) -> int:
    from scl.planning.plan import write_plan

    plan, _, _, notes = make_plan(args.target, args.initial, args.planner, args.seed, args.weights)
    out = write_plan(plan, args.out)
    for note in notes:
        print(f"note: {note}")
    print(
        f"{out}: {len(plan.steps)} steps on {plan.num_levels} levels, "
        f"{len(plan.dependencies)} dependencies, planner {plan.planner}"
    )
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from scl.execution.executor import ExecutorConfig, execute_plan
    from scl.execution.result import write_result

    for given in (args.target, args.initial):
        if given is not None and Path(given).is_dir():
            raise RunInputError(
                f"{given}: scl run needs scene files (the simulator builds from them), not "
                "capture folders"
            )
    t0 = time.perf_counter()
    plan, target, initial, notes = make_plan(
        args.target, args.initial, args.planner, args.seed, args.weights
    )
    assert target is not None and initial is not None
    planned = {s.target_object for s in plan.steps}
    evaluated = SceneSpec(
        tuple(o for o in target.objects if o.id in planned),
        tuple((a, b) for a, b in target.dependencies if a in planned and b in planned),
        target.meta,
    )
    observer = None
    if args.closed_loop:
        from scl.execution.perception_observer import PerceptionObserver
        from scl.perception.pipeline import PerceptionModels

        observer = PerceptionObserver.for_plan(
            plan, initial, PerceptionModels.load(args.weights), np.random.default_rng(args.seed)
        )
    t1 = time.perf_counter()
    config = ExecutorConfig(arms=args.robots, closed_loop=args.closed_loop)
    result = execute_plan(plan, initial, evaluated, config, observer=observer)
    in_place = sum(o.in_place for o in result.objects)
    path = write_result(result, plan, args.out, {"planning_wall": t1 - t0})
    # the contract's success / completion are over every target object, planned or not
    doc = json.loads(Path(path).read_text())
    doc["completion"] = in_place / len(target.objects)
    doc["success"] = in_place == len(target.objects)
    doc["steps_per_object"] = len(result.actions) / len(target.objects)
    doc["notes"] = notes
    Path(path).write_text(json.dumps(doc, indent=1) + "\n")
    print(
        f"{path}: success {doc['success']}, completion {doc['completion']:.3f}, "
        f"{doc['steps_per_object']:.2f} steps/object, {result.sim_time_s:.1f} s simulated, "
        f"{result.wall_time_s:.1f} s wall"
        + (f", failure: {result.failure}" if result.failure else "")
    )
    return 0


def add_run_parsers(sub) -> None:
    """Register ``plan`` and ``run``."""
    for name, help_text in (
        ("plan", "perceive a target (and initial) scene and write plan.json"),
        ("run", "plan and execute with the simulated robot; write result.json"),
    ):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("--target", required=True, help="target scene file or capture folder")
        p.add_argument("--initial", help="initial scene file or capture folder (default: a "
                       "layout generated from the target's objects)")  # fmt: skip
        p.add_argument("--planner", choices=PLANNERS, default="scl")
        p.add_argument("--seed", type=int, default=0, help="initial layout and sensor noise")
        p.add_argument("--weights", help="folder with the weights (default: shipped)")
        p.add_argument("--out", required=True, help=f"{'plan' if name == 'plan' else 'result'}"
                       ".json to write")  # fmt: skip
        if name == "run":
            p.add_argument("--robots", type=int, choices=(1, 2), default=1)
            p.add_argument(
                "--closed-loop",
                action="store_true",
                help="re-observe with the cameras after every place and correct",
            )
        p.set_defaults(func=cmd_plan if name == "plan" else cmd_run)
