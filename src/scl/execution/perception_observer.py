"""Closed-loop re-observation through the cameras and the perception pipeline.

:class:`PerceptionObserver` answers the closed-loop executor's "where is everything now?" from
images only: it asks the cell for images from the camera rigs over the build area and the
re-grasp area (:meth:`~scl.execution.hardware.Cell.look`: the cell's sensor noise, the robot's
own pixels removed by a self-filter), runs the perception pipeline and updates a track of every
object it was told about. Block pixels the arm hides stay hidden.

- **Check first.** Most looks only ask whether everything is where the robot put it. The
  observer first renders its tracks into the images and compares depths
  (:class:`~scl.execution.expected_view.ExpectedView`); when they explain the images the
  tracks stand and no perception runs (:attr:`PerceptionObserver.confirmed` counts those
  looks). Only a look that refutes the belief is perceived, and then only the tracks the
  images did not confirm move to what perception found: quicker, and a block that stands where
  it was put is never "corrected" after a misreading.
- **Pose labels.** Poses are written as a yaw of a catalogued resting orientation (the
  symmetry member the executor's grasp planning expects, as in the plans).
- **Tracking.** The executor reports every release (:meth:`PerceptionObserver.expect`, the
  motion model), so a moved block is looked for where it was put. Detections are named after
  tracked objects by :func:`associate` (same class, one-to-one, nearest within ``gate_m``);
  detections left over are then given to tracks left over within ``reacquire_m`` (an object
  that fell or was knocked away), but only to tracks the look gives a reason to move: the
  images refuted them where they are believed (or, when no comparison ran, they are believed
  inside a rig's view). A block out of view, or hidden, is not handed a far misreading of
  another block. Only detections near a rig's centre count (a block at the
  edge of the view is seen from one side only). A tracked object nobody saw keeps its last
  pose: an occluded block has not moved, as far as the cameras can tell. :attr:`last_seen`
  says which ids the latest observation actually updated.

It reads nothing but images and the arms' encoders: no pose, no body, no id.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from scl.core.geometry import Pose
from scl.core.observation import Observation
from scl.core.rig import RIG_RESOLUTION_PX, default_rig
from scl.core.scene import SHAPE_NAMES
from scl.execution.expected_view import ExpectedView, ExpectedViewConfig
from scl.execution.hardware import Cell
from scl.execution.observer import Sighting
from scl.perception.association import Detection, KnownObject, associate
from scl.perception.correspondence import resting_pose
from scl.perception.pipeline import PerceptionConfig, PerceptionModels, perceive
from scl.planning.plan import Plan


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
        check_first: compare the images with the rendered tracks first and perceive only when
            they disagree (module docstring); ``False`` perceives every look.
        expected_view: the comparison's tolerances.
    """

    rig_centers_xy: tuple[tuple[float, float], ...] = ((0.0, 0.0), (0.0, -0.31))
    roi_radius_m: float = 0.24
    resolution_px: int = RIG_RESOLUTION_PX
    gate_m: float = 0.03
    reacquire_m: float = 0.45
    reuse_within_s: float = 0.25
    check_first: bool = True
    expected_view: ExpectedViewConfig = field(default_factory=ExpectedViewConfig)


@dataclass(frozen=True)
class _Look:
    """One look's images and what was made of them: whether the rendered tracks explained
    them, the ids they showed where the tracks have them, and (when perceived) the detections."""

    time_s: float
    joints: np.ndarray
    images: list[Observation]
    confirms: bool
    agreeing: set[int]
    refuted: set[int] | None
    detections: list[Detection] | None = None


