"""The executor's private planning scene: what a vertical lift may ignore."""

from __future__ import annotations

from scl.core.geometry import Pose
from scl.execution.planning_scene import PlanningScene
from scl.sim.robot.ur5e_model import UR5eSpec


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
