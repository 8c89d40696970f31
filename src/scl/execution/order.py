"""Placing order beyond the plan's: objects another placed object would block go first.

A plan orders objects by level only; any order the supports allow is valid for the structure,
but not for the arm. Two kinds of blocking are found before the first motion:

* descent (:func:`descent_blockers`): an object is lowered vertically onto its goal, so an
  already placed neighbour that reaches over that goal's footprint (two pyramids side by side,
  a block leaning over a lower one) blocks the descent, and every re-grasp ends at the same
  blocked descent;
* release (:func:`release_blockers`): every way of holding the object at its release — every
  cup site facing up or sideways there, every cup rotation, every IK branch — brings the tool,
  the wrist or the held object into a neighbour (a roof on a pyramid between two taller stacks).

Placing the blocked object first avoids both. These constraints are added to the supports only
where they keep the order acyclic (two objects that block each other are left as the plan has
them).

A third, weaker order is for blocks meant to touch (:func:`contact_order`, issue 20): of two
neighbours whose goals lie 0–1 mm apart, the one further from the arm goes first, so a row is
built from its far end towards the arm. No block is then lowered into a slot between two
placed ones, and the side of each new block that faces the arm — where the cup's tube and the
wrist lean — is free. It is added after the other two, where it keeps the order acyclic.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence

import numpy as np

from scl.core.geometry import Pose
from scl.execution.grasps import cup_sites
from scl.execution.hardware import Arm
from scl.execution.legs import LegConfig, release_margins_of, upright
from scl.execution.planning_scene import Held, Margins, PlanningScene
from scl.objects.catalog import get_class

RELEASE_PSI_RAD = tuple(k * np.pi / 6 for k in range(12))
"""Cup rotations about the face normal tried at a release (those of the route search)."""

_HIT_OBJECT = re.compile(r"hits object (\d+)")

DESCENT_RISES_M = (0.012, 0.02, 0.035, 0.06, 0.1)
"""Heights above its goal at which an object's descent is probed (the executor's path check
skips the last 12 mm above the release, where the object meets its supports)."""


def descent_blockers(
    scene: PlanningScene,
    shapes: Mapping[int, str],
    goals: Mapping[int, Pose],
    margin_m: float = 0.001,
    rises_m: tuple[float, ...] = DESCENT_RISES_M,
    touch_overlap_m: float = 0.0005,
) -> dict[int, set[int]]:
    """For every object, the others whose goal pose comes within ``margin_m`` of it while it
    is lowered onto its goal (probed at ``rises_m`` above it). A neighbour it touches at its
    goal (within ``margin_m`` there: a row's next block) blocks only when the raised object
    would overlap it by more than ``touch_overlap_m`` (it reaches over the goal); a descent
    along its face does not. Leaves the scene's objects at their goals: the caller re-syncs
    the scene."""
    scene.sync_objects(shapes, goals)
    out: dict[int, set[int]] = {}
    for oid, goal in goals.items():
        at_goal = set(scene.near_objects(shapes[oid], goal, margin_m))
        hits: set[int] = set()
        for rise in rises_m:
            raised = Pose.from_arrays(
                goal.position_array + np.array([0.0, 0.0, rise]), goal.orientation_array
            )
            near = set(scene.near_objects(shapes[oid], raised, margin_m)) - at_goal
            deep = set(scene.overlapping(shapes[oid], raised, touch_overlap_m)) & at_goal
            hits.update(o for o in near | deep if o != oid)
        out[oid] = hits
    return out


def _transitive(edges: Mapping[int, Sequence[int]], start: int) -> set[int]:
    """Everything reachable from ``start`` along ``edges`` (``start`` excluded)."""
    seen: set[int] = set()
    stack = list(edges.get(start, ()))
    while stack:
        x = stack.pop()
        if x not in seen:
            seen.add(x)
            stack.extend(edges.get(x, ()))
    return seen


def _release_hits(
    arm: Arm,
    arm_index: int,
    scene: PlanningScene,
    shape: str,
    goal: Pose,
    supports: tuple[int, ...],
    cfg: LegConfig,
    margins: Margins,
) -> set[int] | None:
    """``None`` when some release of ``shape`` at ``goal`` keeps the margins (the checks of a
    leg's release configuration), else the objects the releases hit."""
    accept = upright(arm)
    release = goal.as_matrix()
    release[2, 3] += cfg.release_height_m
    at_release = release_margins_of(margins, cfg)
    touching, overlapping = scene.touching(
        shape, goal, at_release.held_object, margins.held_touch, supports
    )
    if overlapping:  # its goal is in a neighbour: no order helps
        return None
    q_seed = arm.joint_positions()
    hits: set[int] = set()
    for site in cup_sites(shape, arm.spec.tool.cup_radius_m):
        normal = goal.rotation_matrix @ np.asarray(site.normal_object)
        if normal[2] < cfg.max_face_down_z:
            continue
        for psi in RELEASE_PSI_RAD:
            T_object_tool = site.T_object_tool(psi)
            held = Held(shape, np.linalg.inv(T_object_tool))
            tool = Pose.from_matrix(release @ T_object_tool)
            for q in arm.ik_solutions(tool, q_seed, accept=accept):
                reason = scene.check(
                    arm_index,
                    q,
                    held=held,
                    margins=at_release,
                    held_ignore_objects=supports,
                    held_touch_objects=touching,
                )
                if reason is None:
                    return None
                hits.update(int(m) for m in _HIT_OBJECT.findall(reason))
    return hits


def release_blockers(
    scene: PlanningScene,
    arms: Sequence[Arm],
    shapes: Mapping[int, str],
    goals: Mapping[int, Pose],
    supports: Mapping[int, tuple[int, ...]],
    cfg: LegConfig,
    margins: Margins,
) -> dict[int, set[int]]:
    """For every object whose releases at its goal are all blocked (by some arm, with every
    object at its goal except those resting on it, perhaps indirectly), the neighbours whose
    absence frees one: each alone, else all that were hit together. Neighbours it rests on are
    never named (they must come first). Leaves the scene's objects at their goals minus the
    last probed ones: the caller re-syncs the scene."""
    above: dict[int, set[int]] = {}
    for oid, below in supports.items():
        for s in below:
            above.setdefault(s, set()).add(oid)
    out: dict[int, set[int]] = {}
    for oid in sorted(goals):
        beneath = _transitive(supports, oid)
        present = {o: g for o, g in goals.items() if o != oid and o not in _transitive(above, oid)}
        found: set[int] = set()
        for i, arm in enumerate(arms):

            def hits_without(
                gone: set[int], arm=arm, i=i, oid=oid, present=present
            ) -> set[int] | None:
                scene.sync_objects(shapes, {o: g for o, g in present.items() if o not in gone})
                own = supports.get(oid, ())
                return _release_hits(arm, i, scene, shapes[oid], goals[oid], own, cfg, margins)

            hit = hits_without(set())
            if hit is None:
                continue
            movable = sorted(hit - beneath)
            alone = {x for x in movable if hits_without({x}) is None}
            if not alone and len(movable) > 1 and hits_without(set(movable)) is None:
                alone = set(movable)
            found |= alone
        if found:
            out[oid] = found
    return out


SIDE_BY_SIDE_M = 0.005
"""In :func:`contact_order`, two touching blocks stand side by side (face to face) when their
heights overlap by more than this; an edge touching an edge diagonally does not count."""

CONTACT_TIE_WEIGHT = 0.1
"""In :func:`contact_order`, the weight of the coordinate across the arm's direction: a row
square to that direction is still built from one end."""


def contact_order(
    scene: PlanningScene,
    shapes: Mapping[int, str],
    goals: Mapping[int, Pose],
    supports: Mapping[int, tuple[int, ...]],
    gap_m: float,
    base_xy: Sequence[float],
) -> dict[int, set[int]]:
    """For every object, the neighbours it touches at its goal side by side (within
    ``gap_m``, heights overlapping, neither resting on the other) that come *after* it:
    nearer the arm's base at ``base_xy`` along the direction from the base to their group of
    touching blocks (ties broken across it), so that every group is built from its far end.
    In the form of the blockers of :func:`place_first` (``out[B] ∋ A``: A goes after B).
    Leaves the scene's objects at their goals: the caller re-syncs the scene."""
    scene.sync_objects(shapes, goals)
    related = {(a, b) for a, below in supports.items() for b in below}
    z_span = {}
    for oid, goal in goals.items():
        z = goal.transform_points(get_class(shapes[oid]).mesh.vertices)[:, 2]
        z_span[oid] = (float(z.min()), float(z.max()))
    touch: dict[int, set[int]] = {oid: set() for oid in goals}
    for oid, goal in goals.items():
        for other in scene.near_objects(shapes[oid], goal, gap_m):
            if other == oid or other not in goals:
                continue
            apart = (oid, other) not in related and (other, oid) not in related
            (a0, a1), (b0, b1) = z_span[oid], z_span[other]
            if apart and min(a1, b1) - max(a0, b0) > SIDE_BY_SIDE_M:
                touch[oid].add(other)
                touch[other].add(oid)
    base = np.asarray(base_xy, dtype=np.float64)[:2]
    out: dict[int, set[int]] = {}
    seen: set[int] = set()
    for start in sorted(goals):
        if start in seen or not touch[start]:
            continue
        group = {start} | _transitive({k: sorted(v) for k, v in touch.items()}, start)
        seen |= group
        centre = np.mean([goals[o].position_array[:2] for o in group], axis=0)
        along = centre - base
        along /= max(float(np.linalg.norm(along)), 1e-9)
        across = np.array([-along[1], along[0]])
        key = {
            o: float((goals[o].position_array[:2] - base) @ (along + CONTACT_TIE_WEIGHT * across))
            for o in group
        }
        for a in sorted(group):
            later = {b for b in touch[a] if key[b] < key[a]}
            if later:
                out[a] = later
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
