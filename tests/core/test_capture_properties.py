"""Property tests for capture folders (CONTRACT.md §4), beside the scene reader's in test_scene.py.

Two properties:

- Reading: a small valid capture, corrupted at random (camera.json fields, matrix entries,
  image and ``.npy`` files replaced, truncated or with flipped bytes, files and folders deleted,
  renamed or added), either reads as a well-formed Observation or raises a one-line
  CaptureError that starts with a path inside the capture folder. Nothing else escapes, and the
  only warning allowed is the reader's own (NaN/inf depth), which also names a file in the folder.
- Writing: whatever ``write_capture`` accepts reads back (sizes, K, T, images); whatever it
  refuses raises CaptureError before anything is created.

Images are 8x6 so that one example takes a few milliseconds.
"""

from __future__ import annotations

import io
import json
import shutil
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import event, given, settings
from hypothesis import strategies as st
from PIL import Image

from scl.core.capture import read_capture, write_capture
from scl.core.errors import CaptureError
from scl.core.geometry import Pose, quat_from_axis_angle
from scl.core.observation import BACKGROUND_ID, CameraFrame, CameraView, Observation

W, H = 8, 6
FILES = ("color.png", "depth.png", "depth.npy", "camera.json", "instances.png")
NAME_CHARS = "abcdefghijklmnopqrstuvwxyz0123456789_.-"


# ---------------------------------------------------------------------------------------------
# The valid starting point
# ---------------------------------------------------------------------------------------------


def tiny_frame(k: int, width: int = W, height: int = H) -> CameraFrame:
    """A valid frame: tabletop depths (0.3-1.5 m, a few holes), a rigid pose, instance ids."""
    rng = np.random.default_rng(k)
    K = np.array([[10.0 + k, 0.0, (width - 1) / 2], [0.0, 11.0, (height - 1) / 2], [0, 0, 1.0]])
    q = quat_from_axis_angle(np.array([1.0, 0.5, -0.2]), 0.3 + k)
    T = Pose.from_arrays(np.array([0.1 * k, -0.2, 0.6]), q).as_matrix()
    rgb = rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8)
    depth = rng.uniform(0.3, 1.5, size=(height, width)).astype(np.float32)
    depth[0, 0] = 0.0
    ids = rng.choice(np.array([BACKGROUND_ID, 0, 3]), size=(height, width)).astype(np.int32)
    return CameraFrame(CameraView(f"camera_{k}", width, height, K, T), rgb, depth, ids)


def write_base(folder: Path, n_frames: int, depth_format: str, instances: bool) -> Path:
    obs = Observation(tuple(tiny_frame(k) for k in range(n_frames)))
    return write_capture(obs, folder, depth_format, write_instances=instances)


# ---------------------------------------------------------------------------------------------
# Random values
# ---------------------------------------------------------------------------------------------

SPECIAL_NUMBERS = st.sampled_from(
    [0, -0.0, 1, -1, 1e308, -1e308, 5e-324, 1e-300, 2**63, 10**400, -(10**30), 1500.0, 0.001]
)
numbers = st.floats() | st.integers() | SPECIAL_NUMBERS  # st.floats() includes NaN and ±inf
float_numbers = st.floats() | st.sampled_from([1e308, -1e308, 5e-324, -0.0, 1500.0])

json_values = st.recursive(
    st.none() | st.booleans() | numbers | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=20,
)

matrix_like = st.lists(st.lists(numbers | json_values, max_size=5), max_size=5)

camera_like = st.fixed_dictionaries(
    {},
    optional={
        "width": st.integers(-1, W + 1) | json_values,
        "height": st.integers(-1, H + 1) | json_values,
        "K": matrix_like | json_values,
        "T_world_camera": matrix_like | json_values,
        "extra": json_values,
    },
)

file_names = st.text(NAME_CHARS, min_size=1, max_size=10).filter(lambda s: s not in (".", ".."))
cameras = st.integers(0, 1)


# ---------------------------------------------------------------------------------------------
# Corruptions: each is a small dataclass so that hypothesis prints a readable failing example
# ---------------------------------------------------------------------------------------------


def _camera_dir(folder: Path, camera: int) -> Path:
    return folder / f"camera_{camera}"


