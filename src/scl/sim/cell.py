"""The simulated work cell: the world side of the robot/world boundary (issue 19).

A :class:`SimCell` owns the physics (:class:`~scl.sim.world.World`) with one scene spawned in
it, the arms and their suction grippers, and the cameras. It gives the robot side exactly what
a real cell gives a robot program (:mod:`scl.execution.hardware` documents the interface):

- **sensors** — RGB-D images from the cameras (:meth:`SimCell.look`, the robot's own pixels
  removed as a URDF self-filter would), the joint encoders (each arm's ``joint_positions``),
  per arm a vacuum switch with its seal sensor and the contact signals at the cup and under
  the held block (:class:`SimVacuum`), and the clock (:attr:`SimCell.time_s`);
- **actuators** — the arms' joint motors (each arm's ``command_joint_positions`` / ``hold``),
  suction on and off, and :meth:`SimCell.step` (time passes).

Everything else the simulator knows stays here: which body is which object, where it is, how
fast it moves. The cell seals its world (:meth:`~scl.sim.world.World.seal`) when it is built,
so that any read of the truth from the robot side raises; the cell's own drivers, the fault
injector (:meth:`SimCell.drop_grip`, :meth:`SimCell.nudge_near`), the contact bookkeeping and
the scorer open :meth:`~scl.sim.world.World.truth` for what they need.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pybullet as p

from scl.core.geometry import Pose
from scl.core.observation import BACKGROUND_ID, CameraView, Observation
from scl.core.scene import SceneSpec
from scl.robot.motion import MotionConfig
from scl.robot.ur5e_model import UR5eSpec
from scl.sim.camera import TablePlane, render_observation
from scl.sim.recording import FrameRecorder
from scl.sim.robot.arm import UR5eArm
from scl.sim.robot.suction import SuctionConfig, SuctionGripper
from scl.sim.sensors import Calibration, SensorPreset
from scl.sim.world import TABLE_HALF_SIZE_M, World, calibrated

ROBOT_MASK_ID = 1_000_000
"""Instance id the robot's pixels get while rendering (removed before the image leaves)."""
CONTACT_CHECK_EVERY_STEPS = 4


@dataclass(frozen=True)
class Suction:
    """What switching suction on tells the robot: whether the cup sealed, and why not."""

    success: bool
    reason: str


class SimVacuum:
    """One arm's vacuum as the robot sees it: a switch, a seal sensor, contact at the cup.

    The simulated gripper (:class:`~scl.sim.robot.suction.SuctionGripper`) decides physically
    what the cup holds; this view tells the robot only what a vacuum sensor and a wrist contact
    signal would: never which body it holds nor where that body is.
    """

    def __init__(self, gripper: SuctionGripper) -> None:
        self._gripper = gripper

    def activate(self) -> Suction:
        """Suction on: sealed on a block, or not (no seal, nothing under the cup)."""
        result = self._gripper.activate()
        if result.success:
            return Suction(True, "sealed")
        reason = result.reason
        if reason.startswith("no seal on body"):
            reason = "no seal: " + reason.split(": ", 1)[-1]
        return Suction(False, reason)

    def release(self) -> None:
        """Suction off."""
        self._gripper.release()

    def holding(self) -> bool:
        """Suction on with a seal, as last sensed (see :meth:`check_grip`)."""
        return self._gripper.holding()

    def check_grip(self) -> bool:
        """Read the vacuum sensor now: ``False`` once the seal is lost (the pressure rises
        when the block slips or falls off the cup); suction is then off."""
        return self._gripper.check_grip().holding

    def cup_in_contact(self) -> bool:
        """The wrist's contact signal: the cup touches something."""
        return self._gripper.cup_in_contact()

    def held_body_in_contact(self) -> bool:
        """The wrist's contact signal while holding: the held block touches something."""
        return self._gripper.held_body_in_contact()

    def held_body_load_n(self) -> float:
        """The wrist's force reading while holding: the upward force (N) on the held block
        from what it touches (it sets down on something)."""
        return self._gripper.held_body_load_n()


@dataclass
class _ContactLog:
    """World-side bookkeeping of unintended contacts (for the episode's fault counts)."""

    count: int = 0
    events: list[str] = field(default_factory=list)
    seen: set[tuple[int, int, str]] = field(default_factory=set)
    pending_held: dict[int, set[int]] = field(default_factory=dict)
    """Arm → the objects its held block touched; at release those it rests against are its
    supports and neighbours, the others are counted."""


