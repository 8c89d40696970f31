"""Legs (scl.execution.legs): which legs get a low way, and where it runs."""

from __future__ import annotations

import numpy as np
import pytest

from scl.core.geometry import Pose
from scl.execution.grasps import cup_sites
from scl.execution.legs import Leg, LegConfig, LegPlan, low_carry_ways


def _plan(shape: str, pick_xyz, place_xyz, hover_pick_z_m: float = 0.14) -> LegPlan:
    """A leg plan by the top face's cup site with what :func:`low_carry_ways` reads (the tool
    poses, the hover heights); its joint configurations are placeholders."""
    site = next(s for s in cup_sites(shape, 0.01) if s.normal_object[2] > 0.99)
    T_object_tool = site.T_object_tool(0.0)
    pick = Pose.from_arrays(pick_xyz, (0.0, 0.0, 0.0, 1.0))
    place = Pose.from_arrays(place_xyz, (0.0, 0.0, 0.0, 1.0))

    def tool(pose: Pose) -> Pose:
        return Pose.from_matrix(pose.as_matrix() @ T_object_tool)

    q = np.zeros(6)
    leg = Leg(0, shape, site, 0.0, pick, place, False)
    return LegPlan(
        leg,
        hover_pick_z_m,
        0.2,
        tool(pick),
        tool(pick),
        tool(pick),
        tool(place),
        tool(place),
        q,
        q,
        q,
        q,
        q,
        cost=0.0,
    )


def test_a_cylinder_off_the_table_gets_low_ways_that_end_near_its_place() -> None:
    cfg = LegConfig()
    plan = _plan("cylinder", (0.0, 0.33, 0.03), (0.0, 0.0, 0.03))
    ways = low_carry_ways(plan, cfg)
    expected = [(v, b) for v in cfg.low_carry_via_m for b in cfg.low_carry_bottoms_m]
    assert len(ways) == len(expected)
    for way, (via_m, bottom_m) in zip(ways, expected, strict=True):
        # The cylinder's bottom bottom_m above the table, the tool keeping its grasp
        # orientation, rising via_m (horizontally) from the release to the place's hover.
        low_z = 0.06 + bottom_m
        assert way.tool_low_pick.position[2] == pytest.approx(low_z)
        assert way.tool_via_low.position[2] == pytest.approx(low_z)
        assert np.allclose(way.tool_via_low.position_array[:2], [0.0, via_m], atol=1e-9)
        assert way.tool_via_high.position[2] == pytest.approx(plan.hover_place_z_m)
        assert np.allclose(way.tool_via_low.orientation_array, plan.tool_grasp.orientation_array)


def test_only_a_long_enough_way_off_the_table_for_a_rolling_shape_is_low() -> None:
    cfg = LegConfig()
    assert low_carry_ways(_plan("cube", (0.0, 0.33, 0.015), (0.0, 0.0, 0.015)), cfg) == []
    # Picked off another block, or too near its place, or under the hover already.
    assert low_carry_ways(_plan("cylinder", (0.0, 0.33, 0.09), (0.0, 0.0, 0.03)), cfg) == []
    near = _plan("cylinder", (0.0, 0.13, 0.03), (0.0, 0.0, 0.03))
    assert [w.tool_via_low.position[1] for w in low_carry_ways(near, cfg)] == [
        pytest.approx(0.07, abs=1e-9)
    ] * len(cfg.low_carry_bottoms_m)
    assert low_carry_ways(_plan("cylinder", (0.0, 0.11, 0.03), (0.0, 0.0, 0.03)), cfg) == []
    assert low_carry_ways(_plan("cylinder", (0.0, 0.33, 0.03), (0.0, 0.0, 0.03), 0.08), cfg) == []
    lower = low_carry_ways(_plan("cylinder", (0.0, 0.33, 0.03), (0.0, 0.0, 0.03), 0.1), cfg)
    # Under a hover of 10 cm only the lower bottom fits.
    assert [w.tool_via_low.position[2] for w in lower] == pytest.approx(
        [0.085] * len(cfg.low_carry_via_m)
    )
    assert (
        low_carry_ways(
            _plan("cylinder", (0.0, 0.33, 0.03), (0.0, 0.0, 0.03)), LegConfig(low_carry_shapes=())
        )
        == []
    )
