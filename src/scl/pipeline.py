"""The learned method end to end on two observations: perception → classes against the
inventory → correspondence → dependency graph → plan.

:func:`plan_from_observations` perceives the target and the initial scene from RGB-D only,
reconciles the target's classes with the blocks seen in the initial scene
(:func:`scl.perception.explain.explain_inventory`: classes, and blocks merged, split or
missed), pairs initial with target objects (per-class Hungarian
assignment, minimal rotation), predicts the dependency graph of the target objects and writes
the plan in perception's own ids (the detection indices, CONTRACT.md §5), with every step's
perceived class. Nothing here reads a
scene file: when the scenes came as files, the scorer matches the built blocks to them after
the episode (:func:`scl.sim.episode.score`).
"""

from __future__ import annotations

import time
import warnings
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
)
from scl.perception.errors import PerceptionError
from scl.perception.explain import explain_inventory
from scl.perception.occupancy import OccupancyConfig, occupied_columns
from scl.perception.pipeline import (
    DetectedObject,
    PerceptionConfig,
    PerceptionModels,
    PerceptionResult,
    perceive_detailed,
)
from scl.planning.features import detection_centroids
from scl.planning.plan import Plan, obstacle_entries
from scl.planning.planner import DependencyPredictor, plan_from_graph

DEPENDENCY_FILE = "dependency.safetensors"
TABLE_SNAP_M = 0.007
"""A block whose estimated lowest point lies within this of the table (z = 0) rests on it:
half the thinnest block's 15 mm, so no block resting on another comes this low."""


def plan_pose(class_index: int, pose: Pose) -> Pose:
    """An estimated pose as the plan states it: its orientation labelled as a catalogued
    resting orientation (:func:`resting_pose`), and, for a block whose lowest point the
    estimate puts within :data:`TABLE_SNAP_M` of the table, lifted or lowered onto it (the
    table is where the robot knows it is; depth noise and calibration error put estimates
    millimetres into it)."""
    rested = resting_pose(class_index, pose)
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

    @staticmethod
    def load(folder: str | Path | None = None, device: str | torch.device = "cpu") -> MethodModels:
        """The shipped weights (``scl/weights/``), or those of ``folder``."""
        perception = PerceptionModels.load(folder, device)
        base = shipped_weights_dir() if folder is None else Path(folder)
        path = base / DEPENDENCY_FILE
        if not path.exists():
            raise PerceptionError(f"{path}: missing model weights")
        return MethodModels(perception, DependencyPredictor.load(path, str(device)))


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
    obs: Observation, models: PerceptionModels, config: PerceptionConfig | None
) -> PerceptionResult:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return perceive_detailed(obs, models, config)


def plan_from_observations(
    target_observation: Observation,
    initial_observation: Observation,
    models: MethodModels,
    config: PerceptionConfig | None = None,
    repair: bool = True,
) -> MethodOutcome:
    """Perceive both scenes and plan (see the module docstring). Target objects with no initial
    partner of their class are left out of the plan (``plan.extra["unmatched_targets"]``)."""
    t0 = time.perf_counter()
    target_result = _perceive(target_observation, models.perception, config)
    initial_result = _perceive(initial_observation, models.perception, config)
    initials = initial_result.objects
    target_result = explain_inventory(target_result, initials, models.perception, config)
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
    centroids, embeddings = detection_centroids(targets)
    x = models.predictor.node_features(centroids, embeddings)
    graph = models.predictor.graph(x, list(range(len(targets))), repair)
    t3 = time.perf_counter()
    plan = plan_from_graph(
        graph,
        {k: plan_pose(d.class_index, d.pose) for k, d in enumerate(targets)},
        {k: plan_pose(d.class_index, d.pose) for k, d in enumerate(initials)},
        matching.initial_for_target(),
        planner="scl",
        skip_unmatched=True,
        shapes={k: SHAPE_NAMES[d.class_index] for k, d in enumerate(targets)},
    )
    moved = {s.initial_object for s in plan.steps}
    seen = {
        k: (SHAPE_NAMES[d.class_index], plan_pose(d.class_index, d.pose))
        for k, d in enumerate(initials)
        if k not in moved
    }
    occupied = occupied_columns(
        initial_result.cloud.points_world, [(d.class_index, d.pose) for d in initials]
    )
    extra = {
        **plan.extra,
        "obstacles": obstacle_entries(seen),
        "occupied": {
            "cell_m": OccupancyConfig().cell_m,
            "columns": [c.to_list() for c in occupied],
        },
    }
    plan = replace(plan, extra=extra)
    t4 = time.perf_counter()
    timing = {
        "perception": t1 - t0,
        "correspondence": t2 - t1,
        "graph": t3 - t2,
        "planning": t4 - t3,
    }
    plan = replace(plan, timing_s=timing)
    return MethodOutcome(plan, targets, initials, matching, timing, target_result, initial_result)
