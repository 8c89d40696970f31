"""Pushing an object along the table towards the arm's base, for an object no grasp reaches.

A ccuboid lying notch side up offers the cup no flat top (the strips beside the notch are
narrower than the cup) and only vertical side faces 6–23 mm above the table; near the edge of
the arm's reach every grasp of those faces brings the stretched arm's wrist onto the table.
Such an object is pushed instead: the cup, pointing down, is lowered just behind the object's
far side and moved straight towards the base, so the cup and its neck slide the object along
the table until it lies where the side faces can be gripped. The push is low (the cup face
``cup_height_m`` above the table, below the object's centre of mass), so the object slides
rather than tips; its new pose is observed afterwards (closed loop only).

Every configuration of the push is checked in the planning scene, the object moved with the
cup once they meet: the cup and its neck may touch the pushed object, nothing else may, and the
pushed object keeps the held-object margin from every other object.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scl.core.geometry import Pose, quat_from_axis_angle, quat_multiply
from scl.execution.hardware import Arm
from scl.execution.legs import LegConfig, object_top_z, upright
from scl.execution.motion import Trajectory, joint_trajectory, linear_trajectory
from scl.execution.planning_scene import Margins, PlanningScene
from scl.objects.catalog import get_class

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PushConfig:
    """Geometry and speed of a push."""

    cup_height_m: float = 0.006
    """Cup face above the table while pushing."""
    gap_m: float = 0.008
    """Between the cup and the object's far side where the cup is lowered."""
    reach_after_m: float = 0.5
    """A full push ends with the object's centre this far (horizontally) from the arm's base;
    no push is shorter than ``min_push_m``."""
    min_push_m: float = 0.04
    hover_above_m: float = 0.05
    """The cup comes down from this far above the object's top."""
    speed_m_s: float = 0.04
    headings: int = 8
    """Turns of the cup about the vertical tried (where the angled tool's tube points)."""
    check_every_m: float = 0.005
    turns_rad: tuple[float, ...] = (0.0, 0.4, -0.4, 0.8, -0.8)
    """Push directions tried, turned from straight at the base."""
    fractions: tuple[float, ...] = (1.0, 0.7, 0.45)
    """Push lengths tried, as fractions of the one that reaches ``reach_after_m``."""
    free_push_m: float = 0.05
    """The one length tried along a direction where every fraction is shorter than
    ``min_push_m`` (the object is in reach already, but blocked where it stands: a dropped
    block beside a stack, its lift into the stack's top)."""
    away_turns_rad: tuple[float, ...] = (1.3, -1.3, 1.9, -1.9, 2.5, -2.5, math.pi)
    """Directions tried after all of ``turns_rad``, ``free_push_m`` each, for an object
    within ``reach_after_m`` of the base: sideways and away from it, for a block wedged on its
    base side (against a neighbour that every push towards the base runs into). One further
    out would only go further out of reach."""


@dataclass(frozen=True)
class PushPlan:
    """A checked push of one object: the arm's path and where the object should end up."""

    object_id: int
    q_above_rad: FloatArray
    q_start_rad: FloatArray
    tool_start: Pose
    tool_end: Pose
    tool_back: Pose
    """The cup backed off the pushed object by the gap, at the push's height…"""
    tool_above_back: Pose
    """…and raised from there."""
    expected_pose: Pose
    """The object's pose if it slides with the cup (the observation after the push decides)."""


def _shifted(pose: Pose, offset_xy: FloatArray) -> Pose:
    return Pose.from_arrays(
        pose.position_array + np.array([offset_xy[0], offset_xy[1], 0.0]), pose.orientation_array
    )


def _cup_down(xy: FloatArray, z: float, heading_rad: float) -> Pose:
    """Tool pose with the cup pointing straight down, its x axis at ``heading_rad``."""
    down = quat_from_axis_angle([1.0, 0.0, 0.0], math.pi)
    turn = quat_from_axis_angle([0.0, 0.0, 1.0], heading_rad)
    return Pose.from_arrays(np.array([xy[0], xy[1], z]), quat_multiply(turn, down))


