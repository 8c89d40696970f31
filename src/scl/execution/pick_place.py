"""One pick-and-place leg as the robot executes it: rise, approach, descend until the cup
touches, suction on, lift, transport, lower until the held block touches, release, retreat.

The in-hand pose for the release comes from the block's believed pose and the tool's pose when
the cup sealed (``in_hand_pose="estimated"``); with ``in_hand_pose="look"`` the arm then brings
the held block in front of the cameras and refits it (:mod:`scl.execution.in_hand`), keeping
the estimate when the fit is not good. Part of :class:`~scl.execution.executor.Episode` (its
state lives there).
"""

from __future__ import annotations

from collections.abc import Generator

import numpy as np

from scl.core.geometry import Pose
from scl.core.rig import default_rig
from scl.execution.hardware import Arm
from scl.execution.in_hand import fit_in_hand, look_tool_pose
from scl.execution.legs import (
    LegPlan,
    check_trajectory,
    lift_waypoints,
    other_branch,
    retreat_pose,
    upright,
)
from scl.execution.motion import (
    MotionOutcome,
    Trajectory,
    joint_trajectory,
    linear_trajectory,
    wait,
)
from scl.execution.planning_scene import Held
from scl.execution.tasks import GAVE_WAY, HANDED_OVER, LegOutcome, at_height, translated
from scl.execution.two_arms import TRANSPORT_FUTURE_EVERY_STEPS


