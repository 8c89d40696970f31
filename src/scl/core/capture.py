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

Reading rules (every violation raises a one-line :class:`~scl.core.errors.CaptureError` that
starts with the offending file or folder):

- Camera folders are the sub-folders whose name starts with ``camera_``. Each must be
  ``camera_<k>`` with ``k`` written in ASCII digits (zero padding is allowed: ``camera_01`` is
  camera 1), and the numbers must be exactly 0..N-1: a gap (a deleted ``camera_1``), a repeated
  number (``camera_1`` beside ``camera_01``) or another suffix (``camera_left``) is refused rather
  than silently reading fewer or unexpected cameras. Frames come in camera order; each view is
  named after its folder. Plain files named ``camera_*`` are ignored.
- Exactly one of ``depth.png`` / ``depth.npy`` must be present (both is ambiguous and rejected).
- Image sizes (and the ``.npy`` header's shape) must match ``camera.json``; they are checked
  before pixel data is decoded, so a corrupt header cannot make the reader allocate huge arrays.
  An image that Pillow cannot decode, or warns about while decoding (corrupt data, a possible
  decompression bomb), is refused.
- ``depth.npy``: a 2-D floating-point array. NaN and +inf mean "no reading" (common in sensor
  exports); they become 0 with a :class:`UserWarning` giving the count (finite values beyond the
  float32 range become infinite on conversion, so they count as such too). Negative depths and
  -inf are rejected.
- Depth units are checked on the median of the valid (finite, non-zero) readings, which a
  tabletop rig (cameras 0.1-5 m from the scene) keeps between 0.1 and 5 m:

  * ``depth.npy`` median deeper than :data:`MAX_MEDIAN_DEPTH_NPY_M` (20 m) is refused as
    millimetres: such a scene in millimetres has a median of at least 100, 5x above the limit,
    while in metres it stays 4x below it.
  * ``depth.png`` median below :data:`MIN_MEDIAN_DEPTH_PNG_MM` (20 mm) is refused as metres
    written as integers (0-5 for such a scene), 5x below the 100 mm that a real reading reaches.

- ``camera.json``: positive integer ``width``/``height`` equal to the image sizes; ``K`` with
  positive focal lengths and last row ``[0, 0, 1]``; ``T_world_camera`` with last row
  ``[0, 0, 0, 1]`` and a proper rotation (orthonormal and det +1 within
  :data:`ROTATION_TOLERANCE`); all numbers finite floats. Extra keys are ignored. Nothing is
  repaired.

:func:`write_capture` checks every frame with these same rules before it changes anything on
disk, so an observation the reader would refuse leaves no partial capture behind.

This module uses only numpy and Pillow (no simulator).
"""

from __future__ import annotations

import json
import math
import re
import shutil
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import DTypeLike, NDArray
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

MAX_MEDIAN_DEPTH_NPY_M = 20.0
"""A ``depth.npy`` whose valid readings have a deeper median is refused as millimetres."""

MIN_MEDIAN_DEPTH_PNG_MM = 20
"""A ``depth.png`` whose valid readings have a smaller median is refused as metres."""

_DEPTH_FORMATS = ("png", "npy")
_NPY_MAGIC = b"\x93NUMPY"
_CAMERA_NUMBER = re.compile(r"[0-9]+")
_VIEW = "its CameraView"
"""What the writer checks image sizes against (the reader checks against ``camera.json``)."""
_MAX_LISTED = 8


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

    Every frame is first checked with the reader's rules (see the module docstring); a frame
    that fails raises :class:`CaptureError` ending in "; nothing was written" before any file is
    created or deleted.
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
    if not obs.frames:
        raise CaptureError(f"{folder}: the observation has no frames; nothing was written")
    try:
        encoded = [
            _encode_frame(frame, folder / f"{CAMERA_PREFIX}{k}", depth_format, write_instances)
            for k, frame in enumerate(obs.frames)
        ]
    except CaptureError as exc:
        raise CaptureError(f"{exc}; nothing was written") from None
    for path in existing:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()
    folder.mkdir(parents=True, exist_ok=True)
    for frame_files in encoded:
        frame_files.save()
    return folder


@dataclass(frozen=True)
class _FrameFiles:
    """One frame's files, already checked and encoded, ready to be saved into ``cam_dir``."""

    cam_dir: Path
    pngs: dict[str, NDArray[Any]]
    depth_npy: NDArray[np.float32] | None
    camera: dict[str, Any]

    def save(self) -> None:
        self.cam_dir.mkdir(parents=True, exist_ok=True)
        for name, pixels in self.pngs.items():
            Image.fromarray(np.ascontiguousarray(pixels)).save(self.cam_dir / name)
        if self.depth_npy is not None:
            np.save(self.cam_dir / DEPTH_NPY_FILE, self.depth_npy, allow_pickle=False)
        text = json.dumps(self.camera, indent=2, allow_nan=False) + "\n"
        (self.cam_dir / CAMERA_FILE).write_text(text, encoding="utf-8")


def _encode_frame(
    frame: CameraFrame, cam_dir: Path, depth_format: str, write_instances: bool
) -> _FrameFiles:
    """Check ``frame`` with the reader's rules and encode its files; nothing touches the disk."""
    camera = _camera_document(frame.view)
    width, height, _, _ = _camera_fields(cam_dir / CAMERA_FILE, camera)
    pngs = {COLOR_FILE: _encode_rgb(cam_dir / COLOR_FILE, frame.rgb, width, height)}
    depth_npy = None
    if depth_format == "png":
        path = cam_dir / DEPTH_PNG_FILE
        pngs[DEPTH_PNG_FILE] = _encode_depth_png(path, frame.depth_m, width, height)
    else:
        depth_npy = _encode_depth_npy(cam_dir / DEPTH_NPY_FILE, frame.depth_m, width, height)
    if write_instances and frame.instance_ids is not None:
        path = cam_dir / INSTANCES_FILE
        pngs[INSTANCES_FILE] = _encode_instances(path, frame.instance_ids, width, height)
    return _FrameFiles(cam_dir, pngs, depth_npy, camera)


def _camera_document(view: CameraView) -> dict[str, Any]:
    """The ``camera.json`` content for ``view``, as the reader will parse it back."""
    return {
        "width": _json_value(view.width),
        "height": _json_value(view.height),
        "K": _json_value(view.K),
        "T_world_camera": _json_value(view.T_world_camera),
    }


def _json_value(value: Any) -> Any:
    """``value`` with numpy scalars and arrays turned into Python numbers and nested lists."""
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    return value


def _numeric_array(path: Path, value: Any, dtype: DTypeLike) -> NDArray[Any]:
    """``value`` as an array of ``dtype``; a CaptureError naming ``path`` if it is not numeric."""
    try:
        return np.asarray(value, dtype=dtype)
    except (TypeError, ValueError, OverflowError) as exc:
        raise CaptureError(f"{path}: not an array of numbers ({_one_line(exc)})") from None


def _encode_rgb(path: Path, rgb: Any, width: int, height: int) -> NDArray[np.uint8]:
    array = np.asarray(rgb)
    if array.dtype != np.uint8 or array.ndim != 3 or array.shape[2] != 3:
        raise CaptureError(
            f"{path}: rgb must be a uint8 (H, W, 3) array, got {array.dtype} {array.shape}"
        )
    _check_size(path, array.shape[:2], width, height, _VIEW)
    return array


def _encode_depth_png(path: Path, depth: Any, width: int, height: int) -> NDArray[np.uint16]:
    depth_m = _numeric_array(path, depth, np.float64)
    _check_size(path, depth_m.shape, width, height, _VIEW)
    with np.errstate(over="ignore", invalid="ignore"):  # huge values overflow; they become 0
        depth_mm = np.rint(np.nan_to_num(depth_m, nan=0.0, posinf=0.0, neginf=0.0) * 1000.0)
    depth_mm[(depth_mm < 0) | (depth_mm > 65535)] = 0
    depth_mm = depth_mm.astype(np.uint16)
    _check_png_depth_scale(path, depth_mm)
    return depth_mm


def _encode_depth_npy(path: Path, depth: Any, width: int, height: int) -> NDArray[np.float32]:
    depth_m = _to_float32(_numeric_array(path, depth, np.float64))
    _check_size(path, depth_m.shape, width, height, _VIEW)
    _check_npy_depth_values(path, depth_m)
    return depth_m


def _encode_instances(path: Path, ids: Any, width: int, height: int) -> NDArray[np.uint16]:
    array = _numeric_array(path, ids, np.int64)
    _check_size(path, array.shape, width, height, _VIEW)
    if array.size and (array.min() < BACKGROUND_ID or array.max() > 65534):
        raise CaptureError(f"{path}: object ids must lie in [{BACKGROUND_ID}, 65534]")
    return (array + 1).astype(np.uint16)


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
    frames = []
    for cam_dir in _camera_folders(folder):  # a loop, not a comprehension: see the stacklevel
        frames.append(_read_frame(cam_dir))
    return Observation(frames=tuple(frames))


def _camera_folders(folder: Path) -> list[Path]:
    """The ``camera_<k>`` sub-folders of ``folder`` in camera order, checked to be 0..N-1."""
    try:
        entries = sorted(
            d for d in folder.iterdir() if d.name.startswith(CAMERA_PREFIX) and d.is_dir()
        )
    except OSError as exc:
        raise CaptureError(f"{folder}: cannot list the folder ({_one_line(exc)})") from None
    if not entries:
        raise CaptureError(f"{folder}: no {CAMERA_PREFIX}<k> sub-folders (not a capture folder)")
    by_number: dict[int, Path] = {}
    for cam_dir in entries:
        suffix = cam_dir.name[len(CAMERA_PREFIX) :]
        if not _CAMERA_NUMBER.fullmatch(suffix):
            raise CaptureError(
                f"{cam_dir}: not a camera folder name (expected {CAMERA_PREFIX}<k>, "
                "k = 0, 1, 2, ... in digits)"
            )
        k = int(suffix)
        if k in by_number:
            raise CaptureError(
                f"{folder}: {by_number[k].name} and {cam_dir.name} are both camera {k}; keep one"
            )
        by_number[k] = cam_dir
    missing = [f"{CAMERA_PREFIX}{k}" for k in range(len(by_number)) if k not in by_number]
    if missing:
        found = [by_number[k].name for k in sorted(by_number)]
        raise CaptureError(
            f"{folder}: {_listing(missing)} {'is' if len(missing) == 1 else 'are'} missing "
            f"(cameras must be numbered 0..N-1 without gaps; found {_listing(found)})"
        )
    return [by_number[k] for k in range(len(by_number))]


def _listing(names: list[str]) -> str:
    """``names`` joined by commas, shortened when there are many."""
    if len(names) <= _MAX_LISTED:
        return ", ".join(names)
    return ", ".join(names[:_MAX_LISTED]) + f", ... ({len(names)} in all)"


def _read_frame(cam_dir: Path) -> CameraFrame:
    width, height, K, T_world_camera = _read_camera_json(cam_dir / CAMERA_FILE)
    rgb = _read_color(cam_dir / COLOR_FILE, width, height)
    depth_m = _read_depth(cam_dir, width, height)
    instance_ids = None
    instances_path = cam_dir / INSTANCES_FILE
    if instances_path.exists():
        instance_ids = _read_uint16_png(instances_path, width, height).astype(np.int32) - 1
    view = CameraView(
        name=cam_dir.name, width=width, height=height, K=K, T_world_camera=T_world_camera
    )
    return CameraFrame(view=view, rgb=rgb, depth_m=depth_m, instance_ids=instance_ids)


def _read_depth(cam_dir: Path, width: int, height: int) -> NDArray[np.float32]:
    """The frame's depth in metres, from whichever of depth.png / depth.npy it holds."""
    png, npy = cam_dir / DEPTH_PNG_FILE, cam_dir / DEPTH_NPY_FILE
    if png.exists() and npy.exists():
        raise CaptureError(f"{cam_dir}: holds both {png.name} and {npy.name}; keep only one")
    if png.exists():
        depth_mm = _read_uint16_png(png, width, height)
        _check_png_depth_scale(png, depth_mm)
        return depth_mm.astype(np.float32) / np.float32(1000.0)
    if npy.exists():
        return _read_depth_npy(npy, width, height)
    raise CaptureError(f"{png}: missing (neither {png.name} nor {npy.name} found)")


def _check_size(
    path: Path, shape: tuple[int, ...], width: int, height: int, source: str = CAMERA_FILE
) -> None:
    """Refuse an image whose ``(rows, columns)`` ``shape`` is not ``height`` x ``width``."""
    if tuple(shape) != (height, width):
        size = f"{shape[1]}x{shape[0]}" if len(shape) == 2 else f"of shape {tuple(shape)}"
        raise CaptureError(f"{path}: image is {size} but {source} says {width}x{height}")


def _require_file(path: Path) -> None:
    if not path.exists():
        raise CaptureError(f"{path}: missing")
    if not path.is_file():
        raise CaptureError(f"{path}: is not a regular file")


def _load_image(
    path: Path, accepted_modes: tuple[str, ...], what: str, width: int, height: int
) -> NDArray[Any]:
    """Pixels of the image at ``path`` (RGBA is reduced to RGB), its size checked first.

    Anything Pillow cannot decode, or warns about while decoding (corrupt data, an image large
    enough to be a decompression bomb), is refused.
    """
    _require_file(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            return _decode_image(path, accepted_modes, what, width, height)
    except CaptureError:
        raise
    except UnidentifiedImageError:
        raise CaptureError(f"{path}: not a readable image file") from None
    except Exception as exc:  # Pillow's decoders raise many exception types on corrupt data
        raise CaptureError(f"{path}: not a readable image ({_one_line(exc)})") from None


def _decode_image(
    path: Path, accepted_modes: tuple[str, ...], what: str, width: int, height: int
) -> NDArray[Any]:
    with Image.open(path) as image:
        _check_size(path, (image.height, image.width), width, height)
        if image.mode not in accepted_modes:
            raise CaptureError(f"{path}: expected {what}, got image mode {image.mode!r}")
        image.load()
        if image.mode == "RGBA":
            return np.array(image.convert("RGB"))
        return np.array(image)


def _read_color(path: Path, width: int, height: int) -> NDArray[np.uint8]:
    array = _load_image(path, ("RGB", "RGBA"), "an 8-bit RGB image", width, height)
    return array.astype(np.uint8)


def _read_uint16_png(path: Path, width: int, height: int) -> NDArray[np.uint16]:
    modes = ("I;16", "I;16B", "I;16L", "I")
    array = _load_image(path, modes, "a 16-bit single-channel PNG", width, height)
    if array.ndim != 2 or (array.size and (array.min() < 0 or array.max() > 65535)):
        raise CaptureError(f"{path}: expected 16-bit values in [0, 65535]")
    return array.astype(np.uint16)


def _check_png_depth_scale(path: Path, depth_mm: NDArray[np.uint16]) -> None:
    """Refuse millimetre depth whose valid readings look like metres written as integers."""
    valid = depth_mm[depth_mm > 0]
    if valid.size and float(np.median(valid)) < MIN_MEDIAN_DEPTH_PNG_MM:
        raise CaptureError(
            f"{path}: median valid reading is {float(np.median(valid)):.4g} (under "
            f"{MIN_MEDIAN_DEPTH_PNG_MM} mm), which looks like metres; expected millimetres "
            "(multiply by 1000)"
        )


def _read_depth_npy(path: Path, width: int, height: int) -> NDArray[np.float32]:
    depth = _to_float32(_load_depth_npy(path, width, height))
    _check_npy_depth_values(path, depth)
    missing = ~np.isfinite(depth)
    if missing.any():
        warnings.warn(
            f"{path}: {int(missing.sum())} NaN/inf depth values treated as no reading (0)",
            UserWarning,
            stacklevel=5,  # _read_depth_npy < _read_depth < _read_frame < read_capture < caller
        )
        depth[missing] = 0.0
    return depth


def _to_float32(array: NDArray[Any]) -> NDArray[np.float32]:
    """A float32 copy of ``array``; values beyond float32's range become infinite."""
    with np.errstate(over="ignore"):
        return array.astype(np.float32)


def _check_npy_depth_values(path: Path, depth: NDArray[np.float32]) -> None:
    """Refuse negative or -inf metres, and valid readings that look like millimetres."""
    negative = depth < 0
    if negative.any():
        raise CaptureError(
            f"{path}: holds negative or -inf depth ({int(negative.sum())} of {depth.size} "
            "pixels; depth is metres >= 0, and 0, NaN or +inf mean no reading)"
        )
    valid = depth[np.isfinite(depth) & (depth > 0)].astype(np.float64)
    if valid.size and float(np.median(valid)) > MAX_MEDIAN_DEPTH_NPY_M:
        raise CaptureError(
            f"{path}: median valid depth is {float(np.median(valid)):.4g} m (over "
            f"{MAX_MEDIAN_DEPTH_NPY_M:g} m), which looks like millimetres; expected metres "
            "(divide by 1000)"
        )


def _load_depth_npy(path: Path, width: int, height: int) -> NDArray[np.floating]:
    """The array in ``path``, its header (dtype, shape, length) checked before loading."""
    _require_file(path)
    try:
        with path.open("rb") as stream:
            shape, dtype = _npy_header(path, stream)
            data_start = stream.tell()
        if dtype.kind != "f":
            raise CaptureError(f"{path}: expected float32 metres, got dtype {dtype}")
        if len(shape) != 2:
            raise CaptureError(f"{path}: expected a 2-D (H, W) array of metres, got {shape}")
        _check_size(path, shape, width, height)
        needed = data_start + math.prod(shape) * dtype.itemsize
        if path.stat().st_size < needed:
            raise CaptureError(f"{path}: truncated (the header announces {needed} bytes)")
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise CaptureError(f"{path}: not a readable .npy array ({_one_line(exc)})") from None


def _npy_header(path: Path, stream: IO[bytes]) -> tuple[tuple[int, ...], np.dtype[Any]]:
    """Shape and dtype from the header of the ``.npy`` file open in ``stream``."""
    if stream.read(len(_NPY_MAGIC)) != _NPY_MAGIC:
        raise CaptureError(f"{path}: not a .npy file")
    stream.seek(0)
    version = np.lib.format.read_magic(stream)
    readers = {
        (1, 0): np.lib.format.read_array_header_1_0,
        (2, 0): np.lib.format.read_array_header_2_0,
    }
    if version not in readers:
        raise CaptureError(f"{path}: unsupported .npy format version {version}")
    try:
        shape, _, dtype = readers[version](stream)
    except Exception as exc:  # numpy parses the header as a Python literal; its errors vary
        raise CaptureError(f"{path}: malformed .npy header ({_one_line(exc)})") from None
    return shape, dtype


def _one_line(exc: BaseException, limit: int = 200) -> str:
    """``exc``'s message on one line, cut to ``limit`` characters, for a CaptureError."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _short_repr(value: Any, limit: int = 60) -> str:
    """``repr(value)`` on one line, cut to ``limit`` characters."""
    try:
        text = repr(value)
    except ValueError:  # an integer too long to print
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _read_camera_json(path: Path) -> tuple[int, int, NDArray[np.float64], NDArray[np.float64]]:
    _require_file(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"), parse_constant=_reject_constant)
    except _NonFiniteJsonError as exc:
        raise CaptureError(
            f"{path}: non-finite number {exc.args[0]} (numbers must be finite)"
        ) from None
    except (ValueError, RecursionError) as exc:  # bad syntax or UTF-8, huge integers, deep nesting
        raise CaptureError(f"{path}: malformed JSON ({_one_line(exc)})") from None
    except OSError as exc:
        raise CaptureError(f"{path}: cannot read ({_one_line(exc)})") from None
    return _camera_fields(path, data)


def _camera_fields(
    path: Path, data: Any
) -> tuple[int, int, NDArray[np.float64], NDArray[np.float64]]:
    """``width``, ``height``, ``K``, ``T_world_camera`` of a parsed ``camera.json``, checked.

    The writer runs the same checks on what it is about to write.
    """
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
    _check_rigid(path, T)
    return width, height, K, T


def _check_rigid(path: Path, T: NDArray[np.float64]) -> None:
    R = T[:3, :3]
    with np.errstate(all="ignore"):  # huge entries overflow to inf or NaN and fail below
        orthonormality = float(np.max(np.abs(R.T @ R - np.eye(3))))
        det = float(np.linalg.det(R))
    if not (orthonormality <= ROTATION_TOLERANCE and abs(det - 1.0) <= ROTATION_TOLERANCE):
        raise CaptureError(
            f"{path}: field 'T_world_camera' is not rigid (rotation block off orthonormal by "
            f"{orthonormality:.2g}, det {det:.6g})"
        )


class _NonFiniteJsonError(ValueError):
    pass


def _reject_constant(name: str) -> float:
    raise _NonFiniteJsonError(name)


def _positive_int(path: Path, data: dict[str, Any], key: str) -> int:
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise CaptureError(
            f"{path}: field {key!r} must be a positive integer, got {_short_repr(value)}"
        )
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
    try:
        matrix = np.array(value, dtype=np.float64)
    except OverflowError:  # an integer beyond the float range
        matrix = np.full((n, n), np.inf)
    if not np.all(np.isfinite(matrix)):
        raise CaptureError(
            f"{path}: field {key!r} holds non-finite numbers (NaN, infinity or beyond the float "
            "range)"
        )
    return matrix
