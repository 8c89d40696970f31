"""Capture folders (CONTRACT.md §4): how real or simulated RGB-D observations enter and leave.

Layout::

    capture/
      camera_0/color.png      8-bit RGB (RGBA is accepted on read; alpha is ignored)
      camera_0/depth.png      16-bit depth in millimetres, 0 = no reading
        or camera_0/depth.npy float32 (H, W) metres, 0 = no reading
      camera_0/camera.json    {"width": W, "height": H, "K": 3x3, "T_world_camera": 4x4 row-major}
      camera_0/instances.png  optional, simulation only: 16-bit, scene object id + 1, 0 = background
      camera_1/...

``T_world_camera`` maps points from the OpenCV camera frame (x right, y down, z forward) to the
world frame; pixel ``(u, v)`` = (column, row) with integer coordinates at pixel centres.

Reading rules (every violation raises a one-line :class:`~scl.core.errors.CaptureError` that names
the offending file):

- Camera folders are the sub-folders named ``camera_*``; they are read in the order of their
  numeric suffix (``camera_2`` before ``camera_10``), non-numeric suffixes after, by name. The
  frame's view is named after its folder.
- Exactly one of ``depth.png`` / ``depth.npy`` must be present (both is ambiguous and rejected).
- ``depth.npy``: NaN and +inf mean "no reading" (common in sensor exports); they become 0 with a
  :class:`UserWarning` giving the count. Negative depths and -inf are rejected.
- ``camera.json``: positive integer ``width``/``height`` equal to the image sizes; ``K`` with
  positive focal lengths and last row ``[0, 0, 1]``; ``T_world_camera`` with last row
  ``[0, 0, 0, 1]`` and a proper rotation (orthonormal and det +1 within
  :data:`ROTATION_TOLERANCE`); all numbers finite. Extra keys are ignored. Nothing is repaired.

This module uses only numpy and Pillow (no simulator).
"""

from __future__ import annotations

import json
import math
import shutil
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from PIL import Image, UnidentifiedImageError

from scl.core.errors import CaptureError
from scl.core.observation import BACKGROUND_ID, CameraFrame, CameraView, Observation

COLOR_FILE = "color.png"
DEPTH_PNG_FILE = "depth.png"
DEPTH_NPY_FILE = "depth.npy"
CAMERA_FILE = "camera.json"
INSTANCES_FILE = "instances.png"
CAMERA_PREFIX = "camera_"

ROTATION_TOLERANCE = 1e-4
"""Largest accepted ``|RᵀR - I|`` entry and ``|det R - 1|`` of ``T_world_camera``'s rotation."""

MAX_DEPTH_PNG_M = 65.535
"""Deepest reading a 16-bit millimetre PNG can hold; deeper readings are written as 0."""

_DEPTH_FORMATS = ("png", "npy")
_NPY_MAGIC = b"\x93NUMPY"


# ----------------------------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------------------------


def write_capture(
    obs: Observation,
    folder: str | Path,
    depth_format: str = "png",
    *,
    write_instances: bool = True,
    overwrite: bool = False,
) -> Path:
    """Write ``obs`` as a capture folder; frame ``k`` goes to ``folder/camera_<k>/``.

    ``depth_format`` is ``"png"`` (16-bit millimetres; depth is rounded to 1 mm and readings
    deeper than 65.535 m, negative or non-finite become 0) or ``"npy"`` (float32 metres, exact).
    Instance masks are written as ``instances.png`` when a frame has one and ``write_instances``
    is set. A folder already holding ``camera_*`` entries is refused unless ``overwrite``, which
    deletes those entries first (nothing else in the folder is touched). Returns the folder.
    """
    folder = Path(folder)
    if depth_format not in _DEPTH_FORMATS:
        raise CaptureError(f"{folder}: unknown depth format {depth_format!r}; use 'png' or 'npy'")
    if folder.exists() and not folder.is_dir():
        raise CaptureError(f"{folder}: exists and is not a folder")
    existing = sorted(folder.glob(f"{CAMERA_PREFIX}*")) if folder.is_dir() else []
    if existing and not overwrite:
        raise CaptureError(
            f"{folder}: already holds {existing[0].name} (pass overwrite=True to replace)"
        )
    for path in existing:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()
    folder.mkdir(parents=True, exist_ok=True)
    for k, frame in enumerate(obs.frames):
        _write_frame(frame, folder / f"{CAMERA_PREFIX}{k}", depth_format, write_instances)
    return folder