class PickPlaceMixin:
    """Pick-and-place legs of an :class:`~scl.execution.executor.Episode` (module docstring)."""

    def _held(self, i: int) -> Held | None:
        h = self.holding[i]
        return None if h is None else Held(self.shapes[h[0]], h[1])

    def _execute_leg(self, i: int, plan: LegPlan) -> Generator[None, None, LegOutcome]:
        arm, grip, cfg = self.arms[i], self.vacuums[i], self.cfg.leg
        leg = plan.leg
        oid = leg.object_id
        hover = plan.hover_pick_z_m
        hover_place = plan.hover_place_z_m

        def fail(reason: str, picked=False, lost=False) -> LegOutcome:
            return LegOutcome(picked, False, lost, reason, deferred=reason.endswith(GAVE_WAY))

        def dropped(stage: str, out: MotionOutcome) -> LegOutcome:
            """A held motion that failed or lost the grip: let go, and say which."""
            self.cell.release(i)
            why = "grip lost" if out.success else out.reason
            return fail(f"{stage}: {why}", picked=True, lost=True)

        tool = arm.tool_pose()
        if tool.position[2] < hover - 0.002:
            rise = linear_trajectory(
                arm, arm.joint_positions(), at_height(tool, hover), cfg.lift_speed_m_s
            )
            # A rise the IK cannot draw as a straight line (a singularity on the way) is left
            # to the joint move, which the route search checked from these joints.
            if not isinstance(rise, str):
                out = yield from self._move(i, rise, may_give_way=True)
                if not out.success:
                    return fail(f"rise: {out.reason}")
        out = yield from self._move(
            i,
            joint_trajectory(arm, arm.joint_positions(), plan.q_above_pick, cfg.joint_speed_rad_s),
            may_give_way=True,
        )
        if not out.success:
            return fail(f"to the pick: {out.reason}")
        out = yield from self._move(
            i,
            linear_trajectory(arm, arm.joint_positions(), plan.tool_pre, cfg.descend_speed_m_s),
            may_give_way=True,
        )
        if not out.success:
            return fail(f"down to the pre-grasp: {out.reason}")
        normal = -plan.tool_grasp.rotation_matrix[:, 2]
        slow = translated(plan.tool_grasp, normal * cfg.slow_zone_m)
        past = translated(plan.tool_grasp, -normal * cfg.overshoot_m)
        touched = False
        for target, speed in ((slow, cfg.descend_speed_m_s), (past, cfg.contact_speed_m_s)):
            line = linear_trajectory(arm, arm.joint_positions(), target, speed)
            if isinstance(line, str) and target is past:
                line = self._shorter_approach(arm, plan.tool_grasp, normal, speed, line)
            out = yield from self._move(i, line, grip.cup_in_contact)
            if not out.success:
                yield from self._back_off(i, hover)
                return fail(f"approach: {out.reason}")
            if out.stopped_early:
                touched = True
                break
        if not touched:
            yield from self._back_off(i, hover)
            return fail("approach: no contact")
        activation = grip.activate()  # the vacuum seals or not; it cannot tell on what
        if not activation.success:
            yield from self._back_off(i, hover)
            return fail(f"suction: {activation.reason}")
        T_true = self.cell.true_T_tool_object(i) if self.cfg.in_hand_pose == "simulator" else None
        if T_true is not None:  # the ablation: the held body's true pose (issue 19, leak 1)
            T_tool_object = T_true
        else:  # where the robot believes the object was when the cup took it
            T_tool_object = arm.tool_pose().inverse().as_matrix() @ self.belief[oid].as_matrix()
        self.holding[i] = (oid, T_tool_object)
        self._hold_commit(i)

        checks = [0]

        def lost() -> bool:
            checks[0] += 1
            if checks[0] % 3 and grip.holding():
                return False
            return not grip.check_grip()

        def lowered() -> bool:
            return lost() or grip.held_body_in_contact()

        try:
            waypoints = lift_waypoints(arm.tool_pose(), hover, plan.lift_slide_m, cfg)
            if plan.lift_slide_m is not None:
                self.events.append(
                    f"t={self._now_s():.2f}s object {oid}: lift slides "
                    f"{1000 * float(np.linalg.norm(plan.lift_slide_m)):.0f} mm sideways"
                )
            for waypoint in waypoints:
                out = yield from self._move(
                    i,
                    linear_trajectory(arm, arm.joint_positions(), waypoint, cfg.lift_speed_m_s),
                    lost,
                )
                if not out.success or not grip.holding():
                    return dropped("lift", out)
            if self.cfg.in_hand_pose == "look":
                out = yield from self._look_in_hand(i, plan, lost)
                if out is not None:
                    return dropped("in-hand look", out)
                T_tool_object = self.holding[i][1]
            release_goal = translated(leg.place_pose, [0.0, 0.0, cfg.release_height_m])
            tool_release = Pose.from_matrix(release_goal.as_matrix() @ np.linalg.inv(T_tool_object))
            q_above = arm.solve_ik(
                at_height(tool_release, hover_place), plan.q_above_place, accept=upright(arm)
            )
            if q_above is None or other_branch(q_above, plan.q_above_place):
                # No IK for the corrected release, or only on another branch than the one the
                # plan checked (a wrist at its joint limit flips): the planned release.
                q_above = plan.q_above_place
                tool_release = plan.tool_release
            self.carrying[i] = True
            claims = len(self.arms) > 1 and self.cfg.place_claims
            place_xy = leg.place_pose.position_array[:2]
            for attempt in range(self.cfg.max_hand_overs + 1):
                if claims:
                    yield from self._claim_place(i, place_xy, lost)
                transport = joint_trajectory(
                    arm, arm.joint_positions(), q_above, cfg.joint_speed_rad_s
                )
                if claims:
                    # Until the transport is done, an arm waiting for this claim keeps clear of
                    # its way too.
                    held = self._held(i)
                    way = [(q, held) for q in transport.q_rad[::TRANSPORT_FUTURE_EVERY_STEPS]]
                    future = self._place_future(i, q_above, tool_release, hover_place)
                    self.place_future[i] = way + future
                if attempt == 0:
                    p_loss = self.faults.grip_loss_probability
                    drop = p_loss > 0 and self.rng.random() < p_loss
                else:  # a grip loss still to come moves with the new transport
                    drop = i in self._drop_at
                if drop:
                    self._drop_at[i] = self.tick + int(self.rng.integers(1, max(2, len(transport))))
                out = yield from self._move(
                    i,
                    transport,
                    lost,
                    detours=lambda: self._detours(i, q_above),
                    hand_over=claims and attempt < self.cfg.max_hand_overs,
                )
                if out.reason != HANDED_OVER:
                    break
                self._hand_over_claim(i)
            if claims:
                self.place_future[i] = future
            if not out.success or not grip.holding():
                return dropped("transport", out)
            near = translated(tool_release, [0.0, 0.0, cfg.slow_zone_m])
            out = yield from self._move(
                i,
                linear_trajectory(arm, arm.joint_positions(), near, cfg.descend_speed_m_s),
                lowered,
            )
            if not out.success or not grip.holding():
                return dropped("lower", out)
            out = yield from self._set_down(i, tool_release, lost)
            if not out.success or not grip.holding():
                return dropped("lower", out)
            yield from wait(arm, 0.15)
            if not grip.check_grip():
                return fail("grip lost before release", picked=True, lost=True)
            self._drop_at.pop(i, None)
            self.cell.release(i)
        finally:
            self.holding[i] = None
            self._drop_at.pop(i, None)
            self._hold_commit(i)
        yield from wait(arm, 0.15)
        back = retreat_pose(arm.tool_pose(), cfg.retreat_m)
        out = yield from self._move(
            i, linear_trajectory(arm, arm.joint_positions(), back, cfg.lift_speed_m_s)
        )
        for share in (0.5, 0.25):
            if out.success:
                break
            # A straight line back that ends at a singularity: a shorter one gets the cup off
            # the released object all the same (left touching it, no later route would start).
            self.events.append(
                f"arm {i}: retreat after placing object {oid}: {out.reason}; "
                f"trying {share:.0%} of it"
            )
            back = retreat_pose(arm.tool_pose(), share * cfg.retreat_m)
            out = yield from self._move(
                i, linear_trajectory(arm, arm.joint_positions(), back, cfg.lift_speed_m_s)
            )
        if out.success:
            out = yield from self._move(
                i,
                linear_trajectory(
                    arm, arm.joint_positions(), at_height(back, hover_place), cfg.lift_speed_m_s
                ),
            )
        if not out.success:
            self.events.append(f"arm {i}: retreat after placing object {oid}: {out.reason}")
        return LegOutcome(True, True, False, "placed")

    def _look_in_hand(
        self, i: int, plan: LegPlan, lost
    ) -> Generator[None, None, MotionOutcome | None]:
        """``in_hand_pose="look"``: carry the held block to the look's viewing pose, look, and
        take the refitted in-hand pose when the fit is good (:mod:`scl.execution.in_hand`).
        Skipped, keeping the estimate, when the viewing pose is out of reach or the way there or
        on to the place is not clear. Returns the motion that lost the grip (the caller lets go),
        else ``None``; every look or skip is an event."""
        arm, grip, look = self.arms[i], self.vacuums[i], self.cfg.in_hand_look
        oid, T_tool_object = self.holding[i]
        shape = self.shapes[oid]
        leg, every = self.cfg.leg, self.cfg.leg.check_every_steps

        def note(text: str) -> None:
            self.events.append(f"t={self._now_s():.2f}s object {oid}: in-hand look: {text}")

        centre = np.array([*look.rig_center_xy, look.center_height_m])
        tool_look = look_tool_pose(arm.tool_pose(), T_tool_object, shape, centre)
        q_look = arm.solve_ik(tool_look, arm.joint_positions(), accept=upright(arm))
        if q_look is None:
            note("skipped, the viewing pose is out of reach; the estimate is kept")
            return None
        there = joint_trajectory(arm, arm.joint_positions(), q_look, leg.joint_speed_rad_s)
        on = joint_trajectory(arm, q_look, plan.q_above_place, leg.joint_speed_rad_s)
        for name, way in (("to the viewing pose", there), ("from it to the place", on)):
            reason = check_trajectory(self.scene, i, way, every, self.cfg.margins, self._held(i))
            if reason is not None:
                note(f"skipped, the way {name} is not clear ({reason}); the estimate is kept")
                return None
        out = yield from self._move(i, there, lost)
        if not out.success or not grip.holding():
            return out
        out = yield from wait(arm, look.settle_s, lost)
        if not grip.holding():
            return out
        observation = self.cell.look(default_rig(look.rig_center_xy, resolution=look.resolution_px))
        fit = fit_in_hand(observation, arm.tool_pose().as_matrix(), T_tool_object, shape, look)
        moved = (
            f"{1000 * fit.shift_m:.1f} mm, {np.degrees(fit.turn_rad):.1f}°"
            if np.isfinite(fit.shift_m)
            else "no fit"
        )
        if fit.used:
            self.holding[i] = (oid, fit.T_tool_object)
            self._hold_commit(i)
            note(f"fit used ({fit.points} points, moved the estimate {moved})")
        else:
            note(f"fit not used ({fit.reason}); the estimate is kept")
        return None

    def _set_down(self, i: int, tool_release: Pose, lost) -> Generator[None, None, MotionOutcome]:
        """The force-limited final descent of a place, from where the tool is: slowly down
        past the planned release until what the held block touches pushes it up
        (``LegConfig.place_stop_load_n``: it sets down on its supports), at most
        ``place_overshoot_m`` below the goal. A neighbour it slides past does not stop it; the
        cup's force-limited hold gives way if the arm presses on."""
        arm, grip, cfg = self.arms[i], self.vacuums[i], self.cfg.leg

        def set_down() -> bool:
            return lost() or grip.held_body_load_n() >= cfg.place_stop_load_n

        below = cfg.release_height_m + cfg.place_overshoot_m
        line = linear_trajectory(
            arm,
            arm.joint_positions(),
            translated(tool_release, [0.0, 0.0, -below]),
            cfg.contact_speed_m_s,
        )
        if isinstance(line, str):  # no straight line that far down: to the planned release
            line = linear_trajectory(
                arm, arm.joint_positions(), tool_release, cfg.contact_speed_m_s
            )
        out = yield from self._move(i, line, set_down)
        return out

    def _shorter_approach(
        self, arm: Arm, tool_grasp: Pose, normal: np.ndarray, speed: float, why: str
    ) -> Trajectory | str:
        """The contact approach with less overshoot past the face (the full overshoot can end
        past a wrist singularity, where the straight line is refused); ``why`` when none is
        feasible."""
        for share in (0.5, 0.25, 0.0):
            end = translated(tool_grasp, -normal * self.cfg.leg.overshoot_m * share)
            line = linear_trajectory(arm, arm.joint_positions(), end, speed)
            if not isinstance(line, str):
                return line
        return why

    def _back_off(self, i: int, hover: float) -> Generator[None, None, None]:
        arm = self.arms[i]
        tool = arm.tool_pose()
        back = retreat_pose(tool, 0.02)
        yield from self._move(i, linear_trajectory(arm, arm.joint_positions(), back, 0.1))
        tool = arm.tool_pose()
        if tool.position[2] < hover - 0.002:
            yield from self._move(
                i, linear_trajectory(arm, arm.joint_positions(), at_height(tool, hover), 0.2)
            )
