"""Tests for capture folders (CONTRACT.md §4): round trips and every class of bad input."""

from __future__ import annotations

import json
import shutil
import struct
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from scl.core.capture import (
    MAX_MEDIAN_DEPTH_NPY_M,
    MIN_MEDIAN_DEPTH_PNG_MM,
    read_capture,
    write_capture,
)
from scl.core.errors import CaptureError
from scl.core.geometry import Pose, quat_from_axis_angle
from scl.core.observation import BACKGROUND_ID, CameraFrame, CameraView, Observation

W, H = 40, 30


def make_frame(rng: np.random.Generator, k: int, *, instances: bool = True) -> CameraFrame:
    """A synthetic frame with random images and a distinct, rigid camera pose."""
    K = np.array([[50.0 + k, 0.0, 19.5], [0.0, 51.0 + k, 14.25], [0.0, 0.0, 1.0]])
    q = quat_from_axis_angle(rng.normal(size=3), float(rng.uniform(0.1, 3.0)))
    T_world_camera = Pose.from_arrays(rng.uniform(-0.5, 0.5, size=3), q).as_matrix()
    rgb = rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8)
    depth_m = rng.uniform(0.05, 3.0, size=(H, W)).astype(np.float32)
    depth_m[rng.random((H, W)) < 0.1] = 0.0
    instance_ids = None
    if instances:
        instance_ids = rng.choice(np.array([BACKGROUND_ID, 0, 5, 12, 4000]), size=(H, W))
        instance_ids = instance_ids.astype(np.int32)
    view = CameraView(f"camera_{k}", W, H, K, T_world_camera)
    return CameraFrame(view, rgb, depth_m, instance_ids)


def make_obs(n: int = 3, *, seed: int = 0, instances: bool = True) -> Observation:
    rng = np.random.default_rng(seed)
    return Observation(tuple(make_frame(rng, k, instances=instances) for k in range(n)))


def assert_same_views_and_images(a: Observation, b: Observation, depth_atol_m: float) -> None:
    assert len(a.frames) == len(b.frames)
    for fa, fb in zip(a.frames, b.frames, strict=True):
        assert fb.view.name == fa.view.name
        assert (fb.view.width, fb.view.height) == (fa.view.width, fa.view.height)
        np.testing.assert_array_equal(fb.view.K, fa.view.K)
        np.testing.assert_array_equal(fb.view.T_world_camera, fa.view.T_world_camera)
        assert fb.rgb.dtype == np.uint8
        np.testing.assert_array_equal(fb.rgb, fa.rgb)
        assert fb.depth_m.dtype == np.float32
        np.testing.assert_allclose(fb.depth_m, fa.depth_m, atol=depth_atol_m, rtol=0)
        np.testing.assert_array_equal(fb.depth_m == 0, fa.depth_m == 0)


# ---------------------------------------------------------------------------------------------
# Round trips
# ---------------------------------------------------------------------------------------------


def test_round_trip_png_depth(tmp_path: Path) -> None:
    obs = make_obs()
    folder = write_capture(obs, tmp_path / "cap")
    for k in range(3):
        cam = folder / f"camera_{k}"
        assert {p.name for p in cam.iterdir()} == {
            "color.png",
            "depth.png",
            "camera.json",
            "instances.png",
        }
        with Image.open(cam / "depth.png") as depth_png:
            assert depth_png.mode.startswith("I;16")
        with Image.open(cam / "color.png") as color_png:
            assert color_png.mode == "RGB"
        data = json.loads((cam / "camera.json").read_text())
        assert data["width"] == W and data["height"] == H
        assert np.asarray(data["T_world_camera"]).shape == (4, 4)
    back = read_capture(folder)
    assert_same_views_and_images(obs, back, depth_atol_m=0.5e-3 + 1e-6)  # 1 mm quantisation
    for fa, fb in zip(obs.frames, back.frames, strict=True):
        assert fb.instance_ids is not None and fb.instance_ids.dtype == np.int32
        np.testing.assert_array_equal(fb.instance_ids, fa.instance_ids)


def test_round_trip_npy_depth_is_exact(tmp_path: Path) -> None:
    obs = make_obs(2, seed=1)
    folder = write_capture(obs, tmp_path / "cap", depth_format="npy")
    assert (folder / "camera_0" / "depth.npy").exists()
    assert not (folder / "camera_0" / "depth.png").exists()
    back = read_capture(folder)
    assert_same_views_and_images(obs, back, depth_atol_m=0.0)


