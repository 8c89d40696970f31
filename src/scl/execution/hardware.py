"""What the robot side may read and command: the one interface between the robot and its world.

The executor, its observers and its recovery read the world only through a :class:`Cell`
(sensors) and act on it only through it (actuators). The simulator implements it
(:class:`scl.sim.cell.SimCell`); a real UR5e cell can implement the same methods:

========================  ========================================  ===============================
method                    what it is                                a real cell
========================  ========================================  ===============================
``arms[i]``               the arm: its kinematic model, encoders    RTDE ``getActualQ`` for the
                          (``joint_positions``) and joint motors    encoders, ``servoJ`` at 125–500
                          (``command_joint_positions``, ``hold``)    Hz for the commands
``vacuums[i].activate``   suction on; did the cup seal?             the ejector's valve and its
                                                                    vacuum switch (digital I/O)
``vacuums[i].check_grip`` is the seal still there?                  the vacuum switch
``vacuums[i].release``    suction off                               the valve (and a blow-off)
``vacuums[i].cup_in_      the cup touches something (a stop         the wrist force/torque sensor
contact``                 signal while descending)                  past a threshold
``vacuums[i].held_body_   the held block touches something (a stop  the same sensor while holding
in_contact``              signal while placing)
``vacuums[i].held_body_   the upward force (N) on the held block    the sensor's force along z,
load_n``                  from what it touches (it sets down: the   the held block's weight
                          force-limited final descent stops on it)  subtracted
``look(views)``           RGB-D images from calibrated cameras,     RealSense frames through
                          the robot's own pixels removed            librealsense, a URDF
                                                                    self-filter
``joint_state()``         every arm's joints, concatenated          the encoders of all arms
``time_s``                the clock (s)                             the controller's clock
``step()``                let one control period pass               wait for the next RTDE cycle
``release(i)``            suction off (bookkept by the cell)        the valve
========================  ========================================  ===============================

Two experiment hooks are part of it too, so that recovery can be tested: ``drop_grip(i)`` (the
vacuum fails) and ``nudge_near(position, direction, speed, duration)`` (a block near a place
is pushed). A real cell implements them as no-ops, or with a person and a stick.

Nothing here names a simulator body or reads a pose: the vacuum tells whether it holds, not
what; the cameras give images, not ids. An in-hand pose read from the simulator exists only as
an ablation (``true_T_tool_object``), and only the executor's ``in_hand_pose="simulator"``
setting calls it.

The arm type is still the simulator's :class:`~scl.sim.robot.arm.UR5eArm` (its kinematics are
the robot's own knowledge; moving them out of ``scl.sim`` is listed in ``pyproject.toml`` as
one of the imports still to remove).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

import numpy as np

from scl.core.observation import CameraView, Observation

if TYPE_CHECKING:  # the arm's type only; no code of the world side is imported
    from scl.sim.robot.arm import UR5eArm


class SuctionResult(Protocol):
    """Suction switched on: whether the cup sealed, and why not."""

    success: bool
    reason: str


class Vacuum(Protocol):
    """One arm's suction cup: a valve, a seal sensor and a contact signal."""

    def activate(self) -> SuctionResult: ...

    def release(self) -> None: ...

    def holding(self) -> bool: ...

    def check_grip(self) -> bool: ...

    def cup_in_contact(self) -> bool: ...

    def held_body_in_contact(self) -> bool: ...

    def held_body_load_n(self) -> float: ...


class Cell(Protocol):
    """A work cell's sensors and actuators (see the module docstring)."""

    arms: Sequence[UR5eArm]
    vacuums: Sequence[Vacuum]

    @property
    def time_s(self) -> float: ...

    def step(self) -> None: ...

    def release(self, i: int) -> None: ...

    def joint_state(self) -> np.ndarray: ...

    def look(self, views: Sequence[CameraView]) -> Observation: ...

    def drop_grip(self, i: int) -> bool: ...

    def nudge_near(
        self,
        position_world: np.ndarray,
        direction_xy: np.ndarray,
        speed_m_s: float,
        duration_s: float,
    ) -> int | None: ...

    def true_T_tool_object(self, i: int) -> np.ndarray | None: ...


__all__ = ["Cell", "SuctionResult", "Vacuum"]
