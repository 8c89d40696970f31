"""Physics-checked ground truth: the stability test and the contact-based dependency graph."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from scl.core.geometry import Pose, quat_distance
from scl.sim.world import GRAVITY_M_S2, World

STABLE_POSITION_TOL_M = 0.002
STABLE_ORIENTATION_TOL = 0.01
"""A scene is stable when no object moves more than 2 mm / 0.01 orientation distance."""

SUPPORT_NORMAL_MIN_Z = 0.5
"""A contact supports the upper body when the normal on the lower one is within 60° of +z
(steeper surfaces are walls that push sideways, not supports)."""

SUPPORT_MIN_WEIGHT_SHARE = 0.02
"""… and its normal force, averaged over the sampling window, carries at least 2% of the upper
object's own weight. Side-by-side objects that merely touch transmit (numerically) ~0 force; a
real support of a two-support bridge carries ~50%, and one of a heavily off-centre bridge still
≳ 10%, so 2% separates the two regimes with a wide margin while ignoring solver noise."""


@dataclass(frozen=True)
class StabilityReport:
    """Outcome of ``check_stability``: the settled poses and how far objects moved."""

    stable: bool
    settled_poses: dict[int, Pose]
    max_settle_displacement_m: float
    max_settle_rotation: float
    max_hold_displacement_m: float
    max_hold_rotation: float
    reason: str = ""


def _max_motion(a: dict[int, Pose], b: dict[int, Pose]) -> tuple[float, float]:
    dp = dq = 0.0
    for oid, pa in a.items():
        pb = b[oid]
        dp = max(dp, float(np.linalg.norm(pa.position_array - pb.position_array)))
        dq = max(dq, float(quat_distance(pa.orientation_array, pb.orientation_array)))
    return dp, dq


DROP_POSITION_TOL_M = 0.006
DROP_ORIENTATION_TOL = 0.05
"""While freshly placed objects drop onto their supports (from a fraction of a millimetre, and
re-tilting a bridge onto its true contact edges by a few degrees), none may move more than this:
more means something slid or toppled, and the structure is rejected."""


@dataclass(frozen=True)
class DropReport:
    """Outcome of ``drop``: whether the placed objects came to rest near where they were put."""

    ok: bool
    poses: dict[int, Pose]
    max_displacement_m: float
    max_rotation: float


def drop(
    world: World,
    duration_s: float = 0.5,
    position_tol_m: float = DROP_POSITION_TOL_M,
    orientation_tol: float = DROP_ORIENTATION_TOL,
) -> DropReport:
    """Let just-placed objects fall onto their supports and come to rest (the release's "lift,
    drop, settle"), rejecting structures in which anything slides or topples."""
    placed = world.poses()
    per_check = max(1, round(0.1 / world.time_step_s))
    steps = round(duration_s / world.time_step_s)
    dp = dq = 0.0
    done = 0
    now = placed
    while done < steps:
        n = min(per_check, steps - done)
        world.step(n)
        done += n
        now = world.poses()
        p1, q1 = _max_motion(placed, now)
        dp, dq = max(dp, p1), max(dq, q1)
        if dp > position_tol_m or dq > orientation_tol:
            return DropReport(False, now, dp, dq)
    return DropReport(True, now, dp, dq)


def check_stability(
    world: World,
    settle_s: float = 0.25,
    hold_s: float = 1.0,
    check_every_s: float = 0.1,
    position_tol_m: float = STABLE_POSITION_TOL_M,
    orientation_tol: float = STABLE_ORIENTATION_TOL,
) -> StabilityReport:
    """Settle the world's objects from their current (spawned) poses and test that they stay.

    Stable ⇔ after ``settle_s`` no object is further than the tolerances from its spawned pose,
    and over a further ``hold_s`` (checked every ``check_every_s``) it stays within them of both
    its spawned and its settled pose. The check is also applied while settling, so a toppling
    scene is rejected as soon as an object has moved too far (blocks dropped 0.5 mm do not move
    2 mm and come back).
    """
    spawned = world.poses()
    per_check = max(1, round(check_every_s / world.time_step_s))
    settle_steps = round(settle_s / world.time_step_s)
    hold_steps = round(hold_s / world.time_step_s)
    settled: dict[int, Pose] | None = None
    sp = sq = hp = hq = 0.0
    done = 0
    while done < settle_steps + hold_steps:
        n = min(per_check, (settle_steps if settled is None else settle_steps + hold_steps) - done)
        world.step(n)
        done += n
        now = world.poses()
        p_sp, q_sp = _max_motion(spawned, now)
        sp, sq = max(sp, p_sp), max(sq, q_sp)
        if settled is not None:
            p_h, q_h = _max_motion(settled, now)
            hp, hq = max(hp, p_h), max(hq, q_h)
        if max(p_sp, hp) > position_tol_m or max(q_sp, hq) > orientation_tol:
            phase = "settling" if settled is None else "holding"
            reason = f"{phase}: an object moved {max(p_sp, hp) * 1000:.1f} mm / {max(q_sp, hq):.3f}"
            return StabilityReport(False, now, sp, sq, hp, hq, reason)
        if settled is None and done >= settle_steps:
            settled = now
    assert settled is not None
    return StabilityReport(True, settled, sp, sq, hp, hq)


def support_graph(world: World, window_steps: int = 12) -> list[tuple[int, int]]:
    """Ground-truth dependencies ``(a, b)`` — *a rests on b* — from contacts in the settled world.

    For every ordered pair the normal forces of contacts whose normal on b points up (z ≥
    ``SUPPORT_NORMAL_MIN_Z``) are summed and averaged over ``window_steps`` simulation steps
    (forces fluctuate step to step); the pair is a dependency when the mean carries at least
    ``SUPPORT_MIN_WEIGHT_SHARE`` of a's weight. The table is not a node.
    """
    cid = world.client_id
    ids = list(world.objects)
    body_to_object = world.body_to_object()
    force = {}
    for _ in range(window_steps):
        world.step(1)
        for oid in ids:
            body_a = world.objects[oid].body_id
            for c in p.getContactPoints(bodyA=body_a, physicsClientId=cid):
                body_b = c[2]
                if body_b not in body_to_object or body_b == body_a:
                    continue
                normal_on_b = c[7]
                if normal_on_b[2] >= SUPPORT_NORMAL_MIN_Z:
                    key = (oid, body_to_object[body_b])
                    force[key] = force.get(key, 0.0) + c[9]
    deps = []
    for (a, b), total in sorted(force.items()):
        mass_a = p.getDynamicsInfo(world.objects[a].body_id, -1, physicsClientId=cid)[0]
        weight_n = mass_a * abs(GRAVITY_M_S2)
        if total / window_steps >= SUPPORT_MIN_WEIGHT_SHARE * weight_n:
            deps.append((a, b))
    return deps


def topological_levels(ids: list[int], deps: list[tuple[int, int]]) -> dict[int, int]:
    """Level of each object: 0 on the table, else 1 + the highest level among its supports."""
    supports: dict[int, list[int]] = {i: [] for i in ids}
    for a, b in deps:
        supports[a].append(b)
    level: dict[int, int] = {}

    def visit(i: int, depth: int = 0) -> int:
        if depth > len(ids):
            raise ValueError("dependency cycle")
        if i not in level:
            level[i] = 0 if not supports[i] else 1 + max(visit(j, depth + 1) for j in supports[i])
        return level[i]

    for i in ids:
        visit(i)
    return level
