"""Tests for the two-arm parking configuration."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from scl.execution.executor import TWO_ARM_BASES, ExecutorConfig, ready_q
from scl.execution.parking import clearance_m, forward_of, parked_q, reach_m
from scl.robot.ur5e_model import UR5eSpec
from scl.sim.robot.arm import UR5eArm

# A build area around the origin and a staging area at +y, as the scene generator lays them out.
WORK_XY = [(x, y) for x in (-0.14, 0.0, 0.14) for y in (-0.1, 0.0, 0.1, 0.26, 0.34, 0.42)]


@pytest.fixture(scope="module")
def spec() -> UR5eSpec:
    return UR5eSpec(tool=ExecutorConfig().tool)


@pytest.mark.parametrize("base", TWO_ARM_BASES)
def test_parked_arm_keeps_away_from_the_work(base, spec) -> None:
    work = np.asarray(WORK_XY)
    client = p.connect(p.DIRECT)
    try:
        arm = UR5eArm(client, base, spec=spec)
        arm.set_joint_positions(ready_q(base, spec))
        clear_ready, reach_ready = clearance_m(arm, client, work), reach_m(arm, client)
        arm.set_joint_positions(parked_q(base, spec, work))
        clear_parked, reach_parked = clearance_m(arm, client, work), reach_m(arm, client)
        tool = arm.tool_pose()
    finally:
        p.disconnect(physicsClientId=client)
    # The one-arm start configuration reaches over the build area's edge; parked, every link
    # keeps 0.15 m from every work point and 0.3 m from the build area's centre.
    assert clear_ready < 0.01
    assert clear_parked > 0.15
    assert reach_parked < min(0.2, reach_ready - 0.1)
    # Cup straight down, in front of the base.
    assert tool.rotation_matrix[:, 2] @ np.array([0.0, 0.0, -1.0]) > 0.999
    ahead = (tool.position_array - base.position_array) @ forward_of(base)
    assert 0.05 < ahead < 0.25
