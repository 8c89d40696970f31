"""Placing in contact (issue 20): releases beside a neighbour's face, the order in which blocks
meant to touch are built, and the force-limited final descent."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scl.core.geometry import Pose
from scl.execution.executor import ExecutorConfig
from scl.execution.grasps import cup_sites
from scl.execution.gt_plan import ground_truth_plan
from scl.execution.legs import (
    Heights,
    Leg,
    LegConfig,
    check_leg_paths,
    goal_contacts,
    release_margins_of,
    solve_leg,
)
from scl.execution.order import contact_order, descent_blockers, place_first
from scl.execution.planning_scene import Held, Margins, PlanningScene
from scl.robot.ur5e_model import UR5eSpec
from scl.sim.episode import execute_plan
from scl.sim.robot.arm import UR5eArm

from .conftest import ARM_BASE, obj, pair

CUBE_M = 0.03


def _at(x: float, y: float, z: float = 0.015) -> Pose:
    return Pose.from_arrays([x, y, z], [0, 0, 0, 1])


def _leg_beside(arm: UR5eArm, scene: PlanningScene, goal: Pose):
    """A cube from the staging area to ``goal``, beside cube 1 at the origin: the first leg
    (top site, some cup rotation) ``solve_leg`` accepts, else the reasons it gave."""
    pick = _at(0.0, 0.3)
    shapes = {0: "cube", 1: "cube"}
    poses = {0: pick, 1: _at(0.0, 0.0)}
    scene.sync_objects(shapes, poses)
    top = next(
        s
        for s in cup_sites("cube", arm.spec.tool.cup_radius_m)
        if s.normal_object[2] > 0.99
        and s.clearance_m
        == max(t.clearance_m for t in cup_sites("cube", arm.spec.tool.cup_radius_m))
    )
    cfg = LegConfig()
    reasons = []
    for k in range(12):
        leg = Leg(0, "cube", top, k * math.pi / 6, pick, goal, False, ())
        plan = solve_leg(arm, 0, scene, arm.joint_positions(), leg, Heights.of(shapes, poses), cfg)
        if isinstance(plan, str):
            reasons.append(plan)
            continue
        return leg, plan, cfg
    return None, reasons, cfg


def test_a_release_half_a_millimetre_from_a_neighbours_face_is_allowed(arm_and_scene) -> None:
    arm, scene = arm_and_scene
    leg, plan, cfg = _leg_beside(arm, scene, _at(CUBE_M + 0.0005, 0.0))
    assert leg is not None, plan
    assert goal_contacts(scene, leg, Margins(), cfg) == (1,)
    assert check_leg_paths(arm, 0, scene, arm.joint_positions(), plan, cfg) is None
    # Without the allowance the same release is refused: the margin is 1.5 mm.
    held = Held("cube", np.linalg.inv(leg.T_object_tool))
    scene.move_object(0, None)
    margins = release_margins_of(Margins(), cfg)
    refused = scene.check(0, plan.q_release, held=held, margins=margins)
    assert refused is not None and "hits object 1" in refused
    allowed = scene.check(0, plan.q_release, held=held, margins=margins, held_touch_objects=(1,))
    assert allowed is None


def test_a_release_into_a_neighbour_is_refused(arm_and_scene) -> None:
    arm, scene = arm_and_scene
    leg, reasons, _ = _leg_beside(arm, scene, _at(CUBE_M - 0.002, 0.0))  # 2 mm into cube 1
    assert leg is None
    assert all("the goal overlaps object 1" in r for r in reasons), reasons


def test_the_planning_scene_has_the_blocks_true_shape() -> None:
    """Two cylinders standing side by side touch; PyBullet's default collision margin would
    make them overlap by 2 mm in the shadow world, and refuse a release between them."""
    scene = PlanningScene(UR5eSpec(), (ARM_BASE,))
    try:
        scene.sync_objects({1: "cylinder"}, {1: _at(0.0, 0.0, 0.03)})
        touch, overlap = scene.touching("cylinder", _at(0.0302, 0.0, 0.03), 0.0015, 0.0005)
        assert touch == [1] and overlap == []
        touch, overlap = scene.touching("cylinder", _at(0.028, 0.0, 0.03), 0.0015, 0.0005)
        assert overlap == [1]
    finally:
        scene.close()


def test_a_touching_neighbour_does_not_block_a_descent_but_an_overhang_does() -> None:
    scene = PlanningScene(UR5eSpec(), (ARM_BASE,))
    try:
        shapes = {0: "cube", 1: "cube", 2: "cuboid"}
        goals = {0: _at(0.0, 0.0), 1: _at(0.0303, 0.0), 2: _at(0.0, 0.05, 0.10)}
        blockers = descent_blockers(scene, shapes, goals)
        assert blockers[0] == set() and blockers[1] == set()
        goals[2] = _at(0.02, 0.0, 0.10)  # a cuboid standing over both goals, 5.5 cm up
        blockers = descent_blockers(scene, shapes, goals)
        assert blockers[0] == {2} and blockers[1] == {2}
    finally:
        scene.close()


def _order(goals: dict[int, Pose], supports=None) -> list[int]:
    """The build order the contact order gives (ties by id), as the executor would take it."""
    scene = PlanningScene(UR5eSpec(), (ARM_BASE,))
    try:
        shapes = dict.fromkeys(goals, "cube")
        supports = supports or {o: () for o in goals}
        rows = contact_order(scene, shapes, goals, supports, 0.0015, (-0.5, 0.0))
        first = place_first(rows, supports)
    finally:
        scene.close()
    done: list[int] = []
    while len(done) < len(goals):
        ready = [
            o
            for o in sorted(goals)
            if o not in done and all(b in done for b in (*first.get(o, ()), *supports[o]))
        ]
        assert ready, "the order has a cycle"
        done.append(ready[0])
    return done


def _never_into_a_slot(order: list[int], goals: dict[int, Pose]) -> bool:
    """No block is placed with placed neighbours on two opposite sides."""
    for k, o in enumerate(order):
        sides = [
            np.sign(goals[b].position_array - goals[o].position_array)
            for b in order[:k]
            if np.linalg.norm(goals[b].position_array - goals[o].position_array) < CUBE_M + 0.002
        ]
        for a in sides:
            for b in sides:
                if np.any(a * b < 0):
                    return False
    return True


def test_a_row_is_built_from_its_far_end_towards_the_arm() -> None:
    step = CUBE_M + 0.0005
    along = {k: _at(0.02 + step * x, 0.0) for k, x in enumerate((1, 3, 0, 2))}
    assert _order(along) == [1, 3, 0, 2]  # x = 3, 2, 1, 0 steps: far end first
    # A row square to the arm's direction is still built from one end, never into a slot.
    across = {k: _at(0.0, step * y) for k, y in enumerate((0, 2, -1, 1, -2))}
    order = _order(across)
    assert _never_into_a_slot(order, across)
    ys = [across[o].position[1] for o in order]
    assert ys == sorted(ys) or ys == sorted(ys, reverse=True)


def test_the_contact_order_leaves_supports_and_far_blocks_alone() -> None:
    goals = {0: _at(0.0, 0.0), 1: _at(0.0, 0.0, 0.045), 2: _at(0.0305, 0.0), 3: _at(0.2, 0.0)}
    supports = {0: (), 1: (0,), 2: (), 3: ()}
    scene = PlanningScene(UR5eSpec(), (ARM_BASE,))
    try:
        rows = contact_order(
            scene, dict.fromkeys(goals, "cube"), goals, supports, 0.0015, (-0.5, 0)
        )
    finally:
        scene.close()
    assert rows == {2: {0}}  # 2 (further out) before 0; 1 rests on 0; 3 touches nothing


@pytest.mark.slow
def test_the_oracle_builds_a_row_of_touching_cubes() -> None:
    """Three cubes in a row, faces 0.3–0.8 mm apart, and a cuboid on two of them: the robot
    builds it, the row from its far end (the release checks before issue 20 kept the held
    block 1.5 mm from every neighbour, which these gaps do not leave)."""
    gaps = (0.0003, 0.0008)
    xs = [0.0, CUBE_M + gaps[0], 2 * CUBE_M + gaps[0] + gaps[1]]
    targets = [obj(k, "cube", (x, 0.0, 0.015)) for k, x in enumerate(xs)]
    targets.append(obj(3, "cuboid", (xs[0] + 0.5 * (xs[1] - xs[0]), 0.0, 0.045), LYING_ALONG_X))
    initials = [obj(k, "cube", (-0.1 + 0.07 * k, 0.32, 0.015)) for k in range(3)]
    initials.append(obj(3, "cuboid", (0.12, 0.32, 0.015), LYING_ALONG_X))
    target, initial = pair(targets, initials, deps=[(3, 0), (3, 1)])
    plan = ground_truth_plan(target, initial)
    result = execute_plan(plan, initial, target, ExecutorConfig())
    assert result.success, (result.failure, result.events)
    placed = [a.object_id for a in result.actions if a.kind == "place" and a.success]
    assert placed.index(2) < placed.index(1) < placed.index(0)  # far end first
    for o in result.objects:
        assert o.position_error < 0.003


LYING_ALONG_X = tuple(float(v) for v in (0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4)))
"""The cuboid (6 cm along its z) lying with its length along world x."""
