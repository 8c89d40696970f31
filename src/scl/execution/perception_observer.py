"""Closed-loop re-observation through the cameras and the perception pipeline.

:class:`PerceptionObserver` answers the closed-loop executor's "where is everything now?" from
images only: it renders the camera rigs over the build area and the re-grasp area (with the
project's sensor noise), removes the robot from the depth images, runs the perception pipeline
and updates a track of every object it was told about.

- **Robot self-filter.** The arms stand in the cameras' view while the executor looks (the cup
  has just retreated from the placed block). Real systems remove the robot from depth images by
  rendering its model at the measured joint angles into each camera (a URDF self-filter); here
  the simulator renders exactly that model, so the pixels of every body that is neither a block
  nor the table get no depth reading. Block pixels the arm hides stay hidden.
- **Pose labels.** Poses are written as a yaw of a catalogued resting orientation (the
  symmetry member the executor's grasp planning expects, as in the plans).
- **Tracking.** The executor reports every release (:meth:`PerceptionObserver.expect`, the
  motion model), so a moved block is looked for where it was put. Detections are named after
  tracked objects by :func:`associate` (same class, one-to-one, nearest within ``gate_m``);
  detections left over are then given to tracks left over within ``reacquire_m`` (an object
  that fell or was knocked away). Only detections near a rig's centre count (a block at the
  edge of the view is seen from one side only). A tracked object nobody saw keeps its last
  pose: an occluded block has not moved, as far as the cameras can tell. :attr:`last_seen`
  says which ids the latest observation actually updated.

The simulator's poses are never read; the only simulator knowledge used is which bodies are
the robot (the self-filter) — the observer does not even know which block is which body.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
import pybullet as p

from scl.core.geometry import Pose
from scl.core.observation import BACKGROUND_ID, Observation
from scl.core.scene import SceneSpec
from scl.execution.observer import Sighting
from scl.perception.association import Detection, KnownObject, associate
from scl.perception.correspondence import resting_pose
from scl.perception.pipeline import PerceptionConfig, PerceptionModels, perceive
from scl.planning.plan import Plan
from scl.sim.camera import RIG_RESOLUTION_PX, DepthNoise, default_rig, render_observation
from scl.sim.world import World

ROBOT_MASK_ID = 1_000_000
"""Instance id the robot's pixels get while rendering (removed before perception)."""


@dataclass(frozen=True)
class ObserverConfig:
    """Where to look and how to associate.

    Attributes:
        rig_centers_xy: Centres (m) of the camera rigs rendered on every observation: the build
            area and the executor's re-grasp area.
        roi_radius_m: Detections farther than this from their rig's centre are ignored.
        resolution_px: Image size of every camera.
        gate_m: Association gate for tracked objects.
        reacquire_m: Second-stage gate for objects that moved a lot (fell, were knocked).
        reuse_within_s: An observation asked for within this many simulated seconds of the
            previous one, with every robot joint where it was, reuses that one's images (the
            executor asks twice after a place: for the placed block, then for everything).
    """

    rig_centers_xy: tuple[tuple[float, float], ...] = ((0.0, 0.0), (0.0, -0.31))
    roi_radius_m: float = 0.24
    resolution_px: int = RIG_RESOLUTION_PX
    gate_m: float = 0.03
    reacquire_m: float = 0.45
    reuse_within_s: float = 0.25


def self_filter(observation: Observation) -> Observation:
    """Remove the robot's pixels (instance id :data:`ROBOT_MASK_ID`) from every depth image."""
    frames = []
    for f in observation.frames:
        if f.instance_ids is None:
            frames.append(f)
            continue
        robot = f.instance_ids == ROBOT_MASK_ID
        depth = f.depth_m.copy()
        depth[robot] = 0.0
        ids = f.instance_ids.copy()
        ids[robot] = BACKGROUND_ID
        frames.append(replace(f, depth_m=depth, instance_ids=ids))
    return Observation(tuple(frames))