def rests_on_a_face(
    shape: str, pose: Pose, band_m: float = 0.001, min_width_m: float = 0.01
) -> bool:
    """Whether ``shape`` at ``pose`` stands on a flat face (its lowest vertices, within
    ``band_m``, span at least ``min_width_m`` in every horizontal direction): a push slides it.
    A cylinder on its side touches the table along a line and would roll away instead (a
    pushed one rolled into the arm's base)."""
    vertices = pose.transform_points(get_class(shape).mesh.vertices)
    low = vertices[vertices[:, 2] < vertices[:, 2].min() + band_m][:, :2]
    if len(low) < 3:
        return False
    centred = low - low.mean(axis=0)
    _, axes = np.linalg.eigh(centred.T @ centred)
    widths = np.ptp(centred @ axes, axis=0)
    return float(widths.min()) >= min_width_m


def _push_length(centre: FloatArray, base_xy: FloatArray, u: FloatArray, reach_m: float) -> float:
    """How far along ``u`` the centre must move to come within ``reach_m`` of the base (as
    near as the line passes when it never does)."""
    rel = centre - base_xy
    b = float(rel @ u)
    c = float(rel @ rel) - reach_m * reach_m
    disc = b * b - c
    return -b - math.sqrt(disc) if disc >= 0.0 else -b


@dataclass(frozen=True)
class _Problem:
    """What every candidate push of one object shares: the arm, the scene, the object."""

    arm: Arm
    arm_index: int
    scene: PlanningScene
    q_start_rad: FloatArray
    object_id: int
    shape: str
    pose: Pose
    config: PushConfig
    leg_config: LegConfig
    margins: Margins

    def clear(self, q: FloatArray) -> str | None:
        """The planning-scene check away from the pushed object."""
        return self.scene.check(self.arm_index, q, margins=self.margins)

    def clear_touching(self, q: FloatArray) -> str | None:
        """The check with the cup against the pushed object: only the cup and neck may touch
        it."""
        reason = self.scene.check(
            self.arm_index, q, margins=self.margins, tool_ignore_objects=(self.object_id,)
        )
        if reason is None and not self.scene.only_cup_touches(
            self.arm_index, q, self.object_id, self.margins.arm_object
        ):
            reason = "the tube would touch the pushed object"
        return reason


def plan_pushes(
    arm: Arm,
    arm_index: int,
    scene: PlanningScene,
    q_start_rad: FloatArray,
    object_id: int,
    shape: str,
    pose: Pose,
    config: PushConfig,
    leg_config: LegConfig,
    margins: Margins,
) -> Iterator[PushPlan | str]:
    """Pushes of ``object_id`` (believed at ``pose``, on the table) towards the arm's base
    whose every configuration keeps the margins — straight at the base first, then turned by
    ``config.turns_rad``, each as far as ``reach_after_m`` and then shorter (``free_push_m``
    where it is that near already), then, for an object that near already, ``free_push_m``
    along each of ``config.away_turns_rad`` — or why each candidate fails (only objects that
    stand on a flat face are pushed). The scene must hold the other objects at their believed
    poses and ``object_id`` at ``pose``; it is left so."""
    if not rests_on_a_face(shape, pose):
        yield "it does not stand on a flat face (it would roll)"
        return
    problem = _Problem(
        arm, arm_index, scene, q_start_rad, object_id, shape, pose, config, leg_config, margins
    )
    base_xy = arm.base_pose.position_array[:2]
    centre = pose.position_array[:2]
    radial = base_xy - centre
    radial /= max(float(np.linalg.norm(radial)), 1e-9)
    vertices = pose.transform_points(get_class(shape).mesh.vertices)
    top = object_top_z(shape, pose)
    turns = config.turns_rad
    if float(np.linalg.norm(centre - base_xy)) <= config.reach_after_m:
        # In reach already, yet blocked where it stands: sideways or away may free it (every
        # push of an object this near is of the free length).
        turns += config.away_turns_rad
    for turn in turns:
        c, s = math.cos(turn), math.sin(turn)
        toward = np.array([c * radial[0] - s * radial[1], s * radial[0] + c * radial[1]])
        full = _push_length(centre, base_xy, toward, config.reach_after_m)
        far_side = float(np.max((vertices[:, :2] - centre) @ -toward))
        start_xy = centre - toward * (far_side + arm.spec.tool.cup_radius_m + config.gap_m)
        lengths = [full * f for f in config.fractions if full * f >= config.min_push_m]
        for length in lengths or [config.free_push_m]:
            end_xy = start_xy + toward * (length + config.gap_m)
            yield _first_clear_heading(problem, start_xy, end_xy, top, toward, length)


