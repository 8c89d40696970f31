"""``scl demo``: the whole pipeline on one generated scene, with a report.

1. generate a target structure (physics-checked ground truth) and an initial layout of the same
   blocks in the staging area;
2. render both from the three-camera rigs with the default sensor noise;
3. perceive both scenes from the images alone (shipped segmenter, classifier, pose estimation),
   pair initial with target objects, predict the dependency graph (shipped GATv2 model) and write
   the plan;
4. execute the plan with the simulated UR5e and its suction cup (real physics, no teleport);
5. measure against the ground truth (perception, graph, CONTRACT §7 metrics) and write a report
   folder: ``index.html``, camera montages, the built structure, the scene, plan and result
   files and ``metrics.json``.

The ground truth is used only in step 5, after the episode: the report names detections after
the scene files' objects to score perception and the graph (:func:`name_detections`); the
plan and the robot keep perception's own ids and act on the estimates.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from scl.core.outputs import write_text_atomic
from scl.core.scene import SceneSpec, write_scene
from scl.data.seeds import scene_seed
from scl.execution.gt_plan import ground_truth_plan
from scl.execution.result import write_result
from scl.perception.association import Detection, KnownObject, associate
from scl.pipeline import MethodModels, MethodOutcome, plan_from_observations
from scl.planning.plan import write_plan
from scl.report.demo_report import write_demo_report
from scl.run import Sensing, build
from scl.scenes.compact import make_generator
from scl.scenes.initial import generate_initial_layout
from scl.sim.camera import default_rig
from scl.sim.recording import FrameRecorder, write_gif
from scl.sim.world import World
from scl.viz import frame_panels, montage, save_png

ANIMATION_FPS = 12.0
"""Playback rate of ``building.gif`` (80 ms a frame): frames 0.25 simulated seconds apart play
at ~3× speed."""


def _edge_scores(predicted: set[tuple[int, int]], true: set[tuple[int, int]]) -> dict[str, Any]:
    hit = len(predicted & true)
    precision = hit / len(predicted) if predicted else float(not true)
    recall = hit / len(true) if true else 1.0
    return {
        "edge_precision": round(precision, 4),
        "edge_recall": round(recall, 4),
        "graph_exact": predicted == true,
    }


def name_detections(objects, scene: SceneSpec) -> dict[int, int]:
    """Scorer: detection index → the scene file's object it lies on (same class, nearest,
    one-to-one). For the report only; the plan never changes."""
    return associate(
        [Detection(k, d.class_index, d.pose) for k, d in enumerate(objects)],
        [KnownObject(o.id, o.class_index, o.pose) for o in scene.objects],
    )


def _perception_scores(
    outcome: MethodOutcome, target: SceneSpec, initial: SceneSpec, t_name: dict[int, int]
) -> dict[str, Any]:
    i_name = name_detections(outcome.initial_objects, initial)
    cls_t = {o.id: o.class_index for o in target.objects}
    cls_i = {o.id: o.class_index for o in initial.objects}
    return {
        "target_detections": len(outcome.target_objects),
        "initial_detections": len(outcome.initial_objects),
        "target_objects_named": f"{len(t_name)}/{len(target.objects)}",
        "initial_objects_named": f"{len(i_name)}/{len(initial.objects)}",
        "classes_right": sum(
            outcome.target_objects[k].class_index == cls_t[v] for k, v in t_name.items()
        )
        + sum(outcome.initial_objects[k].class_index == cls_i[v] for k, v in i_name.items()),
    }


def _mean(values: list[float], digits: int) -> float | None:
    return round(float(np.mean(values)), digits) if values else None


def _render_scene(scene: SceneSpec, center_xy, path: Path) -> None:
    world = World()
    try:
        world.spawn_scene(scene)
        obs = world.observe(default_rig(center_xy))
        save_png(montage([frame_panels(obs.frames[0])[:1] + frame_panels(obs.frames[1])[:1]]), path)
    finally:
        world.close()


def _say(progress: bool, text: str) -> None:
    if progress:
        print(f"... {text}", file=sys.stderr, flush=True)


def run_demo(
    out: Path,
    seed: int = 0,
    weights: Path | None = None,
    closed_loop: bool = True,
    sensors: str = "realistic",
    colors: str = "random",
    *,
    objects: tuple[int, int] = (8, 10),
    levels: tuple[int, int] = (3, 3),
    robots: int = 1,
    progress: bool = True,
    animation: bool = True,
    family: str = "algorithm1",
    planner: str = "scl",
) -> dict:
    """Run the demo and write its report to ``out``; returns the printed metrics. ``weights``:
    a folder with the three weight files instead of the shipped ones; ``closed_loop``: re-observe
    with the cameras after every place and correct (else open loop); ``sensors`` and
    ``colors``: the camera preset and the block colours (:class:`scl.run.Sensing`);
    ``objects``, ``levels``: the generated structure's ranges; ``robots``: one arm or two;
    ``progress``: say each stage on stderr; ``animation``: render the episode from a camera
    into ``building.gif`` (:mod:`scl.sim.recording`); ``family``: the structure generator
    (:data:`scl.scenes.compact.FAMILIES`); ``planner``: ``scl`` (the learned method) or
    ``oracle`` (the ground-truth plan: the robot alone)."""
    _say(progress, "loading the models")
    models = MethodModels.load(weights)
    sensing = Sensing(sensors, colors, seed)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rng = np.random.default_rng([seed, 7])
    noise = sensing.preset().noise
    _say(progress, "generating a structure and its initial layout; rendering both")
    with make_generator(family, objects, levels) as gen:
        generated = gen.generate(scene_seed(seed, "test", 0))
        target = generated.scene
        initial = generate_initial_layout(
            target, scene_seed(seed, "test", 0, "layout"), world=gen.world
        )
        t_gen = time.perf_counter()
        images, observations = {}, {}
        for name, scene, center in (
            ("target", target, (0.0, 0.0)),
            ("initial", initial, tuple(initial.meta["staging_center_xy"])),
        ):
            gen.world.reset()
            gen.world.set_appearance(sensing.appearance())
            gen.world.spawn_scene(scene)
            obs = gen.world.observe(
                default_rig(center), rng=rng, noise=noise, calibration=sensing.calibration()
            )
            gen.world.set_appearance(None)
            observations[name] = obs
            path = out / f"{name}_cameras.png"
            save_png(montage([frame_panels(f) for f in obs.frames]), path)
            images[name] = path.name
    t_render = time.perf_counter()
    write_scene(target, out / "target.json")
    write_scene(initial, out / "initial.json")

    outcome = None
    if planner == "oracle":
        plan = ground_truth_plan(target, initial)
    else:
        _say(progress, "perceiving both scenes, predicting the dependency graph, planning")
        outcome = plan_from_observations(observations["target"], observations["initial"], models)
        plan = outcome.plan
    left_out = [
        f"target detection {k}: no initial detection of its class; not planned"
        for k in plan.extra.get("unmatched_targets", [])
    ]
    write_plan(plan, out / "plan.json")
    t_plan = time.perf_counter()

    _say(progress, f"building with {robots} simulated arm(s) ({len(plan.steps)} steps)")
    staging_xy_m = initial.meta["staging_center_xy"]
    recorder = FrameRecorder.for_staging(staging_xy_m, robots) if animation else None
    done = build(
        plan,
        target,
        initial,
        robots=robots,
        closed_loop=closed_loop,
        perception=models.perception,
        seed=seed,
        sensing=sensing,
        recorder=recorder,
    )
    result = done.result
    write_result(result, plan, out / "result.json")
    t_exec = time.perf_counter()
    animation_frames = 0
    if recorder is not None and recorder.frames:
        animation_frames = write_gif(recorder.frames, out / "building.gif", ANIMATION_FPS)
        images["building"] = "building.gif"
    t_animation = time.perf_counter()
    achieved = {o.target_object: o.achieved_pose for o in result.objects}  # scene ids (scorer)
    built = target.with_poses(achieved) if achieved else target
    built = SceneSpec(tuple(o for o in built.objects if o.id in achieved), (), built.meta)
    if built.objects:
        _render_scene(built, (0.0, 0.0), out / "built.png")
        images["built"] = "built.png"

    n = len(target.objects)
    # the scorer names detections after the scene's blocks; the oracle's plan uses scene ids
    t_name = (
        name_detections(outcome.target_objects, target) if outcome else {i: i for i in target.ids}
    )
    timing = outcome.timing_s if outcome else {"perception": 0.0, **plan.timing_s}
    metrics: dict[str, Any] = {
        "planner": planner,
        "family": target.meta.get("family", family),
        "objects": n,
        "levels": 1 + max(target.meta["levels"]),
        "dependencies": len(target.dependencies),
        "bridges": len(target.meta.get("bridges", [])),
        **(_perception_scores(outcome, target, initial, t_name) if outcome else {}),
        **_edge_scores(
            {(t_name[a], t_name[b]) for a, b in plan.dependencies if a in t_name and b in t_name},
            set(target.dependencies),
        ),
        "plan_levels": plan.num_levels,
        "plan_steps": len(plan.steps),
        "cycle_repaired": bool(plan.extra.get("graph", {}).get("repaired", False)),
        "success": done.success,
        "completion": round(done.completion, 4),
        "steps_per_object": round(done.steps_per_object, 3),
        "position_error_mean_m": _mean([o.position_error for o in result.objects], 5),
        "orientation_error_sym_mean": _mean([o.orientation_error_sym for o in result.objects], 5),
        "closed_loop": closed_loop,
        "robots": robots,
        **sensing.to_dict(),
        "observations": done.observations,
        "corrections": result.count("correction"),
        "execution_failure": result.failure,
        "perception_s": round(timing.get("perception", 0.0), 3),
        "graph_and_plan_s": round(
            sum(timing.get(k, 0.0) for k in ("correspondence", "graph", "planning")), 4
        ),
        "robot_sim_s": round(result.sim_time_s, 2),
        "generate_s": round(t_gen - t0, 2),
        "render_s": round(t_render - t_gen, 2),
        "plan_wall_s": round(t_plan - t_render, 2),
        "execute_wall_s": round(t_exec - t_plan, 2),
        "animation_frames": animation_frames,
        "animation_render_s": round(recorder.render_wall_s if recorder else 0.0, 2),
        "animation_write_s": round(t_animation - t_exec, 2),
    }
    write_text_atomic(out / "metrics.json", json.dumps(metrics, indent=1) + "\n")
    write_demo_report(
        out,
        observations=observations,
        outcome=outcome,
        target=target,
        plan=plan,
        result=result,
        metrics=metrics,
        named_targets=t_name,
        images=images,
        notes=left_out,
    )
    for key, value in metrics.items():
        print(f"{key:>28}: {value}")
    print(f"{'report':>28}: {out / 'index.html'}")
    return metrics
