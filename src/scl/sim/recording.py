"""An animation of the robot at work, for the report: frames rendered during an episode.

A :class:`FrameRecorder` belongs to the world side, like the scorer: the
:class:`~scl.sim.cell.SimCell` calls :meth:`FrameRecorder.maybe_capture` after each physics
step, and the recorder renders one RGB image from a fixed camera every ``every_s`` simulated
seconds. The robot side never sees it, and rendering reads the physics without changing it.
:func:`write_gif` turns the frames into a small looping GIF.

The camera (:func:`animation_view`, :data:`FRAMINGS`) stands high and oblique off the table's
-y side, so that the arms, the build area at the origin and the staging area on +y are all in
the picture, the arms seen from the side they move across.
"""

from __future__ import annotations

import io
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from scl.core.observation import CameraView
from scl.core.outputs import write_bytes_atomic
from scl.core.rig import intrinsics_from_fov, look_at
from scl.sim.camera import TablePlane, render_frame
from scl.sim.world import TABLE_HALF_SIZE_M


@dataclass(frozen=True)
class Framing:
    """Where the animation camera stands, relative to the middle of the work area (halfway
    between the build area at the origin and the staging area)."""

    look_shift_m: tuple[float, float, float]
    """The look-at point minus that middle (m, world frame)."""
    eye_offset_m: tuple[float, float, float]
    """The camera's position minus its look-at point (m, world frame)."""
    vfov_deg: float
    """Vertical field of view (degrees)."""


FRAMINGS = {
    1: Framing((-0.2, 0.0, 0.05), (0.55, -0.55, 0.45), 52.0),
    2: Framing((0.0, -0.05, 0.18), (0.0, -1.32, 0.62), 50.0),
}
"""Per arm count: one arm (base at x = -0.5 m) seen from the table's +x/-y corner, about 0.9 m
from the middle of the work area and ~30° down, its base, the structure and the staging area in
the picture, a 3 cm block about 15 px wide at 400 × 300; two
arms (bases at x = ±0.5 m) from straight off the -y side, 1.5 m away and ~25° down."""
MAX_GIF_FRAMES = 240
"""Most frames a GIF keeps (evenly subsampled beyond): bounds its size for long episodes."""


def animation_view(
    staging_xy_m: Sequence[float] = (0.0, 0.3),
    *,
    arms: int = 1,
    width_px: int = 400,
    height_px: int = 300,
) -> CameraView:
    """The report's animation camera for a cell of ``arms`` arms (:data:`FRAMINGS`) whose
    blocks are staged around ``staging_xy_m``: sees the arms, the structure and the staging
    area."""
    framing = FRAMINGS[arms]
    middle_world = 0.5 * np.array([staging_xy_m[0], staging_xy_m[1], 0.0])
    target_world = middle_world + np.asarray(framing.look_shift_m)
    eye_world = target_world + np.asarray(framing.eye_offset_m)
    return CameraView(
        name="animation",
        width=int(width_px),
        height=int(height_px),
        K=intrinsics_from_fov(int(width_px), int(height_px), framing.vfov_deg),
        T_world_camera=look_at(eye_world, target_world, (0.0, 0.0, 1.0)),
    )


