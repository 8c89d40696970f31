"""The simulated robot: a UR5e (generated from its DH table) with a suction tool.

* :mod:`~scl.sim.robot.ur5e_model` — the model's facts, the URDF text, numpy forward kinematics.
* :mod:`~scl.sim.robot.kinematics` — closed-form inverse kinematics (8 solutions), pose errors.
* :mod:`~scl.sim.robot.arm` — :class:`UR5eArm`: loading, IK, motor-driven joint and straight-line
  motions with step budgets.
* :mod:`~scl.sim.robot.suction` — :class:`SuctionGripper`: contact-checked suction with a
  force-limited fixed constraint, grip-loss detection and fault injection.
* :mod:`~scl.sim.robot.primitives` — :func:`pick` and :func:`place`.
"""

from scl.sim.robot.arm import (
    DEFAULT_BASE_POSE,
    HOME_Q_RAD,
    MotionConfig,
    MotionResult,
    UR5eArm,
    tool_down_quat,
)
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
