"""The executor on tiny scenes: real pick-and-place, re-grasp, closed loop, faults, bad input."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from scl.core.geometry import Pose
from scl.execution.executor import (
    ExecutionError,
    ExecutorConfig,
    FaultConfig,
    ideal_two_arm_ratio,
)
from scl.execution.gt_plan import ground_truth_plan
from scl.execution.result import write_result
from scl.sim.episode import execute_plan, sim_episode
from scl.sim.oracle import OracleObserver


def test_open_loop_builds_a_two_level_stack(stack_pair, tmp_path) -> None:
    target, initial = stack_pair
    plan = ground_truth_plan(target, initial)
    result = execute_plan(plan, initial, target)
    assert result.failure is None, result.events
    assert result.success and result.completion == 1.0
    assert result.steps_per_object == 1.0
    for o in result.objects:
        assert o.position_error < 0.003 and o.orientation_error_sym < 0.01
    assert 5.0 < result.sim_time_s < 40.0
    assert result.wall_time_s > 0
    doc = json.loads(write_result(result, plan, tmp_path / "result.json").read_text())
    for key in (
        "format",
        "planner",
        "success",
        "completion",
        "steps_per_object",
        "objects",
        "plan",
        "timing_s",
    ):
        assert key in doc
    assert doc["format"] == "scl.result/1" and doc["timing_s"]["execution"] > 0
    assert {
        "achieved_pose",
        "position_error",
        "orientation_error",
        "orientation_error_sym",
        "in_place",
    } <= set(doc["objects"][0])


def test_quarter_turn_flip_is_executed(flip_pair) -> None:
    """Lying → upright needs the cup to turn a face from up to sideways (a tilted grasp or a
    re-grasp via the table); the cuboid ends upright at its goal."""
    target, initial = flip_pair
    result = execute_plan(ground_truth_plan(target, initial), initial, target)
    assert result.success, (result.events, result.actions)
    assert result.objects[0].orientation_error_sym < 0.01


REPLAY = pytest.mark.slow
"""Replays a whole episode of a benchmark suite (seconds to a minute): asserts only what
holds on any CPU — the outcome class, orderings the executor enforces, bounds — never the
exact course of the physics."""


def _generated_open_scene(index: int, objects: tuple[int, int] = (8, 10)):
    """Scene ``index`` of the benchmark suites (seed 7; 8–10 objects: the open suite's, 20–25:
    closed-large's)."""
    from scl.data.seeds import scene_seed
    from scl.scenes.generator import GeneratorConfig, StructureGenerator
    from scl.scenes.initial import generate_initial_layout

    generator = StructureGenerator(GeneratorConfig(objects=objects, levels=(3, 3)))
    target = generator.generate(scene_seed(7, "test", index)).scene
    return target, generate_initial_layout(target, scene_seed(7, "test", index, "layout"))


def _place_first(plan, initial, target, config=None) -> dict[int, tuple[int, ...]]:
    """The executor's extra order (object → objects to place before it), found at setup."""
    episode = sim_episode(plan, initial, config)
    episode._setup()
    try:
        return dict(episode.place_first)
    finally:
        episode._close()
        episode.cell.close()


@REPLAY
def test_an_upright_roof_is_picked_by_its_small_end_face() -> None:
    """The open benchmark suite's scene 97 (seed 7): a roof standing in the staging area offers
    only its end faces (8.5 mm above the table, the cup horizontal). Most cup rotations there
    are out of the wrist's reach and the nearest IK branch of the hover pose is not the
    grasp's; the route search skips the former and takes the branch from the grasp (this
    episode failed before it did)."""
    target, initial = _generated_open_scene(97)
    assert any(o.shape == "roof" and o.pose.position[2] < 0.01 for o in initial.objects)
    result = execute_plan(ground_truth_plan(target, initial), initial, target)
    assert result.success, (result.events, result.actions)


@REPLAY
def test_a_neighbour_over_the_goal_is_placed_after_the_object_it_blocks() -> None:
    """The open benchmark suite's scene 27 (seed 7): two pyramids of one level 10 mm apart;
    placed in the plan's order, the first blocks the second's vertical descent and every
    re-grasp of the second ended at the same blocked descent (it was never placed). The
    executor now places the blocked one first, and it lands in place. The episode succeeds
    since the planning scene keeps a held object off its own arm (a ccuboid held by an
    off-centre site was swung into the wrist and knocked out of the cup)."""
    target, initial = _generated_open_scene(27)
    plan = ground_truth_plan(target, initial)
    constrained = _place_first(plan, initial, target)
    assert constrained, "scene 27 has a blocked descent"
    plan_alone = _place_first(plan, initial, target, ExecutorConfig(place_first_layer=False))
    assert not any(plan_alone.values())  # the layer off: the plan's order alone
    result = execute_plan(plan, initial, target)
    placed = [a.object_id for a in result.actions if a.kind == "place" and a.success]
    in_place = {o.initial_object: o.in_place for o in result.objects}
    for a, before in constrained.items():
        for b in before:
            assert b in placed and in_place[b], (result.events, result.actions)
            if a in placed:
                assert placed.index(b) < placed.index(a)
    assert result.success, (result.events, result.actions)


@REPLAY
def test_an_object_whose_releases_a_neighbour_would_block_is_placed_first() -> None:
    """The open benchmark suite's scene 187 (seed 7): a roof of the top level rests on a
    pyramid beside a cylinder (object 2) of the first level; with the cylinder placed, every
    release of the roof brings the tool into it, and the roof was never placed. The executor
    finds that before the first motion and places the roof before the cylinder."""
    target, initial = _generated_open_scene(187)
    plan = ground_truth_plan(target, initial)
    roof = next(o.id for o in initial.objects if o.shape == "roof")
    constrained = _place_first(plan, initial, target)
    assert roof in constrained.get(2, ())
    result = execute_plan(plan, initial, target)
    assert result.success, (result.events, result.actions)
    placed = [a.object_id for a in result.actions if a.kind == "place" and a.success]
    assert placed.index(roof) < placed.index(2)
    in_plan_order = execute_plan(plan, initial, target, ExecutorConfig(release_order=False))
    assert not in_plan_order.success


def _faults_suite_episode(index: int, **config):
    """The faults benchmark suite's episode ``index`` (seed 7: its scene, faults and seed),
    with ``config`` overriding the executor's defaults."""
    target, initial = _generated_open_scene(index)
    faults = FaultConfig.issue_setting(index)
    plan = ground_truth_plan(target, initial)
    cfg = ExecutorConfig(closed_loop=True, **config)
    return execute_plan(plan, initial, target, cfg, faults=faults, observer=OracleObserver())


@REPLAY
def test_a_retreat_ending_at_a_singularity_is_shortened() -> None:
    """The faults suite's scene 61 (seed 7), placed at the exact goals (as before objects
    followed their supports, which takes the episode another way): the straight retreat after
    placing object 1 ends at a singularity; the arm stayed with its cup touching the block,
    and no later route could start. A shorter straight retreat gets it clear, and the
    structure is built."""
    result = _faults_suite_episode(61, follow_supports_min_m=math.inf)
    assert result.success, (result.failure, result.events)
    # A whole chaotic episode: on another CPU it may take another course, and the singular
    # retreat may not come. What holds on any: no retreat is left failed ("trying" marks one
    # that was shortened).
    left = [e for e in result.events if "retreat after placing" in e and "trying" not in e]
    assert not left, left


def test_the_closed_loop_places_an_object_as_its_observed_supports_stand(stack_pair) -> None:
    """A support observed a few millimetres off moves the goal of what rests on it by that
    offset (at most ``follow_supports_max_m``); under ``follow_supports_min_m``, on the table
    and in the open loop the goal stays."""
    target, initial = stack_pair
    plan = ground_truth_plan(target, initial)
    cfg = ExecutorConfig(closed_loop=True)
    episode = sim_episode(plan, initial, cfg, observer=OracleObserver())
    episode._setup()
    try:
        bottom, top = plan.steps[0].initial_object, plan.steps[1].initial_object
        supports = episode.supports[top]
        assert supports == (bottom,)
        goal = episode.goal[top]

        def shifted(offset_xy):
            g = episode.goal[bottom]
            episode.belief[bottom] = Pose.from_arrays(
                g.position_array + np.array([*offset_xy, 0.0]), g.orientation_array
            )
            moved = episode._following_supports(goal, supports)
            assert np.allclose(moved.orientation_array, goal.orientation_array)
            assert moved.position[2] == pytest.approx(goal.position[2])
            return moved.position_array[:2] - goal.position_array[:2]

        assert np.allclose(shifted((0.003, 0.0)), (0.003, 0.0))
        assert np.allclose(shifted((0.0, -0.0005)), (0.0, 0.0))
        far = shifted((0.006, 0.008))
        assert np.linalg.norm(far) == pytest.approx(cfg.follow_supports_max_m)
        assert np.allclose(far / np.linalg.norm(far), (0.6, 0.8))
        assert episode._following_supports(episode.goal[bottom], ()) == episode.goal[bottom]
        episode.cfg = ExecutorConfig(closed_loop=False)
        assert np.allclose(shifted((0.003, 0.0)), (0.0, 0.0))
    finally:
        episode._close()
        episode.cell.close()


def test_closed_loop_looks_once_more_when_all_work_is_done(stack_pair) -> None:
    """A block knocked off after its own verification (here: moved by the test once the
    structure is built) is seen by the last look and put back; without that look the arm
    stops."""
    import pybullet as p

    from scl.execution.result import object_errors

    target, initial = stack_pair
    plan = ground_truth_plan(target, initial)
    cfg = ExecutorConfig(closed_loop=True)
    episode = sim_episode(plan, initial, cfg, observer=OracleObserver())
    world = episode.cell.world
    episode._setup()
    try:
        episode._schedule({0: episode._arm_program(0)})
        assert all(st == "placed" for st in episode.status.values())
        top = plan.steps[-1].initial_object
        with world.truth("test: knock the top block off"):
            body = world.objects[top].body_id
            p.resetBasePositionAndOrientation(
                body, (0.12, 0.0, 0.0155), (0, 0, 0, 1), physicsClientId=world.client_id
            )
            world.wake(top)
        actions = len(episode.actions)
        assert episode._looked_since_work  # the run above ended with its last look ...
        episode._schedule({0: episode._arm_program(0)})
        assert len(episode.actions) == actions  # ... so nothing more is done
        episode._looked_since_work = False  # as after any task: the next idle moment looks
        episode._schedule({0: episode._arm_program(0)})
        assert [a.kind for a in episode.actions[actions:]] == ["correction"]
        with world.truth("test: score"):
            now = world.pose(top)
        dp, _, ds, _ = object_errors(episode.shapes[top], now, episode.goal[top])
        assert dp < 0.01 and ds < 0.03
    finally:
        episode._close()
        episode.cell.close()


def test_regrasp_via_the_table_and_the_leg_cap(roll_pair) -> None:
    """The half roll goes via the table (a re-grasp, then the place); with one leg allowed per
    task the executor stops after the put-down with a recorded reason, instead of looping."""
    target, initial = roll_pair
    plan = ground_truth_plan(target, initial)
    result = execute_plan(plan, initial, target)
    assert result.success, (result.events, result.actions)
    assert [a.kind for a in result.actions] == ["regrasp", "place"]
    capped = execute_plan(plan, initial, target, ExecutorConfig(max_legs_per_task=1))
    assert not capped.success
    assert [a.kind for a in capped.actions] == ["regrasp"]
    assert any("max_legs_per_task" in e for e in capped.events)


def test_an_error_of_the_pick_estimate_reaches_the_placement(stack_pair) -> None:
    """The plan believes the bottom cube 3 mm further along x than it stands. The cup takes it
    3 mm off its centre (well inside its 30 mm top), and the in-hand pose estimated from that
    belief places it 3 mm off its goal, as a real robot would; the simulator's true in-hand
    pose (the leak before issue 19, kept switchable to measure it) hides the error."""
    target, initial = stack_pair
    plan = ground_truth_plan(target, initial)
    first = plan.steps[0]
    off = Pose.from_arrays(
        first.pick_pose.position_array + np.array([0.003, 0.0, 0.0]), first.pick_pose.orientation
    )
    plan = replace(plan, steps=(replace(first, pick_pose=off), *plan.steps[1:]))
    estimated = execute_plan(plan, initial, target)
    simulator = execute_plan(plan, initial, target, ExecutorConfig(in_hand_pose="simulator"))
    bottom = next(o for o in estimated.objects if o.initial_object == first.initial_object)
    assert bottom.position_error == pytest.approx(0.003, abs=0.001)
    bottom = next(o for o in simulator.objects if o.initial_object == first.initial_object)
    assert bottom.position_error < 0.001
    with pytest.raises(ExecutionError, match="in_hand_pose"):
        execute_plan(plan, initial, target, ExecutorConfig(in_hand_pose="oracle"))


class _NoLooking:
    """An observer that fails the test when it is asked to look."""

    def expect(self, object_id, pose) -> None:
        pass

    calls = 0

    def observe(self, cell):
        raise AssertionError("the open loop looked")


def test_the_open_loop_observes_nothing(roll_pair) -> None:
    """Even with a re-grasp (the half roll puts the ccuboid down on the table and picks it
    again) and a lost grip, the open loop never asks its observer: the re-grasp is picked where
    it was commanded, and the lost object fails."""
    target, initial = roll_pair
    plan = ground_truth_plan(target, initial)
    result = execute_plan(plan, initial, target, observer=_NoLooking())
    assert result.success, (result.events, result.actions)
    assert [a.kind for a in result.actions] == ["regrasp", "place"]
    lossy = FaultConfig(grip_loss_probability=1.0, seed=0)
    lost = execute_plan(plan, initial, target, faults=lossy, observer=_NoLooking())
    assert lost.faults["grip_losses"] >= 1 and not lost.success


def test_closed_loop_corrects_noisy_placements(stack_pair) -> None:
    target, initial = stack_pair
    faults = FaultConfig(placement_noise_position_m=0.006, seed=3)
    open_loop = execute_plan(ground_truth_plan(target, initial), initial, target, faults=faults)
    closed = execute_plan(
        ground_truth_plan(target, initial),
        initial,
        target,
        ExecutorConfig(closed_loop=True),
        faults=faults,
        observer=OracleObserver(),
    )
    assert not open_loop.success  # 6 mm noise puts at least one cube out of place
    assert closed.success, closed.events
    assert closed.count("correction") >= 1
    assert closed.steps_per_object > 1.0


def test_closed_loop_recovers_from_a_lost_grip(stack_pair) -> None:
    target, initial = stack_pair
    faults = FaultConfig(grip_loss_probability=0.6, seed=1)
    result = execute_plan(
        ground_truth_plan(target, initial),
        initial,
        target,
        ExecutorConfig(closed_loop=True, max_corrections_per_object=6),
        faults=faults,
        observer=OracleObserver(),
    )
    assert result.faults["grip_losses"] >= 1
    assert result.success, result.events
    assert any(not a.success for a in result.actions)


def test_two_arms_work_at_the_same_time(two_towers_pair) -> None:
    target, initial = two_towers_pair
    plan = ground_truth_plan(target, initial)
    one = execute_plan(plan, initial, target)
    two = execute_plan(plan, initial, target, ExecutorConfig(arms=2))
    assert one.success and two.success, two.events
    assert {a.arm for a in two.actions} == {0, 1}
    a, b = sorted(two.actions, key=lambda x: x.start_s)
    assert b.start_s < a.end_s  # overlapping in time
    assert two.sim_time_s < 0.8 * one.sim_time_s
    assert ideal_two_arm_ratio([s.level for s in plan.steps]) == 0.5


@REPLAY
def test_two_arms_build_a_generated_scene_faster_than_one() -> None:
    """The two-arm suite's scene 1 (seed 7, 9 objects, 3 levels): before the parking
    configuration (an idle arm stood with its wrist 0.13 m from the build area's centre, in
    the other's approaches) two arms took 0.92 of one arm's time; now ≈ 0.69."""
    target, initial = _generated_open_scene(1)
    plan = ground_truth_plan(target, initial)
    one = execute_plan(plan, initial, target)
    two = execute_plan(plan, initial, target, ExecutorConfig(arms=2))
    assert one.success and two.success, two.events
    assert {a.arm for a in two.actions} == {0, 1}
    assert two.sim_time_s < 0.8 * one.sim_time_s
    assert two.faults["unintended_contacts"] == 0


@REPLAY
def test_two_arms_waiting_for_each_other_get_out_of_it() -> None:
    """The two-arm suite's scene 9 (seed 7): one arm gives way above its pick next to the
    other's lowering path; each then waits for the other (the way home of one crosses the
    other's wrist, the other's lowering the first one's). Before the escape moves the lowering
    waited 40 s and failed; now the arm waiting to go home moves up or back first."""
    target, initial = _generated_open_scene(9)
    two = execute_plan(ground_truth_plan(target, initial), initial, target, ExecutorConfig(arms=2))
    # A whole episode of two arms: the outcome and the bound hold on any CPU, the exact waits
    # (which arm detours when) need not.
    assert two.success, two.events
    assert not any("waited too long" in e for e in two.events), two.events


@REPLAY
def test_a_blocked_transport_hands_its_place_claim_over() -> None:
    """The two-arm suite's scene 44 (seed 7): an arm waits with its object for the other's
    place claim where no waiting pose keeps clear of the other's transport, which then waits
    for it. Before the hand-over the transport waited 40 s and failed (3 objects not placed);
    now the claim goes to the waiting arm, which places first."""
    target, initial = _generated_open_scene(44)
    two = execute_plan(ground_truth_plan(target, initial), initial, target, ExecutorConfig(arms=2))
    assert two.success, two.events  # the outcome class (the hand-over itself may not come)
    assert not any("waited too long" in e for e in two.events), two.events


def test_two_arms_take_turns_at_nearby_places() -> None:
    """Places 4 cm apart: the arm that lifts second waits with its cube at its start
    configuration until the first has placed (a place claim), then places; both succeed."""
    from helpers import obj
    from scl.core.scene import SceneSpec

    target = SceneSpec((obj(0, "cube", (-0.02, 0.0, 0.015)), obj(1, "cube", (0.02, 0.0, 0.015))))
    initial = SceneSpec(
        (obj(0, "cube", (-0.09, 0.33, 0.015)), obj(1, "cube", (0.09, 0.33, 0.015))),
        (),
        {"target_ids": [0, 1]},
    )
    two = execute_plan(ground_truth_plan(target, initial), initial, target, ExecutorConfig(arms=2))
    assert two.success, two.events
    assert {a.arm for a in two.actions} == {0, 1}
    assert any("to place" in e for e in two.events), two.events
    assert two.faults["unintended_contacts"] == 0


def test_budget_ends_an_episode_without_hanging(stack_pair) -> None:
    target, initial = stack_pair
    result = execute_plan(
        ground_truth_plan(target, initial),
        initial,
        target,
        ExecutorConfig(sim_time_per_object_s=2.0, sim_time_base_s=0.0),
    )
    assert not result.success
    assert result.failure is not None and "budget" in result.failure


def test_bad_plans_are_rejected_before_motion(stack_pair) -> None:
    target, initial = stack_pair
    plan = ground_truth_plan(target, initial)
    first = plan.steps[0]
    shapeless = replace(plan, steps=(replace(first, shape=None), *plan.steps[1:]))
    with pytest.raises(ExecutionError, match="no shape"):
        execute_plan(shapeless, initial, target)
    below = Pose.from_arrays([0.0, 0.0, -0.01], first.place_pose.orientation)
    under = replace(plan, steps=(replace(first, place_pose=below), *plan.steps[1:]))
    with pytest.raises(ExecutionError, match="under the table"):
        execute_plan(under, initial, target)
    far = Pose.from_arrays([1.4, 0.0, 0.015], first.place_pose.orientation)
    unreachable = replace(plan, steps=(replace(first, place_pose=far), *plan.steps[1:]))
    with pytest.raises(ExecutionError, match="out of reach"):
        execute_plan(unreachable, initial, target)
    swapped = tuple(replace(s, step=k, level=0) for k, s in enumerate(reversed(plan.steps)))
    out_of_order = replace(plan, steps=swapped)  # against the plan's own dependencies
    with pytest.raises(ExecutionError, match="dependency order"):
        execute_plan(out_of_order, initial, target)


class _AnchoredMisreading:
    """The simulator's poses, except one object, read at one wrong place whenever it stands
    within 3 cm of it (as a fit that the neighbours pull aside reads a block the same way
    wherever it stands among them)."""

    def __init__(self, object_id: int, reading: Pose) -> None:
        self.inner = OracleObserver()
        self.object_id, self.reading = object_id, reading
        self.calls = 0

    def expect(self, object_id, pose) -> None:
        pass

    def observe(self, cell):
        self.calls += 1
        sighting = self.inner.observe(cell)
        true = sighting.poses[self.object_id].position_array
        if np.linalg.norm(true - self.reading.position_array) > 0.03:
            return sighting
        return replace(sighting, poses={**sighting.poses, self.object_id: self.reading})


def test_a_correction_that_changes_nothing_is_not_repeated(stack_pair) -> None:
    """The top cube is read 9 mm off its goal whatever happens. Each correction picks it where
    it is read, so it moves the true cube 9 mm the other way: corrected again and again, it
    would end up off the cube below. The first correction changes nothing the cameras see, so
    the cube is left as it stands, 9 mm off: in place."""
    target, initial = stack_pair
    goal = target.object(1).pose
    misread = Pose.from_arrays(
        goal.position_array + np.array([0.009, 0.0, 0.0]), goal.orientation_array
    )
    result = execute_plan(
        ground_truth_plan(target, initial),
        initial,
        target,
        ExecutorConfig(closed_loop=True),
        observer=_AnchoredMisreading(1, misread),
    )
    assert result.count("correction") == 1, "\n".join(result.events)
    assert any("left as it stands" in e for e in result.events)
    assert result.success, result.events
    top = next(o for o in result.objects if o.target_object == 1)
    assert 0.006 < top.position_error < 0.01  # moved by the one correction, still in place
