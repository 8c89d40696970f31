"""``scl plan`` and ``scl run`` (CONTRACT.md §6): plan from scene files or capture folders, and
execute with the simulated robot.

Inputs are scene files (``*.json``, rendered here with the three-camera rig and the default
sensor noise, then perceived from the renders only) or capture folders (CONTRACT.md §4, real or
simulated images). Planners:

- ``scl`` — the learned method (:mod:`scl.pipeline`): perception, correspondence, GATv2
  dependency graph, plan;
- ``mlp``, ``classical-random``, ``classical-iterative`` — the paper's baselines, and
  ``geometric`` — a dependency graph read off the estimated poses and the meshes, no learning:
  the same perception, inventory and correspondence as ``scl``, another way of ordering the
  steps (:mod:`scl.planning.registry`);
- ``oracle`` — the ground-truth graph, correspondence and poses of the scene files (an upper
  bound: what the robot layer achieves when everything before it is right).

Ablations of ``scl evaluate`` replace one stage of ``scl`` by its oracle (``--oracle
segmentation|poses|graph``, wired in here, on the world side, which has the scene) or switch
the executor's own "place first" order off (``--no-place-first``); ``--experiment`` runs the
paper's tables (:mod:`scl.evaluation.experiments`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from scl.core.arguments import base_seed, positive_float, positive_int
from scl.core.capture import read_capture
from scl.core.errors import SclError
from scl.core.observation import Observation
from scl.core.outputs import Output
from scl.core.scene import SceneSpec, read_scene
from scl.scenes.limits import add_range_arguments

if TYPE_CHECKING:
    from scl.execution.result import EpisodeResult
    from scl.planning.plan import Plan

PLANNERS = ("scl", "mlp", "classical-random", "classical-iterative", "geometric", "oracle")
"""Every planner (:data:`scl.planning.registry.PLANNERS`, kept here as a literal so that the
command line's parser does not load torch)."""
ABLATION_ORACLES = ("none", "segmentation", "poses", "graph")
"""``scl evaluate --oracle``: the stage of ``scl`` replaced by the truth (world side)."""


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


@dataclass(frozen=True)
class Sensing:
    """What the cameras and the blocks are like in one experiment: a sensor preset
    (:data:`scl.sim.sensors.SENSOR_PRESETS`) and a colour mode (:class:`scl.sim.sensors.
    Appearance`). ``seed`` fixes the episode's miscalibrated cameras and block colours (shared
    by its planning images and its closed-loop looks)."""

    sensors: str = "realistic"
    colors: str = "random"
    seed: int = 0

    def preset(self):
        from scl.sim.sensors import sensor_preset

        try:
            return sensor_preset(self.sensors)
        except ValueError as exc:
            raise RunInputError(str(exc)) from None

    def appearance(self):
        from scl.sim.sensors import Appearance

        try:
            return Appearance(self.colors, self.seed)
        except ValueError as exc:
            raise RunInputError(str(exc)) from None

    def calibration(self):
        from scl.sim.sensors import Calibration

        return Calibration(self.preset().calibration, self.seed)

    def to_dict(self) -> dict:
        return {"sensors": self.sensors, "colors": self.colors}


def render_scene(scene: SceneSpec, seed: int, sensing: Sensing | None = None) -> Observation:
    """The scene as the project's cameras see it (``sensing``: the sensor preset and block
    colours, default realistic and random; ``seed``: the noise; the rig at the staging centre
    when the scene has one, else at the table centre)."""
    from scl.sim.camera import default_rig
    from scl.sim.world import World

    sensing = sensing if sensing is not None else Sensing(seed=seed)
    with World(appearance=sensing.appearance()) as world:
        world.spawn_scene(scene)
        return world.observe(
            default_rig(_rig_center(scene)),
            rng=np.random.default_rng(seed),
            noise=sensing.preset().noise,
            calibration=sensing.calibration(),
        )


def load_input(path: str | Path) -> SceneInput:
    """A scene file (not rendered yet: :func:`rendered`) or a capture folder."""
    path = Path(path)
    if path.is_dir():
        return SceneInput(read_capture(path), None)
    if not path.exists():
        raise RunInputError(f"{path}: no such scene file or capture folder")
    return SceneInput(None, read_scene(path))


def rendered(given: SceneInput, seed: int, sensing: Sensing) -> SceneInput:
    """``given`` with its observation: a scene file's render, a capture's own images."""
    if given.observation is not None or given.scene is None:
        return given
    return SceneInput(render_scene(given.scene, seed, sensing), given.scene)


#: the views the shipped models were trained on (``scl.sim.camera.default_rig``)
TRAINED_VIEWS = 3


def _say(progress: bool, text: str) -> None:
    if progress:
        print(f"... {text}", file=sys.stderr, flush=True)


def _warn(progress: bool, notes: list[str]) -> None:
    for note in notes if progress else ():
        print(f"warning: {note}", file=sys.stderr, flush=True)


def input_warnings(target: SceneInput, initial: SceneInput, names: tuple[str, str]) -> list[str]:
    """What a user should know about the inputs before trusting a plan from them: blocks the
    two scene files do not share, scenes that cannot stand as written
    (:mod:`scl.scenes.checks`), captures with fewer views than the models were trained on."""
    from scl.scenes.checks import inventory_difference, stability_problems

    warnings = []
    if target.scene is not None and initial.scene is not None:
        difference = inventory_difference(
            target.scene, initial.scene, target_name=names[0], initial_name=names[1]
        )
        if difference is not None:
            warnings.append(f"{difference}; only blocks in both can be planned")
    for given, name in zip((target, initial), names, strict=True):
        if given.scene is not None:
            warnings += [f"{name}: {problem}" for problem in stability_problems(given.scene)]
        elif given.observation is not None and len(given.observation.frames) < TRAINED_VIEWS:
            warnings.append(
                f"{name}: {len(given.observation.frames)} camera(s); the models were trained on "
                f"{TRAINED_VIEWS} views, so blocks the missing views saw may be missed"
            )
    return warnings


def make_plan(
    target_path: str | Path,
    initial_path: str | Path | None,
    planner: str = "scl",
    seed: int = 0,
    weights: str | Path | None = None,
    sensing: Sensing | None = None,
    progress: bool = False,
):
    """``(plan, target scene or None, initial scene or None, notes)`` for the command line;
    ``notes``: warnings about the inputs (:func:`input_warnings`) and about the plan (targets
    left out). A plan that moves no block is an error. ``progress``: say each stage, and each
    note as it is found, on stderr."""
    from scl.execution.gt_plan import ground_truth_plan
    from scl.pipeline import MethodModels, plan_from_observations
    from scl.scenes.initial import generate_initial_layout

    if planner not in PLANNERS:
        raise RunInputError(f"unknown planner {planner!r} (available: {', '.join(PLANNERS)})")
    sensing = sensing if sensing is not None else Sensing(seed=seed)
    target = load_input(target_path)
    names = (str(target_path), str(initial_path or "the generated layout"))
    if initial_path is None:
        if target.scene is None:
            raise RunInputError("--initial is required when the target is a capture folder")
        initial = SceneInput(None, generate_initial_layout(target.scene, seed))
    else:
        initial = load_input(initial_path)
    if planner == "oracle":
        if target.scene is None or initial.scene is None:
            raise RunInputError("the oracle planner needs scene files, not capture folders")
        plan = ground_truth_plan(  # refuses scenes whose blocks differ
            target.scene, initial.scene, target_name=names[0], initial_name=names[1]
        )
        notes = input_warnings(target, initial, names)
        _warn(progress, notes)
        return plan, target.scene, initial.scene, notes
    notes = input_warnings(target, initial, names)
    _warn(progress, notes)
    if any(given.observation is None for given in (target, initial)):
        _say(progress, "rendering the scene files")
    _say(progress, "loading the models")
    target, initial = rendered(target, seed, sensing), rendered(initial, seed + 1, sensing)
    models = MethodModels.load(weights)
    assert target.observation is not None and initial.observation is not None
    _say(progress, "perceiving both scenes, predicting the dependency graph, planning")
    outcome = plan_from_observations(
        target.observation, initial.observation, models, planner=planner, seed=seed
    )
    unmatched = [
        f"target detection {k}: no initial detection of its class; not planned"
        for k in outcome.plan.extra.get("unmatched_targets", [])
    ]
    _warn(progress, unmatched)
    notes += unmatched
    if not outcome.plan.steps:
        raise RunInputError(
            f"nothing to plan: no block detected in {names[0]} has a partner of its class in "
            f"{names[1]}"
        )
    return outcome.plan, target.scene, initial.scene, notes


@dataclass(frozen=True)
class BuildOutcome:
    """One execution, scored over *every* target object (planned or not)."""

    result: EpisodeResult
    observations: int
    looks_confirmed: int = 0
    """Closed loop: looks whose images the rendered belief explained (no perception ran)."""

    @property
    def completion(self) -> float:
        return self.result.completion

    @property
    def success(self) -> bool:
        return self.result.success

    @property
    def steps_per_object(self) -> float:
        return self.result.steps_per_object


def build(
    plan: Plan,
    target: SceneSpec,
    initial: SceneSpec,
    *,
    robots: int = 1,
    closed_loop: bool = False,
    perception=None,
    seed: int = 0,
    wall_budget_s: float | None = None,
    sensing: Sensing | None = None,
    executor: dict | None = None,
    recorder=None,
) -> BuildOutcome:
    """Execute ``plan`` (perception's ids, or the oracle's) with the simulated robot on the
    blocks of ``initial``, then score every target object. Closed loop re-observes through
    ``perception`` (:class:`~scl.perception.pipeline.PerceptionModels`) from the cell's cameras
    (``sensing``, default realistic sensors and random colours; noise seeded by ``seed``).
    ``executor``: :class:`~scl.execution.executor.ExecutorConfig` fields to change;
    ``recorder``: a :class:`~scl.sim.recording.FrameRecorder` that renders the episode for the
    report's animation (``None``: none)."""
    from scl.execution.executor import ExecutorConfig
    from scl.sim.episode import execute_plan

    sensing = sensing if sensing is not None else Sensing(seed=seed)
    config = replace(ExecutorConfig(arms=robots, closed_loop=closed_loop), **(executor or {}))
    observer = None
    if closed_loop:
        from scl.execution.perception_observer import ObserverConfig, PerceptionObserver

        if perception is None:
            raise RunInputError("closed-loop execution needs the perception models")
        looks = ObserverConfig(check_first=config.check_looks_first)
        observer = PerceptionObserver.for_plan(plan, perception, config=looks)
    if wall_budget_s is not None:
        config = replace(config, wall_budget_s=wall_budget_s)
    try:
        result = execute_plan(
            plan,
            initial,
            target,
            config,
            observer=observer,
            sensors=sensing.preset(),
            sensor_seed=sensing.seed,
            appearance=sensing.appearance(),
            recorder=recorder,
        )
    finally:
        if observer is not None:
            observer.close()
    if observer is None:
        return BuildOutcome(result, 0)
    return BuildOutcome(result, observer.calls, observer.confirmed)


def _plan_of(args: argparse.Namespace):
    """:func:`make_plan` with the options of ``scl plan`` / ``scl run``."""
    sensing = Sensing(args.sensors, args.colors, args.seed)
    return make_plan(
        args.target,
        args.initial,
        args.planner,
        args.seed,
        args.weights,
        sensing,
        progress=not args.quiet,
    )


def cmd_plan(args: argparse.Namespace) -> int:
    from scl.planning.plan import write_plan

    plan, *_ = _plan_of(args)
    out = write_plan(plan, args.out)
    summary = {
        "plan": str(out),
        "steps": len(plan.steps),
        "levels": plan.num_levels,
        "dependencies": len(plan.dependencies),
        "planner": plan.planner,
    }
    if args.json:
        print(json.dumps(summary))
        return 0
    print(
        f"{out}: {len(plan.steps)} steps on {plan.num_levels} levels, "
        f"{len(plan.dependencies)} dependencies, planner {plan.planner}"
    )
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from scl.execution.result import write_result

    for given in (args.target, args.initial):
        if given is not None and Path(given).is_dir():
            raise RunInputError(
                f"{given}: scl run needs scene files (the simulator builds from them), not "
                "capture folders"
            )
    t0 = time.perf_counter()
    sensing = Sensing(args.sensors, args.colors, args.seed)
    plan, target, initial, notes = _plan_of(args)
    assert target is not None and initial is not None
    perception = None
    if args.closed_loop:
        from scl.perception.pipeline import PerceptionModels

        perception = PerceptionModels.load(args.weights)
    t1 = time.perf_counter()
    _say(not args.quiet, f"executing the plan ({len(plan.steps)} steps) with the simulated robot")
    outcome = build(
        plan,
        target,
        initial,
        robots=args.robots,
        closed_loop=args.closed_loop,
        perception=perception,
        seed=args.seed,
        sensing=sensing,
        executor={"in_hand_pose": args.in_hand},
    )
    result = outcome.result
    # the contract's success / completion are over every target object, planned or not
    scored = {
        "completion": outcome.completion,
        "success": outcome.success,
        "steps_per_object": outcome.steps_per_object,
        "notes": notes,
    }
    path = write_result(result, plan, args.out, {"planning_wall": t1 - t0}, scored)
    if args.json:
        print(json.dumps({"result": str(path), **scored, "failure": result.failure}))
        return 0
    print(
        f"{path}: success {outcome.success}, completion {outcome.completion:.3f}, "
        f"{outcome.steps_per_object:.2f} steps/object, {result.sim_time_s:.1f} s simulated, "
        f"{result.wall_time_s:.1f} s wall"
        + (f", failure: {result.failure}" if result.failure else "")
    )
    return 0


@dataclass(frozen=True)
class EpisodeSpec:
    """One evaluation episode: scene ``index`` of the ``split`` stream of base ``seed``, the
    planner, the sensors and colours, and how the robot executes."""

    planner: str
    seed: int
    split: str
    index: int
    sensors: str = "realistic"
    colors: str = "random"
    robots: int = 1
    closed_loop: bool = False
    oracle: str = "none"
    """Ablation: the stage of ``scl`` replaced by the truth (:data:`ABLATION_ORACLES`)."""


def evaluate_episode(
    gen,
    spec: EpisodeSpec,
    models,
    *,
    wall_budget_s: float | None = None,
    executor: dict | None = None,
    front_cache: dict | None = None,
) -> dict:
    """Generate, plan, execute and score one episode; its row of the evaluation. ``gen``: a
    :class:`~scl.scenes.generator.StructureGenerator` with the scenes' settings; ``models``:
    :class:`~scl.pipeline.MethodModels` (needed by the perceiving planners and the closed
    loop); ``executor``: :class:`~scl.execution.executor.ExecutorConfig` fields to change
    (ablations); ``front_cache``: a dict shared by the planners of one experiment, so that
    each scene is rendered and perceived once for all of them (perception is deterministic:
    the same images and seeds give the same front end)."""
    from scl.data.seeds import scene_seed
    from scl.execution.executor import ExecutionError
    from scl.execution.gt_plan import ground_truth_plan
    from scl.perception.errors import PerceptionError
    from scl.scenes.initial import generate_initial_layout

    seed, split, i = spec.seed, spec.split, spec.index
    target = gen.generate(scene_seed(seed, split, i)).scene
    initial = generate_initial_layout(target, scene_seed(seed, split, i, "layout"))
    sensing = Sensing(spec.sensors, spec.colors, scene_seed(seed, split, i, "sensing"))
    t0 = time.perf_counter()
    if spec.planner != "oracle":
        try:
            plan = perceived_plan(spec, gen, target, initial, sensing, models, front_cache)
        except PerceptionError as exc:  # a planner that cannot plan this scene fails it
            row = _episode_row(i, len(target.objects), 0, time.perf_counter() - t0, None)
            return {**row, "failure": f"no plan: {exc}"}
        planning_s = float(sum(plan.timing_s.values()))  # the first perception's, if cached
    else:
        plan = ground_truth_plan(target, initial)
        planning_s = time.perf_counter() - t0
    try:
        done = build(
            plan,
            target,
            initial,
            robots=spec.robots,
            closed_loop=spec.closed_loop,
            perception=models.perception if models else None,
            seed=scene_seed(seed, split, i, "observer"),
            wall_budget_s=wall_budget_s,
            sensing=sensing,
            executor=executor,
        )
    except ExecutionError as exc:  # a plan the robot refuses is a failed episode
        row = _episode_row(i, len(target.objects), len(plan.steps), planning_s, None)
        return {**row, **_planning_steps(plan), "failure": f"plan refused: {exc}"}
    row = _episode_row(i, len(target.objects), len(plan.steps), planning_s, done.result)
    looks = {"looks": done.observations, "looks_confirmed": done.looks_confirmed}
    return {**row, **_planning_steps(plan), **(looks if spec.closed_loop else {})}


def _planning_steps(plan: Plan) -> dict:
    """The paper's planning steps of a plan: its steps, and for the classical planners every
    stability check, passed or failed (:mod:`scl.planning.baselines`)."""
    return {"planning_steps": int(plan.extra.get("planning_steps", len(plan.steps)))}


def perceived_plan(
    spec: EpisodeSpec,
    gen,
    target: SceneSpec,
    initial: SceneSpec,
    sensing: Sensing,
    models,
    front_cache: dict | None = None,
) -> Plan:
    """The plan of a perceiving planner from the episode's renders, with the ablation's oracle
    (``spec.oracle``) wired in here, on the world side: ``segmentation`` segments with the
    renders' instance masks, ``poses`` gives every detection the class and pose of the object
    most of its points come from, ``graph`` plans from the true dependencies between the
    detections' objects (:mod:`scl.evaluation.ablations`). ``front_cache``: see
    :func:`evaluate_episode`; its ``timing_s`` are those of the first perception."""
    from scl.data.seeds import scene_seed
    from scl.evaluation import ablations
    from scl.pipeline import perceive_front_end, plan_from_front_end

    seed, split, i = spec.seed, spec.split, spec.index

    if spec.oracle not in ABLATION_ORACLES:
        raise RunInputError(f"unknown oracle {spec.oracle!r} (available: {ABLATION_ORACLES})")
    if spec.oracle != "none" and spec.planner != "scl":
        raise RunInputError(f"--oracle {spec.oracle} ablates the scl planner, not {spec.planner}")
    adjust = None
    if spec.oracle == "poses":
        adjust = ablations.true_poses_adjuster(target, initial)
    oracle = "masks" if spec.oracle == "segmentation" else "none"
    # The generator's class and settings are part of the key: the same seeds give other
    # scenes in another family or range.
    key = (seed, split, i, spec.sensors, spec.colors, type(gen).__name__, repr(gen.config), oracle)
    cached = front_cache.get(key) if front_cache is not None else None
    if cached is None:
        obs_t = render_scene(target, scene_seed(seed, split, i, "noise-target"), sensing)
        obs_i = render_scene(initial, scene_seed(seed, split, i, "noise-initial"), sensing)
        front = perceive_front_end(obs_t, obs_i, models, oracle=oracle, adjust=adjust)
        if front_cache is not None:
            raw = (front.target_perception, front.initial_perception)
            seconds = front.timing_s["perception"]
            front_cache[key] = (obs_t, obs_i, raw if adjust is None else None, seconds)
    else:
        obs_t, obs_i, raw, seconds = cached
        front = perceive_front_end(
            obs_t, obs_i, models, oracle=oracle, adjust=adjust, perceived=raw
        )
        if raw is not None:  # the reused perception's time, as if it ran again
            front.timing_s["perception"] += seconds
    graph = ablations.true_graph(front.targets, target) if spec.oracle == "graph" else None
    seed = scene_seed(spec.seed, spec.split, spec.index, "planner")
    return plan_from_front_end(front, models, spec.planner, graph=graph, seed=seed).plan


def evaluate_planner(
    planner: str,
    num_scenes: int,
    objects: tuple[int, int],
    levels: tuple[int, int],
    seed: int,
    *,
    robots: int = 1,
    closed_loop: bool = False,
    weights: str | Path | None = None,
    progress: bool = True,
    wall_budget_s: float | None = None,
    split: str = "test",
    sensors: str = "realistic",
    colors: str = "random",
    out: str | Path | None = None,
    in_hand: str = "estimated",
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    max_attempts: int = 3,
    timing: dict | None = None,
    family: str = "algorithm1",
    oracle: str = "none",
    place_first: bool = True,
    front_cache: dict | None = None,
) -> dict:
    """The paper's metrics (CONTRACT.md §5b, §7) of ``planner`` over ``num_scenes`` generated
    scene pairs of the seed stream ``split`` (``test``: development; ``heldout``: the stream
    reported figures come from): plan (from renders for ``scl``), execute with the simulated
    robot, score. ``family``: the structure generator
    (:func:`scl.scenes.compact.make_generator`: ``algorithm1``, ``compact`` or ``mixed``). With
    ``out``, every episode is recorded there as it ends and a rerun resumes
    (:mod:`scl.evaluation.records`; without it, in a temporary folder). ``in_hand``:
    ``ExecutorConfig.in_hand_pose``. Ablations: ``oracle`` (:data:`ABLATION_ORACLES`, ``scl``
    only) and ``place_first=False`` (the executor's own geometric order off). ``front_cache``:
    shared by the rows of an experiment (:func:`evaluate_episode`; with one worker only, in
    this process).

    Episodes run on ``workers`` workers of ``backend`` (:mod:`scl.distributed.backends`:
    ``local`` processes or ``ray``, a local instance or the cluster at ``address``), each with
    the models loaded once (:class:`scl.evaluation.episodes.EpisodeTask`). The rows do not
    depend on the backend, the worker count or the order episodes end in (apart from their
    wall-clock fields), and the summary is computed over them in index order. An episode that
    raises, or whose worker dies, runs again (``max_attempts`` in all); one that still fails
    ends the evaluation with an error naming it, after the others are recorded. ``timing``, if
    given, receives ``workers``, ``startup_s`` (starting them and loading their models) and
    ``wall_s`` of the episodes run (benchmarks/scaling.py)."""
    import tempfile

    from scl.core.provenance import git_commit
    from scl.distributed.backends import (
        BackendSpec,
        FaultHook,
        backend_problem,
        make_shards,
    )
    from scl.evaluation.episodes import EpisodeTask
    from scl.evaluation.records import EpisodeRecords
    from scl.scenes.compact import check_family

    if planner not in PLANNERS:
        raise RunInputError(f"unknown planner {planner!r} (available: {', '.join(PLANNERS)})")
    try:
        check_family(family, objects, levels)
    except ValueError as exc:
        raise RunInputError(f"--family {family}: {exc}") from None
    problem = backend_problem(backend, address)
    if problem is not None:
        raise RunInputError(problem)
    if oracle not in ABLATION_ORACLES or (oracle != "none" and planner != "scl"):
        raise RunInputError(f"--oracle {oracle} ablates the scl planner (not {planner})")
    if planner == "mlp":
        from scl.models.io import shipped_weights_dir
        from scl.pipeline import MLP_FILE

        base = Path(weights) if weights is not None else shipped_weights_dir()
        if not (base / MLP_FILE).exists():
            raise RunInputError(
                f"the mlp planner needs {MLP_FILE} in the weights folder "
                "(`scl train mlp-baseline`, docs/training.md)"
            )
    ablation = {} if oracle == "none" and place_first else {"oracle": oracle}
    if not place_first:
        ablation["place_first"] = False
    executor: dict[str, object] = {} if place_first else {"place_first_layer": False}
    if in_hand != "estimated":
        executor["in_hand_pose"] = in_hand
    settings = {
        "format": "scl.evaluation/1",
        "planner": planner,
        "num_scenes": num_scenes,
        "objects": list(objects),
        "levels": list(levels),
        "seed": seed,
        "split": split,
        "sensors": sensors,
        "colors": colors,
        "robots": robots,
        "closed_loop": closed_loop,
        "wall_budget_s": wall_budget_s,
        "weights": str(weights) if weights is not None else None,
        **ablation,
    }
    # Absent when at their defaults, so that folders written before these options resume.
    if family != "algorithm1":
        settings["family"] = family
    if in_hand != "estimated":
        settings["in_hand_pose"] = in_hand
    commit = git_commit()  # the code the episodes run, taken before they start
    scratch = tempfile.TemporaryDirectory(prefix="scl-evaluate-") if out is None else None
    try:
        records = EpisodeRecords(out if scratch is None else scratch.name, settings)
        recorded = records.indices()
        shards = make_shards([i for i in range(num_scenes) if i not in recorded])
        task = EpisodeTask(
            planner,
            seed,
            split,
            tuple(objects),
            tuple(levels),
            sensors,
            colors,
            robots,
            closed_loop,
            str(weights) if weights is not None else None,
            wall_budget_s,
            executor=tuple(sorted(executor.items())),
            family=family,
            oracle=oracle,
            front_cache=front_cache if workers == 1 else None,
        )
        spec = BackendSpec(backend, workers, address, max_attempts, FaultHook.from_environment())
        failed: list[tuple[int, str]] = []
        if shards:
            t0 = time.perf_counter()
            used = _run_episodes(records, task, spec, shards, num_scenes, progress, failed)
            if timing is not None:
                timing.update(used, wall_s=time.perf_counter() - t0)
        if failed:
            first, error = failed[0]
            raise RunInputError(
                f"{len(failed)} episode(s) failed after {max_attempts} attempt(s) (first: "
                f"episode {first}: {error}); the others are recorded"
                + (": rerun the same command to retry them" if out is not None else "")
            )
        summary = {
            **settings,
            "commit": commit,
            **summarize_episodes(records.rows(num_scenes)),
        }
        if scratch is None:
            records.write_summary(summary)
        return summary
    finally:
        if scratch is not None:
            scratch.cleanup()


def _run_episodes(records, task, spec, shards, num_scenes, progress, failed) -> dict:
    """Run ``shards`` of episodes on ``spec``'s backend, appending each row as it arrives;
    returns the workers used and their start-up seconds."""
    from scl.distributed.backends import open_runner

    if progress and spec.kind == "ray":
        print("evaluate: starting the Ray workers", file=sys.stderr, flush=True)
    with open_runner(spec, task, len(shards), quiet=not progress) as runner:
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(
                total=num_scenes,
                initial=num_scenes - sum(len(s.items) for s in shards),
                unit="scene",
                desc=f"evaluate {task.planner}"
                + (f" ({runner.workers} workers)" if runner.workers > 1 else ""),
                file=sys.stderr,
            )
        try:
            for outcome in runner.run(shards):
                if not outcome.ok:
                    failed += [(i, str(outcome.error)) for i in outcome.shard.items]
                    continue
                for row in outcome.result:
                    records.append(row)
                if bar is not None:
                    bar.update(len(outcome.result))
        finally:
            if bar is not None:
                bar.close()
    return {"workers": runner.workers, "startup_s": runner.startup_s}


def summarize_episodes(rows: list[dict]) -> dict:
    """The metrics of an evaluation over its episode rows (:func:`evaluate_episode`), with 95 %
    intervals: Wilson's for the success rate, the normal one for the completion (``null``
    where too few episodes give none)."""
    from scl.core.stats import mean_interval, wilson_interval
    from scl.execution.result import mean_std

    def flat(key: str) -> list[float]:
        return [v for r in rows for v in r[key]]

    def interval(bounds: tuple[float, float]) -> list[float] | None:
        return [float(b) for b in bounds] if all(np.isfinite(bounds)) else None

    successes = sum(bool(r["success"]) for r in rows)
    completions = [float(r["completion"]) for r in rows]
    return {
        "success_rate": float(np.mean([r["success"] for r in rows])),
        "success_wilson95": interval(wilson_interval(successes, len(rows))),
        "completion_rate": float(np.mean([r["completion"] for r in rows])),
        "completion_normal95": interval(mean_interval(completions)),
        "steps_per_object": mean_std([r["steps_per_object"] for r in rows]),
        "planning_steps_per_object": mean_std(
            [r.get("planning_steps", r["planned"]) / max(1, r["objects"]) for r in rows]
        ),
        "position_error": mean_std(flat("position_error")),
        "orientation_error": mean_std(flat("orientation_error")),
        "orientation_error_sym": mean_std(flat("orientation_error_sym")),
        "planning_time_s": mean_std([r["planning_s"] for r in rows]),
        "sim_time_s": mean_std([r["sim_time_s"] for r in rows]),
        "wall_time_s": mean_std([r["wall_time_s"] for r in rows]),
        "episodes": [{k: v for k, v in r.items() if not isinstance(v, list)} for r in rows],
    }


def _episode_row(
    index: int, objects: int, planned: int, planning_s: float, result: EpisodeResult | None
) -> dict:
    """One episode's row of an evaluation; ``result`` ``None``: the executor refused the plan
    before any motion (nothing built)."""
    scored = result.objects if result is not None else []
    return {
        "index": index,
        "objects": objects,
        "planned": planned,
        "success": result.success if result is not None else False,
        "completion": result.completion if result is not None else 0.0,
        "steps_per_object": result.steps_per_object if result is not None else 0.0,
        "position_error": [o.position_error for o in scored],
        "orientation_error": [o.orientation_error for o in scored],
        "orientation_error_sym": [o.orientation_error_sym for o in scored],
        "in_place": [o.in_place for o in scored],
        "planning_s": planning_s,
        "sim_time_s": result.sim_time_s if result is not None else 0.0,
        "wall_time_s": result.wall_time_s if result is not None else 0.0,
        "failure": result.failure if result is not None else None,
    }


def evaluate_problem(args: argparse.Namespace) -> str | None:
    """Why ``scl evaluate``'s options do not go together (checked before any work)."""
    if args.experiment is not None:
        if args.out is None:
            return "--experiment needs --out DIR (one folder per row, resumable)"
        given = [
            flag
            for flag, on in (
                ("--planner", args.planner is not None),
                ("--oracle", args.oracle != "none"),
                ("--no-place-first", args.no_place_first),
            )
            if on
        ]
        if given:
            return f"--experiment sets each row's planner and ablation; drop {', '.join(given)}"
        return None
    if args.oracle != "none" and (args.planner or "scl") != "scl":
        return f"--oracle {args.oracle} ablates the scl planner, not {args.planner}"
    return None


def cmd_evaluate(args: argparse.Namespace) -> int:
    if args.experiment is not None:
        return cmd_experiment(args)
    summary = evaluate_planner(
        args.planner or "scl",
        args.num_scenes,
        args.objects,
        args.levels,
        args.seed,
        robots=args.robots,
        closed_loop=args.closed_loop,
        weights=args.weights,
        progress=not args.json,
        wall_budget_s=args.wall_budget,
        split=args.split,
        sensors=args.sensors,
        colors=args.colors,
        out=args.out,
        in_hand=args.in_hand,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
        family=args.family,
        oracle=args.oracle,
        place_first=not args.no_place_first,
    )
    if args.json:
        print(json.dumps(summary, indent=1, allow_nan=False))
        return 0
    print(
        f"{summary['planner']}: {summary['num_scenes']} scenes, success "
        f"{summary['success_rate']:.3f}{_bounds(summary['success_wilson95'])}, completion "
        f"{summary['completion_rate']:.4f}{_bounds(summary['completion_normal95'])}, "
        f"steps/object {summary['steps_per_object']['mean']:.3f}, position error "
        f"{_mm(summary['position_error']['mean'])}, sym. orientation error "
        f"{_number(summary['orientation_error_sym']['mean'], '.4f')}, planning "
        f"{summary['planning_time_s']['mean']:.2f} s"
        + (f"; episodes and summary in {args.out}" if args.out else "")
    )
    return 0


def _bounds(interval: list[float] | None) -> str:
    """`` (95 %: lo–hi)`` of an interval, or nothing where there is none."""
    return "" if interval is None else f" (95 %: {interval[0]:.3f}–{interval[1]:.3f})"


def cmd_experiment(args: argparse.Namespace) -> int:
    """``scl evaluate --experiment NAME --out DIR``: every row of the experiment
    (:mod:`scl.evaluation.experiments`), then its table and plot."""
    from scl.evaluation.experiments import run_experiment

    settings = {
        "num_scenes": args.num_scenes,
        "seed": args.seed,
        "split": args.split,
        "robots": args.robots,
        "closed_loop": args.closed_loop,
        "weights": args.weights,
        "wall_budget_s": args.wall_budget,
        "sensors": args.sensors,
        "colors": args.colors,
    }
    cache: dict = {}
    results = {}
    for name in dict.fromkeys(args.experiment):  # each once, in the order given
        result = run_experiment(name, args.out, evaluate_planner, settings, not args.json, cache)
        results[name] = result
        if args.json:
            continue
        for row in result["rows"]:
            print(
                f"{name} {row['row']}: success {row['successes']}/{row['episodes']}, completion "
                f"{_number(row['completion_rate'], '.4f')}"
            )
        print(f"{name}: {Path(args.out) / name}.md, {Path(args.out) / name}.png")
    if args.json:
        print(json.dumps(results, indent=1, allow_nan=False))
    return 0


def _number(value: float | None, spec: str) -> str:
    return "n/a" if value is None else format(value, spec)


def _mm(value_m: float | None) -> str:
    return "n/a" if value_m is None else f"{1000 * value_m:.2f} mm"


def add_in_hand_argument(parser: argparse.ArgumentParser) -> None:
    """``--in-hand``: where the held block sits in the cup (``ExecutorConfig.in_hand_pose``;
    the choices are ``scl.execution.config.IN_HAND_POSES``, not imported: it would load the
    executor to print a help text)."""
    parser.add_argument(
        "--in-hand",
        choices=("estimated", "look", "simulator"),
        default="estimated",
        help="the held block's pose in the cup: estimated from the pick (the default), look "
        "(refined by a look with the cameras after the lift) or simulator (read from the "
        "simulator: an ablation)",
    )


def add_sensing_arguments(parser: argparse.ArgumentParser) -> None:
    """``--sensors`` and ``--colors`` (:class:`Sensing`)."""
    from scl.sim.sensors import COLOR_MODES, DEFAULT_PRESET, SENSOR_PRESETS

    parser.add_argument(
        "--sensors",
        choices=tuple(SENSOR_PRESETS),
        default=DEFAULT_PRESET,
        help="camera model: realistic (stereo depth error, 1-2 mm / 0.2 deg calibration "
        "error; the default) or ideal (the earlier independent noise, exact calibration)",
    )
    parser.add_argument(
        "--colors",
        choices=COLOR_MODES,
        default="random",
        help="block colours: random per block (the default), single, or class (one per class, "
        "which gives the class away)",
    )


def add_run_parsers(sub) -> None:
    """Register ``plan``, ``run`` and ``evaluate``."""
    from scl.cli import add_family_argument

    for name, help_text in (
        ("plan", "perceive a target (and initial) scene and write plan.json"),
        ("run", "plan and execute with the simulated robot; write result.json"),
    ):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("--target", required=True, help="target scene file or capture folder")
        p.add_argument("--initial", help="initial scene file or capture folder (default: a "
                       "layout generated from the target's objects)")  # fmt: skip
        p.add_argument("--planner", choices=PLANNERS, default="scl")
        p.add_argument("--seed", type=base_seed, default=0, help="initial layout and sensor noise")
        p.add_argument("--weights", help="folder with the weights (default: shipped)")
        p.add_argument("--quiet", action="store_true", help="no stage lines on stderr")
        p.add_argument("--json", action="store_true", help="print only a JSON summary on stdout")
        add_sensing_arguments(p)
        p.add_argument("--out", required=True, help=f"{'plan' if name == 'plan' else 'result'}"
                       ".json to write")  # fmt: skip
        if name == "run":
            p.add_argument("--robots", type=int, choices=(1, 2), default=1)
            p.add_argument(
                "--closed-loop",
                action="store_true",
                help="re-observe with the cameras after every place and correct",
            )
            add_in_hand_argument(p)
        p.set_defaults(func=cmd_plan if name == "plan" else cmd_run, outputs={"out": Output()})

    e = sub.add_parser("evaluate", help="the paper's metrics of a planner over generated scenes")
    e.add_argument("--planner", choices=PLANNERS, default=None, help="default scl")
    e.add_argument(
        "--oracle",
        choices=ABLATION_ORACLES,
        default="none",
        help="ablation of scl: replace one stage by the truth (segmentation: the simulator's "
        "masks; poses: true classes and poses of the detections; graph: true dependencies)",
    )
    e.add_argument(
        "--no-place-first",
        action="store_true",
        help="ablation: switch off the executor's own geometric place-first order",
    )
    from scl.evaluation.experiments import EXPERIMENTS

    e.add_argument(
        "--experiment",
        choices=tuple(EXPERIMENTS),
        nargs="+",
        default=None,
        help="run paper experiments' rows into --out DIR/<row>/ and write DIR/<name>.md|json|png "
        "(table1: the planners at 8-10 objects; ablations; objects: 8-10 ... 20-24; levels: "
        "1-5); the rows set their own planner, ranges and ablation",
    )
    e.add_argument("--num-scenes", type=positive_int, required=True)
    add_range_arguments(e)
    e.add_argument("--seed", type=base_seed, required=True)
    e.add_argument(
        "--split",
        choices=("test", "heldout"),
        default="test",
        help="seed stream: test (development, the default) or heldout (for reported figures; "
        "never debug on it, docs/held-out.md)",
    )
    add_family_argument(e)
    e.add_argument("--robots", type=int, choices=(1, 2), default=1)
    e.add_argument("--closed-loop", action="store_true", help="re-observe with the cameras")
    add_in_hand_argument(e)
    e.add_argument("--weights", help="folder with the weights (default: shipped)")
    add_sensing_arguments(e)
    e.add_argument(
        "--wall-budget",
        type=positive_float,
        default=None,
        help="wall seconds per episode (default 1800)",
    )
    e.add_argument(
        "--out",
        help="folder for one JSON record per episode and the summary; a rerun resumes",
    )
    e.add_argument("--json", action="store_true", help="print only the summary JSON")
    e.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        help="episodes in parallel, one worker process each (models loaded once per worker)",
    )
    from scl.distributed.backends import add_backend_arguments

    add_backend_arguments(e)
    e.set_defaults(
        func=cmd_evaluate,
        check=evaluate_problem,
        outputs={"out": Output("folder")},
        resumable=lambda args: args.out is not None,
    )
