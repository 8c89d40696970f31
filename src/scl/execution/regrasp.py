"""Grasp and re-grasp search: how to bring one object from where it is to its goal.

A suction grasp only rotates the object with the tool, and the tool can point the cup anywhere
from straight down to horizontal. The goal orientation is reachable directly when one cup site
faces up (or sideways) both where the object is now and at the goal; otherwise the object is
first set down on the table, in a free spot of the re-grasp area, in another stable resting
orientation, and picked again by another face ("re-grasp via the table"), up to twice.

Candidates are ranked by a cheap score (cup tilt at both ends — a straight-down cup is the most
robust — and how far the wrist would point away from the arm's base), then solved by IK and
collision-checked in that order until one passes (:mod:`scl.execution.legs`). The goal may be
replaced by any of its symmetric copies: a cube turned a quarter turn is in place (CONTRACT §7).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from scl.core.geometry import Pose, quat_from_axis_angle, quat_multiply
from scl.execution.grasps import CupSite, cup_sites
from scl.execution.hardware import Arm
from scl.execution.legs import (
    Heights,
    Leg,
    LegConfig,
    LegPlan,
    check_leg_paths,
    grasp_is_clear,
    solve_leg,
    upright,
)
from scl.execution.planning_scene import Margins, PlanningScene
from scl.objects.catalog import get_class
from scl.objects.resting import rested_pose, table_orientations
from scl.objects.symmetry import SYMMETRIES

FloatArray = NDArray[np.float64]

PSI_GRID_RAD = tuple(k * math.pi / 6 for k in range(12))
"""Cup rotations about the face normal that are tried (the cup is round: any is a grasp)."""


@dataclass(frozen=True)
class SearchConfig:
    """Effort limits of the search."""

    direct_candidates: int = 24
    regrasp_orientations: int = 8
    regrasp_candidates_per_leg: int = 10
    spots_per_orientation: int = 3
    max_regrasps: int = 2
    yaws_rad: tuple[float, ...] = tuple(k * math.pi / 4 for k in range(8))
    spot_clearance_m: float = 0.085
    """A re-grasp spot keeps this horizontal distance from every other object's centre."""
    site_rim_clearance_m: float = 0.002
    """A tilted cup's lowest rim point stays this high above the table."""
    lift_slides_m: tuple[float, ...] = ()
    """Sideways lengths of the sliding lifts (``LegPlan.lift_slide_m``, in the eight directions
    of ``yaws_rad``) tried when a leg's straight lift is blocked; none by default (the closed
    loop's last resort tries them)."""


@dataclass(frozen=True)
class Route:
    """The legs that bring an object to its goal (the last one ends at the goal)."""

    legs: tuple[LegPlan, ...]

    @property
    def regrasps(self) -> int:
        return len(self.legs) - 1


def goal_equivalents(shape: str, goal: Pose) -> list[Pose]:
    """``goal`` and its symmetric copies (12 turns about z stand in for the cylinder's
    continuous symmetry)."""
    group = SYMMETRIES[shape]
    quats = list(group.quaternions)
    if group.continuous_z:
        turns = [quat_from_axis_angle([0, 0, 1], k * math.pi / 6) for k in range(12)]
        quats = [quat_multiply(t, s) for s in group.quaternions for t in turns]
    out = []
    for s in quats:
        out.append(Pose.from_arrays(goal.position_array, quat_multiply(goal.orientation_array, s)))
    return out


def _site_ok(site: CupSite, pose: Pose, on_table: bool, cup_radius_m: float, cfg: SearchConfig):
    """Cup tilt (rad) at ``pose`` when the site can be reached there, else ``None``."""
    R = pose.rotation_matrix
    n = R @ np.asarray(site.normal_object)
    if n[2] < -0.05:
        return None
    tilt = math.acos(float(np.clip(n[2], -1.0, 1.0)))
    if on_table:
        height = float(pose.transform_points(np.asarray([site.point_object]))[0, 2])
        if height - cup_radius_m * math.sin(tilt) < cfg.site_rim_clearance_m:
            return None
    return tilt


