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
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Generator, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pybullet as p

from scl.core.errors import SclError
from scl.core.geometry import Pose, quat_multiply, yaw_quat
from scl.execution.hardware import Cell
from scl.execution.legs import (
    Heights,
    LegConfig,
    LegPlan,
    check_leg_paths,
    check_trajectory,
    lift_waypoints,
    object_top_z,
    retreat_pose,
    solve_leg,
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
from scl.execution.observer import Observer, Sighting
from scl.execution.order import descent_blockers, place_first, release_blockers
from scl.execution.parking import cup_down_pose, forward_of, parked_q
from scl.execution.planning_scene import Held, Margins, PlanningScene
from scl.execution.push import PushConfig, PushPlan, plan_pushes
from scl.execution.regrasp import RouteFinder, SearchConfig
from scl.execution.rest import RestProbe, RestProbeConfig
from scl.execution.result import (
    IN_PLACE_ORIENTATION,
    IN_PLACE_POSITION_M,
    ActionRecord,
    EpisodeResult,
    object_errors,
)
from scl.objects.catalog import get_class
from scl.planning.plan import Plan, PlanFormatError, plan_obstacles, plan_occupied
from scl.scenes.initial import table_orientations
from scl.scenes.placement import rested_pose
from scl.sim.robot.arm import HOME_Q_RAD, MotionConfig, UR5eArm
from scl.sim.robot.suction import SuctionConfig
from scl.sim.robot.ur5e_model import ANGLED_SUCTION_TOOL, SuctionToolSpec, UR5eSpec

ONE_ARM_BASES = (Pose((-0.5, 0.0, 0.0), tuple(float(v) for v in yaw_quat(math.pi))),)
"""The release's base position, facing +x (the build area)."""
TWO_ARM_BASES = (
    Pose((-0.5, 0.0, 0.0), tuple(float(v) for v in yaw_quat(math.pi))),
    Pose((0.5, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
)
"""Two arms facing each other across the build area."""
TRANSPORT_FUTURE_EVERY_STEPS = 24
"""Two arms: every how many steps the transport of a claiming arm is sampled for its place
future (0.1 s of motion; the reservations themselves are checked every 6 steps)."""
ESCAPES_M = ((0.0, 0.1), (0.0, 0.2), (0.1, 0.0), (0.1, 0.1))
"""Two arms: (back towards the base, up) moves of the tool an arm whose way home is blocked may
make instead (``Episode._escape_lines``)."""
HOLD_REACH_M = 0.25
HOLD_SHARES = (1.0, 0.67, 0.33, 0.0)
HOLD_HEIGHT_M = 0.35
HOLD_MAX_TURN_RAD = 1.2
"""Two arms: where an arm holding an object waits for the other's place (see
``Episode._waiting_qs``)."""


def ready_q(base: Pose, spec: UR5eSpec) -> np.ndarray:
    """Start configuration: the cup straight down 0.2 m in front of the base (towards the build
    area), 0.4 m high, elbow up; two facing arms start well apart."""
    client = p.connect(p.DIRECT)
    try:
        arm = UR5eArm(client, base, spec=spec)
        q = arm.solve_ik(cup_down_pose(base, 0.2, 0.4), HOME_Q_RAD, accept=upright(arm))
        return np.asarray(HOME_Q_RAD) if q is None else q
    finally:
        p.disconnect(physicsClientId=client)


class ExecutionError(SclError):
    """The plan cannot be executed (detected before any motion)."""


class _BudgetExceededError(Exception):
    pass


@dataclass(frozen=True)
class FaultConfig:
    """Faults injected to test recovery (all off by default).

    ``grip_loss_probability``: chance that the vacuum fails during one transport (at a uniformly
    random moment of it). ``nudges``: placed objects pushed sideways per episode (a horizontal
    force pulse worth ``nudge_speed_m_s`` over ``nudge_duration_s``, on a random placed object,
    right after a random place). ``placement_noise_*``: σ of a horizontal offset and of a yaw
    added to every commanded placement (calibration error).
    """

    grip_loss_probability: float = 0.0
    nudges: int = 0
    nudge_speed_m_s: float = 0.35
    nudge_duration_s: float = 0.05
    placement_noise_position_m: float = 0.0
    placement_noise_yaw_rad: float = 0.0
    seed: int = 0

    @classmethod
    def issue_setting(cls, seed: int) -> FaultConfig:
        """The faults benchmark's setting (issue 5): grip loss p = 0.05 per transport, one
        nudge, 2 mm / 1° placement noise."""
        return cls(
            grip_loss_probability=0.05,
            nudges=1,
            placement_noise_position_m=0.002,
            placement_noise_yaw_rad=math.radians(1.0),
            seed=seed,
        )


@dataclass(frozen=True)
class ExecutorConfig:
    """How an episode is executed."""

    arms: int = 1
    closed_loop: bool = False
    base_poses: tuple[Pose, ...] | None = None
    tool: SuctionToolSpec = ANGLED_SUCTION_TOOL
    suction: SuctionConfig = field(default_factory=lambda: SuctionConfig(max_force_n=6.8))
    leg: LegConfig = field(default_factory=LegConfig)
    motion: MotionConfig = field(
        default_factory=lambda: MotionConfig(
            waypoint_spacing_m=0.01, waypoint_spacing_rad=0.05, max_waypoint_jump_rad=0.3
        )
    )
    """Straight lines are IK-solved every centimetre (the joint-space interpolation between
    such waypoints deviates from the line by micrometres)."""
    search: SearchConfig = field(default_factory=SearchConfig)
    margins: Margins = field(default_factory=Margins)
    last_resort_margins: Margins = field(
        default_factory=lambda: Margins(
            arm_object=0.002,
            tool_table=0.001,
            arm_table=0.005,
            held_object=0.002,
            held_table=0.001,
            held_arm=0.002,
        )
    )
    """Closed loop: half the clearances, for an object about to be given up for want of a
    route (its deferrals used up, or nothing else left to do that could free its way): one
    more route search with these before it fails. The closed loop sees and corrects a touch
    that the tighter way may bring; the arms keep their clearance to each other."""
    last_resort_lift_slides_m: tuple[float, ...] = (0.03, 0.05)
    """Closed loop: that last search also tries sliding lifts of these sideways lengths
    (``SearchConfig.lift_slides_m``) where a straight lift is blocked (a block dropped partly
    under an overhang)."""
    follow_supports_max_m: float = 0.004
    follow_supports_min_m: float = 0.001
    """Closed loop: an object is placed where its goal lies relative to its supports as they
    were observed — shifted by their mean horizontal offset from their own goals when that is
    at least ``follow_supports_min_m``, by at most ``follow_supports_max_m`` — so that it rests
    on them as the target has it (a block on a 15 mm wide top that stood 6 mm off fell off
    its exact goal at every try). Where no route reaches the moved goal (its release too near
    a neighbour) the goal itself is used."""
    correction_fraction: float = 0.8
    """Closed loop: re-place an object when its error exceeds this share of the contract's
    in-place thresholds (so later drift keeps it in place)."""
    max_corrections_per_object: int = 3
    max_no_route_retries: int = 4
    max_actions_per_object: float = 6.0
    """Episode action cap: ``ceil(max_actions_per_object × N) + 4`` legs (checked before every
    leg)."""
    max_legs_per_task: int = 5
    """Legs one task may execute (a direct route is 1, two re-grasps 3): a re-grasp whose
    re-plan from the observed pose keeps ending in another put-down on the table gives up
    here instead of looping until the time budget."""
    sim_time_per_object_s: float = 60.0
    sim_time_base_s: float = 30.0
    """Simulated-time budget of an episode: ``base + per_object × N`` seconds."""
    wall_budget_s: float = 1800.0
    in_hand_pose: str = "estimated"
    """Where the held object sits in the cup, for the release pose: ``"estimated"`` — from the
    object's believed (estimated) pose and the tool's pose at attach, so that an error of the
    pick estimate reaches the placement as it would on a real robot; ``"simulator"`` — the held
    body's true pose read from the simulator (before issue 19; kept only to measure what that
    leak was worth)."""
    open_loop_settle_s: float = 0.3
    """Open loop: how long the arm waits after putting an object down for a re-grasp before it
    picks it again (it does not look whether it has come to rest)."""
    rest_timeout_s: float = 1.5
    """Closed loop: the longest wait for the cameras to see the scene still before a look."""
    rest_probe: RestProbeConfig = field(default_factory=RestProbeConfig)
    """Closed loop: the cameras' motion check (:mod:`scl.execution.rest`)."""
    rest_speed_m_s: float = 2e-3
    """The scorer's settle threshold after the episode (world side; the robot never reads a
    speed)."""
    arm_clearance_m: float = 0.03
    arm_escape_clearance_m: float = 0.005
    mutual_wait_s: float = 3.0
    """Two arms: the clearance a trajectory keeps instead of ``arm_clearance_m`` when the arms
    already stand closer than that (see ``Episode._reserve``), or when both arms have waited
    ``mutual_wait_s`` for each other (see ``Episode._move``)."""
    reservation_every_steps: int = 6
    task_spacing_m: float = 0.15
    """Two arms: a task's pick keeps this far (horizontally) from the other arm's current pick
    and place, and its place from the other's pick."""
    park_after_every_task: bool = False
    """Two arms: go to the parked configuration after every task (``True``), or — the
    default — only when the arm has nothing to do next or its task did not get done; an arm
    with a next task goes straight from its place to its next pick."""
    place_claims: bool = True
    """Two arms: before carrying an object to its place an arm claims the place (until its
    task ends); no other arm carries to a place within ``task_spacing_m`` of a claimed one, it
    waits with its object at a waiting pose instead (``Episode._waiting_qs``). The other arm
    picks its next object meanwhile. Without claims concurrent tasks keep their places apart
    from the start."""
    max_hand_overs: int = 2
    """Two arms: how often one leg's place claim may be handed over (``Episode._move``)."""
    max_wait_s: float = 40.0
    give_way_after_s: float = 1.0
    """Two arms: an empty-handed arm that has waited this long to approach its pick while the
    other has claimed a place gives its task up for now and goes back to its start
    configuration (the claiming arm may be waiting for it to move)."""
    regrasp_area_xy: tuple[tuple[float, float], tuple[float, float]] = (
        (-0.21, 0.21),
        (-0.40, -0.22),
    )
    """Rectangle (x range, y range) of re-grasp spots: the free −y side of the table."""
    regrasp_spacing_m: float = 0.07
    push: PushConfig = field(default_factory=PushConfig)
    max_pushes_per_object: int = 2
    push_routes_tried: int = 3
    """Closed loop: an object on the table with no route is pushed towards the arm (at most
    ``max_pushes_per_object`` times), along the first of the checked pushes — at most
    ``push_routes_tried`` searched — after which the route search finds a route."""
    max_unbuilds_per_object: int = 1
    unbuild_radius_m: float = 0.3
    unbuild_probes: int = 6
    """Closed loop: an object with no route (and no push that gives one), deferred once
    before or the last work left, may have one placed neighbour — within ``unbuild_radius_m``
    of its pick or goal, nothing resting on it, not one it must be placed after; the nearest
    ``unbuild_probes`` searched — taken off the structure to the table when the route search
    without it finds a route for the object, and one for the neighbour back to its goal after
    it; the neighbour is placed again after the object (at most ``max_unbuilds_per_object``
    times an object)."""
    place_first_layer: bool = True
    """The executor's own geometric order on top of the plan's (:mod:`scl.execution.order`):
    an object is placed before the neighbours whose descent it would block. Off, the plan's
    dependencies alone order the steps, so the learned graph can be measured by itself."""
    release_order: bool = True
    """Within that layer, also place an object before the neighbours that would block every
    release of it (:func:`~scl.execution.order.release_blockers`)."""
    friction_anchors: bool = True
    sleeping: bool = True
    rolling_resistance_m: float = 0.0005
    """The world's contact options (:class:`~scl.sim.world.World`): friction anchors stop
    PyBullet's solver from creeping the built structure past the in-place thresholds while the
    robot works on; sleeping freezes what nothing touches; rolling resistance (wood on wood, at
    the contacts of cylinders and roofs) stops a cylinder on its side from rolling away by
    itself or for metres once it toppled. The world side reads them when it builds the cell
    (:func:`scl.sim.episode.execute_plan`)."""

    def bases(self) -> tuple[Pose, ...]:
        if self.base_poses is not None:
            if len(self.base_poses) != self.arms:
                raise ValueError(f"{self.arms} arms but {len(self.base_poses)} base poses")
            return self.base_poses
        if self.arms == 1:
            return ONE_ARM_BASES
        if self.arms == 2:
            return TWO_ARM_BASES
        raise ValueError("1 or 2 arms")


@dataclass
class _Commit:
    start_tick: int
    trajectory: Trajectory
    held: Held | None

    def q_at(self, tick: int) -> np.ndarray:
        k = min(max(tick - self.start_tick, 0), len(self.trajectory) - 1)
        return self.trajectory.q_rad[k]


@dataclass
class _Task:
    object_id: int
    kind: str  # place | correction | clear
    goal: Pose
    goal_on_table: bool
    supports: tuple[int, ...]


@dataclass
class _LegOutcome:
    picked: bool
    placed: bool
    lost: bool
    reason: str
    deferred: bool = False
    """Two arms: the leg gave way to an arm with a place claim before touching anything."""


GAVE_WAY = "gave way to the arm placing"
HANDED_OVER = "handed the place claim to the arm waiting for it"


def _translated(pose: Pose, offset) -> Pose:
    return Pose.from_arrays(
        pose.position_array + np.asarray(offset, dtype=np.float64), pose.orientation_array
    )


def _at_height(pose: Pose, z_m: float) -> Pose:
    position = pose.position_array.copy()
    position[2] = z_m
    return Pose.from_arrays(position, pose.orientation_array)


def _lowest_z(shape: str, pose: Pose) -> float:
    return float(np.min(pose.transform_points(get_class(shape).mesh.vertices)[:, 2]))


def validate_plan(plan: Plan, config: ExecutorConfig) -> None:
    """Bad input → :class:`ExecutionError` before any motion: no steps, a step without a class,
    a place under the table or out of every arm's reach, steps out of the plan's own
    dependency order, or an unknown ``in_hand_pose``."""
    if config.in_hand_pose not in ("estimated", "simulator"):
        raise ExecutionError(
            f"in_hand_pose must be 'estimated' or 'simulator', got {config.in_hand_pose!r}"
        )
    if not plan.steps:
        raise ExecutionError("plan has no steps")
    for s in plan.steps:
        if s.shape is None:
            raise ExecutionError(
                f"plan step {s.step}: no shape (the class of object {s.initial_object}); the "
                "robot needs it to grasp and place"
            )
        low = _lowest_z(s.shape, s.place_pose)
        if low < -1e-3:
            raise ExecutionError(
                f"plan step {s.step}: place pose puts object {s.target_object} "
                f"{-1000 * low:.1f} mm under the table"
            )
    try:
        plan_obstacles(plan)
        plan_occupied(plan)
    except PlanFormatError as exc:
        raise ExecutionError(str(exc)) from None
    order = {s.target_object: s.step for s in plan.steps}
    for a, b in plan.dependencies:
        if a in order and b in order and order[a] < order[b]:
            raise ExecutionError(
                f"plan out of dependency order: object {a} (step {order[a]}) rests on "
                f"object {b} (step {order[b]})"
            )
    _check_reach(plan, config)


def _check_reach(plan: Plan, config: ExecutorConfig) -> None:
    """Every place position must be reachable with the cup pointing down by some arm."""
    spec = UR5eSpec(tool=config.tool)
    client = p.connect(p.DIRECT)
    try:
        arms = [UR5eArm(client, base, spec=spec) for base in config.bases()]
        for s in plan.steps:
            assert s.shape is not None
            top = object_top_z(s.shape, s.place_pose)
            position = [s.place_pose.position[0], s.place_pose.position[1], top]
            ok = False
            for arm in arms:
                for k in range(8):
                    tool = Pose.from_arrays(
                        position,
                        quat_multiply(yaw_quat(k * math.pi / 4), [1.0, 0.0, 0.0, 0.0]),
                    )
                    if arm.solve_ik(tool, HOME_Q_RAD) is not None:
                        ok = True
                        break
                if ok:
                    break
            if not ok:
                raise ExecutionError(
                    f"plan step {s.step}: place pose of object {s.target_object} at "
                    f"({position[0]:.3f}, {position[1]:.3f}, {position[2]:.3f}) m is out of "
                    "reach"
                )
    finally:
        p.disconnect(physicsClientId=client)


def start_configurations(plan: Plan, config: ExecutorConfig) -> list[np.ndarray]:
    """Where each arm starts (its joints, rad): one arm at :func:`ready_q`, two arms parked
    out of the way of every pick and place of the plan."""
    spec = UR5eSpec(tool=config.tool)
    work_xy = [s.pick_pose.position[:2] for s in plan.steps]
    work_xy += [s.place_pose.position[:2] for s in plan.steps]
    return [
        ready_q(base, spec) if config.arms == 1 else parked_q(base, spec, work_xy)
        for base in config.bases()
    ]


class Episode:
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
        self.arms: list[UR5eArm] = list(self.cell.arms)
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
            i: _Commit(0, Trajectory(arm.joint_positions()[None], np.zeros((1, 6))), None)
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
            descent_blockers(self.scene, self.shapes, self.goal) if cfg.place_first_layer else {}
        )
        if cfg.place_first_layer and cfg.release_order:
            released = release_blockers(
                self.scene, self.arms, self.shapes, self.goal, self.supports, cfg.leg, cfg.margins
            )
            for oid, found in released.items():
                blockers.setdefault(oid, set()).update(found)
        self.place_first = place_first(blockers, self.supports)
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

    def _next_task(self, arm_index: int) -> _Task | None:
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
        return _Task(oid, self.kind[oid], step.place_pose, False, self.supports.get(oid, ()))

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

    def _clear_goal(self, oid: int) -> Pose:
        """Where a clear puts ``oid``: the first free table spot near it, same face down."""
        pose = self.belief[oid]
        spots = self.finders[0].free_spots(self.belief, oid, pose.position_array[:2])
        xy = spots[0] if spots else np.array([0.0, -0.3])
        return self._table_pose_like(oid, pose, xy)

    def _clear_task(self, oid: int) -> _Task:
        """Move ``oid`` off what it stands on, to the table, keeping its orientation."""
        goal = self._clear_goal(oid)
        if self.status.get(oid) == "placed":
            self.status[oid] = "todo"
            self.kind[oid] = "correction"
        return _Task(oid, "clear", goal, True, ())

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
        return _translated(goal, [shift[0], shift[1], 0.0])

    def _on_table(self, oid: int) -> bool:
        return _lowest_z(self.shapes[oid], self.belief[oid]) < 0.004

    def _do_task(self, i: int, task: _Task) -> Generator[None, None, None]:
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
                arm, arm.joint_positions(), _translated(tool, offset), self.cfg.leg.lift_speed_m_s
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
        :meth:`_choose_push`'s line (towards arm ``i``'s base where one is clear), then look.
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
        self.belief.update(self._look().poses)
        base_xy = arm.base_pose.position_array[:2]
        now_m = float(np.linalg.norm(self.belief[oid].position_array[:2] - base_xy))
        self.events.append(
            f"t={self._now_s():.2f}s object {oid}: {reason} by arm {i} "
            f"(now {now_m:.3f} m from its base)"
        )
        return True

    def _may_unbuild(self, oid: int) -> bool:
        """Closed loop: once waiting has not helped (deferred before), or at once when nothing
        else is left to do (a deferral would end the episode)."""
        if not self.cfg.closed_loop or self.unbuilds[oid] >= self.cfg.max_unbuilds_per_object:
            return False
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

    def _do_task_inner(self, i: int, task: _Task) -> Generator[None, None, None]:
        arm = self.arms[i]
        oid = task.object_id
        goal = exact = task.goal
        if task.kind != "clear":
            exact = self._noisy(task.goal)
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
            if self._may_push(oid):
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

    def _after_failure(self, i: int, oid: int, outcome: _LegOutcome) -> Generator[None, None, None]:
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

    # ================================================================== motions

    def _held(self, i: int) -> Held | None:
        h = self.holding[i]
        return None if h is None else Held(self.shapes[h[0]], h[1])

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
        self.commits[i] = _Commit(self.tick, traj, held)
        return True

    def _hold_commit(self, i: int) -> None:
        q = self.arms[i].joint_positions()
        self.commits[i] = _Commit(self.tick, Trajectory(q[None], np.zeros((1, 6))), self._held(i))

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

    def _execute_leg(self, i: int, plan: LegPlan) -> Generator[None, None, _LegOutcome]:
        arm, grip, cfg = self.arms[i], self.vacuums[i], self.cfg.leg
        leg = plan.leg
        oid = leg.object_id
        hover = plan.hover_pick_z_m
        hover_place = plan.hover_place_z_m

        def fail(reason: str, picked=False, lost=False) -> _LegOutcome:
            return _LegOutcome(picked, False, lost, reason, deferred=reason.endswith(GAVE_WAY))

        def dropped(stage: str, out: MotionOutcome) -> _LegOutcome:
            """A held motion that failed or lost the grip: let go, and say which."""
            self.cell.release(i)
            why = "grip lost" if out.success else out.reason
            return fail(f"{stage}: {why}", picked=True, lost=True)

        tool = arm.tool_pose()
        if tool.position[2] < hover - 0.002:
            rise = linear_trajectory(
                arm, arm.joint_positions(), _at_height(tool, hover), cfg.lift_speed_m_s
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
        slow = _translated(plan.tool_grasp, normal * cfg.slow_zone_m)
        past = _translated(plan.tool_grasp, -normal * cfg.overshoot_m)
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
            release_goal = _translated(leg.place_pose, [0.0, 0.0, cfg.release_height_m])
            tool_release = Pose.from_matrix(release_goal.as_matrix() @ np.linalg.inv(T_tool_object))
            q_above = arm.solve_ik(
                _at_height(tool_release, hover_place), plan.q_above_place, accept=upright(arm)
            )
            if q_above is None:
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
            near = _translated(tool_release, [0.0, 0.0, cfg.slow_zone_m])
            for target, speed in (
                (near, cfg.descend_speed_m_s),
                (tool_release, cfg.contact_speed_m_s),
            ):
                out = yield from self._move(
                    i, linear_trajectory(arm, arm.joint_positions(), target, speed), lowered
                )
                if not out.success or not grip.holding():
                    return dropped("lower", out)
                if out.stopped_early:
                    break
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
                    arm, arm.joint_positions(), _at_height(back, hover_place), cfg.lift_speed_m_s
                ),
            )
        if not out.success:
            self.events.append(f"arm {i}: retreat after placing object {oid}: {out.reason}")
        return _LegOutcome(True, True, False, "placed")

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
        for pose in (back, _at_height(back, hover_place)):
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

    def _shorter_approach(
        self, arm: UR5eArm, tool_grasp: Pose, normal: np.ndarray, speed: float, why: str
    ) -> Trajectory | str:
        """The contact approach with less overshoot past the face (the full overshoot can end
        past a wrist singularity, where the straight line is refused); ``why`` when none is
        feasible."""
        for share in (0.5, 0.25, 0.0):
            end = _translated(tool_grasp, -normal * self.cfg.leg.overshoot_m * share)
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
                i, linear_trajectory(arm, arm.joint_positions(), _at_height(tool, hover), 0.2)
            )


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