class PerceptionObserver:
    """Tracks objects from the cameras (see the module docstring).

    Args:
        models: Perception networks.
        tracks: Object id → (catalog class index, believed pose) of every object to track.
        rng: Generator of the sensor noise.
        config: Rigs and association gates.
        noise: Sensor noise model (default: the project's).
        perception: Perception settings.
    """

    def __init__(
        self,
        models: PerceptionModels,
        tracks: Mapping[int, tuple[int, Pose]],
        rng: np.random.Generator,
        config: ObserverConfig | None = None,
        noise: DepthNoise | None = None,
        perception: PerceptionConfig | None = None,
    ) -> None:
        self.models = models
        self.tracks = {int(k): (int(c), pose) for k, (c, pose) in tracks.items()}
        self.rng = rng
        self.config = config or ObserverConfig()
        self.noise = noise if noise is not None else DepthNoise.default()
        self.perception = perception
        self.calls = 0
        self.reused = 0
        """Observations answered from the previous images (the robot had not moved since)."""
        self.last_seen: set[int] = set()
        self._cache: tuple[float, np.ndarray, list[Detection], Observation | None] | None = None

    @staticmethod
    def for_plan(
        plan: Plan, initial: SceneSpec, models: PerceptionModels, rng: np.random.Generator, **kw
    ) -> PerceptionObserver:
        """Track the plan's objects from their pick poses (the initial estimates)."""
        tracks = {
            s.initial_object: (initial.object(s.initial_object).class_index, s.pick_pose)
            for s in plan.steps
        }
        return PerceptionObserver(models, tracks, rng, **kw)

    def _robot_bodies(self, world: World) -> list[int]:
        cid = world.client_id
        blocks = set(world.body_to_object())
        count = p.getNumBodies(physicsClientId=cid)
        bodies = [p.getBodyUniqueId(k, physicsClientId=cid) for k in range(count)]
        return [b for b in bodies if b not in blocks and b != world.table_id]

    def detect(self, world: World) -> tuple[list[Detection], Observation | None]:
        """Detections (object-frame poses) of every rig, inside each rig's region of interest."""
        body_map = {b: ROBOT_MASK_ID for b in self._robot_bodies(world)}
        dets: list[Detection] = []
        last = None
        cfg = self.config
        for center in cfg.rig_centers_xy:
            views = default_rig(center, resolution=cfg.resolution_px)
            obs = render_observation(
                world.client_id, views, body_map, rng=self.rng, noise=self.noise
            )
            last = obs = self_filter(obs)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                objects = perceive(obs, self.models, self.perception)
            for d in objects:
                if np.hypot(*(d.pose.position_array[:2] - np.asarray(center))) <= cfg.roi_radius_m:
                    pose = resting_pose(d.class_index, d.pose)
                    dets.append(Detection(len(dets), d.class_index, pose))
        return dets, last

    def expect(self, object_id: int, pose: Pose) -> None:
        """The motion model: a released object is looked for where it was released."""
        if object_id in self.tracks:
            self.tracks[object_id] = (self.tracks[object_id][0], pose)

    def _robot_state(self, world: World) -> np.ndarray:
        """Every robot joint angle (rad), concatenated: the robot's own proprioception."""
        cid = world.client_id
        angles = []
        for body in self._robot_bodies(world):
            n = p.getNumJoints(body, physicsClientId=cid)
            if n:
                angles += [s[0] for s in p.getJointStates(body, range(n), physicsClientId=cid)]
        return np.array(angles)

    def observe(self, world: World) -> Sighting:
        self.calls += 1
        state = self._robot_state(world)
        cached = self._cache
        if (
            cached is not None
            and world.sim_time_s - cached[0] <= self.config.reuse_within_s
            and cached[1].shape == state.shape
            and np.allclose(cached[1], state, atol=1e-4)
        ):
            dets, obs = cached[2], cached[3]  # nothing moved since: the same images
            self.reused += 1
        else:
            dets, obs = self.detect(world)
            self._cache = (world.sim_time_s, state, dets, obs)
        known = [KnownObject(k, c, pose) for k, (c, pose) in self.tracks.items()]
        named = associate(dets, known, self.config.gate_m)
        rest_d = [d for d in dets if d.index not in named]
        rest_k = [k for k in known if k.object_id not in set(named.values())]
        named.update(associate(rest_d, rest_k, self.config.reacquire_m))
        for d in dets:
            if d.index in named:
                oid = named[d.index]
                self.tracks[oid] = (self.tracks[oid][0], d.pose)
        self.last_seen = set(named.values())
        poses = {oid: pose for oid, (_, pose) in self.tracks.items()}
        return Sighting(poses, obs, "perception")
