"""The report's animation: frames rendered during an episode, written as a GIF (issue 22)."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from helpers import obj
from scl.core.scene import SceneSpec
from scl.execution.gt_plan import ground_truth_plan
from scl.sim.episode import execute_plan
from scl.sim.recording import (
    FrameRecorder,
    animation_view,
    frame_duration_ms,
    subsample,
    write_gif,
)
from scl.sim.world import World

WIDTH_PX, HEIGHT_PX = 160, 120
EVERY_S = 0.25


def _two_cubes() -> tuple[SceneSpec, SceneSpec]:
    """(target, initial): two cubes side by side at the origin, from the staging area."""
    target = SceneSpec((obj(0, "cube", (0.0, 0.0, 0.015)), obj(1, "cube", (0.0, 0.05, 0.015))))
    initial = SceneSpec(
        (obj(0, "cube", (-0.05, 0.32, 0.015)), obj(1, "cube", (0.05, 0.32, 0.015))),
        (),
        {"target_ids": [0, 1], "staging_center_xy": [0.0, 0.32]},
    )
    return target, initial


@pytest.fixture(scope="module")
def episodes():
    """The same short oracle episode without and with a recorder: (plain, recorded, recorder)."""
    target, initial = _two_cubes()
    plan = ground_truth_plan(target, initial)
    plain = execute_plan(plan, initial, target)
    recorder = FrameRecorder(
        animation_view(initial.meta["staging_center_xy"], width_px=WIDTH_PX, height_px=HEIGHT_PX),
        every_s=EVERY_S,
    )
    recorded = execute_plan(plan, initial, target, recorder=recorder)
    return plain, recorded, recorder


def test_recording_does_not_change_the_episode(episodes) -> None:
    plain, recorded, _ = episodes
    assert plain.success and recorded.success, (plain.events, recorded.events)
    assert recorded.completion == pytest.approx(plain.completion)
    assert recorded.sim_time_s == pytest.approx(plain.sim_time_s, abs=0.1)
    for a, b in zip(plain.objects, recorded.objects, strict=True):
        assert a.target_object == b.target_object
        gap_m = np.linalg.norm(a.achieved_pose.position_array - b.achieved_pose.position_array)
        assert gap_m < 0.001


def test_frames_are_captured_at_the_requested_period(episodes) -> None:
    _, recorded, recorder = episodes
    assert recorder.sim_time_s >= recorded.sim_time_s  # settling is recorded too
    assert abs(len(recorder.frames) - recorder.sim_time_s / EVERY_S) <= 1
    assert np.allclose(np.diff(recorder.times_s), EVERY_S, atol=1.5 / 240)
    first = recorder.frames[0]
    assert first.shape == (HEIGHT_PX, WIDTH_PX, 3) and first.dtype == np.uint8
    changed = [not np.array_equal(first, f) for f in recorder.frames[1:]]
    assert any(changed), "the arm moves: frames differ"
    assert recorder.render_wall_s > 0


def test_the_gif_decodes_with_every_frame(episodes, tmp_path) -> None:
    _, _, recorder = episodes
    path = tmp_path / "building.gif"
    count = write_gif(recorder.frames, path, fps=12.0)
    assert count == len(recorder.frames)
    assert [p.name for p in tmp_path.iterdir()] == ["building.gif"]  # no temporary file left
    with Image.open(path) as gif:
        assert gif.format == "GIF" and gif.size == (WIDTH_PX, HEIGHT_PX)
        assert count / 2 < gif.n_frames <= count  # Pillow merges identical consecutive frames
        assert _play_time_ms(gif) == count * frame_duration_ms(12.0)  # ... adding durations


def _play_time_ms(gif: Image.Image) -> int:
    """The total duration of an animated GIF (ms), every frame decoded on the way."""
    total_ms = 0
    for k in range(gif.n_frames):
        gif.seek(k)
        gif.convert("RGB").load()
        total_ms += int(gif.info["duration"])
    return total_ms


def test_a_long_recording_is_capped_and_stays_evenly_spaced(tmp_path) -> None:
    world = World()
    try:
        recorder = FrameRecorder(
            animation_view(width_px=32, height_px=24), every_s=0.1, max_frames=8
        )
        for tick in range(1, 3 * 240 + 1):  # 3 s of an empty table
            recorder.maybe_capture(tick / 240, world.client_id)
    finally:
        world.close()
    assert 4 <= len(recorder.frames) < 8
    assert recorder.period_s > 0.1
    assert np.allclose(np.diff(recorder.times_s), recorder.period_s, atol=1.5 / 240)
    assert write_gif(recorder.frames, tmp_path / "a.gif", fps=10.0, max_frames=3) == 3
    with Image.open(tmp_path / "a.gif") as gif:
        assert _play_time_ms(gif) == 3 * 100  # still frames: merged into one, 300 ms long


def test_subsample_keeps_the_ends_and_the_count() -> None:
    frames = [np.full((2, 2, 3), k, dtype=np.uint8) for k in range(10)]
    kept = subsample(frames, 4)
    assert len(kept) == 4 and kept[0][0, 0, 0] == 0 and kept[-1][0, 0, 0] == 9
    assert subsample(frames, 20) == frames


@pytest.mark.parametrize("arms", [1, 2])
def test_the_camera_sees_the_arms_the_build_area_and_the_staging_area(arms) -> None:
    view = animation_view((0.0, 0.34), arms=arms)
    bases = [(-0.5, 0.0, 0.1)] + ([(0.5, 0.0, 0.1)] if arms == 2 else [])
    points_world = np.array([*bases, (0.0, 0.0, 0.0), (0.0, 0.0, 0.12), (0.0, 0.34, 0.0)])
    T_camera_world = np.linalg.inv(view.T_world_camera)
    points_camera = points_world @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
    assert np.all(points_camera[:, 2] > 0.3)
    uv = points_camera @ view.K.T
    uv = uv[:, :2] / uv[:, 2:]
    assert np.all((uv >= 0) & (uv < [view.width, view.height])), uv