@dataclass
class FrameRecorder:
    """Renders an RGB frame of the cell from ``view`` every ``every_s`` simulated seconds.

    The cell calls :meth:`maybe_capture` after each physics step. ``max_frames`` bounds memory
    for long episodes: when the recorder holds that many frames it keeps every other one and
    doubles its period, so the frames stay evenly spaced in time. ``render_wall_s`` is the
    wall time spent rendering (what recording costs).
    """

    view: CameraView = field(default_factory=animation_view)
    every_s: float = 0.25
    max_frames: int = 2 * MAX_GIF_FRAMES
    frames: list[NDArray[np.uint8]] = field(default_factory=list)
    times_s: list[float] = field(default_factory=list)
    render_wall_s: float = 0.0
    sim_time_s: float = 0.0
    """The latest simulated time the cell reported (s): how long the recording spans."""
    period_s: float = field(init=False)
    """The capture period now (``every_s``, doubled at each thinning)."""
    _next_s: float = field(init=False, default=0.0)

    def __post_init__(self) -> None:
        if not self.every_s > 0.0:
            raise ValueError(f"FrameRecorder.every_s must be > 0, got {self.every_s}")
        if self.max_frames < 2:
            raise ValueError(f"FrameRecorder.max_frames must be >= 2, got {self.max_frames}")
        self.period_s = self.every_s

    @classmethod
    def for_staging(
        cls,
        staging_xy_m: Sequence[float] = (0.0, 0.3),
        arms: int = 1,
        every_s: float = 0.25,
        width_px: int = 400,
        height_px: int = 300,
    ) -> FrameRecorder:
        """A recorder through :func:`animation_view` for ``arms`` arms and a layout staged
        at ``staging_xy_m``."""
        view = animation_view(staging_xy_m, arms=arms, width_px=width_px, height_px=height_px)
        return cls(view=view, every_s=every_s)

    def maybe_capture(self, sim_time_s: float, client_id: int) -> bool:
        """Render a frame of PyBullet client ``client_id`` if one is due at ``sim_time_s``
        (simulated seconds since the episode started); returns whether it did."""
        self.sim_time_s = float(sim_time_s)
        if sim_time_s + 1e-9 < self._next_s:
            return False
        self.capture(sim_time_s, client_id)
        while self._next_s <= sim_time_s + 1e-9:
            self._next_s += self.period_s
        return True

    def capture(self, sim_time_s: float, client_id: int) -> None:
        """Render one frame now (RGB only; nothing in the physics changes)."""
        t0 = time.perf_counter()
        frame = render_frame(
            client_id, self.view, {}, table=TablePlane(half_size_m=TABLE_HALF_SIZE_M)
        )
        self.render_wall_s += time.perf_counter() - t0
        self.frames.append(frame.rgb)
        self.times_s.append(float(sim_time_s))
        if len(self.frames) >= self.max_frames:
            self._thin()

    def _thin(self) -> None:
        """Keep every other frame and double the period (bounded memory, even spacing)."""
        self.frames = self.frames[::2]
        self.times_s = self.times_s[::2]
        self.period_s *= 2.0
        self._next_s = self.times_s[-1] + self.period_s


def subsample(frames: Sequence[NDArray[np.uint8]], max_frames: int) -> list[NDArray[np.uint8]]:
    """At most ``max_frames`` of ``frames``, evenly spaced, the first and the last kept."""
    if len(frames) <= max_frames:
        return list(frames)
    index = np.round(np.linspace(0, len(frames) - 1, max_frames)).astype(int)
    return [frames[i] for i in index]


def _shared_palette(frames: Sequence[NDArray[np.uint8]], colors: int = 255) -> Image.Image:
    """One adaptive palette for all frames (from a sample of up to 16 of them): no colour
    flicker between frames, and unchanged pixels stay unchanged so GIF deltas stay small."""
    sample = np.concatenate(subsample(frames, 16), axis=0)
    return Image.fromarray(sample).quantize(colors=colors, method=Image.Quantize.MEDIANCUT)


def frame_duration_ms(fps: float) -> int:
    """How long a GIF shows each frame at ``fps``: GIF counts in hundredths of a second, and
    browsers slow anything under 20 ms down, so the nearest multiple of 10 ms, at least 20."""
    return max(20, 10 * round(100.0 / fps))


def gif_bytes(frames: Sequence[NDArray[np.uint8]], fps: float) -> bytes:
    """An endlessly looping GIF of ``frames`` ((H, W, 3) uint8 each) played at ``fps``."""
    if not frames:
        raise ValueError("gif_bytes: no frames")
    palette = _shared_palette(frames)
    images = [
        Image.fromarray(np.asarray(f, dtype=np.uint8)).quantize(
            palette=palette, dither=Image.Dither.NONE
        )
        for f in frames
    ]
    buffer = io.BytesIO()
    images[0].save(
        buffer,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=frame_duration_ms(fps),
        loop=0,
        optimize=True,
    )
    return buffer.getvalue()


def write_gif(
    frames: Sequence[NDArray[np.uint8]],
    path: str | Path,
    fps: float = 10.0,
    max_frames: int = MAX_GIF_FRAMES,
) -> int:
    """Write ``frames`` as a looping GIF at ``path`` (atomically: a temporary file, then a
    rename), evenly subsampled to at most ``max_frames``; returns how many frames it holds."""
    kept = subsample(frames, max_frames)
    write_bytes_atomic(Path(path), gif_bytes(kept, fps))
    return len(kept)
