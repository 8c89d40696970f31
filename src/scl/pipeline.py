"""The learned method end to end on two observations: perception → classes against the
inventory → correspondence → dependency graph → plan.

:func:`plan_from_observations` perceives the target and the initial scene from RGB-D only,
mends the initial scene's detections with what its layout guarantees and reconciles the
target's classes with them (:func:`scl.perception.layout.read_against_inventory`: blocks seen
twice, classes, and blocks merged, split or missed), pairs initial with target objects
(per-class Hungarian assignment, minimal rotation), predicts the dependency graph of the target
objects and writes the plan in perception's own ids (the detection indices, CONTRACT.md §5),
with every step's perceived class. Nothing here reads a scene file: when the scenes came as
files, the scorer matches the built blocks to them after the episode
(:func:`scl.sim.episode.score`).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from scl.core.geometry import Pose
from scl.core.observation import Observation
from scl.core.scene import SHAPE_NAMES
from scl.models.io import shipped_weights_dir
from scl.objects.catalog import get_class
from scl.perception.correspondence import (
    Matching,
    PosedObject,
    match_objects,
    resting_pose,
    untilted,
)
from scl.perception.errors import PerceptionError
from scl.perception.layout import read_against_inventory
from scl.perception.occupancy import OccupancyConfig, occupied_columns
from scl.perception.pipeline import (
    DetectedObject,
    OracleMode,
    PerceptionConfig,
    PerceptionModels,
    PerceptionResult,
    perceive_detailed,
)
from scl.planning.baselines import MLPSelector
from scl.planning.graph import DependencyGraph
from scl.planning.plan import Plan, obstacle_entries
from scl.planning.planner import DependencyPredictor
from scl.planning.registry import PlannerUnavailableError, PlanRequest, plan_perceived

DEPENDENCY_FILE = "dependency.safetensors"
MLP_FILE = "mlp_baseline.safetensors"
TABLE_SNAP_M = 0.007
"""A block whose estimated lowest point lies within this of the table (z = 0) rests on it:
half the thinnest block's 15 mm, so no block resting on another comes this low."""


def plan_pose(class_index: int, pose: Pose) -> Pose:
    """An estimated pose as the plan states it: its tilt of a few degrees removed
    (:func:`~scl.perception.correspondence.untilted`), its orientation labelled as a catalogued
    resting orientation (:func:`resting_pose`), and, for a block whose lowest point the
    estimate puts within :data:`TABLE_SNAP_M` of the table, lifted or lowered onto it (the
    table is where the robot knows it is; depth noise and calibration error put estimates
    millimetres into it)."""
    level = untilted(get_class(class_index).name, pose.orientation_array)
    rested = resting_pose(class_index, Pose.from_arrays(pose.position_array, level))
    low = float(np.min(rested.transform_points(get_class(class_index).mesh.vertices)[:, 2]))
    if abs(low) > TABLE_SNAP_M:
        return rested
    position = rested.position_array.copy()
    position[2] -= low
    return Pose.from_arrays(position, rested.orientation_array)


@dataclass(frozen=True)
class MethodModels:
    """Every trained network the method uses."""

    perception: PerceptionModels
    predictor: DependencyPredictor
    mlp: MLPSelector | None = None
    """The MLP baseline's selection network (``None`` where the folder has none: only the
    ``mlp`` planner needs it)."""

    @staticmethod
    def load(folder: str | Path | None = None, device: str | torch.device = "cpu") -> MethodModels:
        """The shipped weights (``scl/weights/``), or those of ``folder``."""
        perception = PerceptionModels.load(folder, device)
        base = shipped_weights_dir() if folder is None else Path(folder)
        path = base / DEPENDENCY_FILE
        if not path.exists():
            raise PerceptionError(f"{path}: missing model weights")
        mlp_path = base / MLP_FILE
        mlp = MLPSelector.load(mlp_path, str(device)) if mlp_path.exists() else None
        return MethodModels(perception, DependencyPredictor.load(path, str(device)), mlp)


@dataclass(frozen=True)
class MethodOutcome:
    """The plan (detection indices) with what it was made from."""

    plan: Plan
    target_objects: list[DetectedObject]
    initial_objects: list[DetectedObject]
    matching: Matching
    timing_s: dict[str, float] = field(default_factory=dict)
    target_perception: PerceptionResult | None = None
    """What perception made of the target images (the fused cloud and its segments), for
    reports; ``target_objects`` are its objects with the inventory's classes."""
    initial_perception: PerceptionResult | None = None


def _perceive(
    obs: Observation,
    models: PerceptionModels,
    config: PerceptionConfig | None,
    oracle: OracleMode = "none",
) -> PerceptionResult:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return perceive_detailed(obs, models, config, oracle=oracle)


@dataclass(frozen=True)
class FrontEnd:
    """What every perceiving planner starts from: both scenes perceived, the target's classes
    reconciled with the inventory, and the correspondence (``timing_s``: ``perception``,
    ``correspondence``)."""

    target_perception: PerceptionResult
    initial_perception: PerceptionResult
    targets: list[DetectedObject]
    initials: list[DetectedObject]
    matching: Matching
    timing_s: dict[str, float]


