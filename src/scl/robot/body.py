"""The UR5e model, and catalog blocks, loaded as bodies into a PyBullet client the caller owns.

:class:`ArmBody` is :class:`~scl.robot.model.UR5eModel` plus a body whose joints can be set:
the robot side uses one in a private client as a shadow copy (the links' bounding boxes of a
candidate configuration, :mod:`scl.execution.parking`); the simulator's driven arm
(:class:`scl.sim.robot.arm.UR5eArm`) is one with joint motors, in the world's client.
"""

from __future__ import annotations

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike

from scl.core.geometry import Pose
from scl.objects.assets import urdf_path
from scl.robot.model import UR5eModel
from scl.robot.motion import DEFAULT_BASE_POSE, HOME_Q_RAD, MotionConfig
from scl.robot.ur5e_model import (
    ARM_JOINT_NAMES,
    SUCTION_BODY_LINK,
    SUCTION_CUP_LINK,
    TOOL_TIP_LINK,
    UR5E_SPEC,
    FloatArray,
    UR5eSpec,
    write_urdf,
)


class ArmBody(UR5eModel):
    """A UR5e with a suction tool loaded into PyBullet client ``client_id`` at ``base_pose``,
    its joints set (at rest) to ``initial_q_rad``.

    The URDF is loaded with ``URDF_USE_INERTIA_FROM_FILE`` (the written masses and inertias, not
    PyBullet's estimate from the collision shapes) and ``URDF_USE_IMPLICIT_CYLINDER`` (exact
    cylinders: PyBullet's default convex-hull cylinders carry a ~1 mm collision margin, which
    made the cup stop 1 mm short of a face). Trajectories are sampled at the client's fixed
    time step. Seeds left out mean the body's present joints.
    """

    def __init__(
        self,
        client_id: int,
        base_pose: Pose = DEFAULT_BASE_POSE,
        *,
        spec: UR5eSpec = UR5E_SPEC,
        initial_q_rad: ArrayLike = HOME_Q_RAD,
        motion: MotionConfig | None = None,
        urdf_dir: str | None = None,
    ) -> None:
        dt_s = float(p.getPhysicsEngineParameters(physicsClientId=client_id)["fixedTimeStep"])
        super().__init__(base_pose, spec=spec, motion=motion, dt_s=dt_s)
        self.client_id = client_id
        self.urdf_path = write_urdf(spec, urdf_dir)
        self.body_id: int = p.loadURDF(
            str(self.urdf_path),
            basePosition=base_pose.position,
            baseOrientation=base_pose.orientation,
            useFixedBase=True,
            flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER,
            physicsClientId=client_id,
        )
        joints_by_name: dict[str, int] = {}
        links_by_name: dict[str, int] = {}
        for j in range(p.getNumJoints(self.body_id, physicsClientId=client_id)):
            info = p.getJointInfo(self.body_id, j, physicsClientId=client_id)
            joints_by_name[info[1].decode()] = j
            links_by_name[info[12].decode()] = j
        self.joint_indices: tuple[int, ...] = tuple(joints_by_name[n] for n in ARM_JOINT_NAMES)
        self.tool_link: int = links_by_name[TOOL_TIP_LINK]
        self.cup_link: int = links_by_name[SUCTION_CUP_LINK]
        self.suction_body_link: int = links_by_name[SUCTION_BODY_LINK]
        self.link_indices: dict[str, int] = links_by_name
        self._prepare_body()
        self.set_joint_positions(initial_q_rad)

    def _prepare_body(self) -> None:
        """Called once the body is loaded, before its joints are first set (for subclasses)."""

    def _present_q(self, q_rad: ArrayLike | None) -> FloatArray:
        return self.joint_positions() if q_rad is None else np.asarray(q_rad, dtype=np.float64)

    # ---------------------------------------------------------------- state

    def joint_positions(self) -> FloatArray:
        """The body's joint angles (rad), shape (6,)."""
        states = p.getJointStates(self.body_id, self.joint_indices, physicsClientId=self.client_id)
        return np.array([s[0] for s in states])

    def joint_velocities(self) -> FloatArray:
        """The body's joint speeds (rad/s), shape (6,)."""
        states = p.getJointStates(self.body_id, self.joint_indices, physicsClientId=self.client_id)
        return np.array([s[1] for s in states])

    def set_joint_positions(self, q_rad: ArrayLike) -> None:
        """Reset (teleport) the joints, at rest. For a shadow copy, or a driven arm's start-up:
        a driven arm's motions go through its motors."""
        q = np.asarray(q_rad, dtype=np.float64).reshape(6)
        if not self.within_limits(q):
            raise ValueError(f"joint angles outside the limits: {q.tolist()}")
        for joint, angle in zip(self.joint_indices, q, strict=True):
            p.resetJointState(
                self.body_id, joint, float(angle), 0.0, physicsClientId=self.client_id
            )

    def tool_pose(self) -> Pose:
        """``T_world_tool`` as PyBullet reports it (the tool-tip link frame)."""
        state = p.getLinkState(
            self.body_id,
            self.tool_link,
            computeForwardKinematics=True,
            physicsClientId=self.client_id,
        )
        return Pose.from_arrays(state[4], state[5])


def load_block(
    client_id: int, shape: str, position: tuple[float, float, float]
) -> tuple[int, FloatArray]:
    """A fixed body of catalog class ``shape`` at ``position`` (its centre of mass), with the
    block's exact shape (no collision margin: PyBullet pads a cylinder by 1 mm otherwise, and two
    cylinders side by side would overlap by 2 mm), and ``T_object_com`` (4×4): where PyBullet's
    base frame (the centre of mass) sits in the object frame. Put it at an object-frame pose
    ``T_world_object`` by placing its base at ``T_world_object @ T_object_com``."""
    body = p.loadURDF(
        str(urdf_path(shape)), basePosition=position, useFixedBase=True, physicsClientId=client_id
    )
    p.changeDynamics(body, -1, collisionMargin=0.0, physicsClientId=client_id)
    info = p.getDynamicsInfo(body, -1, physicsClientId=client_id)
    return body, Pose.from_arrays(info[3], info[4]).as_matrix()