def _write_frame(frame: CameraFrame, cam_dir: Path, depth_format: str, instances: bool) -> None:
    view = frame.view
    height, width = int(view.height), int(view.width)
    rgb = np.asarray(frame.rgb)
    depth_m = np.asarray(frame.depth_m, dtype=np.float64)
    if rgb.shape != (height, width, 3) or rgb.dtype != np.uint8:
        raise CaptureError(
            f"{cam_dir / COLOR_FILE}: rgb must be uint8 ({height}, {width}, 3) for a "
            f"{width}x{height} view, got {rgb.dtype} {rgb.shape}"
        )
    if depth_m.shape != (height, width):
        raise CaptureError(
            f"{cam_dir}: depth must be ({height}, {width}) for a {width}x{height} view, "
            f"got {depth_m.shape}"
        )
    cam_dir.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.ascontiguousarray(rgb)).save(cam_dir / COLOR_FILE)
    if depth_format == "png":
        depth_mm = np.rint(np.nan_to_num(depth_m, nan=0.0, posinf=0.0, neginf=0.0) * 1000.0)
        depth_mm[(depth_mm < 0) | (depth_mm > 65535)] = 0
        _save_uint16_png(depth_mm.astype(np.uint16), cam_dir / DEPTH_PNG_FILE)
    else:
        np.save(cam_dir / DEPTH_NPY_FILE, depth_m.astype(np.float32), allow_pickle=False)
    if instances and frame.instance_ids is not None:
        ids = np.asarray(frame.instance_ids, dtype=np.int64)
        path = cam_dir / INSTANCES_FILE
        if ids.shape != (height, width):
            raise CaptureError(
                f"{path}: instance mask must be ({height}, {width}), got {ids.shape}"
            )
        if ids.size and (ids.min() < BACKGROUND_ID or ids.max() > 65534):
            raise CaptureError(f"{path}: object ids must lie in [{BACKGROUND_ID}, 65534]")
        _save_uint16_png((ids + 1).astype(np.uint16), path)
    camera = {
        "width": width,
        "height": height,
        "K": np.asarray(view.K, dtype=np.float64).tolist(),
        "T_world_camera": np.asarray(view.T_world_camera, dtype=np.float64).tolist(),
    }
    (cam_dir / CAMERA_FILE).write_text(json.dumps(camera, indent=2) + "\n", encoding="utf-8")


def _save_uint16_png(image: NDArray[np.uint16], path: Path) -> None:
    Image.fromarray(np.ascontiguousarray(image, dtype=np.uint16)).save(path)


# ----------------------------------------------------------------------------------------------
# Reading
# ----------------------------------------------------------------------------------------------


def read_capture(folder: str | Path) -> Observation:
    """Read a capture folder (see the module docstring for the rules) into an Observation.

    Depth comes back as float32 metres (0 = no reading); instance masks as int32 object ids
    (``BACKGROUND_ID`` for background) when ``instances.png`` is present, else ``None``.
    """
    folder = Path(folder)
    if not folder.exists():
        raise CaptureError(f"{folder}: capture folder does not exist")
    if not folder.is_dir():
        raise CaptureError(f"{folder}: is not a folder (expected a capture folder)")
    cam_dirs = [d for d in folder.iterdir() if d.is_dir() and d.name.startswith(CAMERA_PREFIX)]
    if not cam_dirs:
        raise CaptureError(f"{folder}: no {CAMERA_PREFIX}<k> sub-folders (not a capture folder)")
    cam_dirs.sort(key=_camera_sort_key)
    return Observation(frames=tuple(_read_frame(d) for d in cam_dirs))


