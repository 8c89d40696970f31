"""One *leg*: pick an object by one cup site and put it down at one pose, planned before motion.

A leg is solved into the key arm configurations (above the pick, pre-grasp, grasp, above the
place, release, retreat) by closed-form IK, each seeded by the previous one so the arm stays on
one IK branch, and every configuration — and, for the chosen leg, every sampled configuration
of every motion between them — is checked for collisions in the :class:`PlanningScene`, with the
held object attached to the tool.

Motion pattern (heights are the tool tip's): rise to the transport height, joint move to above
the pre-grasp, straight down to the pre-grasp (``pre_grasp_m`` out along the face normal), a
straight approach along the normal until the cup touches, suction, a vertical lift to the
transport height, a joint move to above the release, a vertical descent to ``slow_zone_m``
above the release (``release_height_m`` above the goal; stopping early when the held object
touches something), a slow force-limited final descent that stops when the block sets down
(the wrist reads an upward force) or ``place_overshoot_m`` below the goal, release, a straight
retreat back along the cup axis, and a vertical rise.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from scl.core.geometry import Pose
from scl.execution.grasps import CupSite
from scl.execution.hardware import Arm
from scl.execution.motion import Trajectory, joint_trajectory, linear_trajectory
from scl.execution.planning_scene import Held, Margins, PlanningScene
from scl.objects.catalog import get_class
from scl.robot.model import UR5eModel
from scl.robot.ur5e_model import dh_frames

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LegConfig:
    """Distances, speeds and check densities of legs."""

    pre_grasp_m: float = 0.03
    slow_zone_m: float = 0.012
    overshoot_m: float = 0.008
    release_height_m: float = 0.003
    """The planned release: the held object this far above its goal (where the checks put it;
    the force-limited final descent goes on from there until the block sets down)."""
    place_overshoot_m: float = 0.004
    """The final descent of a place ends this far below the goal unless the block sets down
    first (``place_stop_load_n``): it stops on the contact, wherever its supports stand."""
    place_stop_load_n: float = 0.05
    """The final descent stops when what the held block touches pushes it up this hard (the
    wrist's force reading, :meth:`~scl.execution.hardware.Vacuum.held_body_load_n`); a
    neighbour it slides past beside it does not stop it."""
    retreat_m: float = 0.03
    transport_clearance_m: float = 0.03
    """The held object's lowest possible point stays this far above everything while moving
    at the transport height."""
    min_hover_above_m: float = 0.05
    local_radius_m: float = 0.15
    """Objects within this of a pick or place set its local hover height."""
    joint_speed_rad_s: float = 1.5
    descend_speed_m_s: float = 0.25
    contact_speed_m_s: float = 0.03
    lift_speed_m_s: float = 0.25
    slide_rise_m: float = 0.015
    """A sliding lift (``LegPlan.lift_slide_m``) raises the held object this much before it
    moves sideways."""
    slide_free_m: float = 0.008
    """The first this much of a slide may stay within the margins of the neighbours beside the
    held object, as its straight rise does (a slide towards one ends in it and is refused)."""
    check_every_steps: int = 8
    """Collision-check every this many trajectory samples (8 steps ≈ 1/30 s)."""
    max_face_down_z: float = -0.05
    """A cup site whose outward normal points further down than this (z) cannot be reached."""


@dataclass(frozen=True)
class Leg:
    """What one pick-and-place of one object should do (object-frame poses, world)."""

    object_id: int
    shape: str
    site: CupSite
    psi_rad: float
    pick_pose: Pose
    place_pose: Pose
    to_table: bool
    """An intermediate placement on the table (a re-grasp), not the object's goal."""
    supports: tuple[int, ...] = ()
    """Objects the placed object will rest on (the table is implied by ``to_table`` or by
    ``place_pose`` being low)."""

    @property
    def T_object_tool(self) -> FloatArray:
        return self.site.T_object_tool(self.psi_rad)


@dataclass(frozen=True)
class Heights:
    """Tops of the objects the arm may pass over: ``(x, y, top z)`` per object (m)."""

    tops: tuple[tuple[float, float, float], ...]

    @staticmethod
    def of(shapes, poses) -> Heights:
        out = []
        for oid, pose in poses.items():
            out.append((pose.position[0], pose.position[1], object_top_z(shapes[oid], pose)))
        return Heights(tuple(out))

    def highest(self) -> float:
        return max((t[2] for t in self.tops), default=0.0)

    def near(self, xy, radius_m: float) -> float:
        """Highest top within ``radius_m`` (horizontally) of ``xy``."""
        best = 0.0
        for x, y, top in self.tops:
            if math.hypot(x - xy[0], y - xy[1]) <= radius_m:
                best = max(best, top)
        return best


@dataclass
class LegPlan:
    """A leg with its key configurations solved and checked.

    ``hover_pick_z_m`` / ``hover_place_z_m``: the tool-tip heights of the moves above the pick
    and above the place (local heights: only what stands near each end must be cleared; the
    transport between them is collision-checked)."""

    leg: Leg
    hover_pick_z_m: float
    hover_place_z_m: float
    tool_above_pick: Pose
    tool_pre: Pose
    tool_grasp: Pose
    tool_above_place: Pose
    tool_release: Pose
    q_above_pick: FloatArray
    q_pre: FloatArray
    q_grasp: FloatArray
    q_above_place: FloatArray
    q_release: FloatArray
    cost: float
    fully_checked: bool = False
    lift_slide_m: FloatArray | None = None
    """Horizontal offset (world x, y) of a sliding lift: the held object rises
    ``LegConfig.slide_rise_m``, moves this far sideways, then rises to the hover height (a
    block standing partly under an overhang); ``None``: straight up."""


def _translated(pose: Pose, offset: FloatArray) -> Pose:
    return Pose.from_arrays(pose.position_array + offset, pose.orientation_array)


def _at_height(pose: Pose, z_m: float) -> Pose:
    position = pose.position_array.copy()
    position[2] = z_m
    return Pose.from_arrays(position, pose.orientation_array)


def lift_waypoints(
    tool_grasp: Pose, hover_z_m: float, slide_xy_m: FloatArray | None, cfg: LegConfig
) -> list[Pose]:
    """The tool poses a lift passes through after the grasp at ``tool_grasp``: straight up to
    ``hover_z_m``; or, with a slide, up ``cfg.slide_rise_m``, sideways by ``slide_xy_m`` (its
    first ``cfg.slide_free_m`` a waypoint of its own), then up. The neighbours beside the held
    object are ignored up to the second waypoint (:func:`check_leg_paths`)."""
    if slide_xy_m is None:
        return [_at_height(tool_grasp, hover_z_m)]
    slide = np.array([slide_xy_m[0], slide_xy_m[1], 0.0])
    risen = _translated(tool_grasp, np.array([0.0, 0.0, cfg.slide_rise_m]))
    free = _translated(risen, slide * min(1.0, cfg.slide_free_m / np.linalg.norm(slide)))
    slid = _translated(risen, slide)
    return [risen, free, slid, _at_height(slid, hover_z_m)]


def held_radius_m(shape: str, T_object_tool: FloatArray) -> float:
    """Largest distance from the tool tip to any point of the object (its reach below the tip
    in any orientation)."""
    vertices = get_class(shape).mesh.vertices
    tip_in_object = T_object_tool[:3, 3]
    return float(np.max(np.linalg.norm(vertices - tip_in_object, axis=1)))


def object_top_z(shape: str, pose: Pose) -> float:
    """Highest world z of an object at ``pose``."""
    vertices = get_class(shape).mesh.vertices
    return float(np.max(pose.transform_points(vertices)[:, 2]))


def upright(arm: Arm | UR5eModel):
    """IK filter: elbow above the shoulder and the wrist well above the table (the closed-form
    IK's nearest-to-seed answer can otherwise be an elbow-down pose under the table)."""
    T_world_base = arm.T_world_base

    def accept(q: FloatArray) -> bool:
        z = [float((T_world_base @ f)[2, 3]) for f in dh_frames(q, arm.spec)]
        return z[2] >= z[1] - 0.02 and min(z[3], z[4], z[5]) >= 0.04

    return accept


def retreat_pose(tool_release: Pose, distance_m: float) -> Pose:
    """The tool moved back along its own axis (away from the released face)."""
    back = -tool_release.rotation_matrix[:, 2]
    return _translated(tool_release, back * distance_m)


MAX_LINE_JUMP_RAD = 1.2
"""Key configurations joined by a short straight tool line differ by less than this in every
joint; more is another IK branch (the line would swing the arm through a singularity)."""


SAME_BRANCH_RAD = 0.5
"""A configuration solved again for a corrected pose is on the planned IK branch when no joint
moved farther than this (an in-hand correction of millimetres moves the joints by hundredths of
a radian; another branch differs by more than a radian)."""


def other_branch(q_rad: FloatArray, q_planned_rad: FloatArray) -> bool:
    """Whether ``q_rad`` left the IK branch of ``q_planned_rad`` (:data:`SAME_BRANCH_RAD`)."""
    return float(np.max(np.abs(np.asarray(q_rad) - np.asarray(q_planned_rad)))) > SAME_BRANCH_RAD


JOINT_LIMIT_MARGIN_RAD = 0.3
"""A planned configuration keeps its joints this far inside their limits where a whole turn
of the joint allows it (the same arm, the joint turned by 2π): the straight lines of a leg,
and a release solved again for an in-hand correction, move the joints a little on from the
plan, and a joint at its limit cannot follow on that branch."""


def away_from_limits(q_rad: FloatArray, lower_rad: FloatArray, upper_rad: FloatArray) -> FloatArray:
    """``q_rad`` with every joint within :data:`JOINT_LIMIT_MARGIN_RAD` of a limit turned a
    whole turn inwards, where that stays inside the other limit by the margin."""
    q = np.array(q_rad, dtype=np.float64)
    margin, turn = JOINT_LIMIT_MARGIN_RAD, 2.0 * math.pi
    low = (q - lower_rad < margin) & (q + turn <= upper_rad - margin)
    high = (upper_rad - q < margin) & (q - turn >= lower_rad + margin)
    q[low] += turn
    q[high] -= turn
    return q


def _branch_chains(
    arm: Arm,
    accept,
    seed_rad: FloatArray,
    stages: tuple[tuple[str, Pose], ...],
) -> Iterator[list[FloatArray] | str]:
    """Configurations for ``stages`` (name, tool pose), each chain on one IK branch: for every
    accepted solution of the first, most constrained pose (nearest to ``seed_rad`` first; a
    joint at a limit turned a whole turn inwards, :func:`away_from_limits`), the nearest
    solutions of the next poses, or why that branch has none. At least one item."""
    first, *rest = stages
    found = False
    for q0 in arm.ik_solutions(first[1], seed_rad, accept=accept):
        found = True
        chain = [away_from_limits(q0, arm.spec.lower_array, arm.spec.upper_array)]
        why = None
        for name, pose in rest:
            q = arm.solve_ik(pose, chain[-1], accept=accept)
            if q is None:
                why = f"{name}: no IK solution"
                break
            if float(np.max(np.abs(q - chain[-1]))) > MAX_LINE_JUMP_RAD:
                why = f"{name}: IK branch change on a short straight line"
                break
            chain.append(q)
        yield chain if why is None else why
    if not found:
        yield f"{first[0]}: no IK solution"


def _first_clear_chain(chains: Iterator[list[FloatArray] | str], check) -> list[FloatArray] | str:
    """The first chain ``check`` passes (``check(chain)`` → ``None`` or a reason), else the
    first reason met."""
    first_reason = None
    for chain in chains:
        reason = chain if isinstance(chain, str) else check(chain)
        if reason is None:
            return chain
        first_reason = first_reason or reason
    return first_reason or "no IK solution"


def _check_pick_configs(
    scene: PlanningScene,
    arm_index: int,
    object_id: int,
    pick_pose: Pose,
    margins: Margins,
    configs: tuple[tuple[str, FloatArray], ...],
) -> str | None:
    """Check named configurations of a pick with the object at ``pick_pose`` (the cup may touch
    it at the ``"grasp"``); ``None`` when all keep the margins, else the first reason."""
    scene.move_object(object_id, pick_pose)
    for name, q in configs:
        extra = {"tool_ignore_objects": (object_id,)} if name == "grasp" else {}
        reason = scene.check(arm_index, q, margins=margins, **extra)
        if reason is not None:
            return f"{name}: {reason}"
    return None


def grasp_is_clear(
    arm: Arm,
    arm_index: int,
    scene: PlanningScene,
    q_seed_rad: FloatArray,
    object_id: int,
    pick_pose: Pose,
    T_object_tool: FloatArray,
    cfg: LegConfig,
    margins: Margins,
) -> bool:
    """Whether some IK branch holds the cup at the grasp and, on the same branch, at the
    pre-grasp, both keeping the margins to the table and the neighbours: the key
    configurations :func:`solve_leg` checks first, without hover poses or the place (a cheap
    filter for the route search)."""
    tool_grasp = Pose.from_matrix(pick_pose.as_matrix() @ T_object_tool)
    tool_pre = _translated(tool_grasp, -tool_grasp.rotation_matrix[:, 2] * cfg.pre_grasp_m)

    def check(chain: list[FloatArray]) -> str | None:
        q_grasp, q_pre = chain
        configs = (("pre-grasp", q_pre), ("grasp", q_grasp))
        return _check_pick_configs(scene, arm_index, object_id, pick_pose, margins, configs)

    stages = (("grasp", tool_grasp), ("pre-grasp", tool_pre))
    chains = _branch_chains(arm, upright(arm), q_seed_rad, stages)
    return not isinstance(_first_clear_chain(chains, check), str)


def release_margins_of(margins: Margins, cfg: LegConfig) -> Margins:
    """``margins`` at a release, where the held object hangs ``release_height_m`` above its
    supports and the table: its own clearances shrink to half of that."""
    return replace(
        margins,
        held_object=min(margins.held_object, 0.5 * cfg.release_height_m),
        held_table=min(margins.held_table, 0.5 * cfg.release_height_m),
    )


def goal_contacts(
    scene: PlanningScene, leg: Leg, margins: Margins, cfg: LegConfig
) -> tuple[int, ...] | str:
    """The neighbours the object of ``leg`` is meant to touch at its goal: those nearer to it
    there than the release's clearance (faces designed 0–1 mm apart), its supports left out;
    the checks of its release and its descent let it touch them but not overlap them by more
    than ``margins.held_touch``. A reason when the goal itself overlaps one by more (a goal in
    a neighbour, not beside it). The scene's objects as they stand (the held one excluded)."""
    gap = release_margins_of(margins, cfg).held_object
    exclude = (leg.object_id, *leg.supports)
    touch, overlap = scene.touching(leg.shape, leg.place_pose, gap, margins.held_touch, exclude)
    if overlap:
        return f"the goal overlaps object {overlap[0]}"
    return tuple(touch)


def solve_leg(
    arm: Arm,
    arm_index: int,
    scene: PlanningScene,
    q_start_rad: FloatArray,
    leg: Leg,
    heights: Heights,
    cfg: LegConfig,
    margins: Margins | None = None,
    local: bool = True,
) -> LegPlan | str:
    """Key configurations of ``leg`` from ``q_start_rad``, checked at those configurations
    only (see :func:`check_leg_paths` for the motions between them). ``heights``: the tops of
    everything the arm may pass over; with ``local`` the hover heights only clear what stands
    within ``local_radius_m`` of each end, else everything."""
    T_ot = leg.T_object_tool
    tool_grasp = Pose.from_matrix(leg.pick_pose.as_matrix() @ T_ot)
    normal_pick = -tool_grasp.rotation_matrix[:, 2]
    if normal_pick[2] < cfg.max_face_down_z:
        return "pick face points down"
    release_goal = _translated(leg.place_pose, np.array([0.0, 0.0, cfg.release_height_m]))
    tool_release = Pose.from_matrix(release_goal.as_matrix() @ T_ot)
    normal_place = -tool_release.rotation_matrix[:, 2]
    if normal_place[2] < cfg.max_face_down_z:
        return "place face points down"
    tool_pre = _translated(tool_grasp, normal_pick * cfg.pre_grasp_m)
    reach = held_radius_m(leg.shape, T_ot)
    if local:
        top_pick = heights.near(tool_pre.position, cfg.local_radius_m)
        top_place = heights.near(tool_release.position, cfg.local_radius_m)
    else:
        top_pick = top_place = heights.highest()
    hover_pick = max(
        top_pick + reach + cfg.transport_clearance_m,
        tool_pre.position[2] + cfg.min_hover_above_m,
    )
    hover_place = max(
        top_place + reach + cfg.transport_clearance_m,
        tool_release.position[2] + cfg.min_hover_above_m,
    )
    tool_above_pick = _at_height(tool_pre, hover_pick)
    tool_above_place = _at_height(tool_release, hover_place)
    m = margins if margins is not None else Margins()
    oid = leg.object_id
    held = Held(leg.shape, np.linalg.inv(T_ot))
    release_margins = release_margins_of(m, cfg)
    touching = goal_contacts(scene, leg, m, cfg)
    if isinstance(touching, str):
        return f"release: {touching}"

    def check_pick(chain: list[FloatArray]) -> str | None:
        q_grasp, q_pre, q_ap = chain
        configs = (("above the pick", q_ap), ("pre-grasp", q_pre), ("grasp", q_grasp))
        return _check_pick_configs(scene, arm_index, oid, leg.pick_pose, m, configs)

    def check_place(chain: list[FloatArray]) -> str | None:
        q_rel, q_aplace = chain
        scene.move_object(oid, None)
        try:
            reason = scene.check(arm_index, q_aplace, held=held, margins=m)
            if reason is not None:
                return f"above the place: {reason}"
            reason = scene.check(
                arm_index,
                q_rel,
                held=held,
                margins=release_margins,
                held_ignore_objects=leg.supports,
                held_touch_objects=touching,
            )
            if reason is not None:
                return f"release: {reason}"
            scene.move_object(oid, leg.place_pose)
            q_back = arm.solve_ik(retreat_pose(tool_release, cfg.retreat_m), q_rel, accept=ok)
            if q_back is None:
                return "retreat: no IK solution"
            reason = scene.check(arm_index, q_back, margins=m, tool_ignore_objects=(oid,))
            return None if reason is None else f"retreat: {reason}"
        finally:
            scene.move_object(oid, leg.pick_pose)

    ok = upright(arm)
    pick_stages = (
        ("grasp", tool_grasp),
        ("pre-grasp", tool_pre),
        ("above the pick", tool_above_pick),
    )
    pick = _first_clear_chain(_branch_chains(arm, ok, q_start_rad, pick_stages), check_pick)
    if isinstance(pick, str):
        return pick
    q_grasp, q_pre, q_ap = pick
    place_stages = (("release", tool_release), ("above the place", tool_above_place))
    place = _first_clear_chain(_branch_chains(arm, ok, q_ap, place_stages), check_place)
    if isinstance(place, str):
        return place
    q_rel, q_aplace = place
    tilt = math.acos(float(np.clip(normal_pick[2], -1, 1))) + math.acos(
        float(np.clip(normal_place[2], -1, 1))
    )
    motion = float(np.sum(np.abs(q_ap - q_start_rad)) + np.sum(np.abs(q_aplace - q_ap)))
    return LegPlan(
        leg,
        hover_pick,
        hover_place,
        tool_above_pick,
        tool_pre,
        tool_grasp,
        tool_above_place,
        tool_release,
        q_ap,
        q_pre,
        q_grasp,
        q_aplace,
        q_rel,
        cost=motion + 2.0 * tilt,
    )


def _check_samples(
    scene: PlanningScene,
    arm_index: int,
    trajectory: Trajectory,
    every: int,
    skip_below_z_m: float | None = None,
    **kwargs,
) -> str | None:
    """Check every ``every``-th configuration (and the last); with ``skip_below_z_m``, those
    whose tool tip is lower than that are skipped (the start of a lift, the end of a descent:
    the held object is in contact there on purpose)."""
    q = trajectory.q_rad
    idx = list(range(0, len(q), max(1, every)))
    if idx[-1] != len(q) - 1:
        idx.append(len(q) - 1)
    for k in idx:
        if skip_below_z_m is not None and scene.tool_matrix(arm_index, q[k])[2, 3] < skip_below_z_m:
            continue
        reason = scene.check(arm_index, q[k], **kwargs)
        if reason is not None:
            return reason
    return None


def check_trajectory(
    scene: PlanningScene,
    arm_index: int,
    trajectory: Trajectory,
    every: int,
    margins: Margins | None = None,
    held: Held | None = None,
) -> str | None:
    """Collision-check every ``every``-th configuration of a motion (and its last one),
    empty-handed or holding ``held``, against the planning scene; ``None`` when all keep the
    margins."""
    return _check_samples(scene, arm_index, trajectory, every, margins=margins, held=held)


def check_leg_paths(
    arm: Arm,
    arm_index: int,
    scene: PlanningScene,
    q_start_rad: FloatArray,
    plan: LegPlan,
    cfg: LegConfig,
    margins: Margins | None = None,
) -> str | None:
    """Check the motions between the key configurations of ``plan`` (``None``: all clear).

    Also verifies that every straight line is feasible (IK along the whole line, no branch
    switch)."""
    m = margins if margins is not None else Margins()
    leg = plan.leg
    oid = leg.object_id
    held = Held(leg.shape, np.linalg.inv(leg.T_object_tool))
    every = cfg.check_every_steps
    lower_margins = replace(m, held_object=min(m.held_object, 0.001))
    touching = goal_contacts(scene, leg, m, cfg)
    if isinstance(touching, str):
        return f"lower: {touching}"
    scene.move_object(oid, leg.pick_pose)
    # A vertical lift only moves the object away from its neighbours beside and below it
    # (e.g. a block standing 2 mm from another): those do not block the lift.
    neighbours = tuple(scene.beside_or_below(oid, m.held_object))
    try:
        to_pick = joint_trajectory(arm, q_start_rad, plan.q_above_pick, cfg.joint_speed_rad_s)
        reason = _check_samples(scene, arm_index, to_pick, every, margins=m)
        if reason is not None:
            return f"to the pick: {reason}"
        down = linear_trajectory(arm, plan.q_above_pick, plan.tool_pre, cfg.descend_speed_m_s)
        if isinstance(down, str):
            return f"down to the pre-grasp: {down}"
        reason = _check_samples(scene, arm_index, down, every, margins=m)
        if reason is not None:
            return f"down to the pre-grasp: {reason}"
        approach = linear_trajectory(arm, down.final_q_rad, plan.tool_grasp, cfg.contact_speed_m_s)
        if isinstance(approach, str):
            return f"approach: {approach}"
        reason = _check_samples(
            scene, arm_index, approach, every * 4, margins=m, tool_ignore_objects=(oid,)
        )
        if reason is not None:
            return f"approach: {reason}"
        scene.move_object(oid, None)
        waypoints = lift_waypoints(plan.tool_grasp, plan.hover_pick_z_m, plan.lift_slide_m, cfg)
        q_lift = plan.q_grasp
        for k, waypoint in enumerate(waypoints):
            lift = linear_trajectory(arm, q_lift, waypoint, cfg.lift_speed_m_s)
            if isinstance(lift, str):
                return f"lift: {lift}"
            # The rise and a slide's first millimetres leave the neighbours beside and below;
            # the rest of a slide moves past them.
            reason = _check_samples(
                scene,
                arm_index,
                lift,
                every,
                skip_below_z_m=plan.tool_grasp.position[2] + 0.012 if k == 0 else None,
                held=held,
                margins=m,
                held_ignore_objects=neighbours if k <= 1 else (),
            )
            if reason is not None:
                return f"lift: {reason}"
            q_lift = lift.final_q_rad
        transport = joint_trajectory(arm, q_lift, plan.q_above_place, cfg.joint_speed_rad_s)
        reason = _check_samples(scene, arm_index, transport, every, held=held, margins=m)
        if reason is not None:
            return f"transport: {reason}"
        lower = linear_trajectory(arm, plan.q_above_place, plan.tool_release, cfg.descend_speed_m_s)
        if isinstance(lower, str):
            return f"lower: {lower}"
        reason = _check_samples(
            scene,
            arm_index,
            lower,
            every,
            skip_below_z_m=plan.tool_release.position[2] + 0.012,
            held=held,
            margins=lower_margins,
            held_ignore_objects=leg.supports,
            held_touch_objects=touching,
        )
        if reason is not None:
            return f"lower: {reason}"
        scene.move_object(oid, leg.place_pose)
        back = retreat_pose(plan.tool_release, cfg.retreat_m)
        retreat = linear_trajectory(arm, plan.q_release, back, cfg.lift_speed_m_s)
        if isinstance(retreat, str):
            return f"retreat: {retreat}"
        reason = _check_samples(
            scene, arm_index, retreat, every, margins=m, tool_ignore_objects=(oid,)
        )
        if reason is not None:
            return f"retreat: {reason}"
        rise = linear_trajectory(
            arm, retreat.final_q_rad, _at_height(back, plan.hover_place_z_m), cfg.lift_speed_m_s
        )
        if isinstance(rise, str):
            return f"rise: {rise}"
        reason = _check_samples(scene, arm_index, rise, every, margins=m)
        if reason is not None:
            return f"rise: {reason}"
    finally:
        scene.move_object(oid, leg.pick_pose)
    plan.fully_checked = True
    return None
