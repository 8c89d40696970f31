"""One episode in simulation, and its score: the world side around the robot side.

:func:`execute_plan` builds a :class:`~scl.sim.cell.SimCell` holding the scene, hands it to
the robot side's :class:`~scl.execution.executor.Episode` (which sees only the plan and the
cell's sensors and actuators), and scores afterwards: the structure is given time to settle,
then :func:`score` compares where the blocks ended up with the target.

The score never names a block by the plan's ids: every target object is matched to one block
of its class where the episode left it (a minimum-cost assignment per class on the position
error). Blocks of one class are interchangeable — the target is a structure of classes at
poses — so a plan that swapped two like blocks builds the same structure. The match never
changes or drops a step: it happens after the episode.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from scl.core.errors import SclError
from scl.core.geometry import Pose
from scl.core.scene import ObjectSpec, SceneSpec
from scl.execution.executor import Episode, ExecutorConfig, FaultConfig, start_configurations
from scl.execution.observer import Observer
from scl.execution.result import EpisodeResult, ObjectResult, object_errors
from scl.planning.plan import Plan
from scl.robot.ur5e_model import UR5eSpec
from scl.sim.cell import SimCell
from scl.sim.recording import FrameRecorder
from scl.sim.robot.suction import SuctionConfig
from scl.sim.sensors import Appearance, SensorPreset
from scl.sim.world import World

SETTLE_S = 2.0
"""How long the finished structure may settle before it is scored (it stops earlier at rest)."""


class ScoringError(SclError, ValueError):
    """The world holds fewer blocks of a class than the target needs (one-line message: the
    target and the initial scene are not the same blocks)."""


def score(
    target: SceneSpec, world_shapes: Mapping[int, str], achieved: Mapping[int, Pose]
) -> list[ObjectResult]:
    """Per-target-object results: ``achieved`` is world id → final pose, ``world_shapes``
    world id → class. Every target object is matched to one block of its class (see the
    module docstring)."""
    out: dict[int, ObjectResult] = {}
    for shape in sorted({o.shape for o in target.objects}):
        targets = [o for o in target.objects if o.shape == shape]
        blocks = sorted(k for k, v in world_shapes.items() if v == shape and k in achieved)
        if len(blocks) < len(targets):
            raise ScoringError(f"the target has {len(targets)} {shape}(s), the world {len(blocks)}")
        cost = np.array(
            [
                [
                    float(np.linalg.norm(achieved[b].position_array - t.pose.position_array))
                    for b in blocks
                ]
                for t in targets
            ]
        )
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows, cols, strict=True):
            t, b = targets[r], blocks[c]
            dp, dq, ds, ok = object_errors(shape, achieved[b], t.pose)
            out[t.id] = ObjectResult(t.id, b, shape, achieved[b], dp, dq, ds, ok)
    return [out[o.id] for o in target.objects]


def plan_target(plan: Plan) -> SceneSpec:
    """The structure a plan means to build (its place poses), for scoring without a target
    scene file."""
    return SceneSpec(
        tuple(ObjectSpec(s.target_object, str(s.shape), s.place_pose) for s in plan.steps)
    )


def executor_world(config: ExecutorConfig, appearance: Appearance | None = None) -> World:
    """An empty world with the physics the executor's episodes run in (``config``'s sleeping,
    friction anchors and rolling resistance)."""
    return World(
        sleeping=config.sleeping,
        friction_anchors=config.friction_anchors,
        rolling_resistance_m=config.rolling_resistance_m,
        appearance=appearance,
    )


def cell_for(
    plan: Plan,
    scene: SceneSpec,
    config: ExecutorConfig,
    sensors: SensorPreset | None = None,
    sensor_seed: int = 0,
    appearance: Appearance | None = None,
    recorder: FrameRecorder | None = None,
) -> SimCell:
    """A simulated cell holding ``scene`` (its blocks coloured by ``appearance``), its arms
    where the executor starts them, its cameras of the ``sensors`` preset; ``recorder``
    renders the report's animation (world side only)."""
    world = executor_world(config, appearance)
    return SimCell(
        scene,
        world,
        config.bases(),
        start_configurations(plan, config),
        UR5eSpec(tool=config.tool),
        motion=config.motion,
        suction=SuctionConfig(max_force_n=config.tool.holding_force_n),
        sensors=sensors,
        sensor_seed=sensor_seed,
        recorder=recorder,
    )


def finish(
    cell: SimCell, result: EpisodeResult, target: SceneSpec, config: ExecutorConfig
) -> EpisodeResult:
    """Score a finished episode: let the structure settle, read where the blocks are."""
    cell.settle(SETTLE_S, config.rest_speed_m_s)
    with cell.world.truth("scorer: classes"):
        shapes = {oid: o.shape for oid, o in cell.world.objects.items()}
    objects = score(target, shapes, cell.final_poses())
    faults = {**result.faults, "unintended_contacts": cell.unintended_contacts}
    return replace(
        result,
        objects=objects,
        num_objects=len(objects),
        faults=faults,
        events=[*result.events, *cell.contact_events],
    )


def execute_plan(
    plan: Plan,
    scene: SceneSpec,
    target: SceneSpec | None = None,
    config: ExecutorConfig | None = None,
    faults: FaultConfig | None = None,
    observer: Observer | None = None,
    sensors: SensorPreset | None = None,
    sensor_seed: int = 0,
    appearance: Appearance | None = None,
    recorder: FrameRecorder | None = None,
) -> EpisodeResult:
    """Run one episode of ``plan`` on the blocks of ``scene`` and score it against ``target``
    (``None``: the plan's own place poses). Bad input raises
    :class:`~scl.execution.executor.ExecutionError` before any motion; everything else ends in
    a recorded result. ``sensors``: the cameras' model for the closed loop's looks (``None``:
    noise-free, exactly calibrated); ``appearance``: the blocks' colours; ``recorder``: renders
    frames of the episode, settling included, for the report's animation (the robot side never
    sees it)."""
    config = config if config is not None else ExecutorConfig()
    cell = cell_for(plan, scene, config, sensors, sensor_seed, appearance, recorder)
    try:
        result = Episode(plan, cell, config, faults, observer).run()  # validates first
        return finish(cell, result, target if target is not None else plan_target(plan), config)
    finally:
        cell.close()


def sim_episode(
    plan: Plan,
    scene: SceneSpec,
    config: ExecutorConfig | None = None,
    faults: FaultConfig | None = None,
    observer: Observer | None = None,
) -> Episode:
    """An episode of ``plan`` in a fresh simulated cell holding ``scene``, not yet run: for
    tests that build a situation between ``_setup`` and ``_run_set_up``. The caller closes
    ``episode.cell``."""
    config = config if config is not None else ExecutorConfig()
    cell = cell_for(plan, scene, config)
    try:
        return Episode(plan, cell, config, faults, observer)
    except BaseException:
        cell.close()
        raise


def run_set_up(episode: Episode, target: SceneSpec | None = None) -> EpisodeResult:
    """Run an episode of :func:`sim_episode` already set up, score it against ``target``
    (``None``: the plan's place poses) and close its cell."""
    try:
        result = episode._run_set_up()
        goal = target if target is not None else plan_target(episode.plan)
        return finish(episode.cell, result, goal, episode.cfg)  # type: ignore[arg-type]
    finally:
        episode.cell.close()
