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

An arm is typed by :class:`Arm`: the methods the executor really calls. Its kinematics are the
robot's own model (:mod:`scl.robot`, the shared base): the simulator's driven arm
(:class:`scl.sim.robot.arm.UR5eArm`) is built on it, and a real cell's arm would wrap the same
model around RTDE.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from scl.core.geometry import Pose
from scl.core.observation import CameraView, Observation
from scl.robot.motion import MotionConfig
from scl.robot.ur5e_model import UR5eSpec


class Arm(Protocol):
    """One arm as the executor uses it: its model (:class:`scl.robot.model.UR5eModel` has
    every attribute and method here but the encoders and motors), its encoders and its joint
    motors. A seed or start configuration left out means the measured joints."""

    base_pose: Pose
    """``T_world_base`` of DH frame 0 (the cell's calibration of the arm's mount)."""
    T_world_base: np.ndarray
    spec: UR5eSpec
    """The arm and its tool: DH table, joint limits, cup geometry."""
    motion: MotionConfig
    """Tolerances and budgets the motions keep."""
    dt_s: float
    """The control period trajectories are sampled at (s)."""

    def joint_positions(self) -> np.ndarray:
        """The encoders: measured joint angles (rad), shape (6,)."""
        ...

    def joint_velocities(self) -> np.ndarray:
        """Measured joint speeds (rad/s), shape (6,)."""
        ...

    def tool_pose(self) -> Pose:
        """``T_world_tool`` at the measured joints (the cup's contact face)."""
        ...

    def fk_matrix(self, q_rad: ArrayLike) -> np.ndarray:
        """``T_world_tool`` (4×4) for joint angles ``q_rad``, from the model."""
        ...

    def solve_ik(
        self,
        target_pose: Pose,
        seed_q_rad: ArrayLike | None = None,
        *,
        max_position_error_m: float = ...,
        max_orientation_error_rad: float = ...,
        accept: Callable[[np.ndarray], bool] | None = None,
    ) -> np.ndarray | None:
        """The joints nearest the seed putting the tool at ``target_pose`` (or ``None``)."""
        ...

    def ik_solutions(
        self,
        target_pose: Pose,
        seed_q_rad: ArrayLike,
        *,
        accept: Callable[[np.ndarray], bool] | None = None,
    ) -> Iterator[np.ndarray]:
        """Every IK branch for ``target_pose``, nearest the seed first."""
        ...

    def plan_joint_trajectory(
        self, q_start_rad: ArrayLike, q_target_rad: ArrayLike, max_joint_speed_rad_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(q, qd)`` per control period of a trapezoidal joint-space move."""
        ...

    def plan_linear_trajectory(
        self,
        target_pose: Pose,
        speed_m_s: float,
        *,
        angular_speed_rad_s: float = 1.0,
        start_q_rad: ArrayLike | None = None,
    ) -> tuple[np.ndarray, np.ndarray] | str:
        """``(q, qd)`` per control period of a straight tool line, or why it is infeasible."""
        ...

    def command_joint_positions(self, q_rad: ArrayLike, qd_rad_s: ArrayLike | None = None) -> None:
        """The joint motors' targets for the next control period (``servoJ``)."""
        ...

    def hold(self) -> None:
        """Hold the measured joints."""
        ...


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

    arms: Sequence[Arm]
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


__all__ = ["Arm", "Cell", "SuctionResult", "Vacuum"]
