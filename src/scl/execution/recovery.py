"""Closed-loop recovery: looks, corrections, pushes, taking a neighbour off, the last resort.

After a place or a failure the closed loop waits until the cameras see the scene still, looks
(:meth:`RecoveryMixin._verify`), and queues corrections of placed blocks that are off; a block
without a route is pushed, has a neighbour taken off the structure for it, or is tried once
more with the last resort's margins before it fails. Part of
:class:`~scl.execution.executor.Episode` (its state lives there).
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass, replace

import numpy as np

from scl.core.geometry import Pose
from scl.execution.config import ExecutorConfig
from scl.execution.legs import (
    Heights,
    LegPlan,
    check_leg_paths,
    solve_leg,
)
from scl.execution.motion import (
    joint_trajectory,
    linear_trajectory,
    wait,
)
from scl.execution.observer import Sighting
from scl.execution.push import PushPlan, plan_pushes
from scl.execution.result import (
    IN_PLACE_ORIENTATION,
    IN_PLACE_POSITION_M,
    ActionRecord,
    object_errors,
)
from scl.execution.tasks import LegOutcome


@dataclass(frozen=True)
class Discrepancy:
    """How far off its goal the cameras saw a placed object: the position offset (world, m)
    and the symmetry-aware orientation error."""

    offset_m: tuple[float, float, float]
    orientation_error_sym: float

    @staticmethod
    def of(seen: Pose, goal: Pose, orientation_error_sym: float) -> Discrepancy:
        d = seen.position_array - goal.position_array
        return Discrepancy((float(d[0]), float(d[1]), float(d[2])), orientation_error_sym)

    def same_as(self, other: Discrepancy, cfg: ExecutorConfig) -> bool:
        """Whether the two sightings are the same discrepancy (within the config's
        ``unchanged_*`` tolerances): a correction in between changed nothing."""
        shift = float(np.linalg.norm(np.subtract(self.offset_m, other.offset_m)))
        turn = abs(self.orientation_error_sym - other.orientation_error_sym)
        return shift <= cfg.unchanged_position_m and turn <= cfg.unchanged_orientation


class RecoveryMixin:
    """Recovery of an :class:`~scl.execution.executor.Episode` (module docstring)."""

    def _give_up_or_retry(self, oid: int, reason: str) -> None:
        self.retries[oid] = self.retries.get(oid, 0) + 1
        self.events.append(f"t={self._now_s():.2f}s object {oid}: {reason}")
        if not self.cfg.closed_loop or self.retries[oid] > self.cfg.max_corrections_per_object:
            self.status[oid] = "failed"
        else:
            self.status[oid] = "todo"
            self.kind[oid] = "correction"

    def _may_push(self, oid: int) -> bool:
        return (
            self.cfg.closed_loop
            and self._on_table(oid)
            and self.pushes[oid] < self.cfg.max_pushes_per_object
        )

    def _choose_push(
        self, i: int, oid: int, goal: Pose, supports: tuple[int, ...]
    ) -> PushPlan | str:
        """The first checked push of ``oid`` towards arm ``i`` (:mod:`scl.execution.push`)
        after which the route search finds a route (at most ``push_routes_tried`` searched),
        or why there is none."""
        arm = self.arms[i]
        poses, shapes = self._sync_scene(i)
        why, tried = "no push keeps the margins", 0
        for candidate in plan_pushes(
            arm,
            i,
            self.scene,
            arm.joint_positions(),
            oid,
            self.shapes[oid],
            self.belief[oid],
            self.cfg.push,
            self.cfg.leg,
            self.cfg.margins,
        ):
            if isinstance(candidate, str):
                why = candidate
                continue
            if tried >= self.cfg.push_routes_tried:
                break
            tried += 1
            after = candidate.expected_pose
            self.scene.move_object(oid, after)
            try:
                route = self.finders[i].find(
                    candidate.q_above_rad,
                    oid,
                    self.shapes[oid],
                    after,
                    True,
                    goal,
                    supports,
                    {**poses, oid: after},
                    shapes,
                )
            finally:
                self.scene.move_object(oid, self.belief[oid])
            if not isinstance(route, str):
                return candidate
            why = f"no route after the push: {route}"
        return why

    def _push(
        self, i: int, oid: int, goal: Pose, supports: tuple[int, ...]
    ) -> Generator[None, None, bool]:
        """Closed loop, no route for ``oid`` where it lies on the table: push it along
        :meth:`_choose_push`'s line (towards arm ``i``'s base where one is clear), then look
        for it where the push was to leave it.
        Whether it was pushed."""
        chosen = self._choose_push(i, oid, goal, supports)
        if isinstance(chosen, str):
            self.events.append(f"t={self._now_s():.2f}s object {oid}: not pushed: {chosen[:200]}")
            return False
        arm, cfg, speed = self.arms[i], self.cfg.leg, self.cfg.push.speed_m_s
        self.pushes[oid] += 1
        start = self._now_s()
        moves = (
            lambda: joint_trajectory(
                arm, arm.joint_positions(), chosen.q_above_rad, cfg.joint_speed_rad_s
            ),
            lambda: linear_trajectory(
                arm, arm.joint_positions(), chosen.tool_start, cfg.descend_speed_m_s
            ),
            lambda: linear_trajectory(arm, arm.joint_positions(), chosen.tool_end, speed),
            lambda: linear_trajectory(arm, arm.joint_positions(), chosen.tool_back, speed),
            lambda: linear_trajectory(
                arm, arm.joint_positions(), chosen.tool_above_back, cfg.lift_speed_m_s
            ),
        )
        reason = "pushed"
        for move in moves:
            out = yield from self._move(i, move())
            if not out.success:
                reason = f"push: {out.reason}"
                break
        self.actions.append(
            ActionRecord(i, oid, "push", reason == "pushed", reason, start, self._now_s())
        )
        yield from self._wait_rest(i, None)
        if reason == "pushed" and self.observer is not None:
            # The motion model: a pushed block is looked for where the push was to leave it
            # (beyond the cameras' regions of interest, where it stays believed).
            self.observer.expect(oid, chosen.expected_pose)
            self.belief[oid] = chosen.expected_pose
        self.belief.update(self._look().poses)
        base_xy = arm.base_pose.position_array[:2]
        now_m = float(np.linalg.norm(self.belief[oid].position_array[:2] - base_xy))
        self.events.append(
            f"t={self._now_s():.2f}s object {oid}: {reason} by arm {i} "
            f"(now {now_m:.3f} m from its base)"
        )
        return True

    def _may_unbuild(self, oid: int) -> bool:
        """Closed loop: once waiting has not helped (:meth:`_waited_in_vain`)."""
        if not self.cfg.closed_loop or self.unbuilds[oid] >= self.cfg.max_unbuilds_per_object:
            return False
        return self._waited_in_vain(oid)

    def _waited_in_vain(self, oid: int) -> bool:
        """Whether ``oid`` was deferred before for want of a route, or nothing else is left to
        do (a deferral would end the episode): the other work placed since may have made its
        route, and a push or an unbuild is the riskier way."""
        others = any(st in ("todo", "active") for o, st in self.status.items() if o != oid)
        return self.no_routes.get(oid, 0) >= 1 or not (others or self.pending_clear)

    def _unbuild_candidates(self, oid: int, goal: Pose) -> list[int]:
        """Placed neighbours that could be taken off the structure for ``oid``: near its pick
        or goal, nothing resting on them, none it must be placed after (its supports among
        them); nearest first."""
        here = [self.belief[oid].position_array[:2], goal.position_array[:2]]
        before = self._placed_before(oid)
        near = []
        for b, st in self.status.items():
            if b == oid or st != "placed" or b in before or self._held_by_any(b):
                continue
            xy = self.belief[b].position_array[:2]
            d = min(float(np.linalg.norm(xy - h)) for h in here)
            if d <= self.cfg.unbuild_radius_m and not self._sitting_on(b):
                near.append((d, b))
        return [b for _, b in sorted(near)[: self.cfg.unbuild_probes]]

    def _placed_before(self, oid: int) -> set[int]:
        """Objects that must be placed before ``oid``: its supports and those of
        ``place_first``, transitively (taking one off for ``oid`` would close a cycle)."""
        seen: set[int] = set()
        stack = [oid]
        while stack:
            x = stack.pop()
            for y in (*self.supports.get(x, ()), *self.place_first.get(x, ())):
                if y not in seen:
                    seen.add(y)
                    stack.append(y)
        return seen

    def _unbuild(self, i: int, oid: int, goal: Pose, supports: tuple[int, ...], why: str) -> bool:
        """Closed loop, no route for ``oid``: take off the structure the first placed
        neighbour (:meth:`_unbuild_candidates`) without which the route search finds a route
        for ``oid``, and with ``oid`` at its goal one for the neighbour from the table back
        to its own; it is cleared to the table now and placed again after ``oid``. Whether
        one was."""
        poses, shapes = self._sync_scene(i)
        q = self.arms[i].joint_positions()
        found = None
        try:
            for b in self._unbuild_candidates(oid, goal):
                without = {k: v for k, v in poses.items() if k != b}
                start = self.belief[oid]
                if not self._route_exists(
                    i, q, oid, start, self._on_table(oid), goal, supports, without, shapes
                ):
                    continue
                back = self._clear_goal(b)
                if self._route_exists(
                    i,
                    q,
                    b,
                    back,
                    True,
                    self.goal[b],
                    self.supports.get(b, ()),
                    {**without, oid: goal},
                    shapes,
                ):
                    found = b
                    break
        finally:
            self.scene.sync_objects(shapes, poses)
        if found is None:
            return False
        self.unbuilds[oid] += 1
        self.unbuilt_for[oid].append(found)
        self.unbuild_kind[found] = self.kind[found]
        self.place_first[found] = (*self.place_first.get(found, ()), oid)
        self.pending_clear.append(found)
        self.status[oid] = "todo"
        self.events.append(
            f"t={self._now_s():.2f}s object {oid}: no route: {why[:200]}; first take {found} "
            "off the structure (placed again after it)"
        )
        return True

    def _route_exists(
        self,
        i: int,
        q: np.ndarray,
        oid: int,
        start: Pose,
        start_on_table: bool,
        goal: Pose,
        supports: tuple[int, ...],
        poses: dict[int, Pose],
        shapes: dict[int, str],
    ) -> bool:
        """Whether arm ``i``'s route search finds a route for ``oid`` among ``poses``."""
        self.scene.sync_objects(shapes, poses)
        route = self.finders[i].find(
            q, oid, self.shapes[oid], start, start_on_table, goal, supports, poses, shapes
        )
        return not isinstance(route, str)

    def _stop_waiting_for(self, oid: int, taken: list[int]) -> None:
        """The neighbours ``taken`` off the structure for ``oid`` no longer wait for it."""
        for b in taken:
            self.place_first[b] = tuple(x for x in self.place_first[b] if x != oid)
            self.unbuilt_for[oid].remove(b)

    def _defer(self, oid: int, reason: str) -> None:
        """No route for ``oid`` now: it waits until other actions have been done (moved
        neighbours may free its way; planning takes no simulated time, so trying again at once
        would find the same) — 1, 2, 4, … of them — at most ``max_no_route_retries`` times."""
        self.no_routes[oid] = self.no_routes.get(oid, 0) + 1
        self.events.append(f"t={self._now_s():.2f}s object {oid}: {reason}")
        # Still no route: the neighbours taken off for it need not wait for it any longer.
        self._stop_waiting_for(oid, list(self.unbuilt_for[oid]))
        if self.kind[oid] == "correction" and self._believed_in_place(oid):
            # Corrected only to keep a margin (``correction_fraction``), it is in place as it
            # stands: left so, what rests on it can go on (it would wait for it, and fail with
            # it when the deferrals run out).
            self.status[oid] = "placed"
            self.left_as_is.add(oid)
            self.events.append(f"t={self._now_s():.2f}s object {oid}: in place, left as it is")
            return
        if self.no_routes[oid] > self.cfg.max_no_route_retries:
            if not self._to_last_resort(oid):
                self.status[oid] = "failed"
        else:
            self.status[oid] = "todo"
            self.retry_after[oid] = len(self.actions) + 2 ** (self.no_routes[oid] - 1)

    def _to_last_resort(self, oid: int) -> bool:
        """Closed loop: ``oid``, about to be given up for want of a route, gets one more search
        with the last-resort margins, at once (``False``: it had it already, or open loop)."""
        if not self.cfg.closed_loop or oid in self.last_resort:
            return False
        self.last_resort.add(oid)
        self.status[oid] = "todo"
        self.retry_after.pop(oid, None)
        self.events.append(f"t={self._now_s():.2f}s object {oid}: no route: last-resort margins")
        return True

    def _waiting_in_vain(self) -> list[int]:
        """Objects waiting to be tried again after more actions when no action is left that
        could come first (nothing else to do, no arm busy): the wait would end the episode."""
        if any(o is not None for o in self.active.values()) or self.pending_clear:
            return []
        return [o for o in self.retry_after if self.status[o] == "todo"]

    def _replan_leg(self, i: int, plan: LegPlan) -> LegPlan | str:
        """The same grasp choice from the object's newly observed pose."""
        leg = replace(plan.leg, pick_pose=self.belief[plan.leg.object_id])
        top = Heights.of(
            self.shapes, {o: pose for o, pose in self.belief.items() if o != leg.object_id}
        )
        q = self.arms[i].joint_positions()
        plan = solve_leg(self.arms[i], i, self.scene, q, leg, top, self.cfg.leg, self.cfg.margins)
        if isinstance(plan, str):
            return plan
        reason = check_leg_paths(
            self.arms[i], i, self.scene, q, plan, self.cfg.leg, self.cfg.margins
        )
        return plan if reason is None else reason

    def _after_failure(self, i: int, oid: int, outcome: LegOutcome) -> Generator[None, None, None]:
        if self.cfg.closed_loop:  # the open loop observes nothing
            yield from self._wait_rest(i, None)
            sighting = self._look()
            self.belief.update(sighting.poses)
        self._give_up_or_retry(oid, outcome.reason)
        if self.cfg.closed_loop:
            self._verify()

    def _wait_rest(self, i: int, oid: int | None) -> Generator[None, None, None]:
        """Wait (at most ``rest_timeout_s``) until the cameras see nothing move where the robot
        is about to look: around ``oid``'s believed pose, or over the build and re-grasp areas
        (:class:`RestProbe`)."""
        probe = self._rest_probe
        if oid is not None:
            centers = [tuple(float(v) for v in self.belief[oid].position_array[:2])]
        else:
            centers = list(self.cfg.rest_probe.centers_xy)
        probe.start(centers)
        every = max(1, round(self.cfg.rest_probe.every_s * 240))
        ticks = [0]

        def at_rest() -> bool:
            ticks[0] += 1
            return ticks[0] % every == 0 and probe.still(self.cell)

        yield from wait(self.arms[i], self.cfg.rest_timeout_s, at_rest)

    def _look(self) -> Sighting:
        """Closed loop: what the observer sees now."""
        assert self.observer is not None  # checked at construction for the closed loop
        return self.observer.observe(self.cell)

    def _verify(self) -> None:
        """Closed loop: observe everything, queue corrections of placed objects that are off."""
        sighting = self._look()
        self.belief.update(sighting.poses)
        frac = self.cfg.correction_fraction
        busy = {o for o in self.active.values() if o is not None}
        for oid, st in self.status.items():
            if st != "placed" or oid in busy:
                continue
            if oid in self.left_as_is:
                if self._believed_in_place(oid):
                    continue
                self.left_as_is.discard(oid)
            dp, _, ds, _ = object_errors(self.shapes[oid], self.belief[oid], self.goal[oid])
            if dp > frac * IN_PLACE_POSITION_M or ds > frac * IN_PLACE_ORIENTATION:
                seen = Discrepancy.of(self.belief[oid], self.goal[oid], ds)
                if oid in self.futile and seen.same_as(self.futile[oid], self.cfg):
                    continue  # still as it was left
                before = self.corrected_from.get(oid)
                if before is not None and seen.same_as(before, self.cfg):
                    # Re-placing it changed nothing the cameras can see: the difference lies
                    # between what they read and the goal (a misread block, or a goal that
                    # cannot be met), and another try would only disturb its neighbours.
                    self.futile[oid] = seen
                    self.events.append(
                        f"t={self._now_s():.2f}s object {oid} off by {1000 * dp:.1f} mm / "
                        f"{ds:.3f} as before its correction: left as it stands"
                    )
                    continue
                self.futile.pop(oid, None)
                self.corrected_from[oid] = seen
                self.retries[oid] += 1
                self.events.append(
                    f"t={self._now_s():.2f}s object {oid} off by {1000 * dp:.1f} mm / {ds:.3f}: "
                    "correcting"
                )
                if self.retries[oid] > self.cfg.max_corrections_per_object:
                    self.status[oid] = "failed"
                else:
                    self.status[oid] = "todo"
                    self.kind[oid] = "correction"

    def _maybe_nudge(self) -> None:
        if not self._nudge_after or self._final_places < self._nudge_after[0]:
            return
        self._nudge_after.pop(0)
        placed = [o for o, st in self.status.items() if st == "placed" and not self._held_by_any(o)]
        if not placed:
            return
        oid = placed[int(self.rng.integers(len(placed)))]
        angle = float(self.rng.uniform(0, 2 * math.pi))
        pushed = self.cell.nudge_near(
            self.belief[oid].position_array,
            np.array([math.cos(angle), math.sin(angle)]),
            self.faults.nudge_speed_m_s,
            self.faults.nudge_duration_s,
        )
        if pushed is None:
            return
        self.fault_counts["nudges"] += 1
        self.events.append(f"t={self._now_s():.2f}s nudged object {oid} (injected)")