class SimCell:
    """A simulated cell holding ``scene``: sensors and actuators for the robot side.

    Args:
        scene: What lies on the table (the truth; the robot never sees it).
        world: The physics, empty (it is sealed here).
        bases: ``T_world_base`` of every arm.
        start_qs_rad: Each arm's start configuration.
        spec: The arms' model (tool included).
        motion: The arms' motor settings.
        suction: The suction grippers' physics.
        sensors: The cameras' sensor model: depth noise and calibration error
            (:mod:`scl.sim.sensors`; ``None``: noise-free, exactly calibrated images).
        sensor_seed: Seeds the noise and the calibration error.
        recorder: Renders the report's animation after the physics steps
            (:class:`~scl.sim.recording.FrameRecorder`; ``None``: no animation). The robot
            side never sees it.
    """

    def __init__(
        self,
        scene: SceneSpec,
        world: World,
        bases: Sequence[Pose],
        start_qs_rad: Sequence[np.ndarray],
        spec: UR5eSpec,
        motion: MotionConfig | None = None,
        suction: SuctionConfig | None = None,
        sensors: SensorPreset | None = None,
        sensor_seed: int = 0,
        recorder: FrameRecorder | None = None,
    ) -> None:
        self.world = world
        self._recorder = recorder
        self.sensors = sensors
        self._noise_rng = np.random.default_rng([sensor_seed, 19])
        self._calibration = Calibration(
            sensors.calibration if sensors is not None else None, sensor_seed
        )
        world.spawn_scene(scene)
        self.arms: list[UR5eArm] = []
        self._grippers: list[SuctionGripper] = []
        for base, q in zip(bases, start_qs_rad, strict=True):
            arm = UR5eArm(world.client_id, base, spec=spec, initial_q_rad=q, motion=motion)
            self.arms.append(arm)
            self._grippers.append(
                SuctionGripper(world.client_id, arm, suction, ignore_body_ids=(world.table_id,))
            )
        self.vacuums = [SimVacuum(g) for g in self._grippers]
        self.tick = 0
        self._contacts = _ContactLog()
        self._nudge: tuple[int, np.ndarray, int] | None = None
        world.seal()

    # ================================================================== sensors

    @property
    def time_s(self) -> float:
        """The clock: simulated seconds since the episode started."""
        return self.tick * self.world.time_step_s

    def joint_state(self) -> np.ndarray:
        """Every arm's measured joint angles (rad), concatenated."""
        return np.concatenate([arm.joint_positions() for arm in self.arms])

    def look(self, views: Sequence[CameraView]) -> Observation:
        """RGB-D images from the cameras ``views`` (the robot's calibration of them), with the
        cell's sensor model: its noise, and each camera standing where it truly is, its
        calibration error away from the view the frame reports. The robot's pixels carry no
        depth (a URDF self-filter: the robot's model rendered at its measured joints), and the
        images name no object."""
        robot = {arm.body_id: ROBOT_MASK_ID for arm in self.arms}
        obs = render_observation(
            self.world.client_id,
            views,
            robot,
            rng=self._noise_rng,
            noise=self.sensors.noise if self.sensors is not None else None,
            table=TablePlane(half_size_m=TABLE_HALF_SIZE_M),
        )
        frames = []
        for f in obs.frames:
            if f.instance_ids is None:
                frames.append(f)
                continue
            depth = f.depth_m.copy()
            depth[f.instance_ids == ROBOT_MASK_ID] = 0.0
            ids = np.full_like(f.instance_ids, BACKGROUND_ID)
            frames.append(replace(f, depth_m=depth, instance_ids=ids))
        return calibrated(Observation(tuple(frames)), self._calibration)

    # ================================================================== actuators

    def step(self) -> None:
        """Let one physics step (1/240 s) pass: the motors follow their commands."""
        if self._nudge is not None:
            body, force, left = self._nudge
            com = p.getBasePositionAndOrientation(body, physicsClientId=self.world.client_id)[0]
            p.applyExternalForce(
                body, -1, force.tolist(), com, p.WORLD_FRAME, physicsClientId=self.world.client_id
            )
            self._nudge = (body, force, left - 1) if left > 1 else None
        self.world.step(1)
        self.tick += 1
        if self.tick % CONTACT_CHECK_EVERY_STEPS == 0:
            self._watch_contacts()
        if self._recorder is not None:
            self._recorder.maybe_capture(self.time_s, self.world.client_id)

    def release(self, i: int) -> None:
        """Switch arm ``i``'s suction off (the contact bookkeeping settles its held block)."""
        self._settle_held_contacts(i)
        self.vacuums[i].release()

    # ================================================================== fault injection

    def drop_grip(self, i: int) -> bool:
        """Injected fault: arm ``i``'s vacuum fails now (only its seal sensor will tell)."""
        gripper = self._grippers[i]
        if not gripper.holding():
            return False
        gripper.drop()
        return True

    def nudge_near(
        self,
        position_world: np.ndarray,
        direction_xy: np.ndarray,
        speed_m_s: float,
        duration_s: float,
    ) -> int | None:
        """Injected fault: push the free block nearest ``position_world`` horizontally along
        ``direction_xy`` (a force pulse worth ``speed_m_s`` over ``duration_s``); returns its
        scene id (``None``: no free block within 3 cm)."""
        held = {g.held_body() for g in self._grippers}
        best, best_d = None, 0.03
        with self.world.truth("fault injection: nudge"):
            for oid, obj in self.world.objects.items():
                if obj.body_id in held:
                    continue
                d = float(np.linalg.norm(self.world.pose(oid).position_array - position_world))
                if d < best_d:
                    best, best_d = oid, d
            if best is None:
                return None
            self.world.wake(best)
            body = self.world.objects[best].body_id
        mass = p.getDynamicsInfo(body, -1, physicsClientId=self.world.client_id)[0]
        steps = max(1, round(duration_s / self.world.time_step_s))
        force = np.array([direction_xy[0], direction_xy[1], 0.0]) * mass * speed_m_s / duration_s
        self._nudge = (body, force, steps)
        return best

    # ================================================================== ablations

    def true_T_tool_object(self, i: int) -> np.ndarray | None:
        """The held block's true pose in arm ``i``'s tool frame, as attached — the in-hand pose
        leak of issue 19, kept only for ``in_hand_pose="simulator"`` (an ablation)."""
        gripper = self._grippers[i]
        T_tool_com = gripper.T_tool_object
        body = gripper.held_body()
        if T_tool_com is None or body is None:
            return None
        with self.world.truth("ablation: in-hand pose from the simulator"):
            obj = next(o for o in self.world.objects.values() if o.body_id == body)
        return T_tool_com.as_matrix() @ obj.T_com_object

    # ================================================================== scorer

    @property
    def unintended_contacts(self) -> int:
        """How often an arm, or a block it held, touched a block it was not working with."""
        return self._contacts.count

    @property
    def contact_events(self) -> list[str]:
        return list(self._contacts.events)

    def settle(self, seconds: float, rest_speed_m_s: float) -> None:
        """Scorer: let the finished structure come to rest (at most ``seconds``)."""
        steps = 12
        for _ in range(int(seconds / self.world.time_step_s / steps)):
            for _ in range(steps):
                self.step()
            with self.world.truth("scorer: settle"):
                speeds = self.world.speeds().values()
            if all(v < rest_speed_m_s and w < 10 * rest_speed_m_s for v, w in speeds):
                return

    def final_poses(self) -> dict[int, Pose]:
        """Scorer: every block's pose now (scene ids)."""
        with self.world.truth("scorer: final poses"):
            return self.world.poses()

    def close(self) -> None:
        for arm in self.arms:
            arm.close()
        self.world.close()

    # ================================================================== internals

    def _watch_contacts(self) -> None:
        cid = self.world.client_id
        log = self._contacts
        with self.world.truth("contact bookkeeping"):
            names = self.world.body_to_object()
        for i, (arm, gripper) in enumerate(zip(self.arms, self._grippers, strict=True)):
            held = gripper.held_body()
            for c in p.getContactPoints(bodyA=arm.body_id, physicsClientId=cid):
                oid = names.get(c[2])
                if oid is None or c[2] == held:
                    continue
                if held is None and c[3] in (arm.cup_link, arm.suction_body_link):
                    continue  # the cup meets the block it is about to grip
                key = (i, oid, "arm")
                if key not in log.seen:
                    log.seen.add(key)
                    log.count += 1
                    log.events.append(
                        f"t={self.time_s:.2f}s arm {i} (link {c[3]}) touched object {oid}"
                    )
            if held is None:
                log.pending_held.pop(i, None)  # let go or lost: nothing left to settle
                continue
            touched = log.pending_held.setdefault(i, set())
            for c in p.getContactPoints(bodyA=held, physicsClientId=cid):
                oid = names.get(c[2])
                if oid is not None:
                    touched.add(oid)

    def _settle_held_contacts(self, i: int) -> None:
        """At release: the blocks the held block touches now are where it was put; any other
        block it touched on the way counts."""
        log = self._contacts
        touched = log.pending_held.pop(i, set())
        held = self._grippers[i].held_body()
        if held is None or not touched:
            return
        with self.world.truth("contact bookkeeping"):
            names = self.world.body_to_object()
        now = {
            names.get(c[2])
            for c in p.getContactPoints(bodyA=held, physicsClientId=self.world.client_id)
        }
        mine = names.get(held)
        for oid in sorted(touched - now):
            key = (i, oid, f"held {mine}")
            if key not in log.seen:
                log.seen.add(key)
                log.count += 1
                log.events.append(f"t={self.time_s:.2f}s held object {mine} touched object {oid}")
