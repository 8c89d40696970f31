"""The executor's private planning scene: what a vertical lift may ignore, what a held object
may not touch."""

from __future__ import annotations

import numpy as np

from scl.core.geometry import Pose
from scl.execution.planning_scene import Held, PlanningScene
from scl.robot.ur5e_model import UR5eSpec, dh_frames


def test_a_lift_ignores_neighbours_beside_and_below_but_not_above() -> None:
    scene = PlanningScene(UR5eSpec(), (Pose.from_arrays([-0.5, 0, 0], [0, 0, 0, 1]),))
    try:
        cube = {k: "cube" for k in range(4)}
        scene.sync_objects(
            cube,
            {
                0: Pose.from_arrays([0.0, 0.0, 0.045], [0, 0, 0, 1]),  # the one lifted
                1: Pose.from_arrays([0.032, 0.0, 0.045], [0, 0, 0, 1]),  # 2 mm beside it
                2: Pose.from_arrays([0.0, 0.0, 0.015], [0, 0, 0, 1]),  # under it
                3: Pose.from_arrays([0.0, 0.0, 0.0775], [0, 0, 0, 1]),  # 2.5 mm above it
            },
        )
        assert sorted(scene.beside_or_below(0, 0.004)) == [1, 2]
        assert scene.beside_or_below(0, 0.001) == [2]
    finally:
        scene.close()


def test_a_held_object_may_not_touch_its_own_arm() -> None:
    """A block swung into the wrist (the transport of the open suite's scene 27 knocked a
    ccuboid held by an off-centre site out of the cup this way) is refused; held under the cup
    it is not."""
    base = Pose.from_arrays([-0.5, 0, 0], [0, 0, 0, 1])
    spec = UR5eSpec()
    scene = PlanningScene(spec, (base,))
    try:
        q = np.array([0.0, -1.3, 1.6, -1.87, -1.57, 0.0])
        T_world_tool = scene.tool_matrix(0, q)
        under_cup = np.eye(4)
        under_cup[2, 3] = 0.015
        assert scene.check(0, q, held=Held("cube", under_cup)) is None
        T_world_wrist = base.as_matrix() @ dh_frames(q, spec)[5]
        at_wrist = np.linalg.inv(T_world_tool) @ T_world_wrist
        reason = scene.check(0, q, held=Held("cube", at_wrist))
        assert reason is not None and reason.startswith("held object hits arm link")
    finally:
        scene.close()


def test_the_arm_and_what_it_holds_keep_clear_of_occupied_space() -> None:
    """A column the cameras see filled (a block perception missed) 2 cm under the cup stops a
    configuration holding a cube there, and the bare cup 2 mm above it; far from it both
    pass."""
    base = Pose.from_arrays([-0.5, 0, 0], [0, 0, 0, 1])
    scene = PlanningScene(UR5eSpec(), (base,))
    try:
        q = np.array([0.0, -1.3, 1.6, -1.87, -1.57, 0.0])
        tool = scene.tool_matrix(0, q)[:3, 3]
        under_cup = np.eye(4)
        under_cup[2, 3] = 0.015
        held = Held("cube", under_cup)
        assert scene.check(0, q, held=held) is None
        scene.add_occupied(0.01, [(float(tool[0]), float(tool[1]), float(tool[2]) - 0.02)])
        reason = scene.check(0, q, held=held)
        assert reason is not None and "occupied" in reason
        assert scene.check(0, q) is None  # the bare cup is 2 cm above it
        scene.add_occupied(0.01, [(float(tool[0]), float(tool[1]), float(tool[2]) - 0.002)])
        reason = scene.check(0, q)
        assert reason is not None and "occupied" in reason
    finally:
        scene.close()


def test_a_goal_reaching_into_a_neighbour_moves_out_of_it_as_far_as_allowed() -> None:
    """A cube's goal 2 mm into the placed cube beside it (two perceived poses, each off by
    a millimetre or two): moved away from it to 0.5 mm, 2.5 mm along the normal; with the
    default limit (the gap itself) only 0.5 mm; a goal already 0.5 mm or more away stays."""
    scene = PlanningScene(UR5eSpec(), (Pose.from_arrays([-0.5, 0, 0], [0, 0, 0, 1]),))
    try:
        scene.sync_objects({1: "cube"}, {1: Pose.from_arrays([0.0, 0.0, 0.015], [0, 0, 0, 1])})
        into = Pose.from_arrays([0.028, 0.0, 0.015], [0, 0, 0, 1])
        shift = scene.away_from("cube", into, [1], 0.0005, max_shift_m=0.004)
        assert abs(shift[0] - 0.0025) < 0.0004 and abs(shift[1]) < 0.0002, shift
        small = scene.away_from("cube", into, [1], 0.0005)
        assert abs(float(np.linalg.norm(small)) - 0.0005) < 1e-6, small
        apart = Pose.from_arrays([0.031, 0.0, 0.015], [0, 0, 0, 1])
        assert not np.any(scene.away_from("cube", apart, [1], 0.0005, max_shift_m=0.004))
    finally:
        scene.close()


def test_a_goal_reaching_into_a_block_under_it_is_lifted_onto_it() -> None:
    """A cube's goal 1.5 mm into a cube under it (a support the plan does not name): lifted by
    1.5 mm, onto its top; one clear of it stays; one 5 mm into it is no goal to lift (limit
    3 mm)."""
    scene = PlanningScene(UR5eSpec(), (Pose.from_arrays([-0.5, 0, 0], [0, 0, 0, 1]),))
    try:
        scene.sync_objects({1: "cube"}, {1: Pose.from_arrays([0.0, 0.0, 0.015], [0, 0, 0, 1])})
        goal = Pose.from_arrays([0.004, 0.0, 0.0435], [0, 0, 0, 1])
        assert abs(scene.lift_out_of("cube", goal, [1], 0.003) - 0.0015) < 0.0002
        on_top = Pose.from_arrays([0.004, 0.0, 0.0452], [0, 0, 0, 1])
        assert scene.lift_out_of("cube", on_top, [1], 0.003) == 0.0
        deep = Pose.from_arrays([0.004, 0.0, 0.040], [0, 0, 0, 1])
        assert scene.lift_out_of("cube", deep, [1], 0.003) == 0.0
    finally:
        scene.close()
