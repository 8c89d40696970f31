"""Tests for capture folders (CONTRACT.md §4): round trips and every class of bad input."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from scl.core.capture import read_capture, write_capture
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
