"""A suction gripper on the arm's cup: grip what the cup touches, hold it with a force-limited
fixed constraint, and notice when the grip is lost.

Rules (what a real vacuum cup can and cannot do):

* :meth:`SuctionGripper.activate` grips only a body touching the cup's contact face — within
  ``touch_distance_m`` of the cup and within ``face_band_m`` of its face plane, so a body
  brushing the side of the cup does not count. Static bodies (the table, the floor, fixed-base
  robots), multi-link bodies (robots) and ``ignore_body_ids`` are never gripped. When several
  bodies qualify, the one whose contact is closest to the cup axis wins; all are reported.
* The object is held at the relative pose it had when suction came on (no snapping), by a
  fixed constraint whose force is capped at ``max_force_n`` (≈ a 20 mm cup at −60 kPa).
* :meth:`SuctionGripper.check_grip` reports a lost grip when the constraint is gone or the body
  has drifted from its attach pose; :meth:`SuctionGripper.drop` loses the grip on purpose
  (fault injection).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pybullet as p

from scl.core.geometry import Pose
from scl.sim.robot.arm import UR5eArm


@dataclass(frozen=True)
class SuctionConfig:
    """Physical limits and detection thresholds of the simulated suction gripper: the world
    side's model of the vacuum. The robot knows its cup by its geometry and rated holding force
    (:class:`scl.robot.ur5e_model.SuctionToolSpec`); the episode builds the cell's gripper with
    that force (:func:`scl.sim.episode.cell_for`)."""

    max_force_n: float = 20.0
    """Holding force cap: −60 kPa over a 20 mm cup is 18.8 N (blocks weigh 0.1–0.6 N)."""
    touch_distance_m: float = 0.001
    """A body counts as touching (for :meth:`SuctionGripper.activate`) when its surface is
    within this of the cup face (simulated contact has a little slack)."""
    contact_distance_m: float = 0.0002
    """:meth:`SuctionGripper.cup_in_contact` (the stop signal while descending) fires when a
    contact point is within this (negative: penetrating)."""
    face_band_m: float = 0.003
    """The touching point must lie within this of the cup's face plane (not its side)."""
    radial_margin_m: float = 0.002
    """…and within the cup radius plus this of the cup axis."""
    drift_position_m: float = 0.003
    drift_orientation_rad: float = 0.05
    """A held body further than these from its attach pose (relative to the tool) is lost."""
    require_seal: bool = True
    """Suction only holds when the cup's lip lies on one flat face of the chosen body (see
    :meth:`SuctionGripper.seal`): not on a ridge, a curved top, an edge or two bodies at once."""
    seal_rays: int = 8
    seal_ring_fraction: float = 0.8
    """The lip is probed at ``seal_rays`` points on a ring of this fraction of the cup radius,
    on the cup face."""
    seal_max_gap_m: float = 0.0015
    """…each must be within this of the chosen body's surface (a leak otherwise)…"""
    seal_max_normal_angle_rad: float = 0.175
    """…with the surface normal within this (10°) of the cup axis."""


@dataclass(frozen=True)
class ContactCandidate:
    """A body touching the cup face."""

    body_id: int
    link_index: int
    distance_m: float
    """Signed surface distance (negative: penetration)."""
    radial_offset_m: float
    """Distance of the touching point from the cup axis."""


@dataclass(frozen=True)
class ActivationResult:
    """Outcome of switching suction on."""

    success: bool
    body_id: int | None
    reason: str
    candidates: tuple[ContactCandidate, ...]


@dataclass(frozen=True)
class GripStatus:
    """Outcome of a grip check."""

    holding: bool
    body_id: int | None
    lost: bool
    """True when a grip held until now was found lost by this check."""
    reason: str
    drift_position_m: float = 0.0
    drift_orientation_rad: float = 0.0