def _camera_sort_key(path: Path) -> tuple[int, int, str]:
    suffix = path.name[len(CAMERA_PREFIX) :]
    if suffix.isdigit():
        return (0, int(suffix), path.name)
    return (1, 0, path.name)


def _read_frame(cam_dir: Path) -> CameraFrame:
    width, height, K, T_world_camera = _read_camera_json(cam_dir / CAMERA_FILE)
    rgb = _read_color(cam_dir / COLOR_FILE)
    _check_size(cam_dir / COLOR_FILE, rgb.shape[:2], width, height)
    png, npy = cam_dir / DEPTH_PNG_FILE, cam_dir / DEPTH_NPY_FILE
    if png.exists() and npy.exists():
        raise CaptureError(f"{cam_dir}: holds both {png.name} and {npy.name}; keep only one")
    if png.exists():
        depth_m = _read_uint16_png(png).astype(np.float32) / np.float32(1000.0)
    elif npy.exists():
        depth_m = _read_depth_npy(npy)
    else:
        raise CaptureError(f"{png}: missing (neither {png.name} nor {npy.name} found)")
    _check_size(png if png.exists() else npy, depth_m.shape, width, height)
    instance_ids = None
    instances_path = cam_dir / INSTANCES_FILE
    if instances_path.exists():
        raw = _read_uint16_png(instances_path)
        _check_size(instances_path, raw.shape, width, height)
        instance_ids = raw.astype(np.int32) - 1
    view = CameraView(
        name=cam_dir.name, width=width, height=height, K=K, T_world_camera=T_world_camera
    )
    return CameraFrame(view=view, rgb=rgb, depth_m=depth_m, instance_ids=instance_ids)


def _check_size(path: Path, shape: tuple[int, ...], width: int, height: int) -> None:
    if tuple(shape) != (height, width):
        raise CaptureError(
            f"{path}: image is {shape[1]}x{shape[0]} but {CAMERA_FILE} says {width}x{height}"
        )


def _load_image(path: Path, accepted_modes: tuple[str, ...], what: str) -> NDArray[Any]:
    """Pixels of the image at ``path`` as an array (RGBA is reduced to RGB)."""
    if not path.is_file():
        raise CaptureError(f"{path}: missing")
    try:
        with Image.open(path) as image:
            image.load()
            if image.mode not in accepted_modes:
                raise CaptureError(f"{path}: expected {what}, got image mode {image.mode!r}")
            if image.mode == "RGBA":
                return np.array(image.convert("RGB"))
            return np.array(image)
    except UnidentifiedImageError as exc:
        raise CaptureError(f"{path}: not a readable image file") from exc
    except (OSError, ValueError, SyntaxError) as exc:
        raise CaptureError(f"{path}: not a readable image ({_one_line(exc)})") from exc


def _read_color(path: Path) -> NDArray[np.uint8]:
    array = _load_image(path, ("RGB", "RGBA"), "an 8-bit RGB image")
    return array.astype(np.uint8)


def _read_uint16_png(path: Path) -> NDArray[np.uint16]:
    array = _load_image(path, ("I;16", "I;16B", "I;16L", "I"), "a 16-bit single-channel PNG")
    if array.ndim != 2 or (array.size and (array.min() < 0 or array.max() > 65535)):
        raise CaptureError(f"{path}: expected 16-bit values in [0, 65535]")
    return array.astype(np.uint16)


