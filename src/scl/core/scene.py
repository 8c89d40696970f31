"""Scenes: which catalog objects stand where, and which rests on which (CONTRACT.md §3).

``SceneSpec`` is the typed value; ``read_scene``/``write_scene`` and ``scene_from_dict``/
``scene_to_dict`` are the only way in and out of JSON, and they validate strictly: a bad file is
rejected with a one-line error naming the file and the field, never silently repaired.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from scl.core.errors import SceneFormatError
from scl.core.geometry import QUAT_UNIT_TOLERANCE, Pose
from scl.core.outputs import write_text_atomic

SCENE_FORMAT = "scl.scene/1"

SHAPE_NAMES: tuple[str, ...] = (
    "cube",
    "cylinder",
    "ccuboid",
    "scuboid",
    "tcuboid",
    "roof",
    "pyramid",
    "cuboid",
)
"""Catalog class names in index order (CONTRACT.md §2); the index is part of the contract."""

BELOW_TABLE_TOLERANCE_M = 1e-3
"""An object frame origin lower than this below z = 0 is 'below the table'."""

WORKSPACE_LIMIT_M = 10.0
"""An object frame origin with |x|, |y| or z beyond this is outside any workspace the project
models (the cell's table is 2 m across): such a number is a typo or garbage, and one like 1e300
would otherwise reach the renderer and the physics engine."""


@dataclass(frozen=True)
class ObjectSpec:
    """One object of a scene: a catalog shape at a pose (the pose of its object frame)."""

    id: int
    shape: str
    pose: Pose
    mass_kg: float | None = None

    @property
    def class_index(self) -> int:
        return SHAPE_NAMES.index(self.shape)


@dataclass(frozen=True)
class SceneSpec:
    """A scene: objects and ground-truth dependencies ``(a, b)`` meaning *a rests on b*."""

    objects: tuple[ObjectSpec, ...]
    dependencies: tuple[tuple[int, int], ...] = ()
    meta: Mapping[str, Any] = field(default_factory=dict)

    @property
    def ids(self) -> list[int]:
        return [o.id for o in self.objects]

    def object(self, object_id: int) -> ObjectSpec:
        for o in self.objects:
            if o.id == object_id:
                return o
        raise KeyError(object_id)

    def with_poses(self, poses: Mapping[int, Pose]) -> SceneSpec:
        """A copy with the given objects moved (others unchanged)."""
        objs = tuple(replace(o, pose=poses.get(o.id, o.pose)) for o in self.objects)
        return replace(self, objects=objs)

    def adjacency(self) -> np.ndarray:
        """``(N, N)`` bool matrix in ``objects`` order: ``A[i, j]`` ⇔ object i rests on object j."""
        index = {oid: i for i, oid in enumerate(self.ids)}
        A = np.zeros((len(self.objects), len(self.objects)), dtype=bool)
        for a, b in self.dependencies:
            A[index[a], index[b]] = True
        return A


def _fail(source: str, where: str, message: str) -> SceneFormatError:
    return SceneFormatError(f"{source}: {where}: {message}")


def _number(value: Any, source: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(source, where, f"expected a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise _fail(source, where, "non-finite number")
    return float(value)


def _vector(value: Any, length: int, source: str, where: str) -> list[float]:
    if not isinstance(value, (list, tuple)) or len(value) != length:
        raise _fail(source, where, f"expected a list of {length} numbers")
    return [_number(v, source, f"{where}[{k}]") for k, v in enumerate(value)]


def _check_position(position: Sequence[float], source: str, where: str) -> None:
    """Reject an object frame origin below the table or outside the workspace."""
    if position[2] < -BELOW_TABLE_TOLERANCE_M:
        raise _fail(source, where, f"z = {position[2]:.6g} is below the table")
    for axis, value in zip("xyz", position, strict=True):
        if abs(value) > WORKSPACE_LIMIT_M:
            raise _fail(
                source,
                where,
                f"{axis} = {value:.6g} m is outside the workspace "
                f"(|x|, |y|, z <= {WORKSPACE_LIMIT_M:g} m)",
            )


def _check_acyclic(ids: Sequence[int], deps: Sequence[tuple[int, int]], source: str) -> None:
    supports: dict[int, list[int]] = {i: [] for i in ids}
    for a, b in deps:
        supports[a].append(b)
    state: dict[int, int] = {}  # 1 = on the stack, 2 = done
    for start in ids:
        if state.get(start):
            continue
        stack = [(start, iter(supports[start]))]
        state[start] = 1
        while stack:
            node, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                state[node] = 2
                stack.pop()
            elif state.get(nxt) == 1:
                raise _fail(source, "dependencies", f"cycle through object {nxt}")
            elif not state.get(nxt):
                state[nxt] = 1
                stack.append((nxt, iter(supports[nxt])))


def scene_from_dict(data: Any, source: str = "<scene>") -> SceneSpec:
    """Validate and convert a parsed JSON document into a ``SceneSpec``."""
    if not isinstance(data, dict):
        raise _fail(source, "top level", "expected a JSON object")
    if data.get("format") != SCENE_FORMAT:
        raise _fail(source, "format", f"expected {SCENE_FORMAT!r}, got {data.get('format')!r}")
    raw_objects = data.get("objects")
    if not isinstance(raw_objects, list):
        raise _fail(source, "objects", "expected a list")
    objects: list[ObjectSpec] = []
    seen: set[int] = set()
    for k, raw in enumerate(raw_objects):
        where = f"objects[{k}]"
        if not isinstance(raw, dict):
            raise _fail(source, where, "expected an object")
        oid = raw.get("id")
        if isinstance(oid, bool) or not isinstance(oid, int) or oid < 0:
            raise _fail(source, f"{where}.id", "expected a non-negative integer")
        if oid in seen:
            raise _fail(source, f"{where}.id", f"duplicate id {oid}")
        seen.add(oid)
        shape = raw.get("shape")
        if shape not in SHAPE_NAMES:
            raise _fail(source, f"{where}.shape", f"unknown shape {shape!r}")
        position = _vector(raw.get("position"), 3, source, f"{where}.position")
        orientation = _vector(raw.get("orientation"), 4, source, f"{where}.orientation")
        norm = float(np.linalg.norm(orientation))
        if abs(norm - 1.0) > QUAT_UNIT_TOLERANCE:
            raise _fail(source, f"{where}.orientation", f"quaternion norm {norm:.9g} is not 1")
        _check_position(position, source, f"{where}.position")
        mass = raw.get("mass")
        if mass is not None:
            mass = _number(mass, source, f"{where}.mass")
            if mass <= 0:
                raise _fail(source, f"{where}.mass", "must be > 0")
        objects.append(ObjectSpec(oid, shape, Pose.from_arrays(position, orientation), mass))
    raw_deps = data.get("dependencies", [])
    if not isinstance(raw_deps, list):
        raise _fail(source, "dependencies", "expected a list of [a, b] pairs")
    deps: list[tuple[int, int]] = []
    for k, pair in enumerate(raw_deps):
        where = f"dependencies[{k}]"
        if (
            not isinstance(pair, list)
            or len(pair) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in pair)
        ):
            raise _fail(source, where, "expected a pair of integer ids")
        a, b = pair
        for v in (a, b):
            if v not in seen:
                raise _fail(source, where, f"unknown object id {v}")
        if a == b:
            raise _fail(source, where, f"object {a} cannot rest on itself")
        deps.append((a, b))
    if len(set(deps)) != len(deps):
        raise _fail(source, "dependencies", "duplicate pair")
    _check_acyclic([o.id for o in objects], deps, source)
    meta = data.get("meta", {})
    if not isinstance(meta, dict):
        raise _fail(source, "meta", "expected an object")
    return SceneSpec(tuple(objects), tuple(deps), meta)


def _count_list(counts: Counter[str]) -> str:
    """``"2 roof, 1 cube"``: most numerous first, ties in catalog order."""
    ordered = sorted(counts.items(), key=lambda kv: (-kv[1], SHAPE_NAMES.index(kv[0])))
    return ", ".join(f"{n} {shape}" for shape, n in ordered)


def inventory_difference(
    target: SceneSpec,
    initial: SceneSpec,
    *,
    target_name: str = "the target",
    initial_name: str = "the initial scene",
) -> str | None:
    """How the blocks of two scenes differ, in one line; ``None`` when both hold the same
    multiset of shapes (the condition for building ``target`` from ``initial``).

    For example ``the target needs 2 roof, 1 cube more than the initial scene has; the initial
    scene has 1 cylinder more than the target needs``. ``target_name``/``initial_name`` name the
    scenes in the message (their file names, for a caller that has them).
    """
    need = Counter(o.shape for o in target.objects)
    have = Counter(o.shape for o in initial.objects)
    parts = []
    if missing := need - have:
        parts.append(f"{target_name} needs {_count_list(missing)} more than {initial_name} has")
    if extra := have - need:
        parts.append(f"{initial_name} has {_count_list(extra)} more than {target_name} needs")
    return "; ".join(parts) or None


def scene_to_dict(scene: SceneSpec) -> dict[str, Any]:
    """The JSON document of a scene (dependencies always written, sorted)."""
    objects = []
    for o in scene.objects:
        entry: dict[str, Any] = {
            "id": o.id,
            "shape": o.shape,
            "position": [round(v, 7) for v in o.pose.position],
            "orientation": [round(v, 9) for v in o.pose.orientation],
        }
        if o.mass_kg is not None:
            entry["mass"] = o.mass_kg
        objects.append(entry)
    doc: dict[str, Any] = {
        "format": SCENE_FORMAT,
        "objects": objects,
        "dependencies": [list(p) for p in sorted(scene.dependencies)],
    }
    if scene.meta:
        doc["meta"] = dict(scene.meta)
    return doc


def as_stored(scene: SceneSpec) -> SceneSpec:
    """The scene exactly as it reads back from its file (numbers rounded as written)."""
    return scene_from_dict(json.loads(scene_to_json(scene)))


def scene_to_json(scene: SceneSpec) -> str:
    """Deterministic text of a scene file (same scene → same bytes)."""
    return json.dumps(scene_to_dict(scene), indent=1, sort_keys=False) + "\n"


def read_scene(path: str | Path) -> SceneSpec:
    """Read and validate a scene file; raises ``SceneFormatError`` with a one-line message."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneFormatError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneFormatError(f"{path}: cannot read: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SceneFormatError(f"{path}: not valid JSON: {exc.msg} at line {exc.lineno}") from None
    except RecursionError:
        raise SceneFormatError(f"{path}: not valid JSON: nested too deeply") from None
    return scene_from_dict(data, source=str(path))


def write_scene(scene: SceneSpec, path: str | Path) -> None:
    """Write a scene file atomically (a partial file is never left under the final name)."""
    write_text_atomic(path, scene_to_json(scene))