def test_frames_without_instances_read_back_without(tmp_path: Path) -> None:
    obs = make_obs(2, instances=False)
    back = read_capture(write_capture(obs, tmp_path / "cap"))
    assert all(f.instance_ids is None for f in back.frames)
    back = read_capture(write_capture(make_obs(1), tmp_path / "cap2", write_instances=False))
    assert back.frames[0].instance_ids is None


def test_cameras_are_read_in_numeric_order(tmp_path: Path) -> None:
    obs = make_obs(12, seed=2, instances=False)
    back = read_capture(write_capture(obs, tmp_path / "cap"))
    assert [f.view.name for f in back.frames] == [f"camera_{k}" for k in range(12)]
    for fa, fb in zip(obs.frames, back.frames, strict=True):
        np.testing.assert_array_equal(fa.view.K, fb.view.K)


def test_depth_png_is_millimetres_and_out_of_range_is_no_reading(tmp_path: Path) -> None:
    frame = make_frame(np.random.default_rng(3), 0, instances=False)
    depth = frame.depth_m.copy()
    depth[0, :4] = [0.2994, 70.0, -1.0, np.nan]
    obs = Observation((CameraFrame(frame.view, frame.rgb, depth, None),))
    folder = write_capture(obs, tmp_path / "cap")
    with Image.open(folder / "camera_0" / "depth.png") as image:
        raw = np.array(image)
    assert raw[0, :4].tolist() == [299, 0, 0, 0]
    assert read_capture(folder).frames[0].depth_m[0, 0] == pytest.approx(0.299)


def test_rgba_color_is_accepted(tmp_path: Path) -> None:
    obs = make_obs(1, instances=False)
    folder = write_capture(obs, tmp_path / "cap")
    rgba = np.concatenate([obs.frames[0].rgb, np.full((H, W, 1), 77, np.uint8)], axis=2)
    Image.fromarray(rgba).save(folder / "camera_0" / "color.png")
    np.testing.assert_array_equal(read_capture(folder).frames[0].rgb, obs.frames[0].rgb)


def test_existing_capture_needs_overwrite(tmp_path: Path) -> None:
    folder = write_capture(make_obs(3), tmp_path / "cap")
    (folder / "notes.txt").write_text("keep me")
    with pytest.raises(CaptureError, match="overwrite"):
        write_capture(make_obs(2), folder)
    write_capture(make_obs(2, seed=9), folder, depth_format="npy", overwrite=True)
    back = read_capture(folder)
    assert len(back.frames) == 2  # the stale camera_2 is gone
    assert not (folder / "camera_0" / "depth.png").exists()
    assert (folder / "notes.txt").read_text() == "keep me"


def test_nan_in_depth_npy_is_no_reading_with_a_warning(tmp_path: Path) -> None:
    folder = write_capture(make_obs(1), tmp_path / "cap", depth_format="npy")
    path = folder / "camera_0" / "depth.npy"
    depth = np.load(path)
    depth[0, 0] = np.nan
    depth[1, 1] = np.inf
    np.save(path, depth)
    with pytest.warns(UserWarning, match=r"depth\.npy: 2 NaN/inf"):
        back = read_capture(folder)
    assert back.frames[0].depth_m[0, 0] == 0.0 and back.frames[0].depth_m[1, 1] == 0.0
    assert np.all(np.isfinite(back.frames[0].depth_m))


def test_write_rejects_inconsistent_frames(tmp_path: Path) -> None:
    frame = make_frame(np.random.default_rng(0), 0)
    bad_rgb = CameraFrame(frame.view, frame.rgb[:-1], frame.depth_m, None)
    with pytest.raises(CaptureError, match=r"color\.png"):
        write_capture(Observation((bad_rgb,)), tmp_path / "a")
    big_ids = CameraFrame(frame.view, frame.rgb, frame.depth_m, np.full((H, W), 70000, np.int32))
    with pytest.raises(CaptureError, match=r"instances\.png"):
        write_capture(Observation((big_ids,)), tmp_path / "b")
    with pytest.raises(CaptureError, match="depth format"):
        write_capture(make_obs(1), tmp_path / "c", depth_format="exr")


# ---------------------------------------------------------------------------------------------
# Bad input: each case names the offending file in a one-line CaptureError
# ---------------------------------------------------------------------------------------------