def _load_json(path: Path) -> Any:
    """The JSON document in ``path``, or None when an earlier corruption left none to edit."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


@dataclass(frozen=True)
class SetJsonField:
    camera: int
    key: str
    value: Any
    delete: bool

    def __call__(self, folder: Path) -> None:
        path = _camera_dir(folder, self.camera) / "camera.json"
        data = _load_json(path)
        if not isinstance(data, dict):
            return
        if self.delete:
            data.pop(self.key, None)
        else:
            data[self.key] = self.value
        path.write_text(json.dumps(data))


@dataclass(frozen=True)
class SetMatrixEntry:
    camera: int
    key: str
    row: int
    col: int
    value: Any

    def __call__(self, folder: Path) -> None:
        path = _camera_dir(folder, self.camera) / "camera.json"
        data = _load_json(path)
        matrix = data.get(self.key) if isinstance(data, dict) else None
        if not (isinstance(matrix, list) and matrix and isinstance(matrix[0], list)):
            return
        row = matrix[self.row % len(matrix)]
        if isinstance(row, list) and row:
            row[self.col % len(row)] = self.value
        path.write_text(json.dumps(data))


@dataclass(frozen=True)
class WriteCameraJson:
    camera: int
    document: Any

    def __call__(self, folder: Path) -> None:
        path = _camera_dir(folder, self.camera) / "camera.json"
        if path.parent.is_dir():
            path.write_text(json.dumps(self.document))


@dataclass(frozen=True)
class WriteBytes:
    camera: int
    name: str
    data: bytes

    def __call__(self, folder: Path) -> None:
        cam = _camera_dir(folder, self.camera)
        if cam.is_dir() and not (cam / self.name).is_dir():
            (cam / self.name).write_bytes(self.data)


@dataclass(frozen=True)
class Truncate:
    camera: int
    name: str
    keep: float

    def __call__(self, folder: Path) -> None:
        path = _camera_dir(folder, self.camera) / self.name
        if path.is_file():
            data = path.read_bytes()
            path.write_bytes(data[: int(len(data) * self.keep)])


@dataclass(frozen=True)
class FlipByte:
    camera: int
    name: str
    where: float
    value: int

    def __call__(self, folder: Path) -> None:
        path = _camera_dir(folder, self.camera) / self.name
        if path.is_file() and path.stat().st_size:
            data = bytearray(path.read_bytes())
            data[min(int(len(data) * self.where), len(data) - 1)] = self.value
            path.write_bytes(bytes(data))


def _random_image(mode: str, width: int, height: int, rng: np.random.Generator) -> Image.Image:
    """Random pixels in ``mode``; integer and float modes get values of a random scale."""
    values = rng.integers(0, 256, size=(height, width))
    if mode in ("I;16", "I", "F"):
        dtype = {"I;16": np.uint16, "I": np.int32, "F": np.float32}[mode]
        return Image.fromarray((values * rng.choice([0.01, 1.0, 100.0, 300.0])).astype(dtype))
    return Image.fromarray(values.astype(np.uint8)).convert(mode)


@dataclass(frozen=True)
class WriteImage:
    """A well-formed image of some mode, size and format, saved under an image's name."""

    camera: int
    name: str
    mode: str
    image_format: str
    width: int
    height: int
    seed: int

    def __call__(self, folder: Path) -> None:
        cam = _camera_dir(folder, self.camera)
        if not cam.is_dir() or (cam / self.name).is_dir():
            return
        image = _random_image(self.mode, self.width, self.height, np.random.default_rng(self.seed))
        buffer = io.BytesIO()
        try:
            image.save(buffer, self.image_format)
        except (OSError, ValueError, KeyError):  # this format cannot hold this mode
            return
        (cam / self.name).write_bytes(buffer.getvalue())


DEPTH_POOL = np.array([0.0, 0.4, 1.2, 4.0, 0.005, 1500.0, -0.5, np.nan, np.inf, -np.inf, 1e30])


