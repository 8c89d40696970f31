"""Tests for the two-arm parking configuration."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from scl.execution.executor import TWO_ARM_BASES, ExecutorConfig, ready_q
from scl.execution.parking import forward_of, parked_q, reach_m
from scl.sim.robot.arm import UR5eArm
from scl.sim.robot.ur5e_model import UR5eSpec


@pytest.fixture(scope="module")
def spec() -> UR5eSpec:
    return UR5eSpec(tool=ExecutorConfig().tool)


@pytest.mark.parametrize("base", TWO_ARM_BASES)
def test_parked_arm_stays_back_from_the_build_area(base, spec) -> None:
    client = p.connect(p.DIRECT)
    try:
        arm = UR5eArm(client, base, spec=spec)
        arm.set_joint_positions(ready_q(base, spec))
        reach_ready = reach_m(arm, client)
        arm.set_joint_positions(parked_q(base, spec))
        reach_parked = reach_m(arm, client)
        tool = arm.tool_pose()
    finally:
        p.disconnect(physicsClientId=client)
    # The one-arm start configuration reaches 0.37 m towards the build area (0.13 m from its
    # centre); parked, no link comes closer than 0.3 m to the centre.
    assert reach_parked < reach_ready - 0.1
    assert reach_parked < 0.2
    # Cup straight down, in front of the base.
    assert tool.rotation_matrix[:, 2] @ np.array([0.0, 0.0, -1.0]) > 0.999
    ahead = (tool.position_array - base.position_array) @ forward_of(base)
    assert 0.05 < ahead < 0.25