def perceive_front_end(
    target_observation: Observation,
    initial_observation: Observation,
    models: MethodModels,
    config: PerceptionConfig | None = None,
    *,
    oracle: OracleMode = "none",
    adjust: Callable[[str, PerceptionResult], PerceptionResult] | None = None,
    perceived: tuple[PerceptionResult, PerceptionResult] | None = None,
) -> FrontEnd:
    """Perceive both scenes, mend the inventory with what the initial layout guarantees (its
    blocks lie apart in view: :func:`~scl.perception.layout.read_against_inventory`), reconcile the
    target's classes with it, pair the objects (see the module docstring). ``oracle``
    and ``adjust`` are for ablations wired in by the world side of an evaluation:
    ``oracle="masks"`` segments with the simulator's masks that came with rendered observations;
    ``adjust(which, result)`` (``which``: ``"target"`` or ``"initial"``) replaces a perception
    result before the rest. ``perceived``: the two perception results of these observations,
    already computed (with ``oracle``), to reuse."""
    t0 = time.perf_counter()
    if perceived is None:
        target_result = _perceive(target_observation, models.perception, config, oracle)
        initial_result = _perceive(initial_observation, models.perception, config, oracle)
    else:
        target_result, initial_result = perceived
    if adjust is not None:
        target_result = adjust("target", target_result)
        initial_result = adjust("initial", initial_result)
    target_result, initial_result = read_against_inventory(
        target_result, initial_result, models.perception, config
    )
    initials = initial_result.objects
    targets = target_result.objects
    for name, found, obs in (
        ("target", targets, target_observation),
        ("initial", initials, initial_observation),
    ):
        if not found:  # an empty table, or cameras that saw nothing: no plan to make
            valid = sum(int((f.depth_m > 0).sum()) for f in obs.frames)
            total = sum(f.depth_m.size for f in obs.frames)
            raise PerceptionError(
                f"{name} scene: no object detected ({valid} of {total} depth pixels valid); "
                "nothing to plan"
            )
    t1 = time.perf_counter()
    matching = match_objects(
        [PosedObject(d.class_index, d.pose) for d in targets],
        [PosedObject(d.class_index, d.pose) for d in initials],
    )
    t2 = time.perf_counter()
    timing = {"perception": t1 - t0, "correspondence": t2 - t1}
    return FrontEnd(target_result, initial_result, targets, initials, matching, timing)


def plan_from_front_end(
    front: FrontEnd,
    models: MethodModels,
    planner: str = "scl",
    *,
    graph: DependencyGraph | None = None,
    seed: int = 0,
    repair: bool = True,
) -> MethodOutcome:
    """The plan of ``planner`` (:data:`scl.planning.registry.PERCEIVING_PLANNERS`) from the
    shared front end, with the blocks it does not move as obstacles and the space no detected
    block explains as occupied. ``graph``: a dependency graph over the target ids to use
    instead of the learned one (the graph-oracle ablation, from the world side); ``seed``: the
    random planner's."""
    targets, initials = front.targets, front.initials
    t2 = time.perf_counter()
    request = PlanRequest(
        targets=targets,
        initial_classes={k: d.class_index for k, d in enumerate(initials)},
        target_poses={k: plan_pose(d.class_index, d.pose) for k, d in enumerate(targets)},
        initial_poses={k: plan_pose(d.class_index, d.pose) for k, d in enumerate(initials)},
        correspondence=front.matching.initial_for_target(),
        shapes={k: SHAPE_NAMES[d.class_index] for k, d in enumerate(targets)},
    )
    try:
        plan = plan_perceived(
            planner,
            request,
            predictor=models.predictor,
            mlp=models.mlp,
            graph=graph,
            seed=seed,
            repair=repair,
        )
    except PlannerUnavailableError as exc:
        raise PerceptionError(f"planner {planner}: {exc}") from None
    t3 = time.perf_counter()
    moved = {s.initial_object for s in plan.steps}
    seen = {
        k: (SHAPE_NAMES[d.class_index], plan_pose(d.class_index, d.pose))
        for k, d in enumerate(initials)
        if k not in moved
    }
    occupied = occupied_columns(
        front.initial_perception.cloud.points_world, [(d.class_index, d.pose) for d in initials]
    )
    extra = {
        **plan.extra,
        "obstacles": obstacle_entries(seen),
        "occupied": {
            "cell_m": OccupancyConfig().cell_m,
            "columns": [c.to_list() for c in occupied],
        },
    }
    t4 = time.perf_counter()
    timing = {**front.timing_s, "graph": t3 - t2, "planning": t4 - t3}
    plan = replace(plan, extra=extra, timing_s=timing)
    return MethodOutcome(
        plan,
        targets,
        initials,
        front.matching,
        timing,
        front.target_perception,
        front.initial_perception,
    )


def plan_from_observations(
    target_observation: Observation,
    initial_observation: Observation,
    models: MethodModels,
    config: PerceptionConfig | None = None,
    repair: bool = True,
    planner: str = "scl",
    seed: int = 0,
) -> MethodOutcome:
    """Perceive both scenes and plan (see the module docstring) with ``planner`` (default the
    learned method; the baselines start from the same front end). Target objects with no
    initial partner of their class are left out of the plan
    (``plan.extra["unmatched_targets"]``)."""
    front = perceive_front_end(target_observation, initial_observation, models, config)
    return plan_from_front_end(front, models, planner, seed=seed, repair=repair)
