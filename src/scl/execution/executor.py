"""Execute a plan with one or two simulated UR5e arms: open loop, closed loop, with faults.

The robot side of an episode. It knows the plan (perception's ids, classes and estimated
poses) and what its work cell's sensors tell it (:mod:`scl.execution.hardware`: cameras, joint
encoders, the vacuum's seal sensor, contact at the cup, the clock); it never reads the
simulator's bodies, poses or speeds, nor a scene file. The world side builds the cell and
scores the episode afterwards (:func:`scl.sim.episode.execute_plan`). Real physics throughout:
the arms move only through their joint motors (240 Hz), objects move only when the suction cup
holds them or when something pushes them; nothing is teleported and no mass is changed.

**Open loop** executes every step once: the route of each object (direct, or via re-grasps on
the table; :mod:`scl.execution.regrasp`) is planned from the plan's pick pose and what the
executor believes about the world (the plan's poses, updated with the commanded place poses).
It observes nothing: an object put down for a re-grasp is believed where it was commanded and
picked again from there after ``open_loop_settle_s``; a lost grip fails the object, and its
belief stays where it was picked.

**Closed loop** re-observes the whole scene after every place (an :class:`Observer`: the
cameras and perception, or an oracle ablation), compares every placed object with its target
(the contract's thresholds scaled by ``correction_fraction``), and corrects: objects resting on
an object to fix are moved off to the table first, the object is re-picked from where it is and
re-placed, the others are put back. A lost grip or a failed pick is re-planned from the observed
pose. Retries are bounded per object and per episode; every corrective action counts as a step.

**Two arms** share one clock: each arm runs a program (a generator advanced once per simulation
step, :mod:`scl.execution.motion`); an object may be started once all its supports are placed,
so steps of one level and of independent substructures run at the same time. Before any
trajectory starts it is checked, time-indexed, against the other arm's committed trajectory
(both arms and what they hold keep ``arm_clearance_m`` apart, the other arm holding its last
configuration after its commitment ends); a trajectory that would come too close waits. This is
a reservation scheme on swept volumes in time: the arms never collide by construction.

**Budgets**: a simulated-time budget (per object) and a wall-time budget end an episode with a
recorded failure instead of hanging.

**Where things are.** This module holds the episode loop: set-up, the clock, each arm's
program and the choice of its next task. One leg's pick and place is
:mod:`scl.execution.pick_place`; looks, corrections, pushes and taking neighbours off are
:mod:`scl.execution.recovery`; reservations, place claims and waiting are
:mod:`scl.execution.two_arms`; the settings and the checks before any motion are
:mod:`scl.execution.config`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Generator, Mapping, Sequence
from dataclasses import replace

import numpy as np

from scl.core.geometry import Pose, quat_multiply, yaw_quat
from scl.execution.config import (
    ONE_ARM_BASES,
    TWO_ARM_BASES,
    ExecutionError,
    ExecutorConfig,
    FaultConfig,
    lowest_z,
    ready_q,
    start_configurations,
    validate_plan,
)
from scl.execution.hardware import Arm, Cell
from scl.execution.legs import (
    check_trajectory,
    release_margins_of,
)
from scl.execution.motion import (
    Trajectory,
    joint_trajectory,
    wait,
)
from scl.execution.observer import Observer
from scl.execution.order import contact_order, descent_blockers, place_first, release_blockers
from scl.execution.pick_place import PickPlaceMixin
from scl.execution.planning_scene import Held, PlanningScene
from scl.execution.recovery import Discrepancy, RecoveryMixin
from scl.execution.regrasp import RouteFinder
from scl.execution.rest import RestProbe
from scl.execution.result import (
    IN_PLACE_ORIENTATION,
    IN_PLACE_POSITION_M,
    ActionRecord,
    EpisodeResult,
    object_errors,
)
from scl.execution.tasks import GAVE_WAY, HANDED_OVER, Commit, Task, translated
from scl.execution.two_arms import TwoArmMixin
from scl.objects.catalog import get_class
from scl.objects.resting import rested_pose, table_orientations
from scl.planning.plan import Plan, plan_obstacles, plan_occupied
from scl.robot.ur5e_model import UR5eSpec

__all__ = [
    "GAVE_WAY",
    "HANDED_OVER",
    "ONE_ARM_BASES",
    "TWO_ARM_BASES",
    "Episode",
    "ExecutionError",
    "ExecutorConfig",
    "FaultConfig",
    "ideal_two_arm_ratio",
    "level_counts",
    "ready_q",
    "start_configurations",
    "validate_plan",
]


class _BudgetExceededError(Exception):
    """The episode's simulated-time or wall-time budget is used up."""


