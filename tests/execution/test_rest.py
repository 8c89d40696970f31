"""The motion check from the cameras: noise is not motion, a falling block is."""

from __future__ import annotations

import numpy as np

from helpers import obj
from scl.core.geometry import Pose
from scl.core.scene import SceneSpec
from scl.execution.rest import RestProbe, RestProbeConfig
from scl.robot.motion import HOME_Q_RAD
from scl.robot.ur5e_model import UR5E_SPEC
from scl.sim.cell import SimCell
from scl.sim.sensors import sensor_preset
from scl.sim.world import World


def _cell(z_m: float) -> SimCell:
    """A cube ``z_m`` above the table (its centre), seen through the realistic sensors."""
    scene = SceneSpec((obj(0, "cube", (0.0, 0.0, z_m)),))
    base = Pose((-0.5, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0))
    start = [np.asarray(HOME_Q_RAD)]
    return SimCell(scene, World(), [base], start, UR5E_SPEC, sensors=sensor_preset("realistic"))


def _looks_still(cell: SimCell, probe: RestProbe, steps_between: int) -> bool:
    for _ in range(steps_between):
        cell.step()
    return probe.still(cell)


def test_a_block_at_rest_looks_still_through_the_sensor_noise() -> None:
    cell = _cell(0.015)
    try:
        probe = RestProbe(RestProbeConfig(centers_xy=((0.0, 0.0),)))
        probe.start([(0.0, 0.0)])
        assert not probe.still(cell)  # one image says nothing yet
        assert all(_looks_still(cell, probe, 24) for _ in range(5))
        assert probe.images == 6
    finally:
        cell.close()


def test_a_falling_block_does_not() -> None:
    cell = _cell(0.12)  # 10 cm above the table: it falls for about 0.14 s
    try:
        probe = RestProbe()
        probe.start([(0.0, 0.0)])
        probe.still(cell)
        assert not _looks_still(cell, probe, 12)  # 50 ms later it has fallen centimetres
        for _ in range(240):
            cell.step()
        probe.still(cell)
        assert _looks_still(cell, probe, 24)  # a second later it lies still
    finally:
        cell.close()
