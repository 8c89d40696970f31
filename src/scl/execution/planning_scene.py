"""Collision checks for planned arm configurations, in a private PyBullet client.

The planning scene mirrors what the executor *believes* (object poses from the plan or from the
last observation, the arms' base poses): static copies of the objects, the table plane, one
shadow copy of every arm, and one shadow copy per arm of the object it holds. Checking a
configuration resets the shadow joints (never the simulated arm) and asks PyBullet for closest
points within a margin. Nothing here steps a simulation.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike, NDArray

from scl.core.geometry import Pose
from scl.robot.body import load_block
from scl.robot.ur5e_model import (
    ARM_JOINT_NAMES,
    SUCTION_BODY_LINK,
    SUCTION_CUP_LINK,
    UR5eSpec,
    forward_kinematics_tool,
    write_urdf,
)

FloatArray = NDArray[np.float64]

_HIDDEN = (50.0, 50.0, -20.0)


@dataclass(frozen=True)
class Margins:
    """Clearances (m) a configuration must keep.

    ``arm_object``: arm links (tool included) to objects; ``tool_table``: the cup and tube to the
    table; ``arm_table``: the other links to the table; ``held_object``: the held object to other
    objects; ``held_table``: the held object to the table; ``held_arm``: the held object to its
    own arm's links other than the cup and tube (a cup turned sideways can swing a long block
    into the wrist); ``arm_arm``: between two arms (and what they hold); ``held_touch``: how
    deep the held object may reach into a neighbour it is meant to touch at its goal (its
    ``held_touch_objects``: faces designed 0–1 mm apart; the slack of settled and estimated
    poses), more is an overlap.
    """

    arm_object: float = 0.004
    tool_table: float = 0.002
    arm_table: float = 0.01
    held_object: float = 0.004
    held_table: float = 0.002
    held_arm: float = 0.004
    arm_arm: float = 0.04
    held_touch: float = 0.0005


@dataclass(frozen=True)
class Held:
    """An object attached to an arm's tool: its class and ``T_tool_object`` (object frame)."""

    shape: str
    T_tool_object: FloatArray


