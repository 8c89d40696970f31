"""Placing order inside a level from descent corridors."""

from __future__ import annotations

from scl.core.geometry import Pose
from scl.execution.order import descent_blockers, place_first
from scl.execution.planning_scene import PlanningScene
from scl.robot.ur5e_model import UR5eSpec


def _at(x: float, y: float, z: float) -> Pose:
    return Pose.from_arrays([x, y, z], [0, 0, 0, 1])


def test_an_object_over_anothers_goal_blocks_its_descent() -> None:
    scene = PlanningScene(UR5eSpec(), (_at(-0.5, 0, 0),))
    try:
        shapes = {0: "cube", 1: "cuboid", 2: "cube", 3: "cube"}
        goals = {
            0: _at(0.0, 0.0, 0.015),  # lowered onto the table ...
            1: _at(0.02, 0.0, 0.10),  # ... under this cuboid's overhang (5.5 cm above it)
            2: _at(0.0325, 0.0, 0.015),  # 2.5 mm beside cube 0: not in its corridor
            3: _at(0.3, 0.0, 0.015),  # far away
        }
        blockers = descent_blockers(scene, shapes, goals)
        assert blockers[0] == {1}
        assert blockers[2] == {1}  # the overhang reaches over cube 2 as well
        assert blockers[3] == set()
        # Probed only from 12 mm up: the neighbour 2.5 mm beside is not in the way.
        assert 2 not in blockers[0] and 0 not in blockers[2]
    finally:
        scene.close()


def test_place_first_respects_supports_and_stays_acyclic() -> None:
    supports = {0: (), 1: (), 2: (0,), 3: ()}
    # 1 blocks 0's descent → 0 before 1; 2 rests on 0 and "blocks" it: ignored (0 must come
    # first anyway); 3 and 1 block each other: only the first order found is kept.
    blockers = {0: {1, 2}, 1: {3}, 2: set(), 3: {1}}
    first = place_first(blockers, supports)
    assert first[1] == (0,)
    assert 0 not in first and 2 not in first  # nothing before 0; 2 only needs its support
    assert first.get(3) == (1,) and 3 not in first.get(1, ())
