"""How an episode is executed, and what is checked before it starts.

:class:`ExecutorConfig` (the executor's settings), :class:`FaultConfig` (faults injected to test
recovery), :func:`validate_plan` (bad input is an :class:`ExecutionError` before any motion) and
:func:`start_configurations` (where the arms start).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from scl.core.errors import SclError
from scl.core.geometry import Pose, quat_multiply, yaw_quat
from scl.execution.in_hand import InHandLookConfig
from scl.execution.legs import (
    LegConfig,
    object_top_z,
    upright,
)
from scl.execution.parking import cup_down_pose, parked_q
from scl.execution.planning_scene import Margins
from scl.execution.push import PushConfig
from scl.execution.regrasp import SearchConfig
from scl.execution.rest import RestProbeConfig
from scl.objects.catalog import get_class
from scl.planning.plan import Plan, PlanFormatError, plan_obstacles, plan_occupied
from scl.robot.model import UR5eModel
from scl.robot.motion import HOME_Q_RAD, MotionConfig
from scl.robot.ur5e_model import ANGLED_SUCTION_TOOL, SuctionToolSpec, UR5eSpec

ONE_ARM_BASES = (Pose((-0.5, 0.0, 0.0), tuple(float(v) for v in yaw_quat(math.pi))),)
"""The release's base position, facing +x (the build area)."""


TWO_ARM_BASES = (
    Pose((-0.5, 0.0, 0.0), tuple(float(v) for v in yaw_quat(math.pi))),
    Pose((0.5, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
)
"""Two arms facing each other across the build area."""


def ready_q(base: Pose, spec: UR5eSpec) -> np.ndarray:
    """Start configuration: the cup straight down 0.2 m in front of the base (towards the build
    area), 0.4 m high, elbow up; two facing arms start well apart."""
    arm = UR5eModel(base, spec=spec)
    q = arm.solve_ik(cup_down_pose(base, 0.2, 0.4), HOME_Q_RAD, accept=upright(arm))
    return np.asarray(HOME_Q_RAD) if q is None else q


IN_HAND_POSES = ("estimated", "look", "simulator")
"""The settings of ``ExecutorConfig.in_hand_pose``."""


class ExecutionError(SclError):
    """The plan cannot be executed (detected before any motion)."""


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
    check_looks_first: bool = True
    """Closed loop: a look first compares the images with the rendered belief and perceives
    only when they disagree (:mod:`scl.execution.expected_view`); ``False`` perceives every
    look (the closed loop before the check)."""
    base_poses: tuple[Pose, ...] | None = None
    tool: SuctionToolSpec = ANGLED_SUCTION_TOOL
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
    unchanged_position_m: float = 0.003
    unchanged_orientation: float = 0.02
    """Closed loop: an object seen off its goal, after a correction, by the same offset (within
    these) as before it is left as it stands: the correction changed nothing the cameras can
    see, so the difference lies between their reading and the goal, and trying again would
    only disturb its neighbours. It is corrected again once it is seen otherwise."""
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
    pick estimate reaches the placement as it would on a real robot; ``"look"`` — that
    estimate refined after the lift by a look at the held block with the cameras
    (:mod:`scl.execution.in_hand`, settings in ``in_hand_look``), the estimate kept where the
    fit is not good; ``"simulator"`` — the held body's true pose read from the simulator
    (before issue 19; kept only to measure what that leak was worth)."""
    in_hand_look: InHandLookConfig = field(default_factory=InHandLookConfig)
    """``in_hand_pose="look"``: where the robot looks at the held block and when it trusts
    the fit."""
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
    """Closed loop: an object on the table with no route, deferred once before or the last work
    left, is pushed towards the arm (at most ``max_pushes_per_object`` times), along the first of
    the checked pushes — at most ``push_routes_tried`` searched — after which the route search
    finds a route."""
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
    contact_clearance_m: float = 0.0005
    """A block whose goal has a face nearer than this to a placed neighbour's (a row's next
    block, designed 0–1 mm from it) is set down that far from it instead — moved away from it
    — so that it slides down past the neighbour's face without scraping it (``0``: at the goal
    itself)."""
    contact_max_shift_m: float = 0.004
    """How far a goal may move for that, at most. A goal perceived beside a neighbour that was
    itself placed at a perceived goal can reach millimetres into it (each pose is about 1.5 mm
    off under the realistic sensors); it moves out of the neighbour, up to this far, instead of
    being refused as a goal in the neighbour. An exact plan's goals move by about
    ``contact_clearance_m``."""
    contact_order: bool = True
    """Within that layer, and after the two above, build blocks meant to touch from the far
    end of their group towards the arm (:func:`~scl.execution.order.contact_order`)."""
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


def lowest_z(shape: str, pose: Pose) -> float:
    return float(np.min(pose.transform_points(get_class(shape).mesh.vertices)[:, 2]))


def validate_plan(plan: Plan, config: ExecutorConfig) -> None:
    """Bad input → :class:`ExecutionError` before any motion: no steps, a step without a class,
    a place under the table or out of every arm's reach, steps out of the plan's own
    dependency order, or an unknown ``in_hand_pose``."""
    if config.in_hand_pose not in IN_HAND_POSES:
        raise ExecutionError(
            f"in_hand_pose must be one of {', '.join(IN_HAND_POSES)}, got {config.in_hand_pose!r}"
        )
    if not plan.steps:
        raise ExecutionError("plan has no steps")
    for s in plan.steps:
        if s.shape is None:
            raise ExecutionError(
                f"plan step {s.step}: no shape (the class of object {s.initial_object}); the "
                "robot needs it to grasp and place"
            )
        low = lowest_z(s.shape, s.place_pose)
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
    arms = [UR5eModel(base, spec=spec) for base in config.bases()]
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
