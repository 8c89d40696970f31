"""The learned method end to end on two observations: perception → correspondence → dependency
graph → plan.

:func:`plan_from_observations` perceives the target and the initial scene from RGB-D only,
pairs initial with target objects (per-class Hungarian assignment, minimal rotation), predicts
the dependency graph of the target objects and writes the plan, in detection indices. When the
scenes came as files (``scl demo``, ``scl run --target T.json``), :func:`name_plan` renames the
detections after the file objects they lie on (CONTRACT.md §5) — the poses in the plan stay the
estimates.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import torch

from scl.core.observation import Observation
from scl.core.scene import SceneSpec
from scl.models.io import shipped_weights_dir
from scl.perception.association import Detection, KnownObject, associate
from scl.perception.correspondence import (
    Matching,
    PosedObject,
    match_objects,
    resting_pose,
)
from scl.perception.errors import PerceptionError
from scl.perception.pipeline import (
    DetectedObject,
    PerceptionConfig,
    PerceptionModels,
    perceive_detailed,
)
from scl.planning.features import detection_centroids
from scl.planning.plan import Plan, PlanStep
from scl.planning.planner import DependencyPredictor, plan_from_graph

DEPENDENCY_FILE = "dependency.safetensors"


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


def _perceive(obs: Observation, models: PerceptionModels, config: PerceptionConfig | None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return perceive_detailed(obs, models, config).objects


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
    targets = _perceive(target_observation, models.perception, config)
    initials = _perceive(initial_observation, models.perception, config)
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
        {k: resting_pose(d.class_index, d.pose) for k, d in enumerate(targets)},
        {k: resting_pose(d.class_index, d.pose) for k, d in enumerate(initials)},
        matching.initial_for_target(),
        planner="scl",
        skip_unmatched=True,
    )
    t4 = time.perf_counter()
    timing = {
        "perception": t1 - t0,
        "correspondence": t2 - t1,
        "graph": t3 - t2,
        "planning": t4 - t3,
    }
    plan = replace(plan, timing_s=timing)
    return MethodOutcome(plan, targets, initials, matching, timing)


def _known(scene: SceneSpec) -> list[KnownObject]:
    return [KnownObject(o.id, o.class_index, o.pose) for o in scene.objects]


def _detections(objects: list[DetectedObject]) -> list[Detection]:
    return [Detection(k, d.class_index, d.pose) for k, d in enumerate(objects)]


def name_plan(
    outcome: MethodOutcome, target: SceneSpec, initial: SceneSpec
) -> tuple[Plan, list[str]]:
    """The plan in the scene files' ids, and a note for every step left out because one of its
    detections matches no file object of its class (a false or misclassified detection)."""
    t_name = associate(_detections(outcome.target_objects), _known(target))
    i_name = associate(_detections(outcome.initial_objects), _known(initial))
    notes: list[str] = []
    steps: list[PlanStep] = []
    for s in outcome.plan.steps:
        if s.target_object not in t_name or s.initial_object not in i_name:
            notes.append(
                f"step {s.step} left out: target detection {s.target_object} / initial "
                f"detection {s.initial_object} matches no object of its class in the scene files"
            )
            continue
        steps.append(
            replace(
                s,
                step=len(steps),
                target_object=t_name[s.target_object],
                initial_object=i_name[s.initial_object],
            )
        )
    named = {s.target_object for s in steps}
    deps = tuple(
        (t_name[a], t_name[b])
        for a, b in outcome.plan.dependencies
        if a in t_name and b in t_name and t_name[a] in named and t_name[b] in named
    )
    extra = dict(outcome.plan.extra)
    extra["naming"] = {
        "target": {str(k): v for k, v in sorted(t_name.items())},
        "initial": {str(k): v for k, v in sorted(i_name.items())},
        "left_out": notes,
    }
    plan = Plan(outcome.plan.planner, tuple(steps), deps, dict(outcome.plan.timing_s), extra)
    return plan, notes
