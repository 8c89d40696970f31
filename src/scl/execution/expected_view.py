"""What the cameras should see if the robot's belief is right: render the belief, compare.

The closed loop looks after every place. Perceiving the whole scene from scratch on every look
costs seconds, and it brings perception's misreadings with it: a block the cameras misread is
"corrected" although it stands where it should, and the correction disturbs its neighbours.
Most looks only need to answer "is everything where I put it?". :class:`ExpectedView` answers
that from depth alone:

1. It renders the believed scene (every tracked block at its believed pose) into each camera of
   an observation, with that camera's own calibration after the correction against the table
   (:func:`scl.perception.selfcal.table_calibrated`, as perception does), in a private PyBullet
   client. Where the render shows no block, the belief is the table plane z = 0.
2. It compares rendered with observed depth pixel by pixel, where the camera has a reading and
   away from the render's depth edges (there a millimetre of calibration error flips a pixel
   between the near and the far surface):

   - a block's **agreement** is the share of its rendered pixels whose observed depth lies
     within ``depth_tolerance_m`` of the rendered one. A block that moved, fell or is missing
     loses its pixels to the surface behind it.
   - **unexplained** pixels are readings nearer than the belief by more than the tolerance,
     inside the watched region and above the table: something stands where the belief has
     nothing (a block that fell or was knocked there).

:meth:`SceneCheck.confirms` says the belief explains the images: every block seen by enough
pixels agrees and no camera shows a clump of unexplained pixels. Then the closed loop keeps its
belief and needs no perception. It reads nothing but the images and the robot's own belief.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pybullet as p
from numpy.typing import NDArray
from scipy import ndimage

from scl.core.geometry import Pose
from scl.core.gl_camera import TINY_SAMPLE_OFFSET_PX, camera_image
from scl.core.observation import CameraFrame, CameraView, Observation
from scl.perception.selfcal import table_calibrated
from scl.robot.body import load_block

FloatArray = NDArray[np.float64]

_HIDDEN = (50.0, 50.0, -20.0)


@dataclass(frozen=True)
class ExpectedViewConfig:
    """Knobs of the comparison (lengths in metres).

    Attributes:
        depth_tolerance_m: a reading agrees with the render within this (the realistic
            preset's depth error is under 1 mm at the rig's 0.3 m; the rest is calibration).
        edge_band_px: pixels this close to a depth edge of the render are not compared.
        edge_jump_m: a jump of rendered depth between neighbouring pixels larger than this is
            an edge.
        max_slope: pixels of surfaces seen so obliquely that the rendered depth changes by
            more than this many pixel footprints from one pixel to the next (the tangent of the
            angle of incidence; 1.2 is 50 degrees) are not compared: there a millimetre of
            calibration error along the table moves the depth by several.
        min_block_pixels: a block with fewer comparable pixels in every camera is not judged
            (hidden: nothing says it moved).
        min_agreement: a judged block must agree on at least this share of its pixels in
            every camera that sees it by ``min_block_pixels``.
        above_table_m: unexplained readings must lie at least this far above the table.
        watch_radius_m: unexplained readings count, and believed blocks are judged, within this
            distance (horizontal) of a camera rig's centre. A block farther out is seen by the
            rig's cameras, if at all, from one side and obliquely: its few pixels say nothing
            reliable (a block at the edge of one rig's view refuted looks that another rig's
            cameras, right above it, confirmed).
        max_unexplained_px: a camera with a clump of more unexplained pixels than this (after
            an opening that removes single-pixel noise) refutes the belief.
    """

    depth_tolerance_m: float = 0.006
    edge_band_px: int = 2
    edge_jump_m: float = 0.004
    max_slope: float = 1.2
    min_block_pixels: int = 40
    min_agreement: float = 0.8
    above_table_m: float = 0.004
    watch_radius_m: float = 0.24
    max_unexplained_px: int = 60


@dataclass(frozen=True)
class BlockAgreement:
    """How one believed block fares in one camera: its comparable pixels and the share that
    agree."""

    camera: str
    pixels: int
    agreement: float


@dataclass(frozen=True)
class SceneCheck:
    """The comparison of one observation with the belief (see the module docstring)."""

    blocks: dict[int, tuple[BlockAgreement, ...]]
    unexplained_px: dict[str, int]
    config: ExpectedViewConfig = field(default_factory=ExpectedViewConfig)

    def judged(self, object_id: int) -> tuple[BlockAgreement, ...]:
        """The cameras that see ``object_id`` well enough to judge it."""
        cfg = self.config
        return tuple(a for a in self.blocks.get(object_id, ()) if a.pixels >= cfg.min_block_pixels)

    def agrees(self, object_id: int) -> bool | None:
        """Whether the cameras see ``object_id`` where it is believed; ``None``: no camera
        sees enough of it to say."""
        judged = self.judged(object_id)
        if not judged:
            return None
        return all(a.agreement >= self.config.min_agreement for a in judged)

    @property
    def disagreeing(self) -> list[int]:
        return [oid for oid in self.blocks if self.agrees(oid) is False]

    @property
    def confirms(self) -> bool:
        """The belief explains the images: no judged block disagrees, nothing unexplained."""
        worst = max(self.unexplained_px.values(), default=0)
        return not self.disagreeing and worst <= self.config.max_unexplained_px


class ExpectedView:
    """Renders believed blocks into calibrated cameras and compares (module docstring).

    Owns a private PyBullet client; :meth:`close` it when done.
    """

    def __init__(self, config: ExpectedViewConfig | None = None) -> None:
        self.config = config or ExpectedViewConfig()
        self.client_id = p.connect(p.DIRECT)
        self._bodies: dict[int, tuple[str, int, FloatArray]] = {}

    def close(self) -> None:
        if self.client_id >= 0:
            p.disconnect(physicsClientId=self.client_id)
            self.client_id = -1

    def __enter__(self) -> ExpectedView:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _body(self, object_id: int, shape: str) -> tuple[int, FloatArray]:
        known = self._bodies.get(object_id)
        if known is not None and known[0] == shape:
            return known[1], known[2]
        if known is not None:
            p.removeBody(known[1], physicsClientId=self.client_id)
        body, T_object_com = load_block(self.client_id, shape, _HIDDEN)
        self._bodies[object_id] = (shape, body, T_object_com)
        return body, T_object_com

    def set_belief(self, shapes: Mapping[int, str], poses: Mapping[int, Pose]) -> None:
        """Make the rendered blocks those of ``poses`` (object-frame poses, world)."""
        cid = self.client_id
        for oid, pose in poses.items():
            body, T_object_com = self._body(oid, shapes[oid])
            com = Pose.from_matrix(pose.as_matrix() @ T_object_com)
            p.resetBasePositionAndOrientation(
                body, com.position, com.orientation, physicsClientId=cid
            )
        for oid, (_, body, _) in self._bodies.items():
            if oid not in poses:
                p.resetBasePositionAndOrientation(body, _HIDDEN, (0, 0, 0, 1), physicsClientId=cid)

    def render(self, view: CameraView) -> tuple[NDArray[np.float32], NDArray[np.int64]]:
        """Rendered depth (m, 0 where nothing is hit) and the object id of every pixel (-1:
        none) of the believed blocks, seen by ``view``."""
        _, depth, body_ids = camera_image(
            self.client_id,
            view,
            renderer=p.ER_TINY_RENDERER,
            sample_offset_px=TINY_SAMPLE_OFFSET_PX,
        )
        to_object = {body: oid for oid, (_, body, _) in self._bodies.items()}
        ids = np.full(body_ids.shape, -1, dtype=np.int64)
        for body, oid in to_object.items():
            ids[body_ids == body] = oid
        depth[ids < 0] = 0.0
        return depth, ids

    def check(
        self,
        observation: Observation,
        shapes: Mapping[int, str],
        poses: Mapping[int, Pose],
        watch_centers_xy: Sequence[tuple[float, float]] | None = None,
    ) -> SceneCheck:
        """Compare ``observation`` with the belief ``poses`` (see the module docstring).
        ``watch_centers_xy``: the rig centres around which unexplained readings count and
        blocks are judged (default: the origin, the build area's rig); blocks believed farther
        out are rendered (their pixels are explained) but not judged."""
        self.set_belief(shapes, poses)
        centers = np.asarray(watch_centers_xy or [(0.0, 0.0)], dtype=np.float64)
        watched = [
            oid
            for oid, pose in poses.items()
            if np.min(np.hypot(*(pose.position_array[:2] - centers).T))
            <= self.config.watch_radius_m
        ]
        blocks: dict[int, list[BlockAgreement]] = {oid: [] for oid in poses}
        unexplained: dict[str, int] = {}
        for frame in table_calibrated(observation).frames:
            for oid, agreement in self._compare(frame, watched, centers, unexplained):
                blocks[oid].append(agreement)
        return SceneCheck({k: tuple(v) for k, v in blocks.items()}, unexplained, self.config)

    def _compare(
        self,
        frame: CameraFrame,
        judged: Sequence[int],
        centers: FloatArray,
        unexplained: dict[str, int],
    ):
        """One camera: yield (object id, agreement) of every block of ``judged`` the camera
        sees; record the camera's largest clump of unexplained pixels in ``unexplained``."""
        cfg = self.config
        view = frame.view
        rendered, ids = self.render(view)
        expected = _with_table(view, rendered)
        observed = np.asarray(frame.depth_m, dtype=np.float64)
        valid = (observed > 0) & (expected > 0)
        step = np.zeros_like(expected)
        step[:, 1:] = np.abs(np.diff(expected, axis=1))
        step[1:, :] = np.maximum(step[1:, :], np.abs(np.diff(expected, axis=0)))
        step = np.maximum(step, np.maximum(np.roll(step, -1, axis=1), np.roll(step, -1, axis=0)))
        edges = ndimage.binary_dilation(step > cfg.edge_jump_m, iterations=cfg.edge_band_px)
        footprint_m = expected / float(np.asarray(view.K)[0, 0])
        compared = valid & ~edges & (step <= cfg.max_slope * footprint_m)
        residual = observed - expected
        agree = np.abs(residual) <= cfg.depth_tolerance_m
        for oid in judged:
            mine = compared & (ids == oid)
            n = int(np.count_nonzero(mine))
            if n:
                share = float(np.count_nonzero(agree & mine)) / n
                yield oid, BlockAgreement(view.name, n, share)
        seen_world = _backproject(view, observed)
        near_xy = np.min(
            np.linalg.norm(seen_world[..., None, :2] - centers[None, None], axis=-1), axis=-1
        )
        extra = (
            compared
            & (residual < -cfg.depth_tolerance_m)
            & (seen_world[..., 2] > cfg.above_table_m)
            & (near_xy <= cfg.watch_radius_m)
        )
        extra = ndimage.binary_opening(extra, iterations=1)
        labels, count = ndimage.label(extra)
        sizes = np.bincount(labels.ravel())[1:] if count else np.zeros(0, dtype=np.int64)
        unexplained[view.name] = int(sizes.max()) if sizes.size else 0


def _rays_camera(view: CameraView) -> FloatArray:
    """(H, W, 3) camera-frame rays with z = 1 through every pixel centre."""
    K = np.asarray(view.K, dtype=np.float64)
    u, v = np.meshgrid(np.arange(view.width), np.arange(view.height))
    x = (u - K[0, 2]) / K[0, 0]
    y = (v - K[1, 2]) / K[1, 1]
    return np.stack([x, y, np.ones_like(x)], axis=-1)


def _backproject(view: CameraView, depth_m: FloatArray) -> FloatArray:
    """(H, W, 3) world points of a depth image (pixels without a reading at the camera)."""
    T = np.asarray(view.T_world_camera, dtype=np.float64)
    points_camera = _rays_camera(view) * depth_m[..., None]
    return points_camera @ T[:3, :3].T + T[:3, 3]


def _with_table(view: CameraView, rendered: NDArray[np.float32]) -> FloatArray:
    """The expected depth: the rendered blocks, else the table plane z = 0 (0 where the ray
    misses it)."""
    T = np.asarray(view.T_world_camera, dtype=np.float64)
    rays_world = _rays_camera(view) @ T[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        t_table = -T[2, 3] / rays_world[..., 2]
    table = np.where(np.isfinite(t_table) & (t_table > 0), t_table, 0.0)
    return np.where(rendered > 0, rendered.astype(np.float64), table)
