"""Route search (``scl.execution.regrasp``) and sliding lifts (``scl.execution.legs``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from scl.core.geometry import Pose
from scl.execution.executor import ExecutorConfig
from scl.execution.gt_plan import ground_truth_plan
from scl.execution.legs import LegConfig, lift_waypoints
from scl.execution.regrasp import Route, RouteFinder
from scl.sim.episode import sim_episode
from scl.sim.oracle import OracleObserver

from .test_executor import _generated_open_scene

SCENE_148_LEFT = {
    0: Pose(
        position=(-0.042813, 0.027728, 0.074978),
        orientation=(-0.692898, -0.14103, -0.692951, 0.14079),
    ),
    1: Pose(position=(-0.064828, 0.083373, 0.02999), orientation=(9e-06, 0.0, -0.73736, 0.6755)),
    2: Pose(position=(-0.025023, 0.120419, 0.01499), orientation=(0.0, 0.0, 0.998604, 0.052828)),
    3: Pose(
        position=(-0.078216, -0.071352, 0.02999),
        orientation=(-5.3e-05, 4.4e-05, -0.996244, 0.086591),
    ),
    4: Pose(
        position=(-0.043442, 0.097629, 0.069978),
        orientation=(0.132995, -0.694493, -0.694479, 0.13301),
    ),
    5: Pose(
        position=(-0.04316, 0.026216, 0.029989),
        orientation=(-4.9e-05, -7.1e-05, 0.649797, 0.760108),
    ),
    6: Pose(
        position=(-0.01438, 0.093919, 0.029989), orientation=(-2.2e-05, -0.0, 0.997531, 0.070231)
    ),
    7: Pose(
        position=(-0.073427, -0.072127, 0.089979), orientation=(4e-06, 6e-05, -0.623177, 0.782081)
    ),
}
"""The poses (initial-scene ids) the faults suite's scene 148 (seed 7) ended with before
sliding lifts: the injected grip loss dropped pyramid 2 upright beside cylinder 6, partly
under pyramid 4, which lies flat across cylinders 1 and 6; the other blocks in place."""


def test_a_straight_lift_goes_up_and_a_sliding_one_rises_moves_aside_then_rises() -> None:
    cfg = LegConfig()
    grasp = Pose(position=(0.1, 0.2, 0.03), orientation=(0.0, 1.0, 0.0, 0.0))
    (up,) = lift_waypoints(grasp, 0.2, None, cfg)
    assert np.allclose(up.position_array, (0.1, 0.2, 0.2))
    risen, free, slid, top = lift_waypoints(grasp, 0.2, np.array([0.03, -0.04]), cfg)
    assert np.allclose(risen.position_array, (0.1, 0.2, 0.03 + cfg.slide_rise_m))
    step = free.position_array - risen.position_array
    assert np.linalg.norm(step) == pytest.approx(cfg.slide_free_m)
    assert np.allclose(step / np.linalg.norm(step), (0.6, -0.8, 0.0))
    assert np.allclose(slid.position_array, (0.13, 0.16, 0.03 + cfg.slide_rise_m))
    assert np.allclose(top.position_array, (0.13, 0.16, 0.2))
    for pose in (risen, free, slid, top):
        assert np.allclose(pose.orientation_array, grasp.orientation_array)


def test_a_block_under_an_overhang_has_a_route_only_with_sliding_lifts() -> None:
    """The state scene 148 of the faults suite was left in (``SCENE_148_LEFT``): the other
    blocks in place, pyramid 2 dropped under pyramid 4's overhang. With the last resort's
    margins and no sliding lifts, every straight lift hits 4; with them, the route lifts 2 out
    sideways."""
    target, initial = _generated_open_scene(148)
    plan = ground_truth_plan(target, initial)
    cfg = ExecutorConfig(closed_loop=True)
    episode = sim_episode(plan, initial, cfg, observer=OracleObserver())
    episode._setup()
    try:
        episode.belief.update(SCENE_148_LEFT)
        poses, shapes = episode._sync_scene(0)
        sliding = episode.last_resort_finders[0]
        assert sliding.search.lift_slides_m == cfg.last_resort_lift_slides_m
        straight = RouteFinder(
            sliding.arm,
            0,
            sliding.scene,
            sliding.cfg,
            replace(sliding.search, lift_slides_m=()),
            sliding.spots_xy,
            sliding.margins,
        )
        routes = [
            finder.find(
                episode.arms[0].joint_positions(),
                2,
                "pyramid",
                SCENE_148_LEFT[2],
                True,
                episode.goal[2],
                episode.supports[2],
                poses,
                shapes,
            )
            for finder in (straight, sliding)
        ]
        assert isinstance(routes[0], str) and "lift: held object hits object 4" in routes[0]
        assert isinstance(routes[1], Route), routes[1]
        slide = routes[1].legs[0].lift_slide_m
        assert slide is not None and np.linalg.norm(slide) == pytest.approx(0.03)
        assert all(leg.lift_slide_m is None for leg in routes[1].legs[1:])
    finally:
        episode._close()
        episode.cell.close()