class PerceptionObserver:
    """Tracks objects from the cameras (see the module docstring).

    Args:
        models: Perception networks.
        tracks: Object id → (catalog class index, believed pose) of every object to track.
        config: Rigs and association gates.
        perception: Perception settings.
    """

    def __init__(
        self,
        models: PerceptionModels,
        tracks: Mapping[int, tuple[int, Pose]],
        config: ObserverConfig | None = None,
        perception: PerceptionConfig | None = None,
    ) -> None:
        self.models = models
        self.tracks = {int(k): (int(c), pose) for k, (c, pose) in tracks.items()}
        self.config = config or ObserverConfig()
        self.perception = perception
        self.calls = 0
        self.reused = 0
        """Observations answered from the previous images (the robot had not moved since)."""
        self.confirmed = 0
        """Looks whose images the rendered tracks explained (no perception ran)."""
        self.last_seen: set[int] = set()
        self._last: _Look | None = None
        self._expected: ExpectedView | None = None

    @staticmethod
    def for_plan(plan: Plan, models: PerceptionModels, **kw) -> PerceptionObserver:
        """Track the plan's objects from their pick poses (the initial estimates), as the
        classes the plan gives them."""
        tracks = {
            s.initial_object: (SHAPE_NAMES.index(str(s.shape)), s.pick_pose) for s in plan.steps
        }
        return PerceptionObserver(models, tracks, **kw)

    def look(self, cell: Cell) -> list[Observation]:
        """One observation per rig."""
        cfg = self.config
        return [
            cell.look(default_rig(center, resolution=cfg.resolution_px))
            for center in cfg.rig_centers_xy
        ]

    def detect(self, looks: list[Observation]) -> list[Detection]:
        """Detections (object-frame poses) of every rig's observation, inside each rig's region
        of interest."""
        dets: list[Detection] = []
        cfg = self.config
        for center, obs in zip(cfg.rig_centers_xy, looks, strict=True):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                objects = perceive(obs, self.models, self.perception)
            for d in objects:
                if np.hypot(*(d.pose.position_array[:2] - np.asarray(center))) <= cfg.roi_radius_m:
                    pose = resting_pose(d.class_index, d.pose)
                    dets.append(Detection(len(dets), d.class_index, pose))
        return dets

    def check(self, looks: list[Observation]) -> tuple[bool, set[int], set[int]]:
        """Whether the rendered tracks explain every rig's images, the ids the images show
        where the tracks have them (seen agreeing by some rig and refuted by none), and the ids
        some rig's images refute."""
        if self._expected is None:
            self._expected = ExpectedView(self.config.expected_view)
        shapes = {oid: SHAPE_NAMES[c] for oid, (c, _) in self.tracks.items()}
        poses = {oid: pose for oid, (_, pose) in self.tracks.items()}
        agree: set[int] = set()
        refuted: set[int] = set()
        confirms = True
        for center, obs in zip(self.config.rig_centers_xy, looks, strict=True):
            result = self._expected.check(obs, shapes, poses, [center])
            confirms = confirms and result.confirms
            for oid in poses:
                verdict = result.agrees(oid)
                if verdict is True:
                    agree.add(oid)
                elif verdict is False:
                    refuted.add(oid)
        return confirms, agree - refuted, refuted

    def close(self) -> None:
        """Free the comparison's private renderer."""
        if self._expected is not None:
            self._expected.close()
            self._expected = None

    def expect(self, object_id: int, pose: Pose) -> None:
        """The motion model: a released object is looked for where it was released."""
        if object_id in self.tracks:
            self.tracks[object_id] = (self.tracks[object_id][0], pose)

    def observe(self, cell: Cell) -> Sighting:
        self.calls += 1
        state = cell.joint_state()
        last = self._last
        if (
            last is not None
            and cell.time_s - last.time_s <= self.config.reuse_within_s
            and last.joints.shape == state.shape
            and np.allclose(last.joints, state, atol=1e-4)
        ):
            self.reused += 1  # nothing moved since: the same images, judged the same
            look = replace(last, time_s=cell.time_s)
        else:
            images = self.look(cell)
            if self.config.check_first:
                confirms, agreeing, refuted = self.check(images)
            else:
                confirms, agreeing, refuted = False, set(), None
            self.confirmed += int(confirms)
            look = _Look(cell.time_s, state, images, confirms, agreeing, refuted)
        if not look.confirms and look.detections is None:
            look = replace(look, detections=self.detect(look.images))
        self._last = look
        if look.confirms:
            self.last_seen = set(look.agreeing)
            poses = {oid: pose for oid, (_, pose) in self.tracks.items()}
            return Sighting(poses, look.images[-1], "expected")
        assert look.detections is not None
        return self._perceived(look.detections, look.images, look.agreeing, self._movable(look))

    def _movable(self, look: _Look) -> set[int]:
        """The tracks this look gives a reason to move far: those its images refuted, or, when
        no comparison ran, those believed inside a rig's region of interest."""
        if look.refuted is not None:
            return set(look.refuted)
        centers = np.asarray(self.config.rig_centers_xy, dtype=float)
        return {
            oid
            for oid, (_, pose) in self.tracks.items()
            if np.min(np.hypot(*(pose.position_array[:2] - centers).T)) <= self.config.roi_radius_m
        }

    def _perceived(
        self, dets: list[Detection], looks: list[Observation], keep: set[int], movable: set[int]
    ) -> Sighting:
        """Name the detections after the tracks and move the tracks to them, except those of
        ``keep``: the images showed them where the tracks have them (a detection of one of them
        is its, and moves it nowhere: perception's estimate is no better than a pose the
        images confirm). Far detections (beyond ``gate_m``) go only to ``movable`` tracks."""
        known = [KnownObject(k, c, pose) for k, (c, pose) in self.tracks.items()]
        named = associate(dets, known, self.config.gate_m)
        rest_d = [d for d in dets if d.index not in named]
        taken = set(named.values())
        rest_k = [k for k in known if k.object_id not in taken and k.object_id in movable]
        named.update(associate(rest_d, rest_k, self.config.reacquire_m))
        for d in dets:
            if d.index in named and named[d.index] not in keep:
                oid = named[d.index]
                self.tracks[oid] = (self.tracks[oid][0], d.pose)
        self.last_seen = set(named.values()) | keep
        poses = {oid: pose for oid, (_, pose) in self.tracks.items()}
        return Sighting(poses, looks[-1], "perception")
