"""Placing order inside a level: an object whose goal lies in another's descent corridor waits.

A plan orders objects by level only; inside a level any order is valid for the structure, but
not for the arm. An object is lowered vertically onto its goal, so an already placed neighbour
that reaches over that goal's footprint (two pyramids side by side, a block leaning over a
lower one) blocks the descent, and every re-grasp ends at the same blocked descent. Placing
the blocked object first avoids it. These constraints are added to the plan's dependencies
only where they keep the order acyclic (two objects that block each other are left as the
plan has them).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from scl.core.geometry import Pose
from scl.execution.planning_scene import PlanningScene

DESCENT_RISES_M = (0.012, 0.02, 0.035, 0.06, 0.1)
"""Heights above its goal at which an object's descent is probed (the executor's path check
skips the last 12 mm above the release, where the object meets its supports)."""


def descent_blockers(
    scene: PlanningScene,
    shapes: Mapping[int, str],
    goals: Mapping[int, Pose],
    margin_m: float = 0.001,
    rises_m: tuple[float, ...] = DESCENT_RISES_M,
) -> dict[int, set[int]]:
    """For every object, the others whose goal pose comes within ``margin_m`` of it while it
    is lowered onto its goal (probed at ``rises_m`` above it). Leaves the scene's objects at
    their goals: the caller re-syncs the scene."""
    scene.sync_objects(shapes, goals)
    out: dict[int, set[int]] = {}
    for oid, goal in goals.items():
        hits: set[int] = set()
        for rise in rises_m:
            raised = Pose.from_arrays(
                goal.position_array + np.array([0.0, 0.0, rise]), goal.orientation_array
            )
            hits.update(o for o in scene.near_objects(shapes[oid], raised, margin_m) if o != oid)
        out[oid] = hits
    return out


def place_first(
    blockers: Mapping[int, set[int]], supports: Mapping[int, tuple[int, ...]]
) -> dict[int, tuple[int, ...]]:
    """For every object A, the objects to place before it because A would block their
    descent: ``B`` with ``A in blockers[B]``, unless the supports order them already (one rests,
    perhaps indirectly, on the other) or it contradicts an order already chosen
    (deterministic, by ids)."""
    after: dict[int, set[int]] = {oid: set() for oid in supports}
    for oid, below in supports.items():
        for s in below:
            after.setdefault(s, set()).add(oid)

    def reaches(a: int, b: int) -> bool:
        seen, stack = {a}, [a]
        while stack:
            x = stack.pop()
            if x == b:
                return True
            for y in after.get(x, ()):
                if y not in seen:
                    seen.add(y)
                    stack.append(y)
        return False

    out: dict[int, set[int]] = {oid: set() for oid in supports}
    for b in sorted(blockers):
        for a in sorted(blockers[b]):
            # reaches(a, b): B comes after A already (it rests on it): contradiction;
            # reaches(b, a): A comes after B already: nothing to add.
            if a not in supports or b not in supports or reaches(a, b) or reaches(b, a):
                continue
            after.setdefault(b, set()).add(a)
            out[a].add(b)
    return {oid: tuple(sorted(v)) for oid, v in out.items() if v}