class Episode(PickPlaceMixin, TwoArmMixin, RecoveryMixin):
    """One execution of one plan in a work cell (see the module docstring).

    Args:
        plan: What to do, in perception's ids, with every step's class (``shape``).
        cell: The sensors and actuators (:class:`~scl.execution.hardware.Cell`), its arms at
            :func:`start_configurations`.
        config: How to execute.
        faults: Faults the cell injects (recovery tests).
        observer: Where the closed loop looks (required for ``closed_loop``).
    """

    def __init__(
        self,
        plan: Plan,
        cell: Cell,
        config: ExecutorConfig | None = None,
        faults: FaultConfig | None = None,
        observer: Observer | None = None,
    ) -> None:
        self.plan = plan
        self.cell = cell
        self.cfg = config if config is not None else ExecutorConfig()
        self.faults = faults if faults is not None else FaultConfig()
        self.observer = observer
        self.rng = np.random.default_rng(self.faults.seed)
        validate_plan(plan, self.cfg)
        if self.cfg.closed_loop and observer is None:
            raise ExecutionError("closed-loop execution needs an observer (where to look)")
        if len(cell.arms) != self.cfg.arms:
            raise ExecutionError(
                f"{self.cfg.arms} arm(s) configured, the cell has {len(cell.arms)}"
            )

    # ================================================================== set-up

    def _setup(self) -> None:
        cfg = self.cfg
        spec = UR5eSpec(tool=cfg.tool)
        self.arms: list[Arm] = list(self.cell.arms)
        self.vacuums = list(self.cell.vacuums)
        self.ready_qs: list[np.ndarray] = [arm.joint_positions() for arm in self.arms]
        """Where each arm started (its encoders at set-up): where it goes back to rest."""
        self.scene = PlanningScene(spec, cfg.bases())
        for i, arm in enumerate(self.arms):
            self.scene.set_arm(i, arm.joint_positions())
        spots = self._regrasp_spots()
        self.finders = [
            RouteFinder(arm, i, self.scene, cfg.leg, cfg.search, spots[i], cfg.margins)
            for i, arm in enumerate(self.arms)
        ]
        last = replace(cfg.last_resort_margins, arm_arm=cfg.margins.arm_arm)
        last_search = replace(cfg.search, lift_slides_m=cfg.last_resort_lift_slides_m)
        self.last_resort_finders = [
            RouteFinder(arm, i, self.scene, cfg.leg, last_search, spots[i], last)
            for i, arm in enumerate(self.arms)
        ]
        self.shapes: dict[int, str] = {s.initial_object: str(s.shape) for s in self.plan.steps}
        self.correspondence = {s.target_object: s.initial_object for s in self.plan.steps}
        self.goal = {s.initial_object: s.place_pose for s in self.plan.steps}
        self.step_of = {s.initial_object: s for s in self.plan.steps}
        t2i = self.correspondence
        supports: dict[int, list[int]] = {s.initial_object: [] for s in self.plan.steps}
        for a, b in self.plan.dependencies:
            if a in t2i and b in t2i:
                supports[t2i[a]].append(t2i[b])
        self.supports = {k: tuple(v) for k, v in supports.items()}
        self.belief: dict[int, Pose] = {s.initial_object: s.pick_pose for s in self.plan.steps}
        """Where the robot believes each block is: a planned one at its estimated pick pose,
        then where it was put, then where the cameras saw it; a block perception saw and the
        plan does not move (an obstacle) where perception saw it. A block perception missed
        is not in it."""
        for oid, (shape, pose) in plan_obstacles(self.plan).items():
            self.shapes[oid] = shape
            self.belief[oid] = pose
        self.scene.add_occupied(*plan_occupied(self.plan))
        self.status: dict[int, str] = {oid: "todo" for oid in self.goal}
        self.kind: dict[int, str] = {oid: "place" for oid in self.goal}
        self.retries: dict[int, int] = {oid: 0 for oid in self.goal}
        self.clear_requests: dict[int, int] = {oid: 0 for oid in self.goal}
        self.no_routes: dict[int, int] = {}
        self.left_as_is: set[int] = set()
        """Closed loop: placed objects whose margin correction found no route; corrected again
        only once out of the contract's in-place thresholds."""
        self.last_resort: set[int] = set()
        """Closed loop: objects whose route search now keeps ``last_resort_margins``."""
        self.corrected_from: dict[int, Discrepancy] = {}
        """Closed loop: object → how far off the cameras saw it when its last correction was
        queued."""
        self.futile: dict[int, Discrepancy] = {}
        """Closed loop: objects a correction did not change (seen as far off the same way
        after it as before): left as they stand while the cameras keep seeing them so."""
        self.retry_after: dict[int, int] = {}
        """Object without a route → the number of actions after which it is tried again."""
        self.pushes: dict[int, int] = {oid: 0 for oid in self.goal}
        self.unbuilds: dict[int, int] = {oid: 0 for oid in self.goal}
        self.unbuilt_for: dict[int, list[int]] = {oid: [] for oid in self.goal}
        """Object → the neighbours taken off the structure or off it for it (they wait until it
        is placed)."""
        self.unbuild_kind: dict[int, str] = {}
        """Neighbour to be taken off (its clear not yet done) → its task kind before."""
        self.active: dict[int, int | None] = {i: None for i in range(len(self.arms))}
        self.active_goals: dict[int, list[Pose]] = {i: [] for i in range(len(self.arms))}
        self.placing: dict[int, np.ndarray] = {}
        """Two arms: arm → the (x, y) of its claimed place."""
        self.place_future: dict[int, list[tuple[np.ndarray, Held | None]]] = {}
        """Arm with a claim → where it will be until its task ends (key configurations of its
        place, retreat and way home): the other arm's approaches keep clear of them too."""
        self.carrying: dict[int, bool] = {i: False for i in range(len(self.arms))}
        """Arm → whether its task is past the lift (its pick spot is free again)."""
        self.wait_s = {i: 0.0 for i in range(len(self.arms))}
        self.claim_wanted: dict[int, np.ndarray] = {}
        """Two arms: arm waiting for a place claim → the (x, y) of its place."""
        self.waiting: dict[int, bool] = {i: False for i in range(len(self.arms))}
        """Two arms: arm → whether it is waiting now for a reservation."""
        self.holding: dict[int, tuple[int, np.ndarray] | None] = {
            i: None for i in range(len(self.arms))
        }
        self.pending_clear: list[int] = []
        self.actions: list[ActionRecord] = []
        self.events: list[str] = []
        self.fault_counts = {
            "grip_losses": 0,
            "nudges": 0,
            "noisy_placements": 0,
            "unintended_contacts": 0,
        }
        self.tick = 0
        self._rest_probe = RestProbe(cfg.rest_probe)
        n = len(self.goal)
        self.sim_budget_ticks = int((cfg.sim_time_per_object_s * n + cfg.sim_time_base_s) * 240)
        self.max_actions = math.ceil(cfg.max_actions_per_object * n) + 4
        self.wall_start = time.perf_counter()
        self.commits = {
            i: Commit(0, Trajectory(arm.joint_positions()[None], np.zeros((1, 6))), None)
            for i, arm in enumerate(self.arms)
        }
        self._drop_at: dict[int, int] = {}
        places = max(1, n - 1)
        self._nudge_after = sorted(
            int(self.rng.integers(1, places + 1)) for _ in range(self.faults.nudges)
        )
        self._final_places = 0
        self._looked_since_work = False
        blockers = (
            descent_blockers(
                self.scene, self.shapes, self.goal, touch_overlap_m=cfg.margins.held_touch
            )
            if cfg.place_first_layer
            else {}
        )
        if cfg.place_first_layer and cfg.release_order:
            released = release_blockers(
                self.scene, self.arms, self.shapes, self.goal, self.supports, cfg.leg, cfg.margins
            )
            for oid, found in released.items():
                blockers.setdefault(oid, set()).update(found)
        self.place_first = place_first(blockers, self.supports)
        if cfg.place_first_layer and cfg.contact_order:
            ordered = {
                oid: (*self.supports.get(oid, ()), *self.place_first.get(oid, ()))
                for oid in self.goal
            }
            touch_gap = release_margins_of(cfg.margins, cfg.leg).held_object
            base_xy = self.arms[0].base_pose.position_array[:2] if len(self.arms) == 1 else (0, 0)
            rows = contact_order(self.scene, self.shapes, self.goal, ordered, touch_gap, base_xy)
            for oid, before in place_first(rows, ordered).items():
                self.place_first[oid] = tuple(sorted({*self.place_first.get(oid, ()), *before}))
        """Object → objects to place before it (it would block their descent or every release
        of theirs)."""
        self.scene.sync_objects(self.shapes, self.belief)

    def _regrasp_spots(self) -> list[list[tuple[float, float]]]:
        (x0, x1), (y0, y1) = self.cfg.regrasp_area_xy
        step = self.cfg.regrasp_spacing_m
        xs = np.arange(x0, x1 + 1e-9, step)
        ys = np.arange(y0, y1 - 1e-9, -step) if y1 < y0 else np.arange(y0, y1 + 1e-9, step)
        spots = [(float(x), float(y)) for y in ys for x in xs]
        if len(self.arms) == 1:
            return [spots]
        out = []
        for arm in self.arms:
            side = float(np.sign(arm.base_pose.position[0]))
            out.append([s for s in spots if s[0] * side >= -1e-9])
        return out

    def _close(self) -> None:
        """Close the robot's own planning scene (the cell is its owner's to close)."""
        if hasattr(self, "scene"):
            self.scene.close()

    # ================================================================== clock

    def _step(self) -> None:
        """Let one control period pass (injected grip losses applied, budgets enforced)."""
        for i, tick in list(self._drop_at.items()):
            if self.tick >= tick:
                del self._drop_at[i]
                if self.cell.drop_grip(i):
                    self.fault_counts["grip_losses"] += 1
                    self.events.append(f"t={self.tick / 240:.2f}s arm {i}: vacuum lost (injected)")
        self.cell.step()
        self.tick += 1
        if self.tick >= self.sim_budget_ticks:
            raise _BudgetExceededError(
                f"simulated-time budget of {self.sim_budget_ticks / 240:.0f} s used up"
            )
        if self.tick % 240 == 0 and time.perf_counter() - self.wall_start > self.cfg.wall_budget_s:
            raise _BudgetExceededError(
                f"wall-time budget of {self.cfg.wall_budget_s:.0f} s used up"
            )

    def _schedule(self, programs: dict[int, Generator]) -> None:
        while programs:
            for i in list(programs):
                try:
                    next(programs[i])
                except StopIteration:
                    del programs[i]
            if programs:
                self._step()

    # ================================================================== run

    def run(self) -> EpisodeResult:
        """Set the episode up and execute it. The result has no per-object scores: only the
        world side knows where the blocks ended up (:func:`scl.sim.episode.score`)."""
        self._setup()
        return self._run_set_up()

    def _run_set_up(self) -> EpisodeResult:
        """Execute an episode already set up (:meth:`_setup`): tests change its state in
        between to build the situation they test (a block already off, wedged or without a
        route)."""
        failure = None
        try:
            programs = {i: self._arm_program(i) for i in range(len(self.arms))}
            try:
                self._schedule(programs)
            except _BudgetExceededError as exc:
                failure = str(exc)
            finally:
                # Run the programs' clean-up (``finally`` blocks that read the arms) now, while
                # the cell is connected: after a ^C the garbage collector would run it later,
                # on a closed physics client ("Exception ignored in: <generator ...>").
                for gen in programs.values():
                    gen.close()
            for oid in self.retry_after:
                if self.status[oid] == "todo":  # still without a route when work ran out
                    self.status[oid] = "failed"
            if failure is None:
                left = [oid for oid, st in self.status.items() if st != "placed"]
                if left:
                    failure = f"{len(left)} object(s) not placed: " + ", ".join(
                        f"{oid} ({self.status[oid]})" for oid in left[:4]
                    )
            for i in range(len(self.arms)):
                self.cell.release(i)
            return EpisodeResult(
                planner=self.plan.planner,
                num_objects=len(self.goal),
                objects=[],
                actions=self.actions,
                sim_time_s=self._makespan_s(),
                wall_time_s=time.perf_counter() - self.wall_start,
                arms=len(self.arms),
                closed_loop=self.cfg.closed_loop,
                failure=failure,
                events=self.events,
                faults=dict(self.fault_counts),
            )
        finally:
            self._close()

    def _makespan_s(self) -> float:
        ends = [a.end_s for a in self.actions]
        return max(ends) if ends else 0.0

    # ================================================================== tasks

    def _now_s(self) -> float:
        return self.tick / 240.0

    def _sitting_on(self, oid: int) -> list[int]:
        """Objects believed to rest on ``oid`` (their bottom at its top, footprints overlapping)."""
        shape = self.shapes[oid]
        verts = self.belief[oid].transform_points(get_class(shape).mesh.vertices)
        top = float(verts[:, 2].max())
        lo, hi = verts[:, :2].min(axis=0), verts[:, :2].max(axis=0)
        out = []
        for other, pose in self.belief.items():
            if other == oid or self._held_by_any(other):
                continue
            v = pose.transform_points(get_class(self.shapes[other]).mesh.vertices)
            bottom = float(v[:, 2].min())
            if abs(bottom - top) > 0.006:
                continue
            olo, ohi = v[:, :2].min(axis=0), v[:, :2].max(axis=0)
            if np.all(olo < hi - 0.003) and np.all(ohi > lo + 0.003):
                out.append(other)
        return out

    def _aabb(self, oid: int, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        v = pose.transform_points(get_class(self.shapes[oid]).mesh.vertices)
        return v.min(axis=0), v.max(axis=0)

    def _intruders(self, oid: int, goal: Pose) -> list[int]:
        """Other objects believed to occupy (part of) ``oid``'s goal volume (penetrating a copy
        of it placed at the goal by more than 1.5 mm)."""
        poses = {
            o: pose for o, pose in self.belief.items() if o != oid and not self._held_by_any(o)
        }
        self.scene.sync_objects(self.shapes, poses)
        found = self.scene.overlapping(self.shapes[oid], goal)
        return [o for o in found if o in poses]

    def _at_own_goal(self, oid: int) -> bool:
        """``oid`` is placed and believed in place: if it overlaps another object's goal, the
        two goals overlap (estimated target poses), and moving it away cannot help."""
        if self.status.get(oid) != "placed" or oid not in self.goal:
            return False
        return self._believed_in_place(oid)

    def _believed_in_place(self, oid: int) -> bool:
        """``oid`` is believed within the contract's in-place thresholds of its goal."""
        dp, _, ds, _ = object_errors(self.shapes[oid], self.belief[oid], self.goal[oid])
        return dp <= IN_PLACE_POSITION_M and ds <= IN_PLACE_ORIENTATION

    def _held_by_any(self, oid: int) -> bool:
        return any(h is not None and h[0] == oid for h in self.holding.values())

    def _next_task(self, arm_index: int) -> Task | None:
        busy = {o for o in self.active.values() if o is not None}
        while self.pending_clear:
            oid = self.pending_clear[0]
            if oid in busy:
                return None
            self.pending_clear.pop(0)
            return self._clear_task(oid)
        ready = []
        for step in self.plan.steps:
            oid = step.initial_object
            if self.status[oid] != "todo" or oid in busy:
                continue
            if self.retry_after.get(oid, 0) > len(self.actions):
                continue
            if any(self.status[s] != "placed" for s in self.supports.get(oid, ())):
                continue
            # Supports still being worked on by the other arm keep this one waiting.
            if any(s in busy for s in self.supports.get(oid, ())):
                continue
            if any(self.status[b] in ("todo", "active") for b in self.place_first.get(oid, ())):
                continue
            if self.cfg.closed_loop:
                intruders = [
                    b for b in self._intruders(oid, step.place_pose) if not self._at_own_goal(b)
                ]
                blockers = [b for b in self._sitting_on(oid) + intruders if b not in busy]
                if blockers:
                    # Planning takes no simulated time: without this bound a blocker that
                    # cannot be moved would be tried again and again until the wall budget.
                    self.clear_requests[oid] += 1
                    if self.clear_requests[oid] > self.cfg.max_corrections_per_object + 1:
                        self.status[oid] = "failed"
                        self.events.append(
                            f"t={self._now_s():.2f}s object {oid}: gave up, {blockers} could "
                            "not be moved out of the way"
                        )
                        continue
                    self.events.append(
                        f"t={self._now_s():.2f}s object {oid}: first move {blockers} out of the way"
                    )
                    self.pending_clear.extend(b for b in blockers if b not in self.pending_clear)
                    before = self._placed_before(oid)
                    for b in blockers:  # placed in the plan's order, they could go back
                        if b not in before and b not in self.unbuilt_for[oid]:
                            self.unbuilt_for[oid].append(b)
                            self.place_first[b] = (*self.place_first.get(b, ()), oid)
                    if set(blockers) & before:
                        # It holds up what it is to stand on (a dropped block under a placed
                        # one): out of the way itself, or that one goes back onto it.
                        self.pending_clear.append(oid)
                    return self._clear_task(self.pending_clear.pop(0))
            ready.append(step)
        if len(self.arms) > 1:
            ready = [s for s in ready if self._apart_from_other_arms(arm_index, s)]
        if not ready:
            return None
        if len(self.arms) > 1:
            side = float(np.sign(self.arms[arm_index].base_pose.position[0]))
            ready.sort(
                key=lambda s: (
                    s.level,
                    -side * self.belief[s.initial_object].position[0],
                    s.step,
                )
            )
        step = ready[0]
        oid = step.initial_object
        return Task(oid, self.kind[oid], step.place_pose, False, self.supports.get(oid, ()))

    def _clear_goal(self, oid: int) -> Pose:
        """Where a clear puts ``oid``: the first free table spot near it, same face down."""
        pose = self.belief[oid]
        spots = self.finders[0].free_spots(self.belief, oid, pose.position_array[:2])
        xy = spots[0] if spots else np.array([0.0, -0.3])
        return self._table_pose_like(oid, pose, xy)

    def _clear_task(self, oid: int) -> Task:
        """Move ``oid`` off what it stands on, to the table, keeping its orientation."""
        goal = self._clear_goal(oid)
        if self.status.get(oid) == "placed":
            self.status[oid] = "todo"
            self.kind[oid] = "correction"
        return Task(oid, "clear", goal, True, ())

    def _table_pose_like(self, oid: int, pose: Pose, xy) -> Pose:
        """A stable table pose at ``xy`` in the resting orientation nearest to ``pose``'s (same
        face down, same heading)."""
        cls = get_class(self.shapes[oid])
        down = pose.rotation_matrix.T @ np.array([0.0, 0.0, -1.0])
        rest = max(
            table_orientations(cls.name),
            key=lambda r: float(down @ np.asarray(r.down_normal) / np.linalg.norm(r.down_normal)),
        )
        # Heading: the object's x axis after resting it, projected on the table.
        R_rest = rest.R_rest
        x_now = pose.rotation_matrix[:, 0]
        x_rest = R_rest[:, 0]
        yaw = math.atan2(x_now[1], x_now[0]) - math.atan2(x_rest[1], x_rest[0])
        return rested_pose(cls, rest, yaw, np.array([xy[0], xy[1], 0.0005]))

    def _work_left(self) -> bool:
        if self.pending_clear:
            return True
        return any(st in ("todo", "active") for st in self.status.values())

    def _arm_program(self, i: int) -> Generator[None, None, None]:
        arm = self.arms[i]
        idle = 0
        while True:
            if len(self.actions) >= self.max_actions:
                self.events.append(f"arm {i}: action cap {self.max_actions} reached")
                return
            task = self._next_task(i)
            if task is None:
                others_busy = any(o is not None for j, o in self.active.items() if j != i)
                if self.cfg.closed_loop and not others_busy and not self._looked_since_work:
                    # A last look once everything is done: a block knocked out of place
                    # after its own verification (still moving then) is corrected too.
                    self._looked_since_work = True
                    yield from self._wait_rest(i, None)
                    self._verify()
                    continue
                if not self._work_left() or (not others_busy and idle > 2):
                    if [o for o in self._waiting_in_vain() if self._to_last_resort(o)]:
                        idle = 0
                        continue
                    return
                idle += 1 if not others_busy else 0
                if len(self.arms) > 1:
                    yield from self._go_ready(i)
                yield from wait(arm, 0.1)
                continue
            idle = 0
            self._looked_since_work = False
            yield from self._do_task(i, task)

    # ================================================================== one task

    def _sync_scene(self, i: int, ghosts: bool = True) -> tuple[dict[int, Pose], dict[int, str]]:
        """Believed poses (minus held objects, plus — with ``ghosts`` — the other arms' current
        goals)."""
        poses = {oid: pose for oid, pose in self.belief.items() if not self._held_by_any(oid)}
        shapes = dict(self.shapes)
        for j, goals in self.active_goals.items() if ghosts else ():
            oid = self.active[j]
            if j == i or oid is None:
                continue
            for k, goal in enumerate(goals):
                key = 100_000 + 1000 * j + k
                poses[key] = goal
                shapes[key] = self.shapes[oid]
        self.scene.sync_objects(shapes, poses)
        return poses, shapes

    def _noisy(self, goal: Pose) -> Pose:
        f = self.faults
        if f.placement_noise_position_m <= 0 and f.placement_noise_yaw_rad <= 0:
            return goal
        self.fault_counts["noisy_placements"] += 1
        dxy = self.rng.normal(0.0, f.placement_noise_position_m, 2)
        dyaw = float(self.rng.normal(0.0, f.placement_noise_yaw_rad))
        q = quat_multiply(yaw_quat(dyaw), goal.orientation_array)
        return Pose.from_arrays(goal.position_array + np.array([dxy[0], dxy[1], 0.0]), q)

    def _following_supports(self, goal: Pose, supports: tuple[int, ...]) -> Pose:
        """``goal`` moved with the observed supports (closed loop, see
        ``ExecutorConfig.follow_supports_max_m``); ``goal`` itself in the open loop, which
        observes nothing, for an object on the table, and under the minimum offset. (A task
        with no route to the moved goal is planned to ``goal``.)"""
        if not self.cfg.closed_loop or not supports:
            return goal
        offsets = [
            self.belief[s].position_array[:2] - self.goal[s].position_array[:2] for s in supports
        ]
        shift = np.mean(offsets, axis=0)
        size = float(np.linalg.norm(shift))
        if size < self.cfg.follow_supports_min_m:
            return goal
        shift *= min(1.0, self.cfg.follow_supports_max_m / size)
        return translated(goal, [shift[0], shift[1], 0.0])

    def _beside_neighbours(self, oid: int, goal: Pose, supports: tuple[int, ...]) -> Pose:
        """``goal`` moved away from the placed neighbours it touches, or reaches into, to
        ``ExecutorConfig.contact_clearance_m`` from them, by at most
        ``ExecutorConfig.contact_max_shift_m``, and lifted out of placed blocks under it
        that it reaches into by as much at most (their believed poses; the plan's supports
        and what is not placed yet do not count)."""
        gap = self.cfg.contact_clearance_m
        if gap <= 0:
            return goal
        placed = [
            o
            for o, st in self.status.items()
            if st == "placed" and o != oid and o not in supports and o in self.belief
        ]
        if not placed:
            return goal
        self._sync_scene(0, ghosts=False)
        shape, limit = self.shapes[oid], self.cfg.contact_max_shift_m
        bottom = lowest_z(shape, goal)
        under = [o for o in placed if self.belief[o].position_array[2] < bottom]
        lift = self.scene.lift_out_of(shape, goal, under, limit)
        if lift > 0:  # a block under it that the plan does not name as a support
            goal = translated(goal, [0.0, 0.0, lift])
        beside = [o for o in placed if o not in under]
        shift = self.scene.away_from(shape, goal, beside, gap, limit) if beside else np.zeros(2)
        if not np.any(shift):
            return goal
        return translated(goal, [float(shift[0]), float(shift[1]), 0.0])

    def _on_table(self, oid: int) -> bool:
        return lowest_z(self.shapes[oid], self.belief[oid]) < 0.004

    def _do_task(self, i: int, task: Task) -> Generator[None, None, None]:
        oid = task.object_id
        self.active[i] = oid
        was = self.status.get(oid)
        if oid in self.status:
            self.status[oid] = "active"
        try:
            yield from self._do_task_inner(i, task)
        finally:
            self.active[i] = None
            self.active_goals[i] = []
            self.placing.pop(i, None)
            self.place_future.pop(i, None)
            self.carrying[i] = False
            if oid in self.status and self.status[oid] == "active":
                self.status[oid] = was if was != "active" else "todo"
        done = self.status.get(oid) == "placed" or task.kind == "clear"
        if len(self.arms) > 1 and (self.cfg.park_after_every_task or not done):
            yield from self._go_ready(i)

    def _go_ready(self, i: int, stop=None) -> Generator[None, None, None]:
        """Two arms: out of the other arm's way — to the parked configuration after a task, or,
        holding an object while another arm's place claim is in the way, to a waiting pose
        (:meth:`_waiting_qs`) that keeps clear of where the claiming arm will go. Skipped when
        no such joint move keeps clear of the believed scene. The other arms' goals are not in
        the scene here (their objects are in their reservations until placed)."""
        arm = self.arms[i]
        q_now = arm.joint_positions()
        held = self._held(i)
        waiting_qs = self._waiting_qs(i)
        if waiting_qs and float(np.max(np.abs(q_now - waiting_qs[0]))) < 1e-3:
            return
        self._sync_scene(i, ghosts=False)
        reason = "no waiting pose"
        for q_wait in waiting_qs:
            if float(np.max(np.abs(q_now - q_wait))) < 1e-3:
                return
            home = joint_trajectory(arm, q_now, q_wait, self.cfg.leg.joint_speed_rad_s)
            reason = check_trajectory(
                self.scene, i, home, self.cfg.leg.check_every_steps, self.cfg.margins, held
            )
            if (
                reason is None
                and held is not None
                and not self._clear_of_place_futures(i, home, held)
            ):
                reason = "in the way of the arm placing"
            if reason is None:
                out = yield from self._move(i, home, stop, detours=lambda: self._escapes(i))
                if not out.success:
                    self.events.append(f"t={self._now_s():.2f}s arm {i}: way home: {out.reason}")
                return
        self.events.append(f"t={self._now_s():.2f}s arm {i}: stays (way home: {reason})")

    def _do_task_inner(self, i: int, task: Task) -> Generator[None, None, None]:
        arm = self.arms[i]
        oid = task.object_id
        goal = exact = task.goal
        if task.kind != "clear":
            exact = self._beside_neighbours(oid, self._noisy(task.goal), task.supports)
            goal = self._following_supports(exact, task.supports)
        finder = (self.last_resort_finders if oid in self.last_resort else self.finders)[i]

        def find_route():
            """A route for the task from the arm's joints and the current beliefs."""
            poses, shapes = self._sync_scene(i)
            return finder.find(
                arm.joint_positions(),
                oid,
                self.shapes[oid],
                self.belief[oid],
                self._on_table(oid),
                goal,
                task.supports,
                poses,
                shapes,
                goal_on_table=task.goal_on_table,
            )

        route = find_route()
        if isinstance(route, str) and goal is not exact:
            # Moved with its supports it may come too near a neighbour: the goal itself then.
            self.events.append(
                f"t={self._now_s():.2f}s object {oid}: no route moved with its supports "
                f"({route}); to its goal"
            )
            goal = exact
            route = find_route()
        if isinstance(route, str):
            if task.kind == "clear":
                self.events.append(f"object {oid}: cannot clear it: {route}")
                if oid in self.unbuild_kind:  # taken off for another object: it stays put
                    self.status[oid], self.kind[oid] = "placed", self.unbuild_kind.pop(oid)
                    for other, taken in self.unbuilt_for.items():
                        if oid in taken:
                            self._stop_waiting_for(other, [oid])
                elif self._may_push(oid):
                    # Lying on the table it may be wedged where it lies (against a lying
                    # ccuboid): slid out, it is looked at again.
                    yield from self._push(i, oid, goal, task.supports)
                return
            if self._may_push(oid) and self._waited_in_vain(oid):
                pushed = yield from self._push(i, oid, goal, task.supports)
                if pushed:
                    return
            if self._may_unbuild(oid) and self._unbuild(i, oid, goal, task.supports, route):
                return
            self._defer(oid, f"no route: {route}")
            return
        self.active_goals[i] = [leg.leg.place_pose for leg in route.legs]
        legs = list(route.legs)
        for k, plan in enumerate(legs):
            if k > 0:
                if k >= self.cfg.max_legs_per_task:
                    self._give_up_or_retry(
                        oid, f"still not at the goal after {k} legs (max_legs_per_task)"
                    )
                    return
                if len(self.actions) >= self.max_actions:
                    self._give_up_or_retry(oid, f"action cap {self.max_actions} reached")
                    return
                self._sync_scene(i)
                again = self._replan_leg(i, plan)
                if isinstance(again, str):
                    route2 = find_route()
                    if isinstance(route2, str):
                        self._give_up_or_retry(oid, f"re-grasp re-plan failed: {route2}")
                        return
                    self.events.append(
                        f"t={self._now_s():.2f}s object {oid}: re-grasp leg {k + 1} re-planned "
                        f"({len(route2.legs)} leg(s)): {again}"
                    )
                    again = route2.legs[0]
                    legs[k + 1 :] = list(route2.legs[1:])
                plan = again
            kind = "regrasp" if plan.leg.to_table and task.kind != "clear" else task.kind
            start = self._now_s()
            outcome = yield from self._execute_leg(i, plan)
            if outcome.deferred:
                self.events.append(f"t={self._now_s():.2f}s object {oid}: {outcome.reason}")
                return
            self.actions.append(
                ActionRecord(i, oid, kind, outcome.placed, outcome.reason, start, self._now_s())
            )
            if not outcome.placed:
                yield from self._after_failure(i, oid, outcome)
                return
            if self.observer is not None:
                self.observer.expect(oid, plan.leg.place_pose)
            if self.cfg.closed_loop:
                yield from self._wait_rest(i, oid)
                self.belief[oid] = self._look().poses[oid]
            else:  # the open loop observes nothing: believed where it was commanded
                self.belief[oid] = plan.leg.place_pose
                if plan.leg.to_table:
                    yield from wait(arm, self.cfg.open_loop_settle_s)
            if k == len(legs) - 1:
                break
        if task.kind == "clear":
            self.unbuild_kind.pop(oid, None)
            return
        self.status[oid] = "placed"
        self._stop_waiting_for(oid, list(self.unbuilt_for[oid]))
        self._final_places += 1
        self._maybe_nudge()
        if self.cfg.closed_loop:
            yield from self._wait_rest(i, None)
            self._verify()

    # ================================================================== motions


def ideal_two_arm_ratio(levels: Sequence[int]) -> float:
    """Lower bound of (two-arm makespan / one-arm makespan) from the plan's levels alone:
    with equal step durations and level-synchronous execution, level k of n_k steps takes
    ⌈n_k / 2⌉ step slots with two arms instead of n_k."""
    counts: dict[int, int] = {}
    for level in levels:
        counts[level] = counts.get(level, 0) + 1
    total = sum(counts.values())
    return sum(math.ceil(n / 2) for n in counts.values()) / max(1, total)


def level_counts(plan: Plan) -> Mapping[int, int]:
    out: dict[int, int] = {}
    for s in plan.steps:
        out[s.level] = out.get(s.level, 0) + 1
    return out
