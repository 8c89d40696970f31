"""A headless PyBullet world holding one scene: spawn, step, read poses, settle.

No global client: every ``World`` owns its own physics client id, so several worlds can live in
one process (and one per worker process). The table is the plane z = 0 (CONTRACT.md §1).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace

import numpy as np
import pybullet as p

from scl.core.errors import SclError
from scl.core.geometry import Pose
from scl.core.observation import CameraView, Observation
from scl.core.scene import ObjectSpec, SceneSpec
from scl.objects.assets import urdf_path
from scl.objects.catalog import get_class
from scl.sim.camera import SensorNoise, TablePlane, render_observation
from scl.sim.sensors import Appearance, Calibration

GRAVITY_M_S2 = -9.81
TIME_STEP_S = 1.0 / 240.0
LATERAL_FRICTION = 0.5
RESTITUTION = 0.0
TABLE_HALF_SIZE_M = 1.0
ROUND_SHAPES = ("cylinder", "roof")
"""Catalog shapes with a curved face they can roll or rock on (the roof on its arc)."""
SLEEP_THRESHOLD = 1e-4
"""Bullet deactivation threshold of a sleeping-enabled object: the sum of its squared linear
(m/s) and angular (rad/s) speeds must stay below this (≈ 1 cm/s or 0.01 rad/s) for Bullet's 2 s
before the body sleeps; a contact with a moving body or a force wakes it. Far below any real
motion, far above the solver's creep (micrometres per second)."""


class BoundaryError(SclError):
    """Something read the world's truth during an episode without saying it may (issue 19)."""


@dataclass(frozen=True)
class SpawnedObject:
    """A scene object living in the world: its body id and the offset of its centre of mass."""

    object_id: int
    shape: str
    body_id: int
    T_object_com: np.ndarray  # 4×4: centre-of-mass (PyBullet base) frame in the object frame
    T_com_object: np.ndarray  # its inverse