@dataclass(frozen=True)
class WriteNpy:
    """A depth.npy of some dtype, shape and values, replacing the frame's depth.png or not."""

    camera: int
    dtype: str
    shape: tuple[int, ...]
    picks: tuple[int, ...]
    keep_png: bool

    def __call__(self, folder: Path) -> None:
        cam = _camera_dir(folder, self.camera)
        if not cam.is_dir() or (cam / "depth.npy").is_dir():
            return
        count = int(np.prod(self.shape))
        picks = np.resize(np.asarray(self.picks or (0,)), count)
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # NaN/inf/1e30 cast to integer or small floats
            array = DEPTH_POOL[picks].astype(self.dtype).reshape(self.shape)
        np.save(cam / "depth.npy", array)
        if not self.keep_png and (cam / "depth.png").is_file():
            (cam / "depth.png").unlink()


@dataclass(frozen=True)
class Delete:
    camera: int
    name: str | None  # None: the whole camera folder

    def __call__(self, folder: Path) -> None:
        cam = _camera_dir(folder, self.camera)
        target = cam if self.name is None else cam / self.name
        if target.is_dir():
            shutil.rmtree(target)
        elif target.is_file():
            target.unlink()


@dataclass(frozen=True)
class AddStray:
    """An extra file or folder in the capture folder (camera None) or in a camera folder."""

    camera: int | None
    name: str
    folder_kind: bool
    data: bytes

    def __call__(self, folder: Path) -> None:
        parent = folder if self.camera is None else _camera_dir(folder, self.camera)
        target = parent / self.name
        if not parent.is_dir() or target.exists():
            return
        if self.folder_kind:
            target.mkdir()
        else:
            target.write_bytes(self.data)


@dataclass(frozen=True)
class Rename:
    camera: int
    suffix: str

    def __call__(self, folder: Path) -> None:
        cam = _camera_dir(folder, self.camera)
        target = folder / f"camera_{self.suffix}"
        if cam.is_dir() and not target.exists():
            cam.rename(target)


image_names = st.sampled_from(["color.png", "depth.png", "instances.png"])
prefixes = st.sampled_from([b"", b"\x89PNG\r\n\x1a\n", b"\x93NUMPY\x01\x00", b"II*\x00", b"{"])

corruptions = st.one_of(
    st.builds(
        SetJsonField,
        cameras,
        st.sampled_from(["width", "height", "K", "T_world_camera"]) | st.text(max_size=4),
        numbers | matrix_like | json_values,
        st.booleans(),
    ),
    st.builds(
        SetMatrixEntry,
        cameras,
        st.sampled_from(["K", "T_world_camera"]),
        st.integers(0, 3),
        st.integers(0, 3),
        numbers | json_values,
    ),
    st.builds(WriteCameraJson, cameras, camera_like | json_values),
    st.builds(
        WriteBytes,
        cameras,
        st.sampled_from(FILES),
        st.builds(lambda p, b: p + b, prefixes, st.binary(max_size=64)),
    ),
    st.builds(Truncate, cameras, st.sampled_from(FILES), st.floats(0, 1)),
    st.builds(FlipByte, cameras, st.sampled_from(FILES), st.floats(0, 1), st.integers(0, 255)),
    st.builds(
        WriteImage,
        cameras,
        image_names,
        st.sampled_from(["1", "L", "LA", "P", "RGB", "RGBA", "CMYK", "I;16", "I", "F"]),
        st.sampled_from(["PNG", "TIFF", "BMP", "GIF"]),
        st.integers(1, W + 1),
        st.integers(1, H + 1),
        st.integers(0, 2**16),
    ),
    st.builds(
        WriteNpy,
        cameras,
        st.sampled_from(["float32", "float64", "float16", "int32", "bool", "complex64"]),
        st.sampled_from([(H, W), (H, W), (W, H), (H, W, 1), (H * W,), (0, W), ()]),
        st.lists(st.integers(0, len(DEPTH_POOL) - 1), min_size=1, max_size=8).map(tuple),
        st.booleans(),
    ),
    st.builds(Delete, cameras, st.none() | st.sampled_from(FILES)),
    st.builds(
        AddStray,
        st.none() | cameras,
        st.sampled_from(["camera_2", "camera_01", "camera_x", "camera_", "camera_²", "notes.txt"])
        | file_names,
        st.booleans(),
        st.binary(max_size=16),
    ),
    st.builds(Rename, cameras, st.sampled_from(["2", "01", "1", "x", "", "٣"]) | file_names),
)


