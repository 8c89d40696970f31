"""The simulated robot: a UR5e (the robot's own model, :mod:`scl.robot`) with a suction tool,
driven in PyBullet.

* :mod:`~scl.sim.robot.arm` — :class:`UR5eArm`: the model in the world's client, motor-driven
  joint and straight-line motions with step budgets.
* :mod:`~scl.sim.robot.suction` — :class:`SuctionGripper`: contact-checked suction with a
  force-limited fixed constraint, grip-loss detection and fault injection.
* :mod:`~scl.sim.robot.primitives` — :func:`pick` and :func:`place`.
"""

from scl.robot.motion import DEFAULT_BASE_POSE, HOME_Q_RAD, MotionConfig, tool_down_quat
from scl.sim.robot.arm import MotionResult, UR5eArm
from scl.sim.robot.primitives import PickPlaceConfig, PrimitiveResult, pick, place
from scl.sim.robot.suction import (
    ActivationResult,
    ContactCandidate,
    GripStatus,
    SuctionConfig,
    SuctionGripper,
)

__all__ = [
    "DEFAULT_BASE_POSE",
    "HOME_Q_RAD",
    "ActivationResult",
    "ContactCandidate",
    "GripStatus",
    "MotionConfig",
    "MotionResult",
    "PickPlaceConfig",
    "PrimitiveResult",
    "SuctionConfig",
    "SuctionGripper",
    "UR5eArm",
    "pick",
    "place",
    "tool_down_quat",
]
