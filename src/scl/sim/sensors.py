"""The sensors a user would meet: a stereo depth model, calibration error, block colours.

Two named presets (:data:`SENSOR_PRESETS`):

- ``ideal`` — the project's earlier sensors: independent Gaussian depth noise per pixel
  (:class:`~scl.sim.camera.DepthNoise`), a one-pixel band lost at silhouettes, exact camera
  calibration;
- ``realistic`` — the default for evaluation and the demo: :class:`StereoDepthNoise` (the error
  of an active-stereo camera such as a RealSense D4xx: noise that grows with the square of the
  depth through the disparity, correlated over patches of pixels as block matching makes it,
  depth quantised to the camera's 1 mm depth unit, readings lost in a band at occluding edges
  and on surfaces seen at grazing angles) and extrinsic calibration error of 1–2 mm and 0.2°
  per camera (:class:`CalibrationError`): the robot back-projects with the calibrated pose, the
  camera stands at the true one.

Block colours (:class:`Appearance`) are a property of the blocks, not of the sensors: ``class``
(one colour per class, as before issue 19: the colour gives the class away), ``random`` (a
random colour per block, the default for data and evaluation: the class must come from
geometry) or ``single`` (every block one wood colour).
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from scl.core.geometry import Pose, quat_from_axis_angle
from scl.core.observation import CameraView
from scl.objects.assets import CLASS_COLORS_RGBA
from scl.sim.camera import DepthNoise

COLOR_MODES = ("class", "random", "single")
SINGLE_RGBA = (0.74, 0.60, 0.44, 1.0)
"""The one colour of ``single`` (light wood)."""


@dataclass(frozen=True)
class Appearance:
    """How blocks are coloured (see the module docstring)."""

    mode: str = "random"
    seed: int = 0

    def __post_init__(self) -> None:
        if self.mode not in COLOR_MODES:
            raise ValueError(f"colour mode must be one of {', '.join(COLOR_MODES)}: {self.mode!r}")

    def colors(self, shapes: list[tuple[int, str]]) -> dict[int, tuple[float, ...]]:
        """Object id → RGBA for the ``(id, class)`` pairs of one scene (random: a hue, a
        saturation in 0.3–0.9 and a value in 0.35–0.95 per block, from ``seed`` and the id)."""
        out = {}
        for oid, shape in shapes:
            if self.mode == "class":
                out[oid] = CLASS_COLORS_RGBA[shape]
            elif self.mode == "single":
                out[oid] = SINGLE_RGBA
            else:
                rng = np.random.default_rng([self.seed, oid, 4242])
                h, s, v = rng.uniform(0, 1), rng.uniform(0.3, 0.9), rng.uniform(0.35, 0.95)
                out[oid] = (*colorsys.hsv_to_rgb(h, s, v), 1.0)
        return out


@dataclass(frozen=True)
class StereoDepthNoise:
    """Active-stereo depth error (see the module docstring); same interface as
    :class:`~scl.sim.camera.DepthNoise`.

    ``σ_z = z² · σ_d / (f · b)`` with the focal length ``f`` (px) of the sensor's native
    ``native_width_px`` image (an image rendered smaller is the native one resampled, with the
    same depth error): with the defaults 0.74 mm at the top camera's 0.3 m, 0.85 mm at the
    oblique cameras' 0.32 m (f ≈ 365 px).
    """

    native_width_px: int = 512

    baseline_m: float = 0.05
    disparity_sigma_px: float = 0.15
    correlated_share: float = 0.5
    """Share of the disparity variance common to a ``patch_px`` × ``patch_px`` patch."""
    patch_px: int = 8
    depth_unit_m: float = 0.001
    edge_jump_ratio: float = 0.03
    edge_band_px: int = 2
    """Readings lost within this many pixels of an occluding edge (stereo shadow)."""
    grazing_start_deg: float = 70.0
    grazing_end_deg: float = 85.0
    """Between these angles of incidence readings are lost with a probability rising from 0 to
    1 (too little texture and signal on a surface seen edge-on)."""
    dropout_fraction: float = 0.005
    rgb_sigma: float = 2.0

    def sigma_m(self, depth_m: NDArray[np.floating], focal_px: float) -> NDArray[np.float64]:
        z = np.asarray(depth_m, dtype=np.float64)
        return z * z * self.disparity_sigma_px / (focal_px * self.baseline_m)

    def _edges(self, z: NDArray[np.float64]) -> NDArray[np.bool_]:
        band = DepthNoise(edge_jump_ratio=self.edge_jump_ratio).edge_mask(z)
        for _ in range(self.edge_band_px - 1):
            grown = band.copy()
            grown[1:, :] |= band[:-1, :]
            grown[:-1, :] |= band[1:, :]
            grown[:, 1:] |= band[:, :-1]
            grown[:, :-1] |= band[:, 1:]
            band = grown
        return band

    def _grazing(self, z: NDArray[np.float64], K: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per-pixel probability of a lost reading from the angle of incidence."""
        h, w = z.shape
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
        points = rays * z[..., None]
        du = np.gradient(points, axis=1)
        dv = np.gradient(points, axis=0)
        normal = np.cross(du, dv)
        norm = np.linalg.norm(normal, axis=-1) * np.linalg.norm(rays, axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            cos = np.abs(np.einsum("hwk,hwk->hw", normal, rays)) / norm
        angle = np.degrees(np.arccos(np.clip(np.nan_to_num(cos, nan=1.0), 0.0, 1.0)))
        span = max(self.grazing_end_deg - self.grazing_start_deg, 1e-9)
        return np.clip((angle - self.grazing_start_deg) / span, 0.0, 1.0)

    def apply_depth(
        self,
        depth_m: NDArray[np.floating],
        rng: np.random.Generator,
        K: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float32]:
        """A noisy copy of a clean ``(H, W)`` depth image (m, 0 = no reading); ``K`` (the
        view's intrinsics) sets the focal length and the angles of incidence."""
        clean = np.asarray(depth_m, dtype=np.float64)
        h, w = clean.shape
        scale = self.native_width_px / w
        focal = float(K[0, 0]) * scale if K is not None else 0.5 * self.native_width_px / 0.7
        c = self.correlated_share
        p = max(1, round(self.patch_px / scale))
        coarse = rng.standard_normal((math.ceil(h / p), math.ceil(w / p)))
        shared = np.repeat(np.repeat(coarse, p, axis=0), p, axis=1)[:h, :w]
        unit = math.sqrt(1.0 - c) * rng.standard_normal((h, w)) + math.sqrt(c) * shared
        noisy = clean + unit * self.sigma_m(clean, focal)
        if self.depth_unit_m > 0:
            noisy = np.round(noisy / self.depth_unit_m) * self.depth_unit_m
        lost = rng.random((h, w)) < self.dropout_fraction
        if K is not None:
            lost |= rng.random((h, w)) < self._grazing(clean, np.asarray(K, dtype=np.float64))
        keep = (clean > 0.0) & ~self._edges(clean) & ~lost & (noisy > 0.0)
        return np.where(keep, noisy, 0.0).astype(np.float32)

    def apply_rgb(self, rgb: NDArray[np.uint8], rng: np.random.Generator) -> NDArray[np.uint8]:
        return DepthNoise(rgb_sigma=self.rgb_sigma).apply_rgb(rgb, rng)


@dataclass(frozen=True)
class CalibrationError:
    """Extrinsic calibration error per camera: a shift of ``position_m`` (its length uniform in
    that range, in a random direction) and a rotation of ``rotation_rad`` about a random axis."""

    position_m: tuple[float, float] = (0.001, 0.002)
    rotation_rad: float = math.radians(0.2)

    def calibrated(self, view: CameraView, rng: np.random.Generator) -> CameraView:
        """The view as the robot's calibration has it, when ``view`` is where it truly is."""
        direction = rng.normal(size=3)
        direction /= max(float(np.linalg.norm(direction)), 1e-12)
        shift = direction * rng.uniform(*self.position_m)
        axis = rng.normal(size=3)
        axis /= max(float(np.linalg.norm(axis)), 1e-12)
        delta = Pose.from_arrays(shift, quat_from_axis_angle(axis, self.rotation_rad))
        T = np.asarray(view.T_world_camera) @ delta.as_matrix()
        return replace(view, T_world_camera=T)


@dataclass(frozen=True)
class SensorPreset:
    """A named sensor model: depth noise and calibration error."""

    name: str
    noise: DepthNoise | StereoDepthNoise
    calibration: CalibrationError | None = None


@dataclass(frozen=True)
class Calibration:
    """A cell's cameras as calibrated: every camera's error is a function of ``seed`` and the
    camera (its name and, to the millimetre, where it stands), so every look of one episode —
    the planning images and the closed loop's — sees the same miscalibrated cameras."""

    error: CalibrationError | None
    seed: int = 0

    def calibrated(self, view: CameraView) -> CameraView:
        if self.error is None:
            return view
        eye_mm = np.round(1000.0 * np.asarray(view.T_world_camera)[:3, 3]).astype(np.int64)
        name = int.from_bytes(view.name.encode()[:8], "little")
        rng = np.random.default_rng([self.seed, name, *(int(v) + 10**6 for v in eye_mm)])
        return self.error.calibrated(view, rng)


SENSOR_PRESETS: dict[str, SensorPreset] = {
    "ideal": SensorPreset("ideal", DepthNoise.default()),
    "realistic": SensorPreset("realistic", StereoDepthNoise(), CalibrationError()),
}
DEFAULT_PRESET = "realistic"


def sensor_preset(name: str) -> SensorPreset:
    """The preset called ``name`` (one-line ``ValueError`` for an unknown one)."""
    if name not in SENSOR_PRESETS:
        raise ValueError(f"unknown sensor preset {name!r} (available: {', '.join(SENSOR_PRESETS)})")
    return SENSOR_PRESETS[name]
