"""The plan file (``plan.json``, CONTRACT.md §5): typed values, strict reading, writing.

A plan is a list of pick-and-place steps in execution order. ``level`` is the hierarchy id
:math:`k` of the paper's plan :math:`P = \\{(S_i, \\delta_i, k_i)\\}`: steps of one level may run
in any order or in parallel, and a level-:math:`k` step may start once every step of a lower
level is done. ``dependencies`` are the pairs ``[a, b]`` (*target object a rests on target
object b*) the plan was built from.

Project extensions (extra keys are allowed and kept; readers that do not know them ignore them):

* per step ``"shape"``: the catalog class of the object the step moves (what perception
  classified it as; the robot needs it to plan grasps and collisions, and never reads a scene
  file for it);
* per step ``"component"``: index of the weakly connected component (independent substructure)
  of the dependency graph the object belongs to; steps of different components never depend on
  each other, so two arms can build different components at the same time;
* top level ``"obstacles"``: blocks perception saw in the initial scene that no step moves,
  as ``[{"id": k, "shape": name, "pose": {...}}, ...]`` (perception's ids, like
  ``initial_object``): the robot keeps clear of them (:func:`plan_obstacles`);
* top level ``"occupied"``: ``{"cell_m": c, "columns": [[x, y, top_z], ...]}``, space in the
  initial scene the cameras see filled that no detected block explains (a block perception
  missed): the robot keeps clear of it (:func:`plan_occupied`);
* top level ``"graph"``: how the dependency graph was obtained (threshold, whether a cycle repair
  happened and which edges it dropped, edge confidences, ...).

:func:`plan_from_dict` / :func:`read_plan` reject a malformed plan with a one-line
:class:`PlanFormatError` naming the file and the field; they never repair input.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scl.core.errors import SclError
from scl.core.geometry import QUAT_UNIT_TOLERANCE, Pose
from scl.core.outputs import write_text_atomic
from scl.core.scene import SHAPE_NAMES

__all__ = [
    "PLAN_FORMAT",
    "Plan",
    "PlanFormatError",
    "PlanStep",
    "plan_from_dict",
    "plan_obstacles",
    "plan_occupied",
    "plan_to_dict",
    "plan_to_json",
    "read_plan",
    "write_plan",
]

PLAN_FORMAT = "scl.plan/1"

_STEP_KEYS = ("step", "level", "target_object", "initial_object", "pick_pose", "place_pose")


class PlanFormatError(SclError):
    """A plan file (or in-memory plan) breaks CONTRACT.md §5."""


@dataclass(frozen=True)
class PlanStep:
    """One pick-and-place action.

    Attributes:
        step: Position in execution order (0, 1, ...).
        level: Hierarchy id :math:`k` (0 = rests on the table).
        target_object: Id of the object in the target scene (or detected-object index).
        initial_object: Id of the same physical object in the initial scene.
        pick_pose: Estimated pose of the object in the initial scene.
        place_pose: Estimated pose the object must reach (target scene).
        component: Weakly connected component of the dependency graph (independent
            substructure), or ``None`` when not computed.
        shape: Catalog class name of the object (as perceived), or ``None`` when the plan's
            writer did not say (the robot then cannot execute the step).
    """

    step: int
    level: int
    target_object: int
    initial_object: int
    pick_pose: Pose
    place_pose: Pose
    component: int | None = None
    shape: str | None = None


@dataclass(frozen=True)
class Plan:
    """A whole plan (CONTRACT.md §5).

    Attributes:
        planner: Planner name (``scl``, ``mlp``, ``oracle``, ...).
        steps: Steps in execution order.
        dependencies: ``(a, b)`` pairs of target ids, *a rests on b*.
        timing_s: Seconds per stage (``perception``, ``graph``, ``planning``, ...).
        extra: Further top-level keys, kept as given (JSON values), e.g. ``graph``.
    """

    planner: str
    steps: tuple[PlanStep, ...]
    dependencies: tuple[tuple[int, int], ...] = ()
    timing_s: Mapping[str, float] = field(default_factory=dict)
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def levels(self) -> dict[int, int]:
        """Target id -> hierarchy id."""
        return {s.target_object: s.level for s in self.steps}

    @property
    def num_levels(self) -> int:
        return 1 + max((s.level for s in self.steps), default=-1)

    def steps_of_level(self, level: int) -> list[PlanStep]:
        return [s for s in self.steps if s.level == level]

    def validate(self, source: str = "<plan>") -> Plan:
        """Check the plan's invariants (what :func:`plan_from_dict` checks); returns ``self``."""
        plan_from_dict(plan_to_dict(self), source)
        return self


