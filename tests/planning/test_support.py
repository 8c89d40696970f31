"""The vertical-ray support test of the model-free planners (hand-built block layouts)."""

from __future__ import annotations

import numpy as np

from scl.core.geometry import Pose, quat_from_axis_angle
from scl.planning.support import TABLE, BlockBelief, resting_on, stands, support_rays, vertical_hits

UPRIGHT = [0.0, 0.0, 0.0, 1.0]
LYING_ALONG_X = quat_from_axis_angle([0.0, 1.0, 0.0], np.pi / 2)  # cuboid: 0.06 × 0.03 × 0.03


def bridge(gap_m: float = 0.0) -> dict[int, BlockBelief]:
    """Two upright cuboids (3 × 3 × 6 cm) 1.4 cm apart and a cuboid lying across them
    (its 6 cm spans both, resting 4 mm on each), plus a cube alone on the table."""
    return {
        0: BlockBelief(7, Pose.from_arrays([-0.022, 0.0, 0.03], UPRIGHT)),
        1: BlockBelief(7, Pose.from_arrays([0.022, 0.0, 0.03], UPRIGHT)),
        2: BlockBelief(7, Pose.from_arrays([0.0, 0.0, 0.075 + gap_m], LYING_ALONG_X)),
        3: BlockBelief(0, Pose.from_arrays([0.2, 0.0, 0.015], UPRIGHT)),
    }


def test_a_bridge_is_unsupported_until_both_supports_are_placed():
    blocks = bridge()
    assert not stands(2, blocks, frozenset())
    assert not stands(2, blocks, frozenset({0}))
    assert not stands(2, blocks, frozenset({1}))
    assert stands(2, blocks, frozenset({0, 1}))


def test_blocks_on_the_table_stand_alone():
    blocks = bridge()
    assert stands(0, blocks, frozenset())
    assert stands(3, blocks, frozenset())
    rays = support_rays(3, blocks, frozenset())
    assert set(rays.support) == {TABLE}


def test_a_gap_within_the_tolerance_still_supports_and_a_larger_one_does_not():
    # 2.5 mm is within the 4 mm gap an estimate may leave; 8 mm is not
    assert stands(2, bridge(0.0025), frozenset({0, 1}))
    assert not stands(2, bridge(0.008), frozenset({0, 1}))


def test_a_two_block_stack_rests_on_its_base():
    blocks = {
        0: BlockBelief(7, Pose.from_arrays([0.05, 0.05, 0.03], UPRIGHT)),
        1: BlockBelief(0, Pose.from_arrays([0.05, 0.05, 0.0751], UPRIGHT)),  # 0.1 mm above
    }
    assert resting_on(blocks) == {0: (), 1: (0,)}
    assert resting_on(bridge())[2] == (0, 1)


def test_vertical_hits_of_a_triangle():
    tri = np.array([[[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 2.0]]])
    z = vertical_hits(tri, np.array([[0.25, 0.25], [2.0, 2.0]]))
    assert abs(z[0, 0] - 1.25) < 1e-12
    assert np.isnan(z[1, 0])