class World:
    """One PyBullet physics client with a table and the objects of one scene.

    Args:
        gui: open the PyBullet GUI instead of a headless DIRECT client.
        friction_anchors: give every object Bullet's friction anchors (contact points that
            remember where they started, correcting friction drift). Without them PyBullet's
            solver lets resting stacks creep: an exactly spawned 24-object target tilts a bridge
            past the contract's in-place thresholds within 30 s; with them it stands for 200 s
            (``tests/sim/test_world.py``).
        rolling_resistance_m: the lever arm ``b`` of rolling resistance (m) at every contact of
            a block with a curved face (:data:`ROUND_SHAPES`), against the table or another
            block (0: none, PyBullet's default). Bullet's contacts on a curved side gain
            energy: a cylinder lying still on the table starts to roll by itself and speeds up
            to 0.2 m/s within 10 s, one that toppled keeps rolling for metres. Wood rolling on
            wood has ``b`` ≈ 0.5–0.8 mm (textbook tables of rolling resistance); with ``b`` =
            0.5 mm a lying cylinder stays still and one rolling at 0.3 m/s stops within about
            0.25 m (``tests/sim/test_world.py``). Flat blocks are left without it: they do not
            roll, and at their contacts it would cost a solver that is nearly twice as slow and
            bodies that fall asleep later.
        appearance: how blocks are coloured (:class:`~scl.sim.sensors.Appearance`; ``None``:
            the assets' class colours). Changeable per scene with :meth:`set_appearance`.
        sleeping: let objects at rest sleep (Bullet deactivation, see :data:`SLEEP_THRESHOLD`):
            no drift and no integration cost while nothing touches them. Bullet keeps a body
            awake while its broadphase box overlaps an awake one's (e.g. a moving arm's).

    The executor's world uses all three; the data engine's world (structure generation and its
    stability check, datasets) uses none, so its scenes stay as they were generated.

    **The runtime guard** (the robot/world boundary, issue 19). Once :meth:`seal` is called (a
    work cell does it when an episode starts), the truth accessors — :meth:`pose`,
    :meth:`poses`, :meth:`speeds`, :meth:`body_to_object`, :meth:`object_classes`,
    :meth:`scene` and :attr:`objects` — raise :class:`BoundaryError` unless the caller opens
    :meth:`truth` with its purpose: the simulated sensors and drivers, the fault injector, the
    scorer after the episode, and the oracle ablations that are meant to read the truth. The
    robot side never opens it.
    """

    def __init__(
        self,
        gui: bool = False,
        sleeping: bool = False,
        friction_anchors: bool = False,
        rolling_resistance_m: float = 0.0,
        appearance: Appearance | None = None,
    ) -> None:
        if not rolling_resistance_m >= 0.0:
            raise ValueError(f"rolling resistance must be >= 0 m, got {rolling_resistance_m}")
        self.gui = gui
        self.sleeping = sleeping
        self.friction_anchors = friction_anchors
        self.rolling_resistance_m = rolling_resistance_m
        self.appearance = appearance
        self.client_id = p.connect(p.GUI if gui else p.DIRECT)
        if self.client_id < 0:
            raise RuntimeError("could not start a PyBullet client")
        self.time_step_s = TIME_STEP_S
        self._objects: dict[int, SpawnedObject] = {}
        self.sim_time_s = 0.0
        self._sealed = False
        self._truth_depth = 0
        self.truth_reads: dict[str, int] = {}
        """Purpose → how many times :meth:`truth` was opened for it while sealed."""
        self._reset_physics()

    # -- the runtime guard -----------------------------------------------------------------
    def seal(self) -> None:
        """From now on the truth accessors raise outside :meth:`truth` (see the class doc)."""
        self._sealed = True

    @property
    def sealed(self) -> bool:
        return self._sealed

    @contextmanager
    def truth(self, purpose: str) -> Iterator[World]:
        """Let the code inside read the world's truth; ``purpose`` says who and why (counted in
        :attr:`truth_reads`)."""
        if self._sealed:
            self.truth_reads[purpose] = self.truth_reads.get(purpose, 0) + 1
        self._truth_depth += 1
        try:
            yield self
        finally:
            self._truth_depth -= 1

    def _guard(self, accessor: str) -> None:
        if self._sealed and self._truth_depth == 0:
            raise BoundaryError(
                f"world.{accessor} read during an episode: the robot side knows only what its "
                "sensors tell it (open World.truth(purpose) on the world side)"
            )

    @property
    def objects(self) -> dict[int, SpawnedObject]:
        """Scene object id → the spawned body (guarded)."""
        self._guard("objects")
        return self._objects

    # -- lifecycle -------------------------------------------------------------------------
    def _reset_physics(self) -> None:
        cid = self.client_id
        p.resetSimulation(physicsClientId=cid)
        p.setGravity(0, 0, GRAVITY_M_S2, physicsClientId=cid)
        p.setTimeStep(self.time_step_s, physicsClientId=cid)
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=cid)
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        # Headless renders draw the table analytically (camera.TablePlane, 4× faster); only the
        # GUI gets a visual table.
        visual = -1
        if self.gui:
            visual = p.createVisualShape(
                p.GEOM_BOX,
                halfExtents=[TABLE_HALF_SIZE_M, TABLE_HALF_SIZE_M, 0.001],
                visualFramePosition=[0, 0, -0.001],
                rgbaColor=[0.78, 0.74, 0.68, 1.0],
                physicsClientId=cid,
            )
        self.table_id = p.createMultiBody(0, plane, visual, physicsClientId=cid)
        if not self.gui:  # PyBullet gives a plane a default visual; hide it from TinyRenderer
            p.changeVisualShape(self.table_id, -1, rgbaColor=[0, 0, 0, 0], physicsClientId=cid)
        p.changeDynamics(
            self.table_id,
            -1,
            lateralFriction=LATERAL_FRICTION,
            restitution=RESTITUTION,
            physicsClientId=cid,
        )
        self._objects = {}
        self.sim_time_s = 0.0

    def _rolling_friction(self, shape: str) -> float:
        """Bullet's per-body rolling friction of a ``shape`` block: Bullet combines two bodies'
        values as ``r_a · μ_b + r_b · μ_a``; with ``r = b / μ`` on round blocks only, a round
        block's contact with the table or a flat block gets the lever arm ``b`` (two round
        blocks touching: 2 ``b``)."""
        if shape not in ROUND_SHAPES:
            return 0.0
        return self.rolling_resistance_m / LATERAL_FRICTION

    def reset(self) -> None:
        """Remove everything and start again with an empty table."""
        self._reset_physics()

    def close(self) -> None:
        if self.client_id >= 0:
            p.disconnect(physicsClientId=self.client_id)
            self.client_id = -1

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- objects ---------------------------------------------------------------------------
    def spawn_object(self, spec: ObjectSpec) -> SpawnedObject:
        """Load one catalog object at its object-frame pose, with the contract's dynamics."""
        cid = self.client_id
        if spec.id in self._objects:
            raise ValueError(f"object id {spec.id} already spawned")
        body = p.loadURDF(
            str(urdf_path(spec.shape)),
            basePosition=spec.pose.position,
            baseOrientation=spec.pose.orientation,
            physicsClientId=cid,
        )
        info = p.getDynamicsInfo(body, -1, physicsClientId=cid)
        T_object_com = Pose.from_arrays(info[3], info[4]).as_matrix()
        obj = SpawnedObject(spec.id, spec.shape, body, T_object_com, np.linalg.inv(T_object_com))
        self._objects[spec.id] = obj
        # Zero margin: PyBullet pads cylinders by 1 mm otherwise (mesh hulls are pre-shrunk).
        dynamics = {
            "lateralFriction": LATERAL_FRICTION,
            "restitution": RESTITUTION,
            "collisionMargin": 0.0,
            "rollingFriction": self._rolling_friction(spec.shape),
        }
        if self.friction_anchors:
            dynamics["frictionAnchor"] = 1
        if self.sleeping:
            dynamics.update(
                activationState=p.ACTIVATION_STATE_ENABLE_SLEEPING, sleepThreshold=SLEEP_THRESHOLD
            )
        if spec.mass_kg is not None:
            cls = get_class(spec.shape)
            inertia = np.linalg.eigvalsh(cls.inertia_kg_m2(spec.mass_kg))
            dynamics.update(mass=spec.mass_kg, localInertiaDiagonal=list(inertia))
        p.changeDynamics(body, -1, physicsClientId=cid, **dynamics)
        self.set_pose(spec.id, spec.pose)
        return obj

    def spawn_scene(self, scene: SceneSpec) -> dict[int, int]:
        """Spawn every object of ``scene`` (coloured by :attr:`appearance`; a block keeps its
        colour between a target and its initial layout, whose ``meta["target_ids"]`` names
        it); returns object id → body id."""
        for spec in scene.objects:
            self.spawn_object(spec)
        if self.appearance is not None:
            names = (scene.meta or {}).get("target_ids")
            blocks = [
                (names[o.id] if isinstance(names, list) and o.id < len(names) else o.id, o)
                for o in scene.objects
            ]
            colors = self.appearance.colors([(key, o.shape) for key, o in blocks])
            for key, o in blocks:
                p.changeVisualShape(
                    self._objects[o.id].body_id,
                    -1,
                    rgbaColor=list(colors[key]),
                    physicsClientId=self.client_id,
                )
        return {oid: o.body_id for oid, o in self._objects.items()}

    def set_appearance(self, appearance: Appearance | None) -> None:
        """Colour the blocks of scenes spawned from now on by ``appearance``."""
        self.appearance = appearance

    def body_to_object(self) -> dict[int, int]:
        """Body id → scene object id (what cameras need to label pixels; guarded)."""
        self._guard("body_to_object")
        return {o.body_id: oid for oid, o in self._objects.items()}

    def object_classes(self) -> dict[int, int]:
        """Scene object id → catalog class index (guarded)."""
        self._guard("object_classes")
        return {oid: get_class(o.shape).index for oid, o in self._objects.items()}

    def set_pose(self, object_id: int, pose: Pose) -> None:
        """Place an object's frame at ``pose`` with zero velocity (set-up only, never mid-task)."""
        self._guard("set_pose")
        obj = self._objects[object_id]
        T_world_com = pose.as_matrix() @ obj.T_object_com
        com = Pose.from_matrix(T_world_com)
        cid = self.client_id
        p.resetBasePositionAndOrientation(
            obj.body_id, com.position, com.orientation, physicsClientId=cid
        )
        p.resetBaseVelocity(obj.body_id, [0, 0, 0], [0, 0, 0], physicsClientId=cid)

    def wake(self, object_id: int) -> None:
        """Wake a sleeping object (before forces that are not contacts act on it)."""
        self._guard("wake")
        body = self._objects[object_id].body_id
        p.changeDynamics(
            body, -1, activationState=p.ACTIVATION_STATE_WAKE_UP, physicsClientId=self.client_id
        )

    def pose(self, object_id: int) -> Pose:
        """Current pose of an object's frame (CONTRACT.md §1), from its centre-of-mass frame
        (guarded)."""
        self._guard("pose")
        return self._pose(object_id)

    def _pose(self, object_id: int) -> Pose:
        obj = self._objects[object_id]
        pos, orn = p.getBasePositionAndOrientation(obj.body_id, physicsClientId=self.client_id)
        T_world_com = Pose.from_arrays(pos, orn).as_matrix()
        return Pose.from_matrix(T_world_com @ obj.T_com_object)

    def poses(self) -> dict[int, Pose]:
        """Scene object id → current pose (guarded)."""
        self._guard("poses")
        return {oid: self._pose(oid) for oid in self._objects}

    def speeds(self) -> dict[int, tuple[float, float]]:
        """Object id → (linear speed m/s, angular speed rad/s) (guarded)."""
        self._guard("speeds")
        out = {}
        for oid, obj in self._objects.items():
            v, w = p.getBaseVelocity(obj.body_id, physicsClientId=self.client_id)
            out[oid] = (float(np.linalg.norm(v)), float(np.linalg.norm(w)))
        return out

    # -- time ------------------------------------------------------------------------------
    def step(self, count: int = 1) -> None:
        for _ in range(count):
            p.stepSimulation(physicsClientId=self.client_id)
        self.sim_time_s += count * self.time_step_s

    def observe(
        self,
        views: Sequence[CameraView],
        rng: np.random.Generator | None = None,
        noise: SensorNoise | None = None,
        calibration: Calibration | None = None,
    ) -> Observation:
        """Render the world from ``views`` (where the cameras truly stand): RGB, metric depth
        and object-id masks, with the table composited analytically (see
        ``camera.TablePlane``). With ``calibration`` every frame carries the view as calibrated
        instead (its extrinsic error). The id masks are ground truth (guarded)."""
        self._guard("observe")
        obs = render_observation(
            self.client_id,
            views,
            self.body_to_object(),
            rng=rng,
            noise=noise,
            table=TablePlane(half_size_m=TABLE_HALF_SIZE_M),
        )
        return calibrated(obs, calibration)

    def scene(self, base: SceneSpec) -> SceneSpec:
        """``base`` with every spawned object's pose replaced by its current pose (guarded)."""
        self._guard("scene")
        return base.with_poses({oid: self._pose(oid) for oid in self._objects})


def calibrated(obs: Observation, calibration: Calibration | None) -> Observation:
    """``obs`` with every frame's view replaced by the view as ``calibration`` has it."""
    if calibration is None:
        return obs
    return Observation(tuple(replace(f, view=calibration.calibrated(f.view)) for f in obs.frames))
