"""Pick and place with the suction arm, in real physics (no teleporting, no mass changes).

``pick``: rise to the hover height, travel in a straight line above the face to grasp, turn
the wrist on the spot if it is wound up, descend (slowing down for the last centimetre) until the
cup touches something, switch suction on, lift back to the hover height. ``place``: travel at
the hover height, turn about the tool axis on the spot to the goal yaw, descend until the held
body is a few millimetres above its goal (or touches something earlier), let the arm settle,
release, retreat, and let the body come to rest.

Heights are world z of the tool tip. Every phase is a motion with its own step budget; the first
failing phase ends the primitive with a :class:`PrimitiveResult` saying why.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from scl.core.geometry import Pose, quat_distance
from scl.sim.robot.arm import MotionResult, StepFn, StopCondition, UR5eArm
from scl.sim.robot.suction import SuctionGripper

_FLIP_X = Pose((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))  # rotation by π about x: z → −z


@dataclass(frozen=True)
class PickPlaceConfig:
    """Heights, speeds and waits of the primitives."""

    hover_height_m: float = 0.20
    """Tool-tip height for approach and transport (the release's hover height)."""
    min_clearance_m: float = 0.05
    """Hover at least this far above a target, however high it is."""
    transport_speed_m_s: float = 0.4
    descend_speed_m_s: float = 0.2
    """Vertical moves (descend, lift, retreat) outside the slow zone."""
    contact_speed_m_s: float = 0.02
    slow_zone_m: float = 0.01
    """Descend at ``contact_speed_m_s`` over this last distance before the expected contact."""
    overshoot_m: float = 0.01
    """Descend up to this far past the expected contact before giving up on touching."""
    angular_speed_rad_s: float = 1.5
    turn_speed_rad_s: float = 1.5
    """Joint speed of the on-the-spot turns about the tool axis."""
    wrist_3_window_rad: float = 1.5 * math.pi
    """A turn to a goal yaw goes the shorter way unless wrist 3 would leave ±this."""
    free_yaw_window_rad: float = 0.5 * math.pi
    """At a grasp (round cup: any yaw will do) wrist 3 is only turned back into ±this."""
    release_height_m: float = 0.003
    """Release with the body this far above its goal (the release's 2–3 mm)."""
    settle_before_release_s: float = 0.2
    settle_after_release_s: float = 0.2
    rest_timeout_s: float = 1.5
    rest_speed_m_s: float = 1e-3
    """The body is at rest when its linear speed is below this (and angular below 10× it)."""


@dataclass(frozen=True)
class PrimitiveResult:
    """Outcome of a pick or a place."""

    success: bool
    reason: str
    phase: str
    """The phase that ended the primitive (``"done"`` on success)."""
    sim_time_s: float
    object_pose: Pose | None
    """World pose of the object at the end (``None`` if unknown): of its PyBullet base frame, or
    of its object frame when :func:`place` was given ``T_object_base``."""
    position_error_m: float = math.nan
    """For a place: distance of the object from its goal at the end."""
    orientation_error: float = math.nan
    """For a place: the contract's quaternion distance to the goal orientation."""
    motions: tuple[tuple[str, MotionResult], ...] = field(default_factory=tuple)


class _Clock:
    """Counts simulation steps while forwarding them to the real step function."""

    def __init__(self, arm: UR5eArm, step_fn: StepFn | None) -> None:
        self.arm = arm
        self.inner = step_fn
        self.steps = 0

    def __call__(self) -> None:
        if self.inner is None:
            p.stepSimulation(physicsClientId=self.arm.client_id)
        else:
            self.inner()
        self.steps += 1

    @property
    def sim_time_s(self) -> float:
        return self.steps * self.arm.dt_s

    def wait(self, seconds: float, until: Callable[[], bool] | None = None) -> bool:
        """Hold the arm and step for ``seconds`` (or until ``until()``); ``True`` if ``until``
        became true."""
        self.arm.hold()
        for _ in range(max(1, math.ceil(seconds / self.arm.dt_s))):
            self()
            if until is not None and until():
                return True
        return False


def _body_pose(client_id: int, body_id: int) -> Pose:
    position, orientation = p.getBasePositionAndOrientation(body_id, physicsClientId=client_id)
    return Pose.from_arrays(position, orientation)


def _body_at_rest(client_id: int, body_id: int, speed_m_s: float) -> bool:
    linear, angular = p.getBaseVelocity(body_id, physicsClientId=client_id)
    return (
        float(np.linalg.norm(linear)) < speed_m_s
        and float(np.linalg.norm(angular)) < 10 * speed_m_s
    )


def _translated(pose: Pose, offset: np.ndarray) -> Pose:
    return Pose.from_arrays(pose.position_array + offset, pose.orientation_array)


def _at_height(pose: Pose, z_m: float) -> Pose:
    position = pose.position_array.copy()
    position[2] = z_m
    return Pose.from_arrays(position, pose.orientation_array)


def _turned_about_z(pose: Pose, angle_rad: float) -> Pose:
    """``pose`` rotated by ``angle_rad`` about its own z axis."""
    half = 0.5 * angle_rad
    return pose.compose(Pose((0.0, 0.0, 0.0), (0.0, 0.0, math.sin(half), math.cos(half))))


class _Run:
    """Bookkeeping shared by the phases of one primitive."""

    def __init__(self, arm: UR5eArm, step_fn: StepFn | None) -> None:
        self.arm = arm
        self.clock = _Clock(arm, step_fn)
        self.motions: list[tuple[str, MotionResult]] = []

    def linear(
        self,
        phase: str,
        target: Pose,
        speed_m_s: float,
        angular_speed_rad_s: float,
        stop: StopCondition | None = None,
    ) -> MotionResult:
        result = self.arm.move_linear(
            target,
            speed_m_s,
            self.clock,
            angular_speed_rad_s=angular_speed_rad_s,
            stop_condition=stop,
        )
        self.motions.append((phase, result))
        return result

    def result(
        self,
        success: bool,
        reason: str,
        phase: str,
        object_pose: Pose | None,
        goal: Pose | None = None,
    ) -> PrimitiveResult:
        dp = dq = math.nan
        if goal is not None and object_pose is not None:
            dp = float(np.linalg.norm(object_pose.position_array - goal.position_array))
            dq = float(quat_distance(object_pose.orientation_array, goal.orientation_array))
        return PrimitiveResult(
            success, reason, phase, self.clock.sim_time_s, object_pose, dp, dq, tuple(self.motions)
        )


def _travel(
    run: _Run,
    target: Pose,
    hover_z: float,
    cfg: PickPlaceConfig,
    stop: StopCondition | None = None,
    *,
    free_yaw: bool = False,
) -> tuple[str | None, Pose]:
    """Go to ``target`` (a pose at the hover height) in three moves: straight up to ``hover_z``
    if below it, a straight line to the target position keeping the tool orientation, then a
    turn on the spot (a joint move, essentially wrist 3) into the target orientation.

    Turning on the spot, rather than while travelling, lets the wrist-3 angle be chosen: the
    turn is the shorter way round unless that would leave ``wrist_3_window_rad``, so the
    wrist never winds up against its ±2π limit over many picks. With ``free_yaw`` (a round cup
    on a grasp) the yaw about the tool axis is free, and wrist 3 is only brought back into
    ``±free_yaw_window_rad``. Returns ``(failure reason or None, the pose actually reached)``.
    """
    arm = run.arm
    current = arm.tool_pose()
    if current.position[2] < hover_z - 1e-3:
        rise = run.linear("rise", _at_height(current, hover_z), cfg.descend_speed_m_s, 1.0, stop)
        if not rise.success or rise.stopped_early:
            return f"rise: {'stopped (grip lost?)' if rise.success else rise.reason}", target
        current = arm.tool_pose()
    moved = run.linear(
        "travel",
        Pose(target.position, current.orientation),
        cfg.transport_speed_m_s,
        cfg.angular_speed_rad_s,
        stop,
    )
    if not moved.success or moved.stopped_early:
        return f"travel: {'stopped (grip lost?)' if moved.success else moved.reason}", target
    q_now = arm.joint_positions()
    q_goal = arm.solve_ik(target, q_now)
    if q_goal is None:
        return "turn: target orientation unreachable", target
    if free_yaw:
        wrist = float(np.clip(q_now[5], -cfg.free_yaw_window_rad, cfg.free_yaw_window_rad))
        target = _turned_about_z(target, wrist - q_goal[5])
        q_goal[5] = wrist
    else:
        options = [q_goal[5] + k * 2.0 * math.pi for k in (-2, -1, 0, 1, 2)]
        inside = [w for w in options if abs(w) <= cfg.wrist_3_window_rad] or [min(options, key=abs)]
        q_goal[5] = min(inside, key=lambda w: abs(w - q_now[5]))
    if float(np.max(np.abs(q_goal - q_now))) > 1e-4:
        turn = arm.move_to_joint(q_goal, cfg.turn_speed_rad_s, run.clock, stop_condition=stop)
        run.motions.append(("turn", turn))
        if not turn.success or turn.stopped_early:
            return f"turn: {'stopped (grip lost?)' if turn.success else turn.reason}", target
    return None, target


def pick(
    arm: UR5eArm,
    gripper: SuctionGripper,
    object_body: int,
    top_face_pose: Pose,
    config: PickPlaceConfig | None = None,
    step_fn: StepFn | None = None,
) -> PrimitiveResult:
    """Pick ``object_body`` by suction on the face described by ``top_face_pose`` (world): its
    position is the face centre and its z axis the outward face normal (up for a top face).

    Success means the object is held after lifting it back to the hover height.
    """
    cfg = config if config is not None else PickPlaceConfig()
    run = _Run(arm, step_fn)
    cid = arm.client_id
    if gripper.holding():
        return run.result(False, "already holding a body", "start", None)
    normal = top_face_pose.rotation_matrix[:, 2]
    grasp = top_face_pose.compose(_FLIP_X)
    hover_z = max(cfg.hover_height_m, grasp.position[2] + cfg.min_clearance_m)
    above = _translated(grasp, normal * (hover_z - grasp.position[2]) / max(normal[2], 1e-6))

    def fail(reason: str, phase: str) -> PrimitiveResult:
        """Back off straight up to the hover height (best effort), then report."""
        if arm.tool_pose().position[2] < hover_z - 1e-3:
            run.linear("back off", _at_height(arm.tool_pose(), hover_z), cfg.descend_speed_m_s, 1.0)
        return run.result(False, reason, phase, _body_pose(cid, object_body))

    failure, above = _travel(run, above, hover_z, cfg, free_yaw=True)
    if failure is not None:
        return fail(failure, "approach")
    grasp = Pose(grasp.position, above.orientation)
    near = _translated(grasp, normal * cfg.slow_zone_m)
    move = run.linear("descend", near, cfg.descend_speed_m_s, 1.0, gripper.cup_in_contact)
    if not move.success:
        return fail(f"descend: {move.reason}", "descend")
    if not move.stopped_early:
        past = _translated(grasp, -normal * cfg.overshoot_m)
        move = run.linear("touch", past, cfg.contact_speed_m_s, 1.0, gripper.cup_in_contact)
        if not move.success:
            return fail(f"touch: {move.reason}", "touch")
        if not move.stopped_early:
            return fail("no contact within the overshoot", "touch")
    activation = gripper.activate()
    if not activation.success or activation.body_id != object_body:
        reason = activation.reason
        if activation.success:
            gripper.release()
            reason = f"the cup touches body {activation.body_id}, not {object_body}"
        return fail(f"suction: {reason}", "suction")
    lift = run.linear(
        "lift",
        _at_height(arm.tool_pose(), hover_z),
        cfg.descend_speed_m_s,
        1.0,
        lambda: not gripper.check_grip().holding,
    )
    if not lift.success or lift.stopped_early or not gripper.holding():
        gripper.release()
        return fail("grip lost while lifting" if lift.success else f"lift: {lift.reason}", "lift")
    return run.result(True, "picked", "done", _body_pose(cid, object_body))


def place(
    arm: UR5eArm,
    gripper: SuctionGripper,
    goal_pose: Pose,
    config: PickPlaceConfig | None = None,
    step_fn: StepFn | None = None,
    *,
    T_object_base: Pose | None = None,
) -> PrimitiveResult:
    """Put the held body at ``goal_pose`` (world). The tool pose follows from the attach pose
    recorded when suction came on; the body is released ``release_height_m`` above the goal and
    falls.

    Without ``T_object_base``, ``goal_pose`` and the reported poses are those of the body's
    PyBullet base frame (its inertial frame). With it — the pose of that base frame in the
    object frame, e.g. ``World``'s ``T_object_com`` — they are object-frame poses (CONTRACT §1).
    """
    cfg = config if config is not None else PickPlaceConfig()
    run = _Run(arm, step_fn)
    cid = arm.client_id
    body = gripper.held_body()
    T_tool_base = gripper.T_tool_object
    if body is None or T_tool_base is None:
        return run.result(False, "not holding anything", "start", None)
    T_base_object = Pose((0.0, 0.0, 0.0)) if T_object_base is None else T_object_base.inverse()
    # The object frame in the tool frame: the tool pose at release follows from the goal.
    T_tool_object = T_tool_base.compose(T_base_object)

    def object_pose() -> Pose:
        return _body_pose(cid, body).compose(T_base_object)

    release_goal = _translated(goal_pose, np.array([0.0, 0.0, cfg.release_height_m]))
    release_tool = release_goal.compose(T_tool_object.inverse())
    hover_z = max(cfg.hover_height_m, release_tool.position[2] + cfg.min_clearance_m)
    above = _at_height(release_tool, hover_z)

    def grip_lost() -> bool:
        return not gripper.check_grip().holding

    failure, _ = _travel(run, above, hover_z, cfg, grip_lost)
    if failure is not None:
        return run.result(False, failure, "transport", object_pose(), goal_pose)

    def stop_descent() -> bool:
        return grip_lost() or gripper.held_body_in_contact()

    near = _translated(release_tool, np.array([0.0, 0.0, cfg.slow_zone_m]))
    for phase, target, speed in (
        ("lower", near, cfg.descend_speed_m_s),
        ("lower slowly", release_tool, cfg.contact_speed_m_s),
    ):
        move = run.linear(phase, target, speed, 1.0, stop_descent)
        if not move.success:
            return run.result(False, f"{phase}: {move.reason}", phase, object_pose(), goal_pose)
        if not gripper.holding():
            return run.result(False, "grip lost while lowering", phase, object_pose(), goal_pose)
        if move.stopped_early:
            break
    run.clock.wait(cfg.settle_before_release_s)
    if not gripper.check_grip().holding:
        return run.result(False, "grip lost before release", "release", object_pose(), goal_pose)
    gripper.release()
    run.clock.wait(cfg.settle_after_release_s)
    current = arm.tool_pose()
    retreat = run.linear("retreat", _at_height(current, hover_z), cfg.descend_speed_m_s, 1.0)
    run.clock.wait(cfg.rest_timeout_s, lambda: _body_at_rest(cid, body, cfg.rest_speed_m_s))
    final = object_pose()
    if not retreat.success:
        return run.result(False, f"retreat: {retreat.reason}", "retreat", final, goal_pose)
    return run.result(True, "placed", "done", final, goal_pose)