# ---------------------------------------------------------------------------------------------
# What every outcome must look like
# ---------------------------------------------------------------------------------------------


def _inside(path_text: str, folder: Path) -> bool:
    path = Path(path_text)
    return path == folder or folder in path.parents


def assert_capture_error_names_a_path_inside(exc: CaptureError, folder: Path) -> None:
    message = str(exc)
    assert "\n" not in message and "Traceback" not in message, message
    head, sep, _ = message.partition(": ")
    assert sep and _inside(head, folder), message


def assert_well_formed(obs: Observation) -> None:
    """What every Observation the reader returns satisfies (CONTRACT.md §4 after reading)."""
    assert obs.frames
    for k, frame in enumerate(obs.frames):
        view = frame.view
        assert view.name.startswith("camera_") and int(view.name[len("camera_") :]) == k
        assert frame.rgb.dtype == np.uint8 and frame.rgb.shape == (view.height, view.width, 3)
        assert frame.depth_m.dtype == np.float32
        assert frame.depth_m.shape == (view.height, view.width)
        assert np.all(np.isfinite(frame.depth_m)) and np.all(frame.depth_m >= 0)
        if frame.instance_ids is not None:
            assert frame.instance_ids.dtype == np.int32
            assert frame.instance_ids.shape == (view.height, view.width)
        assert view.K.shape == (3, 3) and np.all(np.isfinite(view.K))
        assert view.T_world_camera.shape == (4, 4) and np.all(np.isfinite(view.T_world_camera))


def read_or_refuse(folder: Path) -> Observation | CaptureError:
    """``read_capture(folder)`` held to the property: the Observation, or the error it raised."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result: Observation | CaptureError = read_capture(folder)
        except CaptureError as exc:
            assert_capture_error_names_a_path_inside(exc, folder)
            result = exc
    for warning in caught:
        assert warning.category is UserWarning, warning
        assert _inside(str(warning.message).partition(": ")[0], folder), warning
    if isinstance(result, Observation):
        assert_well_formed(result)
    return result


def outcome(result: Observation | CaptureError, folder: Path) -> str:
    """A label for hypothesis' statistics: accepted, or which kind of path the error named."""
    if isinstance(result, Observation):
        return "read: accepted"
    path = Path(str(result).partition(": ")[0])
    if path == folder:
        return "read: refused, the capture folder"
    if path.parent == folder:
        return "read: refused, a camera folder"
    return f"read: refused, {path.name}"


# ---------------------------------------------------------------------------------------------
# Properties
# ---------------------------------------------------------------------------------------------


@settings(max_examples=400, deadline=None)
@given(
    n_frames=st.integers(1, 2),
    depth_format=st.sampled_from(["png", "npy"]),
    instances=st.booleans(),
    damage=st.lists(corruptions, min_size=1, max_size=3),
)
def test_a_corrupted_capture_reads_or_raises_one_line_capture_error(
    n_frames: int, depth_format: str, instances: bool, damage: list[Any]
) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_base(Path(tmp) / "cap", n_frames, depth_format, instances)
        for corrupt in damage:
            corrupt(folder)
        event(outcome(read_or_refuse(folder), folder))


def test_the_uncorrupted_base_capture_reads(tmp_path: Path) -> None:
    """The starting point of the property above is itself valid, in both depth formats."""
    for depth_format in ("png", "npy"):
        folder = write_base(tmp_path / depth_format, 2, depth_format, True)
        obs = read_or_refuse(folder)
        assert isinstance(obs, Observation) and len(obs.frames) == 2


# Writing ---------------------------------------------------------------------------------------