class RouteFinder:
    """Finds a :class:`Route` for one object with one arm (see the module docstring)."""

    def __init__(
        self,
        arm: Arm,
        arm_index: int,
        scene: PlanningScene,
        leg_config: LegConfig,
        search: SearchConfig,
        regrasp_spots_xy: Sequence[tuple[float, float]],
        margins: Margins | None = None,
    ) -> None:
        self.arm = arm
        self.arm_index = arm_index
        self.scene = scene
        self.cfg = leg_config
        self.search = search
        self.spots_xy = tuple(regrasp_spots_xy)
        self.margins = margins if margins is not None else Margins()
        self.cup_radius_m = arm.spec.tool.cup_radius_m
        T_tool_flange = np.linalg.inv(arm.spec.tool.T_flange_tool)
        wrist = T_tool_flange @ np.array([0.0, 0.0, -arm.spec.dh[5].d_m, 1.0])
        self._wrist_in_tool = wrist[:3]
        self.base_xy = arm.base_pose.position_array[:2]

    # ------------------------------------------------------------------ scoring

    def _direction_cost(self, tool: FloatArray) -> float:
        """0 when the wrist sits up and towards the arm's base from the cup, up to 2."""
        tip = tool[:3, 3]
        wrist = tool[:3, :3] @ self._wrist_in_tool
        toward = self.base_xy - tip[:2]
        norm = float(np.linalg.norm(toward))
        toward = toward / norm if norm > 1e-9 else np.zeros(2)
        pref = np.array([toward[0] * 0.707, toward[1] * 0.707, 0.707])
        return 1.0 - float(wrist @ pref / max(np.linalg.norm(wrist), 1e-9))

    def _ranked(
        self,
        shape: str,
        start: Pose,
        start_on_table: bool,
        goals: Sequence[Pose],
        goal_on_table: bool,
    ) -> list[tuple[float, CupSite, float, Pose]]:
        """Every (score, site, psi, goal) candidate for one leg, best first and diversified:
        the best cup rotation of every (site, goal) pair first, then the second best of every
        pair, … (a site blocked by a neighbour fails for every rotation alike)."""
        groups: list[list[tuple[float, CupSite, float, Pose]]] = []
        T_start = start.as_matrix()
        for site in cup_sites(shape, self.cup_radius_m):
            tilt_a = _site_ok(site, start, start_on_table, self.cup_radius_m, self.search)
            if tilt_a is None:
                continue
            for goal in goals:
                tilt_b = _site_ok(site, goal, goal_on_table, self.cup_radius_m, self.search)
                if tilt_b is None:
                    continue
                T_goal = goal.as_matrix()
                group = []
                for psi in PSI_GRID_RAD:
                    T_ot = site.T_object_tool(psi)
                    score = (
                        2.0 * (tilt_a + tilt_b)
                        + self._direction_cost(T_start @ T_ot)
                        + self._direction_cost(T_goal @ T_ot)
                        + 3.0 * float(np.linalg.norm(site.point_object)) / 0.03
                    )
                    group.append((score, site, psi, goal))
                group.sort(key=lambda c: c[0])
                groups.append(group)
        out: list[tuple[float, CupSite, float, Pose]] = []
        for rank in range(len(PSI_GRID_RAD)):
            out.extend(sorted((g[rank] for g in groups if len(g) > rank), key=lambda c: c[0]))
        return out

    def _promising(
        self,
        q_seed: FloatArray,
        object_id: int,
        site: CupSite,
        psi: float,
        start: Pose,
        goal: Pose,
    ) -> bool:
        """Whether the arm can hold the cup on ``site`` at rotation ``psi`` at the release
        (``goal`` raised by the release height) and, on some IK branch, at the grasp and the
        pre-grasp without touching the table or a neighbour: a few closed-form IK solves and the
        planning-scene checks of the grasp branches until one is clear (a few milliseconds),
        against ~30 ms for a full :func:`solve_leg`. The score of
        :meth:`_ranked` cannot tell which cup rotations the wrist reaches, nor which of them
        put the wrist on the table beside a low side face."""
        T_ot = site.T_object_tool(psi)
        ok = upright(self.arm)
        release = goal.as_matrix()
        release[2, 3] += self.cfg.release_height_m
        if self.arm.solve_ik(Pose.from_matrix(release @ T_ot), q_seed, accept=ok) is None:
            return False
        return grasp_is_clear(
            self.arm,
            self.arm_index,
            self.scene,
            q_seed,
            object_id,
            start,
            T_ot,
            self.cfg,
            self.margins,
        )

    # ------------------------------------------------------------------ solving

    def _solve(
        self,
        q_start: FloatArray,
        leg: Leg,
        heights: Heights,
        full: bool,
    ) -> LegPlan | str:
        """Local hover heights first; everything-clearing heights when those fail."""
        last: LegPlan | str = "not tried"
        for local in (True, False):
            plan = solve_leg(
                self.arm,
                self.arm_index,
                self.scene,
                q_start,
                leg,
                heights,
                self.cfg,
                self.margins,
                local=local,
            )
            if isinstance(plan, str):
                last = plan
                continue
            if not full:
                return plan
            reason = check_leg_paths(
                self.arm, self.arm_index, self.scene, q_start, plan, self.cfg, self.margins
            )
            if reason is None:
                return plan
            if reason.startswith("lift:"):
                slid = self._sliding_lift(q_start, plan)
                if slid is not None:
                    return slid
            last = reason
        return last

    def _sliding_lift(self, q_start: FloatArray, plan: LegPlan) -> LegPlan | None:
        """``plan`` with the first sliding lift of ``SearchConfig.lift_slides_m`` whose motions
        are all clear, shortest first (``None``: none is)."""
        for length in self.search.lift_slides_m:
            for yaw in self.search.yaws_rad:
                slide = length * np.array([math.cos(yaw), math.sin(yaw)])
                slid = replace(plan, lift_slide_m=slide)
                reason = check_leg_paths(
                    self.arm, self.arm_index, self.scene, q_start, slid, self.cfg, self.margins
                )
                if reason is None:
                    return slid
        return None

    def _first_leg(
        self,
        q_start: FloatArray,
        object_id: int,
        shape: str,
        start: Pose,
        start_on_table: bool,
        goals: Sequence[Pose],
        goal_on_table: bool,
        supports: tuple[int, ...],
        heights: Heights,
        limit: int,
        full: bool,
    ) -> tuple[LegPlan | None, str]:
        last = "no cup site faces up both before and after"
        tried = 0
        for _, site, psi, goal in self._ranked(shape, start, start_on_table, goals, goal_on_table):
            if tried >= limit:
                break
            if not self._promising(q_start, object_id, site, psi, start, goal):
                if tried == 0:
                    last = (
                        "no cup site and rotation the arm reaches both before and after "
                        "(clear of the table and neighbours at the grasp)"
                    )
                continue
            tried += 1
            leg = Leg(object_id, shape, site, psi, start, goal, goal_on_table, supports)
            plan = self._solve(q_start, leg, heights, full)
            if not isinstance(plan, str):
                return plan, ""
            last = plan
        return None, last

    def free_spots(
        self, believed: Mapping[int, Pose], exclude: int, near_xy: FloatArray
    ) -> list[FloatArray]:
        """Re-grasp spots clear of every other object, nearest to ``near_xy`` first."""
        others = [pose.position_array[:2] for oid, pose in believed.items() if oid != exclude]
        spots = []
        for xy in self.spots_xy:
            xy = np.asarray(xy, dtype=np.float64)
            if all(np.linalg.norm(xy - o) >= self.search.spot_clearance_m for o in others):
                spots.append(xy)
        spots.sort(key=lambda xy: float(np.linalg.norm(xy - near_xy)))
        return spots

    def find(
        self,
        q_start: FloatArray,
        object_id: int,
        shape: str,
        start: Pose,
        start_on_table: bool,
        goal: Pose,
        goal_supports: tuple[int, ...],
        believed: Mapping[int, Pose],
        shapes: Mapping[int, str],
        goal_on_table: bool = False,
    ) -> Route | str:
        """A route for ``object_id`` from ``start`` to ``goal`` (or why there is none).

        The first leg is fully checked (every motion), and so is the last one (from the
        previous leg's end; its lowering into the goal does not depend on where the object was
        set down before, and a route whose final lowering is blocked — a goal under an
        overhang — would otherwise be re-planned after every put-down and re-grasped until the
        action cap); legs between are checked at their key configurations. Every leg after the
        first is re-planned from the observed pose after the previous one."""
        top_z = Heights.of(shapes, {k: v for k, v in believed.items() if k != object_id})
        goals = goal_equivalents(shape, goal)
        plan, why = self._first_leg(
            q_start,
            object_id,
            shape,
            start,
            start_on_table,
            goals,
            goal_on_table,
            goal_supports,
            top_z,
            self.search.direct_candidates,
            True,
        )
        if plan is not None:
            return Route((plan,))
        reasons = [f"direct: {why}"]
        cls = get_class(shape)
        spots = self.free_spots(believed, object_id, start.position_array[:2])
        if not spots:
            return "no free re-grasp spot; " + reasons[0]

        # One re-grasp: start → M (table) → goal; then two: start → M1 → M2 → goal.
        def via_lists():
            mids = self._intermediates(cls, shape, start, start_on_table, goals, spots)
            limit = self.search.regrasp_orientations * self.search.spots_per_orientation
            for mid in mids[:limit]:
                yield [mid]
            if self.search.max_regrasps >= 2:
                for pair in self._two_intermediates(
                    cls, shape, start, start_on_table, goals, spots
                ):
                    yield list(pair)

        for via in via_lists():
            route = self._via(
                q_start,
                object_id,
                shape,
                start,
                start_on_table,
                via,
                goals,
                goal_on_table,
                goal_supports,
                top_z,
            )
            if isinstance(route, Route):
                return route
            reasons.append(route)
        return "; ".join(reasons[:3])

    def _table_poses(self, cls, spots: Sequence[FloatArray]) -> list[tuple[Pose, FloatArray]]:
        out = []
        for rest in table_orientations(cls.name):
            for yaw in self.search.yaws_rad:
                for xy in spots[: self.search.spots_per_orientation]:
                    pose = rested_pose(cls, rest, yaw, np.array([xy[0], xy[1], 0.0005]))
                    out.append((pose, xy))
        return out

    def _link_score(self, shape: str, a: Pose, a_table: bool, b: Sequence[Pose], b_table: bool):
        best = None
        for site in cup_sites(shape, self.cup_radius_m):
            ta = _site_ok(site, a, a_table, self.cup_radius_m, self.search)
            if ta is None:
                continue
            for g in b:
                tb = _site_ok(site, g, b_table, self.cup_radius_m, self.search)
                if tb is not None and (best is None or ta + tb < best):
                    best = ta + tb
        return best

    def _intermediates(self, cls, shape, start, start_on_table, goals, spots) -> list[Pose]:
        scored = []
        for pose, xy in self._table_poses(cls, spots):
            s1 = self._link_score(shape, start, start_on_table, [pose], True)
            if s1 is None:
                continue
            s2 = self._link_score(shape, pose, True, goals, False)
            if s2 is None:
                continue
            dist = float(np.linalg.norm(xy - start.position_array[:2]))
            scored.append((s1 + s2 + 2.0 * dist, pose))
        scored.sort(key=lambda c: c[0])
        return [pose for _, pose in scored]

    def _two_intermediates(self, cls, shape, start, start_on_table, goals, spots):
        poses = [pose for pose, _ in self._table_poses(cls, spots[:1])]
        firsts = [
            p
            for p in poses
            if self._link_score(shape, start, start_on_table, [p], True) is not None
        ]
        lasts = [p for p in poses if self._link_score(shape, p, True, goals, False) is not None]
        pairs = []
        for a in firsts:
            for b in lasts:
                s = self._link_score(shape, a, True, [b], True)
                if s is not None:
                    pairs.append((s, a, b))
        pairs.sort(key=lambda c: c[0])
        return [(a, b) for _, a, b in pairs[: self.search.regrasp_orientations]]

    def _via(
        self,
        q_start,
        object_id,
        shape,
        start,
        start_on_table,
        mids: list[Pose],
        goals,
        goal_on_table,
        goal_supports,
        top_z,
    ) -> Route | str:
        legs: list[LegPlan] = []
        q = q_start
        here, here_table = start, start_on_table
        limit = self.search.regrasp_candidates_per_leg
        for k, target in enumerate([*mids, None]):
            last = target is None
            plan, why = self._first_leg(
                q,
                object_id,
                shape,
                here,
                here_table,
                goals if last else [target],
                goal_on_table if last else True,
                goal_supports if last else (),
                top_z,
                limit,
                k == 0 or last,
            )
            if plan is None:
                return f"re-grasp leg {k + 1}: {why}"
            legs.append(plan)
            q = plan.q_above_place
            here, here_table = plan.leg.place_pose, True
        return Route(tuple(legs))