def _edit_json(cam: Path, edit: Callable[[dict], object]) -> None:
    path = cam / "camera.json"
    data = json.loads(path.read_text())
    result = edit(data)
    path.write_text(json.dumps(data if result is None else result))


def _set(key: str, value: object) -> Callable[[dict], None]:
    def edit(data: dict) -> None:
        data[key] = value

    return edit


def _json(key: str, value: object) -> Callable[[Path], None]:
    return lambda cam: _edit_json(cam, _set(key, value))


K_BAD_LAST_ROW = [[50, 0, 20], [0, 50, 15], [0, 1, 1]]
K_NEGATIVE_FOCAL = [[-50, 0, 20], [0, 50, 15], [0, 0, 1]]
T_BAD_LAST_ROW = (np.eye(4) + np.diag([0, 0, 0, 1])).tolist()


def _scale_rotation(data: dict) -> None:
    T = np.asarray(data["T_world_camera"])
    T[:3, :3] *= 1.1
    data["T_world_camera"] = T.tolist()


def _mirror_rotation(data: dict) -> None:
    T = np.asarray(data["T_world_camera"])
    T[:3, 0] *= -1
    data["T_world_camera"] = T.tolist()


def _write_raw_json(text: str) -> Callable[[Path], None]:
    def corrupt(cam: Path) -> None:
        (cam / "camera.json").write_text(text)

    return corrupt


def _json_with_token(token: str) -> Callable[[Path], None]:
    def corrupt(cam: Path) -> None:
        data = json.loads((cam / "camera.json").read_text())
        data["K"][0][0] = "__TOKEN__"
        text = json.dumps(data).replace('"__TOKEN__"', token)
        (cam / "camera.json").write_text(text)

    return corrupt


def _save_image(name: str, array: np.ndarray) -> Callable[[Path], None]:
    def corrupt(cam: Path) -> None:
        Image.fromarray(array).save(cam / name)

    return corrupt


def _save_npy(array: np.ndarray) -> Callable[[Path], None]:
    def corrupt(cam: Path) -> None:
        (cam / "depth.png").unlink()
        np.save(cam / "depth.npy", array)

    return corrupt


def _remove(name: str) -> Callable[[Path], None]:
    return lambda cam: (cam / name).unlink()


def _garbage(name: str) -> Callable[[Path], None]:
    return lambda cam: (cam / name).write_bytes(b"\x89PNG not really a png")


def _both_depths(cam: Path) -> None:
    np.save(cam / "depth.npy", np.zeros((H, W), np.float32))


def _depth_npy_garbage(cam: Path) -> None:
    (cam / "depth.png").unlink()
    (cam / "depth.npy").write_bytes(b"garbage")


def _json_text_edit(old: str, new: str) -> Callable[[Path], None]:
    def corrupt(cam: Path) -> None:
        path = cam / "camera.json"
        path.write_text(path.read_text().replace(old, new, 1))

    return corrupt


def _npy_with_header(header: dict, data: bytes) -> Callable[[Path], None]:
    def corrupt(cam: Path) -> None:
        (cam / "depth.png").unlink()
        with (cam / "depth.npy").open("wb") as stream:
            np.lib.format.write_array_header_1_0(stream, header)
            stream.write(data)

    return corrupt


def _npy_raw_header(text: bytes) -> Callable[[Path], None]:
    def corrupt(cam: Path) -> None:
        (cam / "depth.png").unlink()
        padded = text.ljust(118) + b"\n"
        (cam / "depth.npy").write_bytes(
            b"\x93NUMPY\x01\x00" + struct.pack("<H", len(padded)) + padded
        )

    return corrupt


def _png_claiming_size(width: int, height: int) -> bytes:
    """A PNG signature and IHDR announcing ``width`` x ``height`` RGB, with no pixel data."""

    def chunk(kind: bytes, body: bytes) -> bytes:
        crc = zlib.crc32(kind + body)
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", crc)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IEND", b"")


def _write_bytes(name: str, data: bytes) -> Callable[[Path], None]:
    return lambda cam: (cam / name).write_bytes(data)


def _replace_by_folder(name: str) -> Callable[[Path], None]:
    def corrupt(cam: Path) -> None:
        (cam / name).unlink()
        (cam / name).mkdir()

    return corrupt


