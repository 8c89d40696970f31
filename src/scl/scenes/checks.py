"""Checks of scenes before they are planned: are the blocks the same, and can the scene stand?

Both planners' callers use these: :func:`inventory_difference` says how two scenes' blocks
differ (defined in :mod:`scl.core.scene` so that the robot side, the oracle planner included,
may use it too; re-exported here), and :func:`stability_problems` lists what in a scene cannot
stand as written. Problems are warnings, not errors: a user may want to plan anyway.

The stability checks spawn the scene in the data engine's PyBullet world
(:class:`~scl.sim.world.World`, a DIRECT client, the catalog's collision shapes) and ask Bullet
for closest points between bodies, then let the scene settle through the project's stability
test (:func:`~scl.sim.physics_checks.check_stability`). Tolerances are millimetres, far above
the hundredths of a millimetre by which generated, settled scenes interpenetrate: the project's
own scenes produce no problems on any CPU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as p

from scl.core.scene import WORKSPACE_LIMIT_M, ObjectSpec, SceneSpec, inventory_difference
from scl.sim.physics_checks import SUPPORT_NORMAL_MIN_Z, check_stability
from scl.sim.world import World

__all__ = [
    "GAP_TOLERANCE_MM",
    "MOVE_TOLERANCE_MM",
    "OVERLAP_TOLERANCE_MM",
    "SETTLE_S",
    "inventory_difference",
    "stability_problems",
]

OVERLAP_TOLERANCE_MM = 3.0
"""Two bodies (or a body and the table) that interpenetrate deeper than this overlap."""

GAP_TOLERANCE_MM = 3.0
"""A body with nothing under it within this floats; a dependency's two bodies farther apart than
this do not touch. Catalog poses written by hand (a cube at z = 0.015) are exact to 0 mm."""

SETTLE_S = 1.0
"""Simulated seconds of the settling test."""

MOVE_TOLERANCE_MM = 10.0
"""A body that moves more than this while settling does not stand as written."""

_FAR_M = 4.0 * WORKSPACE_LIMIT_M
_EXACT_CONTACT_M = 0.0005
"""Bodies closer than this touch exactly: their contact normal is not to be trusted."""
"""Closest-point search radius beyond the distance of any two points of the workspace."""


def stability_problems(
    scene: SceneSpec, *, settle_s: float = SETTLE_S, world: World | None = None
) -> list[str]:
    """What in ``scene`` cannot stand as written, one line per problem naming the object id
    (empty: nothing found). Deterministic; about 0.1 s for 10 blocks.

    In order: objects that overlap another object or sink into the table (deeper than
    :data:`OVERLAP_TOLERANCE_MM`), objects that float (nothing within :data:`GAP_TOLERANCE_MM`
    below them), dependencies ``[a, b]`` (*a rests on b*) whose objects do not touch or where a
    is not above b, and — only when nothing overlaps or floats, whose consequences it would
    merely repeat — objects that move more than :data:`MOVE_TOLERANCE_MM` within ``settle_s``
    of simulation (0: no simulation). ``world``: a :class:`World` to reset and use (default: a
    new one, closed afterwards).
    """
    own = world is None
    world = world or World()
    try:
        world.reset()
        bodies = world.spawn_scene(scene)
        geometry = _overlaps(scene, world, bodies) + _floating(scene, world, bodies)
        problems = geometry + _contradicted_dependencies(scene, world, bodies)
        if not geometry and settle_s > 0:
            problems += _unsettled(scene, world, settle_s)
        return problems
    finally:
        if own:
            world.close()


def _name(o: ObjectSpec) -> str:
    return f"object {o.id} ({o.shape})"


@dataclass(frozen=True)
class _Closest:
    """One closest-point pair of bodies a and b: the distance (negative: a penetration), the z
    of the contact normal on b pointing to a, and how far the point on a lies below a's centre
    (the object frame's origin, CONTRACT.md §1)."""

    distance_m: float
    normal_z: float
    below_centre_m: float

    def b_is_under_a(self) -> bool:
        """b carries a here. Where the bodies touch exactly (designed, unsettled scenes), Bullet's
        normal between two coplanar faces can point anywhere; then the contact's height decides:
        a support touches a below its centre."""
        if self.normal_z >= SUPPORT_NORMAL_MIN_Z:
            return True
        return abs(self.distance_m) <= _EXACT_CONTACT_M and self.below_centre_m > _EXACT_CONTACT_M


def _closest_points(world: World, body_a: int, body_b: int, radius_m: float) -> list[_Closest]:
    """The closest points of two bodies within ``radius_m`` (one per pair of convex pieces)."""
    found = p.getClosestPoints(body_a, body_b, radius_m, physicsClientId=world.client_id)
    centre_z = p.getBasePositionAndOrientation(body_a, physicsClientId=world.client_id)[0][2]
    return [_Closest(float(q[8]), float(q[7][2]), centre_z - float(q[5][2])) for q in found]


def _min_distance_m(points: list[_Closest], below_only: bool = False) -> float:
    """Smallest distance of ``points`` (``below_only``: of those where b is under a, as a
    support is under what it carries); ``inf`` when there is none."""
    kept = [q.distance_m for q in points if not below_only or q.b_is_under_a()]
    return min(kept, default=math.inf)


def _overlaps(scene: SceneSpec, world: World, bodies: dict[int, int]) -> list[str]:
    """Objects that interpenetrate another object, or the table, deeper than the tolerance."""
    tolerance_m = OVERLAP_TOLERANCE_MM / 1000.0
    problems = []
    for k, a in enumerate(scene.objects):
        for b in scene.objects[k + 1 :]:
            depth_m = -_min_distance_m(_closest_points(world, bodies[a.id], bodies[b.id], 0.0))
            if depth_m > tolerance_m:
                problems.append(f"{_name(a)} overlaps {_name(b)} by about {depth_m * 1000:.0f} mm")
    for o in scene.objects:
        depth_m = -_min_distance_m(_closest_points(world, bodies[o.id], world.table_id, 0.0))
        if depth_m > tolerance_m:
            problems.append(f"{_name(o)} sinks {depth_m * 1000:.0f} mm into the table")
    return problems


def _gap_below_m(scene: SceneSpec, world: World, bodies: dict[int, int], oid: int) -> float:
    """Distance from object ``oid`` down to the nearest thing under it (the table or an
    object); negative when it is pressed into it."""
    gap_m = _min_distance_m(_closest_points(world, bodies[oid], world.table_id, _FAR_M))
    if gap_m <= GAP_TOLERANCE_MM / 1000.0:
        return gap_m
    for other in scene.objects:
        if other.id != oid:
            points = _closest_points(world, bodies[oid], bodies[other.id], gap_m)
            gap_m = min(gap_m, _min_distance_m(points, below_only=True))
    return gap_m


def _floating(scene: SceneSpec, world: World, bodies: dict[int, int]) -> list[str]:
    """Objects with nothing within the gap tolerance under them."""
    problems = []
    for o in scene.objects:
        gap_m = _gap_below_m(scene, world, bodies, o.id)
        if gap_m > GAP_TOLERANCE_MM / 1000.0:
            problems.append(f"{_name(o)} floats {gap_m * 1000:.0f} mm above anything under it")
    return problems


def _contradicted_dependencies(scene: SceneSpec, world: World, bodies: dict[int, int]) -> list[str]:
    """Dependencies ``[a, b]`` whose objects do not touch, or touch with a not above b (the
    contact's normal on b less than 60° from up, the support graph's own rule)."""
    tolerance_m = GAP_TOLERANCE_MM / 1000.0
    problems = []
    for a_id, b_id in scene.dependencies:
        a, b = scene.object(a_id), scene.object(b_id)
        points = _closest_points(world, bodies[a_id], bodies[b_id], _FAR_M)
        where = f"dependency [{a_id}, {b_id}]: {_name(a)}"
        gap_m = _min_distance_m(points)
        if gap_m > tolerance_m:
            problems.append(f"{where} does not touch {_name(b)} ({gap_m * 1000:.0f} mm apart)")
        elif _min_distance_m(points, below_only=True) > tolerance_m:
            problems.append(f"{where} is not above {_name(b)} where they touch")
    return problems


def _unsettled(scene: SceneSpec, world: World, settle_s: float) -> list[str]:
    """Objects that move more than the tolerance while the spawned scene settles (the
    project's stability test with the tolerance, which stops at the first check that fails)."""
    spawned = world.poses()
    start_s = world.sim_time_s
    report = check_stability(
        world,
        settle_s=settle_s,
        hold_s=0.0,
        position_tol_m=MOVE_TOLERANCE_MM / 1000.0,
        orientation_tol=math.inf,
    )
    if report.stable:
        return []
    elapsed_s = world.sim_time_s - start_s
    problems = []
    for o in scene.objects:
        moved = report.settled_poses[o.id].position_array - spawned[o.id].position_array
        moved_mm = float(np.linalg.norm(moved)) * 1000.0
        if moved_mm > MOVE_TOLERANCE_MM:
            problems.append(
                f"{_name(o)} does not stand: it moves {moved_mm:.0f} mm "
                f"within {elapsed_s:.1f} s of simulation"
            )
    return problems
