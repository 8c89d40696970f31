"""Episode results: per-object errors (CONTRACT.md §7) and the ``result.json`` file (§5b)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scl.core.geometry import Pose, quat_distance
from scl.core.outputs import write_text_atomic
from scl.core.scene import SceneSpec
from scl.objects.symmetry import symmetric_orientation_error
from scl.planning.plan import Plan, plan_to_dict

RESULT_FORMAT = "scl.result/1"
IN_PLACE_POSITION_M = 0.01
IN_PLACE_ORIENTATION = 0.03
"""CONTRACT.md §7: in place ⇔ position error ≤ 1 cm and (symmetry-aware) orientation error ≤
0.03."""


@dataclass(frozen=True)
class ObjectResult:
    """One target object at the end of an episode."""

    target_object: int
    initial_object: int
    shape: str
    achieved_pose: Pose
    position_error: float
    orientation_error: float
    orientation_error_sym: float
    in_place: bool


@dataclass(frozen=True)
class ActionRecord:
    """One pick-and-place action the robot executed (or tried)."""

    arm: int
    object_id: int
    """Initial-scene id of the object moved."""
    kind: str
    """``"place"`` (to its goal), ``"regrasp"`` (down on the table to pick it again),
    ``"correction"`` (closed loop: back to its goal), ``"clear"`` (moved off an object to be
    fixed), ``"push"`` (closed loop: slid along the table towards the arm, no grasp reaching it
    where it lay)."""
    success: bool
    reason: str
    start_s: float
    end_s: float


@dataclass
class EpisodeResult:
    """Everything measured in one episode.

    ``steps_per_object`` = pick-and-place actions executed / number of objects (CONTRACT §7);
    re-grasps and corrections count. ``sim_time_s`` is the simulated makespan (the arms work in
    parallel with two arms), ``wall_time_s`` the real time the episode took on this machine.
    """

    planner: str
    num_objects: int
    objects: list[ObjectResult]
    actions: list[ActionRecord]
    sim_time_s: float
    wall_time_s: float
    arms: int
    closed_loop: bool
    failure: str | None = None
    """Why the episode stopped short (budget, bad input, a step that could not be done)."""
    events: list[str] = field(default_factory=list)
    faults: dict[str, int] = field(default_factory=dict)

    @property
    def completion(self) -> float:
        if not self.objects:
            return 0.0
        return sum(o.in_place for o in self.objects) / len(self.objects)

    @property
    def success(self) -> bool:
        return bool(self.objects) and all(o.in_place for o in self.objects)

    @property
    def executed_actions(self) -> int:
        return len(self.actions)

    @property
    def steps_per_object(self) -> float:
        return len(self.actions) / max(1, self.num_objects)

    def count(self, kind: str) -> int:
        return sum(a.kind == kind for a in self.actions)

    def summary(self) -> dict[str, Any]:
        """Flat numbers for benchmarks (one JSON line per episode)."""
        pos = [o.position_error for o in self.objects]
        ori = [o.orientation_error for o in self.objects]
        sym = [o.orientation_error_sym for o in self.objects]
        return {
            "success": self.success,
            "completion": round(self.completion, 6),
            "num_objects": self.num_objects,
            "steps_per_object": round(self.steps_per_object, 4),
            "actions": {
                kind: self.count(kind)
                for kind in ("place", "regrasp", "correction", "clear", "push")
            },
            "failed_actions": sum(not a.success for a in self.actions),
            "position_error_mean": float(np.mean(pos)) if pos else math.nan,
            "orientation_error_mean": float(np.mean(ori)) if ori else math.nan,
            "orientation_error_sym_mean": float(np.mean(sym)) if sym else math.nan,
            "sim_time_s": round(self.sim_time_s, 4),
            "wall_time_s": round(self.wall_time_s, 3),
            "arms": self.arms,
            "closed_loop": self.closed_loop,
            "failure": self.failure,
            "faults": dict(self.faults),
            "not_in_place": [
                [
                    o.target_object,
                    o.shape,
                    round(o.position_error, 4),
                    round(o.orientation_error_sym, 4),
                ]
                for o in self.objects
                if not o.in_place
            ],
        }


def object_errors(shape: str, achieved: Pose, target: Pose) -> tuple[float, float, float, bool]:
    """(position error m, orientation error, symmetry-aware orientation error, in place)."""
    dp = float(np.linalg.norm(achieved.position_array - target.position_array))
    dq = float(quat_distance(achieved.orientation_array, target.orientation_array))
    ds = symmetric_orientation_error(shape, achieved.orientation_array, target.orientation_array)
    return dp, dq, ds, dp <= IN_PLACE_POSITION_M and ds <= IN_PLACE_ORIENTATION


def evaluate_objects(
    target: SceneSpec,
    correspondence: Mapping[int, int],
    achieved: Mapping[int, Pose],
) -> list[ObjectResult]:
    """Per-target-object results; ``correspondence`` maps target id → initial id and
    ``achieved`` initial id → final pose."""
    out = []
    for obj in target.objects:
        iid = correspondence[obj.id]
        pose = achieved[iid]
        dp, dq, ds, ok = object_errors(obj.shape, pose, obj.pose)
        out.append(ObjectResult(obj.id, iid, obj.shape, pose, dp, dq, ds, ok))
    return out


def _pose_dict(pose: Pose) -> dict[str, list[float]]:
    return {
        "position": [round(float(v), 7) for v in pose.position],
        "orientation": [round(float(v), 9) for v in pose.orientation],
    }


def result_to_dict(
    result: EpisodeResult, plan: Plan, timing_s: Mapping[str, float] | None = None
) -> dict[str, Any]:
    """The ``result.json`` document (CONTRACT.md §5b), with extra keys for the robot layer."""
    timing = {str(k): float(v) for k, v in plan.timing_s.items()}
    timing.update({str(k): float(v) for k, v in (timing_s or {}).items()})
    timing.setdefault("execution", float(result.wall_time_s))
    return {
        "format": RESULT_FORMAT,
        "planner": plan.planner,
        "success": result.success,
        "completion": result.completion,
        "steps_per_object": result.steps_per_object,
        "objects": [
            {
                "target_object": o.target_object,
                "initial_object": o.initial_object,
                "shape": o.shape,
                "achieved_pose": _pose_dict(o.achieved_pose),
                "position_error": o.position_error,
                "orientation_error": o.orientation_error,
                "orientation_error_sym": o.orientation_error_sym,
                "in_place": o.in_place,
            }
            for o in result.objects
        ],
        "plan": plan_to_dict(plan),
        "timing_s": timing,
        "execution": {
            "arms": result.arms,
            "closed_loop": result.closed_loop,
            "sim_time_s": result.sim_time_s,
            "wall_time_s": result.wall_time_s,
            "failure": result.failure,
            "faults": dict(result.faults),
            "actions": [asdict(a) for a in result.actions],
            "events": list(result.events),
        },
    }


def write_result(
    result: EpisodeResult,
    plan: Plan,
    path: str | Path,
    timing_s: Mapping[str, float] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``result.json`` atomically (top-level keys replaced by ``overrides``); returns the
    path."""
    path = Path(path)
    doc = {**result_to_dict(result, plan, timing_s), **(overrides or {})}
    return write_text_atomic(path, json.dumps(doc, indent=1, allow_nan=False) + "\n")


def mean_std(values: Sequence[float]) -> dict[str, float | None]:
    """Mean and standard deviation; ``None`` for both when there are no values (JSON has no
    NaN)."""
    if not values:
        return {"mean": None, "std": None}
    return {"mean": float(np.mean(values)), "std": float(np.std(values))}