def _read_depth_npy(path: Path) -> NDArray[np.float32]:
    try:
        with path.open("rb") as stream:
            magic = stream.read(len(_NPY_MAGIC))
        if magic != _NPY_MAGIC:
            raise CaptureError(f"{path}: not a .npy file")
        array = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise CaptureError(f"{path}: not a readable .npy array ({_one_line(exc)})") from exc
    if not isinstance(array, np.ndarray) or array.ndim != 2:
        raise CaptureError(f"{path}: expected a 2-D (H, W) array of metres, got {_shape(array)}")
    if array.dtype.kind != "f":
        raise CaptureError(f"{path}: expected float32 metres, got dtype {array.dtype}")
    depth = array.astype(np.float32)
    if np.any(depth == -np.inf) or np.any(depth < 0):
        raise CaptureError(f"{path}: negative depth values")
    missing = np.isnan(depth) | np.isposinf(depth)
    if missing.any():
        warnings.warn(
            f"{path}: {int(missing.sum())} NaN/inf depth values treated as no reading (0)",
            UserWarning,
            stacklevel=5,  # _read_depth_npy < _read_frame < genexpr < read_capture < caller
        )
        depth[missing] = 0.0
    return depth


def _shape(value: Any) -> str:
    return str(getattr(value, "shape", type(value).__name__))


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _read_camera_json(path: Path) -> tuple[int, int, NDArray[np.float64], NDArray[np.float64]]:
    if not path.is_file():
        raise CaptureError(f"{path}: missing")
    try:
        data = json.loads(path.read_text(encoding="utf-8"), parse_constant=_reject_constant)
    except _NonFiniteJsonError as exc:
        raise CaptureError(
            f"{path}: non-finite number {exc.args[0]} (numbers must be finite)"
        ) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CaptureError(f"{path}: malformed JSON ({_one_line(exc)})") from exc
    except OSError as exc:
        raise CaptureError(f"{path}: cannot read ({_one_line(exc)})") from exc
    if not isinstance(data, dict):
        raise CaptureError(f"{path}: expected a JSON object")
    for key in ("width", "height", "K", "T_world_camera"):
        if key not in data:
            raise CaptureError(f"{path}: missing field {key!r}")
    width = _positive_int(path, data, "width")
    height = _positive_int(path, data, "height")
    K = _matrix(path, data["K"], "K", 3)
    T = _matrix(path, data["T_world_camera"], "T_world_camera", 4)
    if not np.allclose(K[2], [0.0, 0.0, 1.0], atol=1e-9, rtol=0.0):
        raise CaptureError(f"{path}: field 'K' must have last row [0, 0, 1], got {K[2].tolist()}")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CaptureError(f"{path}: field 'K' must have positive focal lengths fx, fy")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9, rtol=0.0):
        raise CaptureError(f"{path}: field 'T_world_camera' must have last row [0, 0, 0, 1]")
    R = T[:3, :3]
    orthonormality = float(np.max(np.abs(R.T @ R - np.eye(3))))
    det = float(np.linalg.det(R))
    if orthonormality > ROTATION_TOLERANCE or abs(det - 1.0) > ROTATION_TOLERANCE:
        raise CaptureError(
            f"{path}: field 'T_world_camera' is not rigid (rotation block off orthonormal by "
            f"{orthonormality:.2g}, det {det:.6g})"
        )
    return width, height, K, T


class _NonFiniteJsonError(ValueError):
    pass


def _reject_constant(name: str) -> float:
    raise _NonFiniteJsonError(name)


def _positive_int(path: Path, data: dict[str, Any], key: str) -> int:
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise CaptureError(f"{path}: field {key!r} must be a positive integer, got {value!r}")
    return value


def _matrix(path: Path, value: Any, key: str, n: int) -> NDArray[np.float64]:
    ok = (
        isinstance(value, list)
        and len(value) == n
        and all(isinstance(row, list) and len(row) == n for row in value)
        and all(
            isinstance(x, int | float) and not isinstance(x, bool) for row in value for x in row
        )
    )
    if not ok:
        raise CaptureError(f"{path}: field {key!r} must be a {n}x{n} array of numbers")
    matrix = np.array(value, dtype=np.float64)
    if not all(math.isfinite(x) for x in matrix.flat):
        raise CaptureError(f"{path}: field {key!r} holds non-finite numbers")
    return matrix