@st.composite
def frames_to_write(draw: st.DrawFn, k: int) -> CameraFrame:
    """A frame that is usually valid; each part is replaced by a bad one now and then."""

    def sometimes(bad: st.SearchStrategy[Any], good: Any) -> Any:
        return draw(bad) if draw(st.integers(0, 19)) == 0 else good

    width = sometimes(st.integers(-1, 0) | st.sampled_from([2.0, True]), draw(st.integers(1, W)))
    height = sometimes(st.integers(-1, 0), draw(st.integers(1, H)))
    size = (int(height), int(width))
    fx, fy, cx, cy = (draw(st.floats(0.5, 1e4)) for _ in range(4))
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    axis = np.array(draw(st.lists(st.floats(-1, 1), min_size=3, max_size=3)))
    axis[2] += 1e-3  # never the zero vector
    q = quat_from_axis_angle(axis, draw(st.floats(-4, 4)))
    t = np.array(draw(st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3)))
    T = Pose.from_arrays(t, q).as_matrix()
    for matrix in (K, T):
        row, col = draw(st.integers(0, len(matrix) - 1)), draw(st.integers(0, len(matrix) - 1))
        matrix[row, col] = sometimes(float_numbers, matrix[row, col])
    rows, cols = sometimes(st.tuples(st.integers(1, H + 1), st.integers(1, W + 1)), size)
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    rgb = rng.integers(0, 256, size=(max(rows, 1), max(cols, 1), 3), dtype=np.uint8)
    rgb = sometimes(st.just(rgb.astype(np.int16)), rgb)
    picks = draw(st.lists(st.integers(0, len(DEPTH_POOL) - 1), min_size=1, max_size=4))
    typical = rng.uniform(0.2, 3.0, size=(max(rows, 1), max(cols, 1)))
    depth = sometimes(st.just(np.resize(DEPTH_POOL[picks], typical.shape)), typical)
    ids = rng.integers(BACKGROUND_ID, 9, size=depth.shape).astype(np.int32)
    ids = sometimes(st.just(ids + 70000) | st.just(ids[:1]) | st.none(), ids)
    view = CameraView(f"camera_{k}", width, height, K, T)
    return CameraFrame(view, rgb, depth, ids)


@st.composite
def observations_to_write(draw: st.DrawFn) -> Observation:
    n = draw(st.integers(1, 2))
    return Observation(tuple(draw(frames_to_write(k)) for k in range(n)))


def assert_reads_back(written: Observation, back: Observation, depth_format: str) -> None:
    assert len(back.frames) == len(written.frames)
    for a, b in zip(written.frames, back.frames, strict=True):
        assert (b.view.width, b.view.height) == (int(a.view.width), int(a.view.height))
        np.testing.assert_allclose(b.view.K, a.view.K, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b.view.T_world_camera, a.view.T_world_camera, rtol=1e-12)
        np.testing.assert_array_equal(b.rgb, a.rgb)  # uint8: exact
        assert_depth_reads_back(np.asarray(a.depth_m, dtype=np.float64), b.depth_m, depth_format)


def assert_depth_reads_back(depth: np.ndarray, back: np.ndarray, depth_format: str) -> None:
    """Readings come back within the format's precision; everything else as 0 (no reading)."""
    if depth_format == "png":
        readable = np.isfinite(depth) & (depth >= 0.0005) & (depth < 65.5)
        # Near the 0.5 mm rounding step and the 65.535 m limit either outcome is right.
        ambiguous = (depth > 0.0004) & (depth < 0.0006) | (depth > 65.5) & (depth < 65.6)
        np.testing.assert_allclose(back[readable], depth[readable], rtol=0, atol=0.5e-3 + 1e-6)
    else:
        readable = np.isfinite(depth) & (depth > 0)
        ambiguous = np.zeros_like(readable)
        np.testing.assert_allclose(back[readable], depth[readable].astype(np.float32), rtol=1e-6)
    assert not np.any(back[~readable & ~ambiguous] > 0)  # no reading (depth is never negative)


@settings(max_examples=150, deadline=None)
@given(obs=observations_to_write(), depth_format=st.sampled_from(["png", "npy"]))
def test_what_write_capture_accepts_reads_back_and_what_it_refuses_leaves_nothing(
    obs: Observation, depth_format: str
) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "cap"
        try:
            write_capture(obs, folder, depth_format)
        except CaptureError as exc:
            assert_capture_error_names_a_path_inside(exc, folder)
            assert not folder.exists()
            event("write: refused")
            return
        event("write: accepted")
        back = read_or_refuse(folder)
        assert isinstance(back, Observation), (
            f"write_capture wrote what read_capture refuses: {back}"
        )
        assert_reads_back(obs, back, depth_format)