class PlanningScene:
    """Shadow world for collision checks (see the module docstring)."""

    def __init__(self, spec: UR5eSpec, base_poses: Sequence[Pose]) -> None:
        self.spec = spec
        self.client_id = p.connect(p.DIRECT)
        cid = self.client_id
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        self.table_id = p.createMultiBody(0, plane, physicsClientId=cid)
        urdf = str(write_urdf(spec))
        self.base_poses = tuple(base_poses)
        self.T_world_base = [b.as_matrix() for b in self.base_poses]
        self.arm_ids: list[int] = []
        self.joint_indices: tuple[int, ...] = ()
        self.tool_links: set[int] = set()
        self.cup_links: set[int] = set()
        """The cup and its neck (part of ``tool_links``, without the tube)."""
        for base in self.base_poses:
            body = p.loadURDF(
                urdf,
                basePosition=base.position,
                baseOrientation=base.orientation,
                useFixedBase=True,
                flags=p.URDF_USE_IMPLICIT_CYLINDER,
                physicsClientId=cid,
            )
            self.arm_ids.append(body)
            names = {}
            for j in range(p.getNumJoints(body, physicsClientId=cid)):
                info = p.getJointInfo(body, j, physicsClientId=cid)
                names[info[1].decode()] = j
                if info[12].decode() in (SUCTION_BODY_LINK, SUCTION_CUP_LINK):
                    self.tool_links.add(j)
                if info[12].decode() == SUCTION_CUP_LINK:
                    self.cup_links.add(j)
            self.joint_indices = tuple(names[n] for n in ARM_JOINT_NAMES)
        self.object_bodies: dict[int, int] = {}
        self.object_shapes: dict[int, str] = {}
        self._T_object_com: dict[int, FloatArray] = {}
        self._centres_xy: dict[int, FloatArray] = {}  # the believed poses' origins (x, y)
        self._held_bodies: dict[tuple[int, str], int] = {}
        self._held_com: dict[str, FloatArray] = {}
        self.arm_q: list[FloatArray] = [np.zeros(6) for _ in self.arm_ids]
        self.held: list[Held | None] = [None for _ in self.arm_ids]
        self.occupied_bodies: list[int] = []
        """Fixed boxes of space the cameras see filled that no known block explains."""

    def close(self) -> None:
        if self.client_id >= 0:
            p.disconnect(physicsClientId=self.client_id)
            self.client_id = -1

    # ---------------------------------------------------------------- objects

    def _load(self, shape: str) -> tuple[int, FloatArray]:
        return load_block(self.client_id, shape, _HIDDEN)

    def _put(self, body: int, T_object_com: FloatArray, T_world_object: FloatArray) -> None:
        com = Pose.from_matrix(T_world_object @ T_object_com)
        p.resetBasePositionAndOrientation(
            body, com.position, com.orientation, physicsClientId=self.client_id
        )

    def sync_objects(self, shapes: Mapping[int, str], poses: Mapping[int, Pose]) -> None:
        """Make the scene's objects those of ``poses`` (object-frame poses, world)."""
        for oid, pose in poses.items():
            if oid not in self.object_bodies:
                body, T_oc = self._load(shapes[oid])
                self.object_bodies[oid] = body
                self.object_shapes[oid] = shapes[oid]
                self._T_object_com[oid] = T_oc
            self._put(self.object_bodies[oid], self._T_object_com[oid], pose.as_matrix())
            self._centres_xy[oid] = pose.position_array[:2].copy()
        for oid, body in self.object_bodies.items():
            if oid not in poses:
                self._centres_xy.pop(oid, None)
                p.resetBasePositionAndOrientation(
                    body, _HIDDEN, (0, 0, 0, 1), physicsClientId=self.client_id
                )

    def add_occupied(self, cell_m: float, columns: Sequence[tuple[float, float, float]]) -> None:
        """Add occupied columns (x, y, top z; ``cell_m`` square, from the table up): the arms
        and what they hold keep the object clearances to them."""
        cid = self.client_id
        for x, y, top in columns:
            half = [cell_m / 2, cell_m / 2, top / 2]
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            self.occupied_bodies.append(
                p.createMultiBody(0, shape, basePosition=[x, y, top / 2], physicsClientId=cid)
            )

    def move_object(self, oid: int, pose: Pose | None) -> None:
        """Move one object (``None``: take it out of the scene, e.g. while it is held)."""
        body = self.object_bodies[oid]
        if pose is None:
            p.resetBasePositionAndOrientation(
                body, _HIDDEN, (0, 0, 0, 1), physicsClientId=self.client_id
            )
        else:
            self._put(body, self._T_object_com[oid], pose.as_matrix())

    def beside_or_below(self, oid: int, distance_m: float) -> list[int]:
        """Objects of the scene within ``distance_m`` of object ``oid`` (at its scene pose)
        none of whose nearest points lies above it: what a vertical lift of ``oid`` moves away
        from, never into."""
        body = self.object_bodies[oid]
        out = []
        for other, obj in self.object_bodies.items():
            points = self._near(body, obj, distance_m) if other != oid else ()
            # pt[7]: the normal on ``other`` towards ``oid``; pointing down means ``other`` is
            # above it.
            if points and all(pt[7][2] > -0.5 for pt in points):
                out.append(other)
        return out

    def overlapping(self, shape: str, pose: Pose, depth_m: float = 0.0015) -> list[int]:
        """Objects of the scene that a ``shape`` at ``pose`` would penetrate by more than
        ``depth_m`` (touching neighbours and supports do not count)."""
        return [oid for oid, d in self._probe(shape, pose, 0.0).items() if d < -depth_m]

    def touching(
        self, shape: str, pose: Pose, gap_m: float, overlap_m: float, exclude: Iterable[int] = ()
    ) -> tuple[list[int], list[int]]:
        """The neighbours a ``shape`` at ``pose`` (a goal) touches — within ``gap_m`` of it,
        ``exclude`` left out — and, among them, those it overlaps by more than ``overlap_m``
        (a goal in a neighbour, not beside it)."""
        skip = set(exclude)
        near = {o: d for o, d in self._probe(shape, pose, gap_m).items() if o not in skip}
        touch = sorted(o for o, d in near.items() if d < gap_m)
        return touch, [o for o in touch if near[o] < -overlap_m]

    def away_from(
        self,
        shape: str,
        pose: Pose,
        objects: Iterable[int],
        gap_m: float,
        max_shift_m: float | None = None,
        iterations: int = 4,
    ) -> FloatArray:
        """The horizontal offset (world x, y; m) that moves a ``shape`` at ``pose`` until its
        faces beside ``objects`` are ``gap_m`` from theirs (zero where they are that far
        already; contacts above or below it do not count), at most ``max_shift_m`` long
        (default ``gap_m``)."""
        body = self._probe_body(shape)
        present = [o for o in objects if o in self.object_bodies]
        targets = [self.object_bodies[o] for o in present]
        limit = gap_m if max_shift_m is None else max(max_shift_m, gap_m)
        offset = np.zeros(2)
        try:
            if limit > gap_m and self._clearance(body, shape, pose, offset, targets, gap_m) < 0:
                # Reaching into a neighbour, where contact normals are not to be trusted: the
                # shortest way out along the block's own sides or away from the neighbours.
                centres = [self._centres_xy[o] for o in present if o in self._centres_xy]
                out = self._way_out(body, shape, pose, targets, centres, gap_m, limit)
                if out is not None:
                    return out
            for _ in range(iterations):
                T = pose.as_matrix()
                T[:2, 3] += offset
                self._put(body, self._held_com[shape], T)
                step = np.zeros(2)
                for obj in targets:
                    points = self._near(body, obj, gap_m)
                    if not points:
                        continue
                    nearest = min(points, key=lambda pt: pt[8])
                    # pt[7]: the normal on the neighbour, towards the shape.
                    side = np.asarray(nearest[7][:2], dtype=np.float64)
                    if np.linalg.norm(side) < 0.7:  # a support or a block above: not beside
                        continue
                    step += (gap_m - nearest[8]) * side / np.linalg.norm(side)
                if not np.any(step):
                    break
                offset = offset + step
                if np.linalg.norm(offset) > limit:
                    offset *= limit / np.linalg.norm(offset)
        finally:
            p.resetBasePositionAndOrientation(
                body, _HIDDEN, (0, 0, 0, 1), physicsClientId=self.client_id
            )
        return offset

    def lift_out_of(self, shape: str, pose: Pose, objects: Iterable[int], limit_m: float) -> float:
        """The least lift (m) that takes a ``shape`` at ``pose`` out of ``objects`` (blocks
        under it that it reaches into), touching them at most; ``0`` where it is clear already
        or where no lift of at most ``limit_m`` clears them."""
        body = self._probe_body(shape)
        targets = [self.object_bodies[o] for o in objects if o in self.object_bodies]
        if not targets:
            return 0.0

        def clear(dz_m: float) -> bool:
            lifted = Pose.from_arrays(
                pose.position_array + np.array([0.0, 0.0, dz_m]), pose.orientation
            )
            return self._clearance(body, shape, lifted, np.zeros(2), targets, 0.0) >= -1e-4

        try:
            if clear(0.0) or not clear(limit_m):
                return 0.0
            return _least(clear, limit_m)
        finally:
            p.resetBasePositionAndOrientation(
                body, _HIDDEN, (0, 0, 0, 1), physicsClientId=self.client_id
            )

    def _clearance(
        self,
        body: int,
        shape: str,
        pose: Pose,
        offset: FloatArray,
        targets: list[int],
        gap_m: float,
    ) -> float:
        """The least distance (m) of ``body`` (a ``shape`` at ``pose`` moved by ``offset``) to
        ``targets``, ``gap_m`` where all are farther; negative in a target (its depth there
        is not to be trusted)."""
        T = pose.as_matrix()
        T[:2, 3] += offset
        self._put(body, self._held_com[shape], T)
        return min((pt[8] for obj in targets for pt in self._near(body, obj, gap_m)), default=gap_m)

    def _way_out(
        self,
        body: int,
        shape: str,
        pose: Pose,
        targets: list[int],
        centres_xy: list[FloatArray],
        gap_m: float,
        limit_m: float,
    ) -> FloatArray | None:
        """The shortest horizontal offset, at most ``limit_m`` long, that puts ``body`` at least
        about ``gap_m`` from every target: searched along the shape's own horizontal axes and
        away from each target's centre (``centres_xy``: the believed poses' origins; ``None``
        where none is that short)."""
        R = pose.rotation_matrix
        axes = [R[:2, k] for k in range(3) if np.linalg.norm(R[:2, k]) >= 0.5]  # not upright
        directions = [s * a / np.linalg.norm(a) for a in axes for s in (1.0, -1.0)]
        centre = pose.position_array[:2]
        for other in centres_xy:
            away = centre - other
            if np.linalg.norm(away) > 1e-6:
                directions.append(away / np.linalg.norm(away))
        best: FloatArray | None = None
        for d in directions:

            def clear(s: float, d: FloatArray = d) -> bool:
                offset = s * d
                return self._clearance(body, shape, pose, offset, targets, gap_m) >= gap_m - 1e-4

            if not clear(limit_m):
                continue
            s = _least(clear, limit_m)
            if best is None or s < float(np.linalg.norm(best)):
                best = s * d
        return best

    def _probe_body(self, shape: str) -> int:
        """The body of class ``shape`` that :meth:`away_from` and :meth:`_probe` move around
        (loaded once per class, hidden between uses)."""
        key = (-1, shape)
        if key not in self._held_bodies:
            body, T_oc = self._load(shape)
            self._held_bodies[key] = body
            self._held_com[shape] = T_oc
        return self._held_bodies[key]

    def near_objects(self, shape: str, pose: Pose, distance_m: float) -> list[int]:
        """Objects of the scene that a ``shape`` at ``pose`` would come within ``distance_m``
        of (touching and penetrating ones included)."""
        return [oid for oid, d in self._probe(shape, pose, distance_m).items() if d < distance_m]

    def _probe(self, shape: str, pose: Pose, distance_m: float) -> dict[int, float]:
        """Signed distance (m, negative: penetration) from a ``shape`` at ``pose`` to each
        scene object within ``distance_m``."""
        body = self._probe_body(shape)
        self._put(body, self._held_com[shape], pose.as_matrix())
        out = {}
        try:
            for oid, obj in self.object_bodies.items():
                points = self._near(body, obj, distance_m)
                if points:
                    out[oid] = min(pt[8] for pt in points)
        finally:
            p.resetBasePositionAndOrientation(
                body, _HIDDEN, (0, 0, 0, 1), physicsClientId=self.client_id
            )
        return out

    # ---------------------------------------------------------------- arms

    def set_arm(self, arm: int, q_rad: ArrayLike, held: Held | None = None) -> None:
        """Where arm ``arm`` is (and what it holds) for checks of the *other* arm."""
        self.arm_q[arm] = np.asarray(q_rad, dtype=np.float64).copy()
        self.held[arm] = held
        self._pose_arm(arm, self.arm_q[arm], held)

    def _pose_arm(self, arm: int, q: FloatArray, held: Held | None) -> int | None:
        cid = self.client_id
        for joint, angle in zip(self.joint_indices, q, strict=True):
            p.resetJointState(self.arm_ids[arm], joint, float(angle), physicsClientId=cid)
        for (owner, _), body in self._held_bodies.items():
            if owner == arm:
                p.resetBasePositionAndOrientation(body, _HIDDEN, (0, 0, 0, 1), physicsClientId=cid)
        if held is None:
            return None
        key = (arm, held.shape)
        if key not in self._held_bodies:
            body, T_oc = self._load(held.shape)
            self._held_bodies[key] = body
            self._held_com[held.shape] = T_oc
        body = self._held_bodies[key]
        T_world_tool = self.T_world_base[arm] @ forward_kinematics_tool(q, self.spec)
        self._put(body, self._held_com[held.shape], T_world_tool @ held.T_tool_object)
        return body

    def tool_matrix(self, arm: int, q_rad: ArrayLike) -> FloatArray:
        return self.T_world_base[arm] @ forward_kinematics_tool(q_rad, self.spec)

    # ---------------------------------------------------------------- checks

    def _near(self, a: int, b: int, distance: float) -> list:
        return p.getClosestPoints(a, b, distance, physicsClientId=self.client_id)

    def check(
        self,
        arm: int,
        q_rad: ArrayLike,
        *,
        held: Held | None = None,
        ignore_objects: Iterable[int] = (),
        tool_ignore_objects: Iterable[int] = (),
        held_ignore_objects: Iterable[int] = (),
        held_touch_objects: Iterable[int] = (),
        margins: Margins | None = None,
        check_other_arms: bool = False,
    ) -> str | None:
        """``None`` when arm ``arm`` at ``q_rad`` (holding ``held``) keeps every margin, else
        a short reason. ``tool_ignore_objects``: objects the cup may touch (the one being
        gripped); ``held_ignore_objects``: objects the held one may touch (its supports, at a
        release pose); ``held_touch_objects``: objects the held one may touch but not overlap
        by more than ``margins.held_touch`` (the neighbours it is meant to touch at its goal,
        :meth:`touching`). Other arms are only checked with ``check_other_arms`` (at their
        :meth:`set_arm` configuration); moving arms are kept apart by the executor's
        time-indexed reservations instead."""
        m = margins if margins is not None else Margins()
        q = np.asarray(q_rad, dtype=np.float64)
        body = self.arm_ids[arm]
        held_body = self._pose_arm(arm, q, held)
        ignore = set(ignore_objects)
        tool_ignore = set(tool_ignore_objects)
        held_ignore = set(held_ignore_objects)
        held_touch = set(held_touch_objects)
        for pt in self._near(body, self.table_id, max(m.arm_table, m.tool_table)):
            link = pt[3]
            if link < 1:  # base and shoulder stand on the table
                continue
            limit = m.tool_table if link in self.tool_links else m.arm_table
            if pt[8] < limit:
                return f"arm link {link} near the table ({1000 * pt[8]:.1f} mm)"
        for oid, obj in self.object_bodies.items():
            if oid in ignore:
                continue
            for pt in self._near(body, obj, m.arm_object):
                if oid in tool_ignore and pt[3] in self.tool_links:
                    continue
                return f"arm link {pt[3]} hits object {oid} ({1000 * pt[8]:.1f} mm)"
            if held_body is None or oid in held_ignore:
                continue
            if oid in held_touch:
                depth = min((pt[8] for pt in self._near(held_body, obj, 0.0)), default=0.0)
                if depth < -m.held_touch:
                    return f"held object overlaps object {oid} ({-1000 * depth:.1f} mm)"
            elif self._near(held_body, obj, m.held_object):
                return f"held object hits object {oid}"
        for box in self.occupied_bodies:
            if self._near(body, box, m.arm_object):
                return "arm near space the cameras see occupied"
            if held_body is not None and self._near(held_body, box, m.held_object):
                return "held object near space the cameras see occupied"
        if held_body is not None:
            if self._near(held_body, self.table_id, m.held_table):
                return "held object hits the table"
            for pt in self._near(held_body, body, m.held_arm):
                if pt[4] not in self.tool_links:
                    return f"held object hits arm link {pt[4]}"
        if check_other_arms:
            for other, other_body in enumerate(self.arm_ids):
                if other == arm:
                    continue
                self._pose_arm(other, self.arm_q[other], self.held[other])
                mine = [body] + ([held_body] if held_body is not None else [])
                theirs = [other_body] + [
                    b for (owner, _), b in self._held_bodies.items() if owner == other
                ]
                for a in mine:
                    for b in theirs:
                        if self._near(a, b, m.arm_arm):
                            return f"too close to arm {other}"
        return None

    def only_cup_touches(self, arm: int, q_rad: ArrayLike, oid: int, distance_m: float) -> bool:
        """Whether, with arm ``arm`` at ``q_rad``, only its cup and neck come within
        ``distance_m`` of object ``oid`` (a push: the tube must stay off the object)."""
        body = self.arm_ids[arm]
        self._pose_arm(arm, np.asarray(q_rad, dtype=np.float64), None)
        points = self._near(body, self.object_bodies[oid], distance_m)
        return all(pt[3] in self.cup_links for pt in points)

    def arms_clear(
        self,
        q_by_arm: Mapping[int, ArrayLike],
        held_by_arm: Mapping[int, Held | None],
        margin_m: float,
    ) -> bool:
        """Whether the given arm configurations (and held objects) keep ``margin_m`` apart."""
        bodies: dict[int, list[int]] = {}
        for arm, q in q_by_arm.items():
            held_body = self._pose_arm(arm, np.asarray(q, dtype=np.float64), held_by_arm.get(arm))
            bodies[arm] = [self.arm_ids[arm]] + ([held_body] if held_body is not None else [])
        arms = sorted(bodies)
        for i, a in enumerate(arms):
            for b in arms[i + 1 :]:
                for x in bodies[a]:
                    for y in bodies[b]:
                        if self._near(x, y, margin_m):
                            return False
        return True


def _least(clear: Callable[[float], bool], limit: float, steps: int = 10) -> float:
    """The least ``s`` in ``(0, limit]`` with ``clear(s)``, to ``limit / 2**steps``, by
    bisection (``clear(limit)`` holds, and ``clear`` holds beyond wherever it holds)."""
    lo, hi = 0.0, limit
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if clear(mid) else (mid, hi)
    return hi