def _fail(source: str, where: str, message: str) -> PlanFormatError:
    return PlanFormatError(f"{source}: {where}: {message}")


def _int(value: Any, source: str, where: str, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _fail(source, where, f"expected an integer, got {type(value).__name__}")
    if value < minimum:
        raise _fail(source, where, f"must be >= {minimum}, got {value}")
    return int(value)


def _number(value: Any, source: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _fail(source, where, f"expected a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise _fail(source, where, "non-finite number")
    return float(value)


def _vector(value: Any, length: int, source: str, where: str) -> list[float]:
    if not isinstance(value, list | tuple) or len(value) != length:
        raise _fail(source, where, f"expected a list of {length} numbers")
    return [_number(v, source, f"{where}[{k}]") for k, v in enumerate(value)]


def _pose(value: Any, source: str, where: str) -> Pose:
    if not isinstance(value, dict):
        raise _fail(source, where, "expected an object with position and orientation")
    missing = [k for k in ("position", "orientation") if k not in value]
    if missing:
        raise _fail(source, where, f"missing {missing[0]!r}")
    p = _vector(value["position"], 3, source, f"{where}.position")
    q = _vector(value["orientation"], 4, source, f"{where}.orientation")
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > QUAT_UNIT_TOLERANCE:
        raise _fail(source, f"{where}.orientation", f"not a unit quaternion (norm {norm:.9g})")
    return Pose((p[0], p[1], p[2]), (q[0], q[1], q[2], q[3]))


def _pose_to_dict(pose: Pose) -> dict[str, list[float]]:
    return {
        "position": [float(v) for v in pose.position],
        "orientation": [float(v) for v in pose.orientation],
    }


def _step(value: Any, k: int, source: str) -> PlanStep:
    where = f"steps[{k}]"
    if not isinstance(value, dict):
        raise _fail(source, where, "expected an object")
    for key in _STEP_KEYS:
        if key not in value:
            raise _fail(source, where, f"missing {key!r}")
    step = _int(value["step"], source, f"{where}.step")
    if step != k:
        raise _fail(source, f"{where}.step", f"expected {k} (steps are in execution order)")
    component = value.get("component")
    if component is not None:
        component = _int(component, source, f"{where}.component")
    shape = value.get("shape")
    if shape is not None and shape not in SHAPE_NAMES:
        raise _fail(source, f"{where}.shape", f"unknown class {shape!r}")
    return PlanStep(
        step=step,
        level=_int(value["level"], source, f"{where}.level"),
        target_object=_int(value["target_object"], source, f"{where}.target_object"),
        initial_object=_int(value["initial_object"], source, f"{where}.initial_object"),
        pick_pose=_pose(value["pick_pose"], source, f"{where}.pick_pose"),
        place_pose=_pose(value["place_pose"], source, f"{where}.place_pose"),
        component=component,
        shape=shape,
    )


def _check_unique(values: Sequence[int], source: str, field_name: str) -> None:
    seen: set[int] = set()
    for k, v in enumerate(values):
        if v in seen:
            raise _fail(source, f"steps[{k}].{field_name}", f"object {v} appears twice")
        seen.add(v)


def plan_from_dict(data: Any, source: str = "<plan>") -> Plan:
    """Validate a parsed ``plan.json`` document and convert it into a :class:`Plan`.

    Rejected (one-line :class:`PlanFormatError`): wrong format, a missing or mistyped field,
    step numbers out of execution order, levels that decrease along the execution order, an
    object picked or placed twice, non-finite numbers, non-unit quaternions, dependencies that
    name objects not in the plan, that are self pairs or duplicates, or that contradict the
    levels (``a`` rests on ``b`` needs ``level(a) > level(b)``, which also rules out cycles),
    negative or non-finite timings, and, when given, ``component`` labels that put the two
    ends of a dependency into different components.
    """
    if not isinstance(data, dict):
        raise _fail(source, "top level", "expected a JSON object")
    if data.get("format") != PLAN_FORMAT:
        raise _fail(source, "format", f"expected {PLAN_FORMAT!r}, got {data.get('format')!r}")
    planner = data.get("planner")
    if not isinstance(planner, str) or not planner:
        raise _fail(source, "planner", "expected a non-empty string")
    raw_steps = data.get("steps")
    if not isinstance(raw_steps, list):
        raise _fail(source, "steps", "expected a list")
    steps = tuple(_step(s, k, source) for k, s in enumerate(raw_steps))
    _check_unique([s.target_object for s in steps], source, "target_object")
    _check_unique([s.initial_object for s in steps], source, "initial_object")
    for k in range(1, len(steps)):
        if steps[k].level < steps[k - 1].level:
            raise _fail(
                source,
                f"steps[{k}].level",
                f"level {steps[k].level} after level {steps[k - 1].level} (levels must not "
                "decrease in execution order)",
            )
    raw_deps = data.get("dependencies", [])
    if not isinstance(raw_deps, list):
        raise _fail(source, "dependencies", "expected a list of [a, b] pairs")
    level = {s.target_object: s.level for s in steps}
    comp = {s.target_object: s.component for s in steps}
    deps: list[tuple[int, int]] = []
    seen: set[tuple[int, int]] = set()
    for k, pair in enumerate(raw_deps):
        where = f"dependencies[{k}]"
        if not isinstance(pair, list | tuple) or len(pair) != 2:
            raise _fail(source, where, "expected a pair [a, b]")
        a = _int(pair[0], source, f"{where}[0]")
        b = _int(pair[1], source, f"{where}[1]")
        for v in (a, b):
            if v not in level:
                raise _fail(source, where, f"object {v} is not a target_object of any step")
        if a == b:
            raise _fail(source, where, f"object {a} rests on itself")
        if (a, b) in seen:
            raise _fail(source, where, f"duplicate pair [{a}, {b}]")
        seen.add((a, b))
        if level[a] <= level[b]:
            raise _fail(
                source,
                where,
                f"object {a} (level {level[a]}) rests on object {b} (level {level[b]}); "
                "needs a higher level",
            )
        if comp[a] is not None and comp[b] is not None and comp[a] != comp[b]:
            raise _fail(source, where, f"objects {a} and {b} are in different components")
        deps.append((a, b))
    raw_timing = data.get("timing_s", {})
    if not isinstance(raw_timing, dict):
        raise _fail(source, "timing_s", "expected an object of stage -> seconds")
    timing: dict[str, float] = {}
    for name, value in raw_timing.items():
        seconds = _number(value, source, f"timing_s.{name}")
        if seconds < 0:
            raise _fail(source, f"timing_s.{name}", f"negative time {seconds}")
        timing[str(name)] = seconds
    known = {"format", "planner", "steps", "dependencies", "timing_s"}
    extra = {k: v for k, v in data.items() if k not in known}
    return Plan(planner, steps, tuple(deps), timing, extra)


def _json_value(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _json_value(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_value(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return _json_value(value.tolist())
    return value


def plan_to_dict(plan: Plan) -> dict[str, Any]:
    """The JSON document of a plan (contract keys first, then ``extra``)."""
    steps = []
    for s in plan.steps:
        d: dict[str, Any] = {
            "step": int(s.step),
            "level": int(s.level),
            "target_object": int(s.target_object),
            "initial_object": int(s.initial_object),
            "pick_pose": _pose_to_dict(s.pick_pose),
            "place_pose": _pose_to_dict(s.place_pose),
        }
        if s.component is not None:
            d["component"] = int(s.component)
        if s.shape is not None:
            d["shape"] = s.shape
        steps.append(d)
    out: dict[str, Any] = {
        "format": PLAN_FORMAT,
        "planner": plan.planner,
        "steps": steps,
        "dependencies": [[int(a), int(b)] for a, b in plan.dependencies],
        "timing_s": {str(k): float(v) for k, v in plan.timing_s.items()},
    }
    for k, v in plan.extra.items():
        if k in out:
            raise PlanFormatError(f"<plan>: extra: key {k!r} is reserved")
        out[k] = _json_value(v)
    return out


def plan_to_json(plan: Plan) -> str:
    """Deterministic text of a plan file."""
    try:
        return json.dumps(plan_to_dict(plan), indent=1, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise PlanFormatError(f"<plan>: not representable as JSON: {exc}") from None


def read_plan(path: str | Path) -> Plan:
    """Read and validate a plan file; raises :class:`PlanFormatError` with a one-line message."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PlanFormatError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanFormatError(f"{path}: cannot read: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanFormatError(f"{path}: not valid JSON: {exc.msg} at line {exc.lineno}") from None
    except RecursionError:
        raise PlanFormatError(f"{path}: not valid JSON: nested too deeply") from None
    return plan_from_dict(data, source=str(path))


def write_plan(plan: Plan, path: str | Path) -> Path:
    """Validate and write a plan file atomically; returns the path."""
    path = Path(path)
    text = plan_to_json(plan)
    plan_from_dict(json.loads(text), source=str(path))  # never write an invalid plan
    return write_text_atomic(path, text)


def plan_obstacles(plan: Plan) -> dict[int, tuple[str, Pose]]:
    """The plan's ``extra["obstacles"]``: initial id → (class, estimated pose) of every block
    seen and not moved. Raises :class:`PlanFormatError` on a malformed entry, an unknown class,
    or an id that a step moves."""
    raw = plan.extra.get("obstacles", [])
    if not isinstance(raw, list):
        raise PlanFormatError("<plan>: obstacles: expected a list")
    moved = {s.initial_object for s in plan.steps}
    out: dict[int, tuple[str, Pose]] = {}
    for k, item in enumerate(raw):
        where = f"obstacles[{k}]"
        if not isinstance(item, dict):
            raise _fail("<plan>", where, "expected an object")
        oid = _int(item.get("id"), "<plan>", f"{where}.id")
        shape = item.get("shape")
        if shape not in SHAPE_NAMES:
            raise _fail("<plan>", f"{where}.shape", f"unknown class {shape!r}")
        if oid in moved or oid in out:
            raise _fail("<plan>", f"{where}.id", f"object {oid} is moved by a step or repeated")
        out[oid] = (shape, _pose(item.get("pose"), "<plan>", f"{where}.pose"))
    return out


def plan_occupied(plan: Plan) -> tuple[float, list[tuple[float, float, float]]]:
    """The plan's ``extra["occupied"]``: (cell size m, columns (x, y, top z)); no columns when
    the plan has none. Raises :class:`PlanFormatError` on a malformed entry."""
    raw = plan.extra.get("occupied")
    if raw is None:
        return 0.01, []
    if not isinstance(raw, dict):
        raise PlanFormatError("<plan>: occupied: expected an object with cell_m and columns")
    cell = _number(raw.get("cell_m"), "<plan>", "occupied.cell_m")
    if cell <= 0:
        raise _fail("<plan>", "occupied.cell_m", f"must be > 0, got {cell}")
    columns = raw.get("columns", [])
    if not isinstance(columns, list):
        raise _fail("<plan>", "occupied.columns", "expected a list of [x, y, top_z]")
    out = []
    for k, c in enumerate(columns):
        x, y, top = _vector(c, 3, "<plan>", f"occupied.columns[{k}]")
        if top <= 0:
            raise _fail("<plan>", f"occupied.columns[{k}]", f"top {top} is not above the table")
        out.append((x, y, top))
    return cell, out


def obstacle_entries(obstacles: Mapping[int, tuple[str, Pose]]) -> list[dict[str, Any]]:
    """``extra["obstacles"]`` of initial id → (class, pose)."""
    return [
        {"id": int(k), "shape": shape, "pose": _pose_to_dict(pose)}
        for k, (shape, pose) in sorted(obstacles.items())
    ]
