"""Fixtures for the robot tests: a bare headless world built here (plane at z = 0, contract
physics), so these tests do not depend on ``scl.sim.world``."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pybullet as p
import pytest

from scl.core.geometry import yaw_quat
from scl.sim.robot.arm import UR5eArm
from scl.sim.robot.suction import SuctionGripper

FRICTION = 0.5
TIME_STEP_S = 1.0 / 240.0
WOOD_DENSITY_KG_M3 = 600.0


@pytest.fixture
def client() -> Iterator[int]:
    """A DIRECT client with gravity, the contract's time step, and no bodies."""
    cid = p.connect(p.DIRECT)
    p.setGravity(0.0, 0.0, -9.81, physicsClientId=cid)
    p.setTimeStep(TIME_STEP_S, physicsClientId=cid)
    yield cid
    p.disconnect(physicsClientId=cid)


@pytest.fixture
def table(client: int) -> int:
    """A static plane at z = 0 (the table top) with the contract's friction and restitution."""
    shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    body = p.createMultiBody(0.0, shape, physicsClientId=client)
    p.changeDynamics(body, -1, lateralFriction=FRICTION, restitution=0.0, physicsClientId=client)
    return body


@pytest.fixture
def arm(client: int, table: int) -> Iterator[UR5eArm]:
    robot = UR5eArm(client)
    yield robot
    robot.close()


@pytest.fixture
def gripper(client: int, arm: UR5eArm, table: int) -> SuctionGripper:
    return SuctionGripper(client, arm, ignore_body_ids=(table,))


BoxFactory = Callable[..., int]


@pytest.fixture
def make_box(client: int) -> BoxFactory:
    """``make_box(half_extents_m, position, yaw_rad=0, mass_kg=None) -> body id``: a box of
    wooden density (unless ``mass_kg``), friction 0.5, restitution 0."""

    def factory(
        half_extents_m: tuple[float, float, float],
        position: tuple[float, float, float],
        yaw_rad: float = 0.0,
        mass_kg: float | None = None,
    ) -> int:
        if mass_kg is None:
            hx, hy, hz = half_extents_m
            mass_kg = WOOD_DENSITY_KG_M3 * 8.0 * hx * hy * hz
        shape = p.createCollisionShape(
            p.GEOM_BOX, halfExtents=half_extents_m, physicsClientId=client
        )
        body = p.createMultiBody(
            mass_kg,
            shape,
            basePosition=position,
            baseOrientation=yaw_quat(yaw_rad).tolist(),
            physicsClientId=client,
        )
        p.changeDynamics(
            body, -1, lateralFriction=FRICTION, restitution=0.0, physicsClientId=client
        )
        return body

    return factory


@pytest.fixture
def step(client: int) -> Callable[[int], None]:
    """``step(n)``: advance the simulation by ``n`` fixed steps."""

    def advance(n: int) -> None:
        for _ in range(n):
            p.stepSimulation(physicsClientId=client)

    return advance
