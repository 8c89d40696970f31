"""Two arms on one clock: reservations, place claims, waiting poses, ways round and out.

Every trajectory is checked, time-indexed, against the other arm's committed one before it
starts (:meth:`TwoArmMixin._reserve`); an arm about to carry to a place claims it
(:meth:`TwoArmMixin._claim_place`), and an arm that must wait does so at a pose out of the
way. Part of :class:`~scl.execution.executor.Episode` (its state lives there).
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Iterator

import numpy as np

from scl.core.geometry import Pose
from scl.execution.legs import (
    check_trajectory,
    retreat_pose,
    upright,
)
from scl.execution.motion import (
    MotionOutcome,
    Trajectory,
    follow,
    joint_trajectory,
    linear_trajectory,
    wait,
)
from scl.execution.parking import forward_of
from scl.execution.planning_scene import Held
from scl.execution.tasks import GAVE_WAY, HANDED_OVER, Commit, at_height, translated

TRANSPORT_FUTURE_EVERY_STEPS = 24
"""Two arms: every how many steps the transport of a claiming arm is sampled for its place
future (0.1 s of motion; the reservations themselves are checked every 6 steps)."""


ESCAPES_M = ((0.0, 0.1), (0.0, 0.2), (0.1, 0.0), (0.1, 0.1))
"""Two arms: (back towards the base, up) moves of the tool an arm whose way home is blocked may
make instead (``TwoArmMixin._escape_lines``)."""


HOLD_REACH_M = 0.25


HOLD_SHARES = (1.0, 0.67, 0.33, 0.0)


HOLD_HEIGHT_M = 0.35


HOLD_MAX_TURN_RAD = 1.2
"""Two arms: where an arm holding an object waits for the other's place (see
``TwoArmMixin._waiting_qs``)."""


class TwoArmMixin:
    """Two-arm scheduling of an :class:`~scl.execution.executor.Episode` (module docstring)."""

    def _apart_from_other_arms(self, arm_index: int, step) -> bool:
        """Two arms: a step may start only when its pick lies ``task_spacing_m`` (horizontally)
        from where the other arm picks (until it has lifted its object) and places now, and its
        place from where the other picks; without place claims, places keep that distance
        from each other too. Two arms working side by side, each parked in the other's way,
        could otherwise wait for each other until ``max_wait_s``."""
        pick = self.belief[step.initial_object].position_array[:2]
        place = step.place_pose.position_array[:2]
        for j, other in self.active.items():
            if j == arm_index or other is None:
                continue
            their_places = [g.position_array[:2] for g in self.active_goals[j]]
            if other in self.goal:
                their_places.append(self.goal[other].position_array[:2])
            pairs = [(pick, b) for b in their_places]
            if not self.carrying[j]:
                their_pick = self.belief[other].position_array[:2]
                pairs += [(pick, their_pick), (place, their_pick)]
            if not self.cfg.place_claims:
                pairs += [(place, b) for b in their_places]
            if any(float(np.linalg.norm(a - b)) < self.cfg.task_spacing_m for a, b in pairs):
                return False
        return True

    def _detours(self, i: int, q_goal: np.ndarray) -> Iterator[Trajectory]:
        """Two arms: moves from where arm ``i`` is to ``q_goal`` through one of its waiting
        poses (:meth:`_waiting_qs`) or after a straight move up or back (:meth:`_escape_lines`),
        each clear of the believed scene — ways round the other arm for a transport it
        blocks."""
        arm, cfg = self.arms[i], self.cfg.leg
        held = self._held(i)
        q_now = arm.joint_positions()
        firsts = [
            joint_trajectory(arm, q_now, q, cfg.joint_speed_rad_s) for q in self._waiting_qs(i)
        ]
        self._sync_scene(i)
        for a in [*firsts, *self._escape_lines(i)]:
            b = joint_trajectory(arm, a.final_q_rad, q_goal, cfg.joint_speed_rad_s)
            way = Trajectory(
                np.concatenate([a.q_rad, b.q_rad[1:]]), np.concatenate([a.qd_rad_s, b.qd_rad_s[1:]])
            )
            if check_trajectory(self.scene, i, way, cfg.check_every_steps, self.cfg.margins, held):
                continue
            yield way

    def _escapes(self, i: int) -> Iterator[Trajectory]:
        """The straight moves of :meth:`_escape_lines` that keep clear of the believed scene:
        when the way home is blocked by the other arm, which waits for this one to move, one
        of them may let it pass (the arm goes home from there later)."""
        cfg = self.cfg.leg
        held = self._held(i)
        self._sync_scene(i, ghosts=False)
        for line in self._escape_lines(i):
            if not check_trajectory(
                self.scene, i, line, cfg.check_every_steps, self.cfg.margins, held
            ):
                yield line

    def _escape_lines(self, i: int) -> list[Trajectory]:
        """Straight moves of arm ``i``'s tool from where it is, up or back towards its base
        (``ESCAPES_M``), those the IK can draw."""
        arm = self.arms[i]
        tool = arm.tool_pose()
        forward = forward_of(arm.base_pose)
        out = []
        for back, rise in ESCAPES_M:
            offset = -back * forward + np.array([0.0, 0.0, rise])
            line = linear_trajectory(
                arm, arm.joint_positions(), translated(tool, offset), self.cfg.leg.lift_speed_m_s
            )
            if not isinstance(line, str):
                out.append(line)
        return out

    def _waiting_qs(self, i: int) -> list[np.ndarray]:
        """Where arm ``i`` may wait, best first: its parked configuration; or — holding an
        object — high up on the way from where it is to ``HOLD_REACH_M`` in front of its base,
        with the tool turned as it is now, furthest first, each reached with no joint turning
        more than ``HOLD_MAX_TURN_RAD`` (a swing of the shoulder and wrist with the object
        flings it off the cup)."""
        if self.holding[i] is None:
            return [self.ready_qs[i]]
        arm = self.arms[i]
        q_now = arm.joint_positions()
        base = arm.base_pose
        tool = arm.tool_pose()
        line = base.position_array + HOLD_REACH_M * forward_of(base)
        out = []
        for share in HOLD_SHARES:
            position = tool.position_array + share * (line - tool.position_array)
            position[2] = max(HOLD_HEIGHT_M, float(tool.position[2]))
            q = arm.solve_ik(
                Pose.from_arrays(position, tool.orientation_array), q_now, accept=upright(arm)
            )
            if q is not None and float(np.max(np.abs(q - q_now))) <= HOLD_MAX_TURN_RAD:
                out.append(q)
        return out

    def _reserve(
        self,
        i: int,
        traj: Trajectory,
        avoid_place_futures: bool = False,
        clearance_m: float | None = None,
    ) -> bool:
        """Two arms: commit ``traj`` if it keeps clear of the other arm's commitment by
        ``clearance_m`` (default ``arm_clearance_m``) and, with ``avoid_place_futures``, of
        where arms with a place claim will be."""
        held = self._held(i)
        if len(self.arms) > 1:
            t0 = self.tick
            every = self.cfg.reservation_every_steps
            for j, commit in self.commits.items():
                if j == i:
                    continue
                helds = {i: held, j: commit.held}
                margin = self.cfg.arm_clearance_m if clearance_m is None else clearance_m
                if not self.scene.arms_clear({i: traj.q_rad[0], j: commit.q_at(t0)}, helds, margin):
                    # Already closer than the clearance (tracking error at the end of the last
                    # moves): nothing could move any more; keep the escape clearance instead.
                    margin = min(margin, self.cfg.arm_escape_clearance_m)
                horizon = max(len(traj), commit.start_tick + len(commit.trajectory) - t0)
                ks = [*range(0, horizon, every), horizon - 1]
                for k in ks:
                    qi = traj.q_rad[min(k, len(traj) - 1)]
                    qj = commit.q_at(t0 + k)
                    if not self.scene.arms_clear({i: qi, j: qj}, helds, margin):
                        return False
            if avoid_place_futures and not self._clear_of_place_futures(i, traj, held):
                return False
        self.commits[i] = Commit(self.tick, traj, held)
        return True

    def _hold_commit(self, i: int) -> None:
        q = self.arms[i].joint_positions()
        self.commits[i] = Commit(self.tick, Trajectory(q[None], np.zeros((1, 6))), self._held(i))

    def _move(
        self,
        i: int,
        traj: Trajectory | str,
        stop=None,
        may_give_way: bool = False,
        detours: Callable[[], Iterator[Trajectory]] | None = None,
        hand_over: bool = False,
    ) -> Generator[None, None, MotionOutcome]:
        """Follow ``traj`` once it can be reserved against the other arms (see ``_reserve``).
        While it waits: with ``may_give_way``, an approach gives up for an arm that is placing
        (``GAVE_WAY``); with ``detours``, after ``give_way_after_s`` and then every second, the
        first other trajectory to the same end that can be reserved is taken instead; with
        ``hand_over``, after ``give_way_after_s`` it gives up (``HANDED_OVER``) while another
        arm waits for this one's place claim."""
        if isinstance(traj, str):
            return MotionOutcome(False, traj, 0)
        arm = self.arms[i]
        waited = 0.0
        next_detour = self.cfg.give_way_after_s
        while not self._reserve(i, traj, avoid_place_futures=may_give_way):
            self.waiting[i] = True
            yield from wait(arm, 0.05)
            waited += 0.05
            self.waiting[i] = False
            if (
                waited >= self.cfg.mutual_wait_s
                and any(self.waiting.get(j) for j in self.commits if j != i)
                and self._reserve(i, traj, clearance_m=self.cfg.arm_escape_clearance_m)
            ):
                # Both arms wait for each other: one moves with the escape clearance.
                self.events.append(
                    f"t={self._now_s():.2f}s arm {i} moved closer to the other arm "
                    f"after {waited:.2f} s of waiting for each other"
                )
                break
            if waited > self.cfg.max_wait_s:
                return MotionOutcome(False, "waited too long for the other arm", 0)
            if detours is not None and waited >= next_detour:
                next_detour += 1.0
                detour = next((d for d in detours() if self._reserve(i, d)), None)
                if detour is not None:
                    self.events.append(
                        f"t={self._now_s():.2f}s arm {i} took a detour after {waited:.2f} s"
                    )
                    traj = detour
                    break
            if (
                hand_over
                and waited >= self.cfg.give_way_after_s
                and any(j != i for j in self.claim_wanted)
            ):
                return MotionOutcome(False, HANDED_OVER, 0)
            if (
                may_give_way
                and waited >= self.cfg.give_way_after_s
                and any(j != i for j in self.placing)
            ):
                return MotionOutcome(False, GAVE_WAY, 0)
            # The world may have changed while waiting: re-plan straight from where we are.
        if waited > 0:
            self.wait_s[i] += waited
            self.events.append(
                f"t={self._now_s():.2f}s arm {i} waited {waited:.2f} s for the other arm"
            )
        out = yield from follow(arm, traj, stop=stop)
        self._hold_commit(i)
        return out

    def _hand_over_claim(self, i: int) -> None:
        """Arm ``i``'s transport waits for an arm that waits for ``i``'s claim: the claim goes
        to that arm (``i`` then waits for it in turn)."""
        j = next(j for j in self.claim_wanted if j != i)
        self.placing.pop(i, None)
        self.place_future.pop(i, None)
        self.placing[j] = self.claim_wanted[j]
        self.events.append(f"t={self._now_s():.2f}s arm {i} handed its place claim to arm {j}")

    def _claim_place(self, i: int, xy: np.ndarray, stop) -> Generator[None, None, None]:
        """Claim the place at ``xy``; while another arm's claim lies within ``task_spacing_m``,
        wait with the object at a waiting pose out of the other's way (:meth:`_go_ready`; where
        none is reachable, where the arm is). The simulated-time budget bounds the wait."""

        def free() -> bool:
            return all(
                float(np.linalg.norm(xy - other)) >= self.cfg.task_spacing_m
                for j, other in self.placing.items()
                if j != i
            )

        if not free():
            self.claim_wanted[i] = np.asarray(xy, dtype=np.float64)
            try:
                yield from self._go_ready(i, stop)
                waited = 0.0
                while not free():
                    yield from wait(self.arms[i], 0.05)
                    waited += 0.05
            finally:
                self.claim_wanted.pop(i, None)
            self.wait_s[i] += waited
            self.events.append(f"t={self._now_s():.2f}s arm {i} waited {waited:.2f} s to place")
        self.placing[i] = np.asarray(xy, dtype=np.float64)

    def _place_future(
        self, i: int, q_above: np.ndarray, tool_release: Pose, hover_place: float
    ) -> list[tuple[np.ndarray, Held | None]]:
        """Key configurations of arm ``i`` from above its place to its start configuration:
        above the place and at the release (holding the object), after the retreat, above
        it, and along the joint move home."""
        arm = self.arms[i]
        held = self._held(i)
        ok = upright(arm)
        out: list[tuple[np.ndarray, Held | None]] = [(q_above, held)]
        q_rel = arm.solve_ik(tool_release, q_above, accept=ok)
        if q_rel is None:
            return out
        out.append((q_rel, held))
        back = retreat_pose(tool_release, self.cfg.leg.retreat_m)
        q_last = q_rel
        for pose in (back, at_height(back, hover_place)):
            q = arm.solve_ik(pose, q_last, accept=ok)
            if q is None:
                return out
            out.append((q, None))
            q_last = q
        for share in (0.25, 0.5, 0.75, 1.0):
            out.append((q_last + share * (self.ready_qs[i] - q_last), None))
        return out

    def _clear_of_place_futures(self, i: int, traj: Trajectory, held: Held | None) -> bool:
        """Whether ``traj`` of arm ``i`` keeps clear of where arms with a place claim will be."""
        every = self.cfg.reservation_every_steps
        for j, future in self.place_future.items():
            if j == i:
                continue
            for k in [*range(0, len(traj), every), len(traj) - 1]:
                for q_j, held_j in future:
                    if not self.scene.arms_clear(
                        {i: traj.q_rad[k], j: q_j}, {i: held, j: held_j}, self.cfg.arm_clearance_m
                    ):
                        return False
        return True