def _first_clear_heading(
    problem: _Problem,
    start_xy: FloatArray,
    end_xy: FloatArray,
    top_z: float,
    toward: FloatArray,
    length: float,
) -> PushPlan | str:
    """The push of the cup from ``start_xy`` to ``end_xy`` (``length`` of it moving the object
    along ``toward``; ``top_z``: the object's top) with the first cup heading whose motions are
    all clear, or why none is."""
    config = problem.config
    expected = _shifted(problem.pose, toward * length)
    accept = upright(problem.arm)
    back_xy = end_xy - toward * config.gap_m
    last = "no IK solution above the push's start"
    for k in range(config.headings):
        heading = 2.0 * math.pi * k / config.headings
        low, high = config.cup_height_m, top_z + config.hover_above_m
        tools = (
            _cup_down(start_xy, low, heading),
            _cup_down(end_xy, low, heading),
            _cup_down(back_xy, low, heading),
            _cup_down(back_xy, high, heading),
        )
        tool_above = _cup_down(start_xy, high, heading)
        q_above = problem.arm.solve_ik(tool_above, problem.q_start_rad, accept=accept)
        if q_above is None:
            continue
        checked = _check_push(problem, q_above, tools, expected, toward)
        if isinstance(checked, str):
            last = checked
            continue
        return PushPlan(problem.object_id, q_above, checked, *tools, expected)
    return last


def _check_push(
    problem: _Problem,
    q_above: FloatArray,
    tools: tuple[Pose, Pose, Pose, Pose],
    expected: Pose,
    toward: FloatArray,
) -> FloatArray | str:
    """The configuration at the push's start when every motion of it is clear, else why not."""
    arm, scene, config, legs = problem.arm, problem.scene, problem.config, problem.leg_config
    oid, pose = problem.object_id, problem.pose
    tool_start, tool_end, tool_back, tool_above_back = tools
    every = legs.check_every_steps
    to_above = joint_trajectory(arm, problem.q_start_rad, q_above, legs.joint_speed_rad_s)
    for q in to_above.samples(every):
        reason = problem.clear(q)
        if reason is not None:
            return f"to the push: {reason}"
    down = linear_trajectory(arm, q_above, tool_start, legs.descend_speed_m_s)
    if isinstance(down, str):
        return f"down to the push: {down}"
    for q in down.samples(every):
        reason = problem.clear(q)
        if reason is not None:
            return f"down to the push: {reason}"
    push = linear_trajectory(arm, down.final_q_rad, tool_end, config.speed_m_s)
    if isinstance(push, str):
        return f"push: {push}"
    reason = _check_pushing(problem, push, tool_start, toward)
    scene.move_object(oid, pose)
    if reason is not None:
        return f"push: {reason}"
    back = linear_trajectory(arm, push.final_q_rad, tool_back, config.speed_m_s)
    if isinstance(back, str):
        return f"back from the push: {back}"
    up = linear_trajectory(arm, back.final_q_rad, tool_above_back, legs.lift_speed_m_s)
    if isinstance(up, str):
        return f"up from the push: {up}"
    scene.move_object(oid, expected)
    try:
        for q in back.samples(every):
            reason = problem.clear_touching(q)
            if reason is not None:
                return f"back from the push: {reason}"
        for q in up.samples(every)[1:]:
            reason = problem.clear(q)
            if reason is not None:
                return f"up from the push: {reason}"
    finally:
        scene.move_object(oid, pose)
    return down.final_q_rad


def _check_pushing(
    problem: _Problem, push: Trajectory, tool_start: Pose, toward: FloatArray
) -> str | None:
    """Check the push line, the object moved with the cup once the gap is closed."""
    scene, config, oid = problem.scene, problem.config, problem.object_id
    step = max(1, round(config.check_every_m / config.speed_m_s * 240.0))
    start_xy = tool_start.position_array[:2]
    for q in push.samples(step):
        travelled = float((scene.tool_matrix(problem.arm_index, q)[:2, 3] - start_xy) @ toward)
        moved = _shifted(problem.pose, toward * max(0.0, travelled - config.gap_m))
        scene.move_object(oid, moved)
        reason = problem.clear_touching(q)
        if reason is not None:
            return reason
        near = scene.near_objects(problem.shape, moved, problem.margins.held_object)
        hits = [o for o in near if o != oid]
        if hits:
            return f"pushed object hits object {hits[0]}"
    return None