def _truncate(name: str, size: int) -> Callable[[Path], None]:
    return lambda cam: (cam / name).write_bytes((cam / name).read_bytes()[:size])


def _scale_depth_png(factor: float) -> Callable[[Path], None]:
    def corrupt(cam: Path) -> None:
        with Image.open(cam / "depth.png") as image:
            raw = np.array(image).astype(np.float64)
        _save_image("depth.png", np.rint(raw * factor).astype(np.uint16))(cam)

    return corrupt


DEPTH_MM = np.full((H, W), 1200.0, np.float32)
NPY_HUGE = {"descr": "<f4", "fortran_order": False, "shape": (10**5, 10**5)}
NPY_SHORT = {"descr": "<f4", "fortran_order": False, "shape": (H, W)}
LONG_WIDTH = '"width": ' + "9" * 5000  # more digits than Python converts to int by default
BOMB = _png_claiming_size(50_000, 50_000)  # past Pillow's decompression-bomb limit
BAD_CASES: list[tuple[str, Callable[[Path], None], str]] = [
    ("missing color", _remove("color.png"), "color.png"),
    ("missing depth", _remove("depth.png"), "depth.png"),
    ("missing camera.json", _remove("camera.json"), "camera.json"),
    ("color size", _save_image("color.png", np.zeros((H, W + 1, 3), np.uint8)), "color.png"),
    ("depth size", _save_image("depth.png", np.zeros((H + 2, W), np.uint16)), "depth.png"),
    ("instances size", _save_image("instances.png", np.zeros((H, 3), np.uint16)), "instances.png"),
    ("json width", _json("width", W + 5), "color.png"),
    ("json width type", _json("width", "40"), "camera.json"),
    ("json height bool", _json("height", True), "camera.json"),
    ("json height zero", _json("height", 0), "camera.json"),
    ("malformed json", _write_raw_json('{"width": 40, "height": '), "camera.json"),
    ("json not object", _write_raw_json("[1, 2, 3]"), "camera.json"),
    ("json missing K", lambda c: _edit_json(c, lambda d: d.pop("K") and None), "camera.json"),
    ("K shape", _json("K", [[1, 0, 0], [0, 1, 0]]), "camera.json"),
    ("K not numbers", _json("K", [["a"] * 3] * 3), "camera.json"),
    ("K last row", _json("K", K_BAD_LAST_ROW), "camera.json"),
    ("K focal", _json("K", K_NEGATIVE_FOCAL), "camera.json"),
    ("T shape", _json("T_world_camera", np.eye(4)[:3].tolist()), "camera.json"),
    ("T not a list", _json("T_world_camera", "identity"), "camera.json"),
    ("T last row", _json("T_world_camera", T_BAD_LAST_ROW), "camera.json"),
    ("K NaN", _json_with_token("NaN"), "camera.json"),
    ("K Infinity", _json_with_token("-Infinity"), "camera.json"),
    ("K overflow", _json_with_token("1e999"), "camera.json"),
    ("T scaled", lambda c: _edit_json(c, _scale_rotation), "camera.json"),
    ("T mirrored", lambda c: _edit_json(c, _mirror_rotation), "camera.json"),
    ("color not image", _garbage("color.png"), "color.png"),
    ("color 16-bit", _save_image("color.png", np.zeros((H, W), np.uint16)), "color.png"),
    ("depth 8-bit", _save_image("depth.png", np.zeros((H, W), np.uint8)), "depth.png"),
    ("depth rgb", _save_image("depth.png", np.zeros((H, W, 3), np.uint8)), "depth.png"),
    ("instances not image", _garbage("instances.png"), "instances.png"),
    ("both depths", _both_depths, "camera_0"),
    ("npy garbage", _depth_npy_garbage, "depth.npy"),
    ("npy int", _save_npy(np.zeros((H, W), np.int32)), "depth.npy"),
    ("npy 3-D", _save_npy(np.zeros((H, W, 1), np.float32)), "depth.npy"),
    ("npy size", _save_npy(np.zeros((H, W - 1), np.float32)), "depth.npy"),
    ("npy negative", _save_npy(-np.ones((H, W), np.float32)), "depth.npy"),
    ("npy object", _save_npy(np.array([[object()]] * H, dtype=object)), "depth.npy"),
    ("npy -inf", _save_npy(np.where(DEPTH_MM > 0, -np.inf, 0).astype(np.float32)), "depth.npy"),
    ("npy millimetres", _save_npy(DEPTH_MM), "depth.npy"),
    ("npy huge header shape", _npy_with_header(NPY_HUGE, b""), "depth.npy"),
    ("npy truncated data", _npy_with_header(NPY_SHORT, b"\0" * 8), "depth.npy"),
    ("npy header garbage", _npy_raw_header(b"{'descr': '<f4', 'shape': (1,"), "depth.npy"),
    ("npy header not a dict", _npy_raw_header(b"[[[[[["), "depth.npy"),
    ("depth png metres", _scale_depth_png(0.001), "depth.png"),
    ("json huge integer", _json_text_edit(f'"width": {W}', LONG_WIDTH), "camera.json"),
    ("json nested deep", _write_raw_json("[" * 100_000 + "]" * 100_000), "camera.json"),
    ("json bad utf-8", _write_bytes("camera.json", b'{"width": "\xff"}'), "camera.json"),
    ("K integer overflow", _json_with_token("1" + "0" * 400), "camera.json"),
    ("T huge entries", _json("T_world_camera", [[1e308] * 4] * 3 + [[0, 0, 0, 1]]), "camera.json"),
    ("camera.json folder", _replace_by_folder("camera.json"), "camera.json"),
    ("color decompression bomb", _write_bytes("color.png", BOMB), "color.png"),
    ("color truncated", _truncate("color.png", 60), "color.png"),
    ("depth png truncated", _truncate("depth.png", 70), "depth.png"),
    ("color corrupt tiff", _write_bytes("color.png", b"II*\x00\x00\x00\x00\x01"), "color.png"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("corrupt", "file_name"),
    [pytest.param(c, f, id=name) for name, c, f in BAD_CASES],
)
def test_bad_camera_folder_raises_capture_error_naming_the_file(
    tmp_path: Path, corrupt: Callable[[Path], None], file_name: str
) -> None:
    folder = write_capture(make_obs(2), tmp_path / "cap")
    cam = folder / "camera_0"
    corrupt(cam)
    with pytest.raises(CaptureError) as info:
        read_capture(folder)
    message = str(info.value)
    assert "\n" not in message
    expected = cam if file_name == "camera_0" else cam / file_name
    assert message.startswith(f"{expected}:"), message


def test_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(CaptureError, match="does not exist") as info:
        read_capture(tmp_path / "nope")
    assert str(tmp_path / "nope") in str(info.value)


def test_folder_is_a_file(tmp_path: Path) -> None:
    path = tmp_path / "file.txt"
    path.write_text("x")
    with pytest.raises(CaptureError, match="not a folder") as info:
        read_capture(path)
    assert str(path) in str(info.value)


def test_no_camera_subfolders(tmp_path: Path) -> None:
    (tmp_path / "cap" / "cameras").mkdir(parents=True)
    (tmp_path / "cap" / "camera_0.txt").write_text("not a folder")
    with pytest.raises(CaptureError, match="no camera_") as info:
        read_capture(tmp_path / "cap")
    assert str(tmp_path / "cap") in str(info.value)


def test_error_in_a_later_camera_names_that_camera(tmp_path: Path) -> None:
    folder = write_capture(make_obs(3), tmp_path / "cap")
    shutil.rmtree(folder / "camera_2")
    (folder / "camera_2").mkdir()
    with pytest.raises(CaptureError) as info:
        read_capture(folder)
    assert str(folder / "camera_2" / "camera.json") in str(info.value)


# ---------------------------------------------------------------------------------------------
# Camera numbering: a gap, a repeat or another suffix is refused, never read as fewer cameras
# ---------------------------------------------------------------------------------------------


def test_a_deleted_camera_folder_is_refused_naming_the_missing_camera(tmp_path: Path) -> None:
    folder = write_capture(make_obs(3, instances=False), tmp_path / "cap")
    shutil.rmtree(folder / "camera_1")
    with pytest.raises(CaptureError) as info:
        read_capture(folder)
    assert str(info.value) == (
        f"{folder}: camera_1 is missing (cameras must be numbered 0..N-1 without gaps; "
        "found camera_0, camera_2)"
    )


def test_numbering_must_start_at_zero(tmp_path: Path) -> None:
    folder = write_capture(make_obs(2, instances=False), tmp_path / "cap")
    (folder / "camera_0").rename(folder / "camera_2")
    with pytest.raises(CaptureError, match=r": camera_0 is missing .*found camera_1, camera_2\)$"):
        read_capture(folder)


def test_several_missing_cameras_are_listed_and_long_listings_shortened(tmp_path: Path) -> None:
    folder = write_capture(make_obs(12, instances=False), tmp_path / "cap")
    shutil.rmtree(folder / "camera_3")
    shutil.rmtree(folder / "camera_5")
    with pytest.raises(CaptureError) as info:
        read_capture(folder)
    message = str(info.value)
    assert message.startswith(f"{folder}: camera_3, camera_5 are missing (cameras must be")
    assert message.endswith(
        "found camera_0, camera_1, camera_2, camera_4, camera_6, camera_7, camera_8, camera_9, "
        "... (10 in all))"
    )
    assert "\n" not in message


def test_camera_1_beside_camera_01_is_refused(tmp_path: Path) -> None:
    folder = write_capture(make_obs(2, instances=False), tmp_path / "cap")
    shutil.copytree(folder / "camera_1", folder / "camera_01")
    with pytest.raises(CaptureError) as info:
        read_capture(folder)
    assert str(info.value) == f"{folder}: camera_01 and camera_1 are both camera 1; keep one"


def test_zero_padded_camera_numbers_are_read_in_order(tmp_path: Path) -> None:
    obs = make_obs(3, instances=False)
    folder = write_capture(obs, tmp_path / "cap")
    for k in range(3):
        (folder / f"camera_{k}").rename(folder / f"camera_{k:02d}")
    back = read_capture(folder)
    assert [f.view.name for f in back.frames] == ["camera_00", "camera_01", "camera_02"]
    for fa, fb in zip(obs.frames, back.frames, strict=True):
        np.testing.assert_allclose(fb.view.K, fa.view.K, rtol=1e-12)


@pytest.mark.parametrize(
    "name", ["camera_left", "camera_1.bak", "camera_", "camera_-1", "camera_²", "camera_١"]
)
def test_a_camera_folder_without_a_number_is_refused(tmp_path: Path, name: str) -> None:
    folder = write_capture(make_obs(2, instances=False), tmp_path / "cap")
    shutil.copytree(folder / "camera_1", folder / name)
    with pytest.raises(CaptureError) as info:
        read_capture(folder)
    assert str(info.value) == (
        f"{folder / name}: not a camera folder name (expected camera_<k>, k = 0, 1, 2, ... "
        "in digits)"
    )


def test_files_named_camera_something_are_ignored(tmp_path: Path) -> None:
    folder = write_capture(make_obs(2, instances=False), tmp_path / "cap")
    (folder / "camera_2").write_text("a file, not a camera folder")
    (folder / "camera_notes.txt").write_text("notes")
    assert len(read_capture(folder).frames) == 2


# ---------------------------------------------------------------------------------------------
# Depth units: millimetres in depth.npy and metres in depth.png are refused; tabletop depths pass
# ---------------------------------------------------------------------------------------------


def obs_with_depth(depth_m: np.ndarray) -> Observation:
    frame = make_frame(np.random.default_rng(4), 0, instances=False)
    return Observation((CameraFrame(frame.view, frame.rgb, depth_m.astype(np.float32), None),))


def test_depth_npy_in_millimetres_is_refused(tmp_path: Path) -> None:
    folder = write_capture(obs_with_depth(np.full((H, W), 1.2)), tmp_path / "cap", "npy")
    path = folder / "camera_0" / "depth.npy"
    np.save(path, np.load(path) * 1000)
    with pytest.raises(CaptureError) as info:
        read_capture(folder)
    assert str(info.value) == (
        f"{path}: median valid depth is 1200 m (over 20 m), which looks like millimetres; "
        "expected metres (divide by 1000)"
    )


def test_depth_png_in_metres_is_refused(tmp_path: Path) -> None:
    folder = write_capture(obs_with_depth(np.full((H, W), 1.2)), tmp_path / "cap")
    path = folder / "camera_0" / "depth.png"
    Image.fromarray(np.full((H, W), 1, np.uint16)).save(path)  # 1.2 m written as the integer 1
    with pytest.raises(CaptureError) as info:
        read_capture(folder)
    assert str(info.value) == (
        f"{path}: median valid reading is 1 (under 20 mm), which looks like metres; "
        "expected millimetres (multiply by 1000)"
    )


def tabletop_depth(near_m: float, far_m: float, holes: float = 0.5) -> np.ndarray:
    """Depth between ``near_m`` and ``far_m`` with a fraction ``holes`` of no-reading pixels."""
    rng = np.random.default_rng(5)
    depth = rng.uniform(near_m, far_m, size=(H, W))
    depth[rng.random((H, W)) < holes] = 0.0
    return depth


@pytest.mark.parametrize("depth_format", ["png", "npy"])
@pytest.mark.parametrize(
    "depth_m",
    [
        np.full((H, W), 0.1),  # the nearest tabletop camera
        np.full((H, W), 5.0),  # the farthest
        tabletop_depth(0.1, 5.0),
        tabletop_depth(0.1, 0.12, holes=0.95),  # few readings, all near
        tabletop_depth(4.5, 5.0, holes=0.95),  # few readings, all far
        np.zeros((H, W)),  # no reading at all
    ],
    ids=["0.1m", "5m", "0.1-5m", "few near", "few far", "none"],
)
def test_unit_checks_do_not_fire_on_tabletop_depths(
    tmp_path: Path, depth_format: str, depth_m: np.ndarray
) -> None:
    back = read_capture(write_capture(obs_with_depth(depth_m), tmp_path / "cap", depth_format))
    np.testing.assert_allclose(back.frames[0].depth_m, depth_m, rtol=0, atol=0.5e-3 + 1e-6)


def test_unit_thresholds_lie_between_metres_and_millimetres_with_margin() -> None:
    """Millimetres of the nearest camera stay 5x above the npy limit; metres 4x below it."""
    assert 5.0 * 4 <= MAX_MEDIAN_DEPTH_NPY_M <= 0.1 * 1000 / 5
    assert 5.0 * 4 <= MIN_MEDIAN_DEPTH_PNG_MM <= 0.1 * 1000 / 5


@pytest.mark.parametrize(
    ("depth_format", "depth_m", "refused"),
    [
        ("npy", MAX_MEDIAN_DEPTH_NPY_M * 0.99, False),
        ("npy", MAX_MEDIAN_DEPTH_NPY_M * 1.01, True),
        ("png", MIN_MEDIAN_DEPTH_PNG_MM / 1000, False),
        ("png", (MIN_MEDIAN_DEPTH_PNG_MM - 1) / 1000, True),
    ],
)
def test_unit_thresholds_at_the_boundary(
    tmp_path: Path, depth_format: str, depth_m: float, refused: bool
) -> None:
    obs = obs_with_depth(np.full((H, W), depth_m))
    folder = tmp_path / "cap"
    if refused:  # the writer refuses it too, with the reader's message
        with pytest.raises(CaptureError, match="looks like"):
            write_capture(obs, folder, depth_format)
    else:
        read_capture(write_capture(obs, folder, depth_format))


def test_warning_about_nan_depth_points_at_the_caller(tmp_path: Path) -> None:
    depth = np.full((H, W), 1.0)
    depth[0, 0] = np.nan
    folder = write_capture(obs_with_depth(depth), tmp_path / "cap", "npy")
    with pytest.warns(UserWarning, match="1 NaN/inf") as record:
        read_capture(folder)
    assert record[0].filename == __file__


# ---------------------------------------------------------------------------------------------
# The writer refuses, before writing anything, what the reader would refuse
# ---------------------------------------------------------------------------------------------


def with_view(frame: CameraFrame, **changes: object) -> CameraFrame:
    view = frame.view
    fields = {"name": view.name, "width": view.width, "height": view.height, "K": view.K}
    fields["T_world_camera"] = view.T_world_camera
    fields.update(changes)
    return CameraFrame(CameraView(**fields), frame.rgb, frame.depth_m, frame.instance_ids)


def with_depth(frame: CameraFrame, depth_m: np.ndarray) -> CameraFrame:
    return CameraFrame(frame.view, frame.rgb, depth_m, frame.instance_ids)


def test_writer_refuses_a_non_finite_camera_pose_and_writes_nothing(tmp_path: Path) -> None:
    """What ``scl render --center nan 0`` produced: a NaN in T_world_camera's translation."""
    good = make_frame(np.random.default_rng(0), 0)
    T = good.view.T_world_camera.copy()
    T[0, 3] = np.nan
    folder = tmp_path / "cap"
    with pytest.raises(CaptureError) as info:
        write_capture(Observation((good, with_view(good, T_world_camera=T))), folder)
    assert str(info.value) == (
        f"{folder}/camera_1/camera.json: field 'T_world_camera' holds non-finite numbers "
        "(NaN, infinity or beyond the float range); nothing was written"
    )
    assert not folder.exists()  # not even the good camera_0


def _bad_K_last_row(frame: CameraFrame) -> CameraFrame:
    return with_view(frame, K=np.asarray(K_BAD_LAST_ROW, float))


def _zero_focal(frame: CameraFrame) -> CameraFrame:
    K = frame.view.K.copy()
    K[1, 1] = 0.0
    return with_view(frame, K=K)


def _scaled_rotation(frame: CameraFrame) -> CameraFrame:
    T = frame.view.T_world_camera.copy()
    T[:3, :3] *= 1.001
    return with_view(frame, T_world_camera=T)


WRITER_CASES: list[tuple[str, Callable[[CameraFrame], CameraFrame], str, str]] = [
    ("K last row", _bad_K_last_row, "camera.json", "npy"),
    ("K zero focal", _zero_focal, "camera.json", "png"),
    ("K infinite", lambda f: with_view(f, K=f.view.K + np.inf), "camera.json", "png"),
    ("K 2x3", lambda f: with_view(f, K=f.view.K[:2]), "camera.json", "png"),
    ("K text", lambda f: with_view(f, K="eye"), "camera.json", "png"),
    ("T not rigid", _scaled_rotation, "camera.json", "png"),
    ("width float", lambda f: with_view(f, width=float(W)), "camera.json", "png"),
    ("height zero", lambda f: with_view(f, height=0), "camera.json", "png"),
    ("width vs rgb", lambda f: with_view(f, width=W + 1), "color.png", "png"),
    ("depth size", lambda f: with_depth(f, f.depth_m[:, :-1]), "depth.png", "png"),
    ("depth 1-D", lambda f: with_depth(f, f.depth_m.ravel()), "depth.npy", "npy"),
    ("depth text", lambda f: with_depth(f, np.full((H, W), "x")), "depth.npy", "npy"),
    ("depth mm npy", lambda f: with_depth(f, f.depth_m * 1000), "depth.npy", "npy"),
    ("depth negative npy", lambda f: with_depth(f, -f.depth_m), "depth.npy", "npy"),
    ("depth metres/1000 png", lambda f: with_depth(f, f.depth_m / 1000), "depth.png", "png"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("change", "file_name", "depth_format"),
    [pytest.param(c, f, d, id=name) for name, c, f, d in WRITER_CASES],
)
def test_writer_applies_the_reader_rules_before_writing(
    tmp_path: Path, change: Callable[[CameraFrame], CameraFrame], file_name: str, depth_format: str
) -> None:
    good = make_frame(np.random.default_rng(0), 0)
    folder = tmp_path / "cap"
    with pytest.raises(CaptureError) as info:
        write_capture(Observation((good, change(good))), folder, depth_format)
    message = str(info.value)
    assert message.startswith(f"{folder / 'camera_1' / file_name}: "), message
    assert message.endswith("; nothing was written") and "\n" not in message
    assert not folder.exists()


def test_refused_overwrite_keeps_the_existing_capture(tmp_path: Path) -> None:
    folder = write_capture(make_obs(3), tmp_path / "cap")
    frame = make_frame(np.random.default_rng(1), 0)
    bad = with_view(frame, K=frame.view.K * np.nan)
    with pytest.raises(CaptureError, match="nothing was written"):
        write_capture(Observation((bad,)), folder, overwrite=True)
    assert len(read_capture(folder).frames) == 3


def test_writer_refuses_an_empty_observation(tmp_path: Path) -> None:
    with pytest.raises(CaptureError, match="no frames; nothing was written"):
        write_capture(Observation(()), tmp_path / "cap")
    assert not (tmp_path / "cap").exists()


def test_writer_accepts_numpy_integer_sizes(tmp_path: Path) -> None:
    frame = make_frame(np.random.default_rng(2), 0)
    obs = Observation((with_view(frame, width=np.int64(W), height=np.int32(H)),))
    back = read_capture(write_capture(obs, tmp_path / "cap"))
    assert (back.frames[0].view.width, back.frames[0].view.height) == (W, H)