class SuctionGripper:
    """Suction on ``arm``'s cup link, in PyBullet client ``client_id``."""

    def __init__(
        self,
        client_id: int,
        arm: UR5eArm,
        config: SuctionConfig | None = None,
        ignore_body_ids: tuple[int, ...] = (),
    ) -> None:
        self.client_id = client_id
        self.arm = arm
        self.config = config if config is not None else SuctionConfig()
        self.ignore_body_ids = set(ignore_body_ids)
        self._constraint_id: int | None = None
        self._body_id: int | None = None
        self._T_tool_object: Pose | None = None
        self._dropped_on_purpose = False
        self._probe_shape: int | None = None

    # ---------------------------------------------------------------- queries

    def holding(self) -> bool:
        """Whether suction is on with a body attached (as last known; see :meth:`check_grip`)."""
        return self._body_id is not None

    def held_body(self) -> int | None:
        return self._body_id

    @property
    def T_tool_object(self) -> Pose | None:
        """Pose of the held body's base (PyBullet's base frame) in the tool frame, as attached."""
        return self._T_tool_object

    def _body_pose(self, body_id: int) -> Pose:
        position, orientation = p.getBasePositionAndOrientation(
            body_id, physicsClientId=self.client_id
        )
        return Pose.from_arrays(position, orientation)

    def _grippable(self, body_id: int) -> bool:
        if body_id == self.arm.body_id or body_id in self.ignore_body_ids:
            return False
        if p.getNumJoints(body_id, physicsClientId=self.client_id) > 0:
            return False
        mass = p.getDynamicsInfo(body_id, -1, physicsClientId=self.client_id)[0]
        return mass > 0.0

    def touching(self) -> list[ContactCandidate]:
        """Grippable bodies touching the cup face now (fresh distance queries, best first)."""
        cfg = self.config
        tool = self.arm.tool_pose()
        T_tool_world = tool.inverse()
        cup_radius = self.arm.spec.tool.cup_radius_m
        found: dict[int, ContactCandidate] = {}
        for i in range(p.getNumBodies(physicsClientId=self.client_id)):
            body = p.getBodyUniqueId(i, physicsClientId=self.client_id)
            if not self._grippable(body):
                continue
            points = p.getClosestPoints(
                self.arm.body_id,
                body,
                cfg.touch_distance_m,
                linkIndexA=self.arm.cup_link,
                physicsClientId=self.client_id,
            )
            for point in points:
                on_cup, on_body = T_tool_world.transform_points(np.array([point[5], point[6]]))
                if on_cup[2] < -cfg.face_band_m:
                    continue
                radial = float(np.hypot(on_body[0], on_body[1]))
                if radial > cup_radius + cfg.radial_margin_m:
                    continue
                candidate = ContactCandidate(body, int(point[4]), float(point[8]), radial)
                best = found.get(body)
                if best is None or radial < best.radial_offset_m:
                    found[body] = candidate
        on_axis = self._body_on_axis(tool)
        if on_axis in found:
            found[on_axis] = replace(found[on_axis], radial_offset_m=0.0)
        return sorted(found.values(), key=lambda c: (c.radial_offset_m, c.distance_m))

    def _body_on_axis(self, tool: Pose) -> int | None:
        """The body the cup axis meets just beyond the cup face (short ray tests). A ray starting
        inside the cup reports the cup itself, so the rays start on the face plane and a hair
        outside it."""
        axis = tool.rotation_matrix[:, 2]
        reach = self.config.touch_distance_m + 0.002
        starts = [tool.position_array + offset * axis for offset in (0.0, 3e-4)]
        ends = [start + reach * axis for start in starts]
        hits = p.rayTestBatch(
            [v.tolist() for v in starts], [v.tolist() for v in ends], physicsClientId=self.client_id
        )
        for hit in hits:
            if hit[0] >= 0 and hit[0] != self.arm.body_id:
                return int(hit[0])
        return None

    def seal(self, body_id: int) -> tuple[bool, str]:
        """Would the cup seal on ``body_id``? Every probe point on a ring just inside the cup's
        lip must lie within ``seal_max_gap_m`` of that body's surface (or in it: the cup pressed
        in), with the surface normal there within ``seal_max_normal_angle_rad`` of the cup axis:
        a flat face under the whole lip. Probes are tiny spheres queried against the body alone
        (shape-to-body closest points), so the cup itself and other bodies never interfere."""
        cfg = self.config
        cid = self.client_id
        if self._probe_shape is None:
            self._probe_shape = p.createCollisionShape(
                p.GEOM_SPHERE, radius=1e-4, physicsClientId=cid
            )
        tool = self.arm.tool_pose()
        R = tool.rotation_matrix
        x_axis, y_axis, axis = R[:, 0], R[:, 1], R[:, 2]
        radius = cfg.seal_ring_fraction * self.arm.spec.tool.cup_radius_m
        cos_limit = float(np.cos(cfg.seal_max_normal_angle_rad))
        for k in range(cfg.seal_rays):
            angle = 2.0 * np.pi * k / cfg.seal_rays
            point = (
                tool.position_array
                + radius * (np.cos(angle) * x_axis + np.sin(angle) * y_axis)
                + 3e-4 * axis
            )
            found = p.getClosestPoints(
                bodyA=body_id,
                bodyB=-1,
                distance=cfg.seal_max_gap_m,
                collisionShapeB=self._probe_shape,
                collisionShapePositionB=point.tolist(),
                physicsClientId=cid,
            )
            if not found:
                return False, f"lip point {k} is off the face (leak)"
            best = min(found, key=lambda c: c[8])
            # On or in the body (the cup pressed in): the lip is on it. Further out, the
            # surface it faces must be square to the cup axis. (On the seam between two convex
            # pieces of a compound body the closest feature is a piece's side, hence the band.)
            if best[8] > 5e-4 and float(np.asarray(best[7]) @ axis) < cos_limit:
                return False, f"lip point {k} on a surface tilted from the cup axis"
        return True, "sealed"

    def cup_in_contact(self) -> bool:
        """Cheap per-step test (last step's contact manifold): does anything at all — a block,
        the table, a robot — touch the cup or the suction tube? Meant as a stop condition."""
        for link in (self.arm.cup_link, self.arm.suction_body_link):
            for point in p.getContactPoints(
                bodyA=self.arm.body_id, linkIndexA=link, physicsClientId=self.client_id
            ):
                if point[2] != self.arm.body_id and point[8] <= self.config.contact_distance_m:
                    return True
        return False

    def held_body_in_contact(self) -> bool:
        """Does the held body touch anything other than the robot (last step's contacts)?"""
        if self._body_id is None:
            return False
        for point in p.getContactPoints(bodyA=self._body_id, physicsClientId=self.client_id):
            if point[2] != self.arm.body_id and point[8] <= self.config.contact_distance_m:
                return True
        return False

    def held_body_load_n(self) -> float:
        """The upward force (N) on the held body from what it touches (last step's contacts:
        the vertical part of their normal forces), as a wrist force/torque sensor reads the
        weight taken off the cup when the block sets down. A neighbour it only slides past
        beside it pushes sideways and adds nothing."""
        if self._body_id is None:
            return 0.0
        load = 0.0
        for point in p.getContactPoints(bodyA=self._body_id, physicsClientId=self.client_id):
            if point[2] != self.arm.body_id and point[8] <= self.config.contact_distance_m:
                # point[7]: the normal on the other body, towards the held one; point[9]: the
                # normal force (N).
                load += float(point[9]) * float(point[7][2])
        return load

    # ---------------------------------------------------------------- actions

    def activate(self) -> ActivationResult:
        """Switch suction on: attach the best body touching the cup face, at its current pose
        relative to the tool. Already holding: reports success with the held body."""
        if self._body_id is not None:
            return ActivationResult(True, self._body_id, "already holding", ())
        candidates = tuple(self.touching())
        if not candidates:
            return ActivationResult(False, None, "nothing grippable touches the cup", ())
        chosen = candidates[0]
        if self.config.require_seal:
            sealed, why = self.seal(chosen.body_id)
            if not sealed:
                return ActivationResult(
                    False, None, f"no seal on body {chosen.body_id}: {why}", candidates
                )
        cid = self.client_id
        tool_com = p.getLinkState(
            self.arm.body_id, self.arm.cup_link, computeForwardKinematics=True, physicsClientId=cid
        )
        T_world_cupcom = Pose.from_arrays(tool_com[0], tool_com[1])
        T_world_body = self._body_pose(chosen.body_id)
        T_cupcom_body = T_world_cupcom.inverse().compose(T_world_body)
        # A sleeping body (World(sleeping=True)) would ignore the constraint until touched.
        p.changeDynamics(
            chosen.body_id, -1, activationState=p.ACTIVATION_STATE_WAKE_UP, physicsClientId=cid
        )
        self._constraint_id = p.createConstraint(
            parentBodyUniqueId=self.arm.body_id,
            parentLinkIndex=self.arm.cup_link,
            childBodyUniqueId=chosen.body_id,
            childLinkIndex=-1,
            jointType=p.JOINT_FIXED,
            jointAxis=[0.0, 0.0, 0.0],
            parentFramePosition=T_cupcom_body.position,
            childFramePosition=[0.0, 0.0, 0.0],
            parentFrameOrientation=T_cupcom_body.orientation,
            childFrameOrientation=[0.0, 0.0, 0.0, 1.0],
            physicsClientId=cid,
        )
        p.changeConstraint(
            self._constraint_id, maxForce=self.config.max_force_n, physicsClientId=cid
        )
        self._set_cup_collision(chosen.body_id, enabled=False)
        self._body_id = chosen.body_id
        self._T_tool_object = self.arm.tool_pose().inverse().compose(T_world_body)
        self._dropped_on_purpose = False
        others = "" if len(candidates) == 1 else f" ({len(candidates) - 1} other body touching)"
        return ActivationResult(True, chosen.body_id, f"attached{others}", candidates)

    def release(self) -> bool:
        """Switch suction off; ``True`` when a body was released."""
        had_body = self._body_id is not None
        self._detach()
        return had_body

    def drop(self) -> None:
        """Fault injection: the vacuum fails. The constraint vanishes but the gripper's own state
        is left as it was, so only :meth:`check_grip` can notice."""
        if self._constraint_id is not None and self._constraint_exists(self._constraint_id):
            p.removeConstraint(self._constraint_id, physicsClientId=self.client_id)
        self._dropped_on_purpose = True

    def check_grip(self) -> GripStatus:
        """Is the held body still held? A lost grip (constraint gone, or the body drifted more
        than the thresholds from its attach pose) is reported once, and suction is switched off."""
        if self._body_id is None:
            return GripStatus(False, None, False, "not holding")
        body = self._body_id
        if self._constraint_id is None or not self._constraint_exists(self._constraint_id):
            reason = "constraint gone" + (
                " (dropped on purpose)" if self._dropped_on_purpose else ""
            )
            self._detach()
            return GripStatus(False, body, True, reason)
        assert self._T_tool_object is not None
        dp, dr = self._drift(body)
        if dp > self.config.drift_position_m or dr > self.config.drift_orientation_rad:
            self._detach()
            return GripStatus(
                False, body, True, f"body drifted {1000 * dp:.1f} mm / {dr:.3f} rad", dp, dr
            )
        return GripStatus(True, body, False, "holding", dp, dr)

    # ---------------------------------------------------------------- internals

    def _drift(self, body: int) -> tuple[float, float]:
        """(m, rad) of the held body from its attach pose relative to the tool, with PyBullet's
        own transform helpers (this runs every few simulation steps while carrying)."""
        cid = self.client_id
        state = p.getLinkState(
            self.arm.body_id, self.arm.tool_link, computeForwardKinematics=True, physicsClientId=cid
        )
        inv_pos, inv_orn = p.invertTransform(state[4], state[5])
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        rel_pos, rel_orn = p.multiplyTransforms(inv_pos, inv_orn, pos, orn)
        ref = self._T_tool_object
        assert ref is not None
        dp = math.dist(rel_pos, ref.position)
        dot = abs(sum(a * b for a, b in zip(rel_orn, ref.orientation, strict=True)))
        dr = 2.0 * math.acos(min(1.0, dot))
        return dp, dr

    def _constraint_exists(self, constraint_id: int) -> bool:
        cid = self.client_id
        return any(
            p.getConstraintUniqueId(i, physicsClientId=cid) == constraint_id
            for i in range(p.getNumConstraints(physicsClientId=cid))
        )

    def _set_cup_collision(self, body_id: int, *, enabled: bool) -> None:
        for link in (self.arm.cup_link, self.arm.suction_body_link):
            p.setCollisionFilterPair(
                self.arm.body_id,
                body_id,
                link,
                -1,
                enableCollision=int(enabled),
                physicsClientId=self.client_id,
            )

    def _detach(self) -> None:
        if self._constraint_id is not None and self._constraint_exists(self._constraint_id):
            p.removeConstraint(self._constraint_id, physicsClientId=self.client_id)
        if self._body_id is not None:
            self._set_cup_collision(self._body_id, enabled=True)
        self._constraint_id = None
        self._body_id = None
        self._T_tool_object = None
