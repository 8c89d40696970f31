"""Tests for the simulated RGB-D rig: real TinyRenderer renders of boxes of known geometry."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data
import pytest

from scl.core.capture import read_capture, write_capture
from scl.core.geometry import quat_to_matrix, yaw_quat
from scl.core.observation import BACKGROUND_ID, CameraFrame, CameraView, Observation
from scl.sim.camera import (
    FAR_M,
    NEAR_M,
    RIG_EYES_WORLD,
    RIG_VFOV_DEG,
    DepthNoise,
    default_rig,
    depth_buffer_to_metric,
    frame_to_points,
    intrinsics_from_fov,
    look_at,
    observation_to_cloud,
    pybullet_projection_matrix,
    pybullet_view_matrix,
    render_frame,
    render_observation,
)

RESOLUTION = 256
HALF_M = 0.015  # half edge of the 0.03 m cube


@dataclasses.dataclass(frozen=True)
class Box:
    """A rendered box: its body id, scene object id (None: not mapped) and pose."""

    body: int
    object_id: int | None
    position_world: np.ndarray
    R_world_box: np.ndarray
    half_extents_m: np.ndarray

    def surface_distance_m(self, points_world: np.ndarray) -> np.ndarray:
        """Unsigned distance (m) from each point to the box surface."""
        local = (
            np.asarray(points_world, dtype=np.float64) - self.position_world
        ) @ self.R_world_box
        q = np.abs(local) - self.half_extents_m
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        inside = np.minimum(q.max(axis=1), 0.0)
        return np.abs(outside + inside)


@dataclasses.dataclass(frozen=True)
class Scene:
    client_id: int
    plane: int
    cubes: tuple[Box, ...]
    unmapped: Box
    body_to_object: dict[int, int]


def _add_box(cid: int, position, yaw_rad: float, half, rgba, object_id) -> Box:
    half = np.asarray(half, dtype=np.float64)
    q = yaw_quat(yaw_rad)
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half.tolist(), physicsClientId=cid)
    vis = p.createVisualShape(
        p.GEOM_BOX, halfExtents=half.tolist(), rgbaColor=rgba, physicsClientId=cid
    )
    body = p.createMultiBody(
        baseMass=0.1,
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=list(position),
        baseOrientation=q.tolist(),
        physicsClientId=cid,
    )
    return Box(body, object_id, np.asarray(position, float), quat_to_matrix(q), half)


@pytest.fixture(scope="module")
def scene() -> Iterator[Scene]:
    cid = p.connect(p.DIRECT)
    try:
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=cid)
        plane = p.loadURDF("plane.urdf", physicsClientId=cid)
        cube_a = _add_box(cid, (0.01, -0.02, HALF_M), 0.4, [HALF_M] * 3, [0.9, 0.2, 0.1, 1], 7)
        cube_b = _add_box(cid, (-0.05, 0.04, HALF_M), -0.2, [HALF_M] * 3, [0.1, 0.3, 0.9, 1], 3)
        # A body that is not a scene object (think: robot part) must render as background.
        other = _add_box(cid, (0.05, 0.06, 0.01), 0.0, [0.01, 0.01, 0.01], [0.2, 0.8, 0.2, 1], None)
        yield Scene(cid, plane, (cube_a, cube_b), other, {cube_a.body: 7, cube_b.body: 3})
    finally:
        p.disconnect(physicsClientId=cid)


@pytest.fixture(scope="module")
def frames(scene: Scene) -> tuple[CameraFrame, ...]:
    return render_observation(
        scene.client_id, default_rig(resolution=RESOLUTION), scene.body_to_object
    ).frames


# ---------------------------------------------------------------------------------------------
# Rig and matrices
# ---------------------------------------------------------------------------------------------


def test_default_rig_matches_reference_cameras() -> None:
    rig = default_rig()
    assert [v.name for v in rig] == ["camera_0", "camera_1", "camera_2"]
    for view, eye in zip(rig, RIG_EYES_WORLD, strict=True):
        assert (view.width, view.height) == (512, 512)
        T = view.T_world_camera
        np.testing.assert_allclose(T[:3, 3], eye, atol=1e-12)
        R = T[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        # Optical axis (camera +z) points from the eye at the origin.
        to_origin = -np.asarray(eye) / np.linalg.norm(eye)
        np.testing.assert_allclose(R[:, 2], to_origin, atol=1e-12)
        # Vertical FOV 70.25°: the top image row is 35.125° above the axis.
        fov = 2 * np.degrees(np.arctan((view.height / 2) / view.K[1, 1]))
        assert fov == pytest.approx(RIG_VFOV_DEG)
        assert view.K[0, 2] == pytest.approx(255.5) and view.K[1, 2] == pytest.approx(255.5)
    # Oblique cameras: image "down" has a world -z component (no roll upside down).
    for view in rig[:2]:
        assert view.T_world_camera[2, 1] < 0
    # Top camera: documented up vector world +x, so image down (camera y) is world -x.
    np.testing.assert_allclose(rig[2].T_world_camera[:3, 1], [-1, 0, 0], atol=1e-12)


def test_rig_resolution_keeps_fov_and_center_shifts_everything() -> None:
    small = default_rig((0.0, 0.0), resolution=128)
    big = default_rig()
    for s, b in zip(small, big, strict=True):
        assert s.width == 128
        assert s.K[0, 0] / s.width == pytest.approx(b.K[0, 0] / b.width)
        np.testing.assert_allclose(s.T_world_camera, b.T_world_camera)
    shifted = default_rig(center_xy=(0.3, -0.4))
    for s, b in zip(shifted, big, strict=True):
        np.testing.assert_allclose(s.T_world_camera[:3, :3], b.T_world_camera[:3, :3], atol=1e-12)
        np.testing.assert_allclose(
            s.T_world_camera[:3, 3] - b.T_world_camera[:3, 3], [0.3, -0.4, 0]
        )
        np.testing.assert_allclose(s.K, b.K)


def test_look_at_rejects_degenerate_up() -> None:
    with pytest.raises(ValueError, match="parallel"):
        look_at([0, 0, 0.3], [0, 0, 0], [0, 0, 1])


def test_pybullet_matrices_agree_with_pybullet_helpers() -> None:
    ups = [(0, 0, 1), (0, 0, 1), (1, 0, 0)]
    for view, eye, up in zip(default_rig(), RIG_EYES_WORLD, ups, strict=True):
        expected = p.computeViewMatrix(eye, [0, 0, 0], up)
        np.testing.assert_allclose(pybullet_view_matrix(view.T_world_camera), expected, atol=1e-6)
    K = intrinsics_from_fov(640, 480, 55.0)
    expected = p.computeProjectionMatrixFOV(55.0, 640 / 480, NEAR_M, FAR_M)
    np.testing.assert_allclose(pybullet_projection_matrix(K, 640, 480), expected, atol=1e-6)


def test_depth_buffer_to_metric_inverts_the_gl_depth_mapping() -> None:
    z_true = np.array([0.01, 0.05, 0.3, 1.0, 2.5])
    d = (FAR_M - FAR_M * NEAR_M / z_true) / (FAR_M - NEAR_M)  # OpenGL window depth in [0, 1]
    np.testing.assert_allclose(depth_buffer_to_metric(d), z_true, rtol=1e-6)
    # Nothing hit (buffer 1.0), or just below it, is "no reading".
    assert depth_buffer_to_metric(np.array([1.0, 0.99995]), NEAR_M, FAR_M).tolist() == [0.0, 0.0]


# ---------------------------------------------------------------------------------------------
# Renders against known geometry
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("camera", [0, 1, 2])
def test_cube_points_lie_on_cube_faces(
    scene: Scene, frames: tuple[CameraFrame, ...], camera: int
) -> None:
    points_world, colors, object_ids = frame_to_points(frames[camera])
    assert points_world.dtype == np.float32 and colors.dtype == np.uint8
    assert object_ids is not None
    for cube in scene.cubes:
        mine = object_ids == cube.object_id
        assert mine.sum() > 100, f"cube {cube.object_id} barely visible from camera {camera}"
        dist = cube.surface_distance_m(points_world[mine])
        assert dist.max() < 1e-3
        # Much tighter on average: a half-pixel misregistration would show here (~0.3 mm).
        assert dist.mean() < 5e-5
        # Every camera sees the top face (local z = +half edge).
        local = (points_world[mine] - cube.position_world) @ cube.R_world_box
        assert np.sum(np.abs(local[:, 2] - HALF_M) < 1e-3) > 20
    # Background points that are not on the unmapped box are on the table top (z = 0).
    background = points_world[object_ids == BACKGROUND_ID]
    off_box = scene.unmapped.surface_distance_m(background) > 1e-3
    assert np.abs(background[off_box, 2]).max() < 1e-3


def test_instance_mask_maps_bodies_to_object_ids(
    scene: Scene, frames: tuple[CameraFrame, ...]
) -> None:
    for frame in frames:
        ids = frame.instance_ids
        assert ids is not None and ids.dtype == np.int32 and ids.shape == frame.depth_m.shape
        assert set(np.unique(ids).tolist()) == {BACKGROUND_ID, 3, 7}
        T_camera_world = np.linalg.inv(frame.view.T_world_camera)
        for box in (*scene.cubes, scene.unmapped):
            top_center = box.position_world + np.array([0, 0, box.half_extents_m[2]])
            cam = T_camera_world[:3, :3] @ top_center + T_camera_world[:3, 3]
            u, v = np.rint((frame.view.K @ cam)[:2] / cam[2]).astype(int)
            expected = BACKGROUND_ID if box.object_id is None else box.object_id
            assert ids[v, u] == expected
        # Pixels that see the table are background.
        points_world, _, object_ids = frame_to_points(frame)
        assert object_ids is not None
        on_table = np.abs(points_world[:, 2]) < 1e-4
        for cube in scene.cubes:  # leave out the cubes' bottom edges, which also touch z = 0
            on_table &= cube.surface_distance_m(points_world) > 1e-3
        assert on_table.sum() > 1000
        assert np.all(object_ids[on_table] == BACKGROUND_ID)


def test_top_camera_depth_is_camera_z_not_ray_length(
    scene: Scene, frames: tuple[CameraFrame, ...]
) -> None:
    top = frames[2]
    assert top.instance_ids is not None
    # The top camera looks straight down from 0.30 m: every table pixel is 0.30 m deep, even in
    # the image corners, where the ray is ~1.4 times longer than that.
    K_inv = np.linalg.inv(top.view.K)
    ray_length = np.linalg.norm(K_inv @ np.array([0.0, 0.0, 1.0]))
    assert ray_length > 1.3
    assert top.depth_m[0, 0] == pytest.approx(0.30, abs=1e-4)
    # All background pixels off the unmapped box are table at 0.30 m.
    points_world, _, ids = frame_to_points(top)
    assert ids is not None and len(ids) == top.depth_m.size  # the plane fills the view
    table = (ids == BACKGROUND_ID) & (scene.unmapped.surface_distance_m(points_world) > 1e-3)
    assert table.sum() > 0.9 * top.depth_m.size
    np.testing.assert_allclose(top.depth_m.reshape(-1)[table], 0.30, atol=1e-4)
    # Cube pixels: the top faces (0.27 m deep) and, near the silhouettes, the side faces.
    cube_depth = top.depth_m[top.instance_ids >= 0]
    assert np.mean(np.abs(cube_depth - (0.30 - 2 * HALF_M)) < 1e-4) > 0.8
    assert cube_depth.min() == pytest.approx(0.30 - 2 * HALF_M, abs=1e-4)
    assert cube_depth.max() <= 0.30


@pytest.mark.parametrize("camera", [0, 1])
def test_oblique_depth_equals_camera_z_of_known_face(
    scene: Scene, frames: tuple[CameraFrame, ...], camera: int
) -> None:
    frame = frames[camera]
    cube = scene.cubes[0]
    T_camera_world = np.linalg.inv(frame.view.T_world_camera)
    # The cube's top face as a plane n·X = c in the camera frame.
    n_cam = T_camera_world[:3, :3] @ np.array([0.0, 0.0, 1.0])
    center_world = cube.position_world + np.array([0.0, 0.0, HALF_M])
    center_cam = T_camera_world[:3, :3] @ center_world + T_camera_world[:3, 3]
    c = n_cam @ center_cam
    u0, v0 = np.rint((frame.view.K @ center_cam)[:2] / center_cam[2]).astype(int)
    K_inv = np.linalg.inv(frame.view.K)
    checked = 0
    for dv in (-1, 0, 1):
        for du in (-1, 0, 1):
            u, v = u0 + du, v0 + dv
            ray = K_inv @ np.array([u, v, 1.0])  # ray with z = 1
            expected_z = c / (n_cam @ ray)
            assert frame.instance_ids[v, u] == cube.object_id
            assert frame.depth_m[v, u] == pytest.approx(expected_z, abs=5e-5)
            checked += 1
    assert checked == 9


def test_non_square_off_center_camera_renders_consistently(scene: Scene) -> None:
    K = intrinsics_from_fov(160, 120, 60.0)
    K[0, 0] *= 1.1
    K[0, 2] += 6.3
    K[1, 2] -= 4.0
    view = CameraView("odd", 160, 120, K, look_at([0.2, -0.1, 0.25], [0.0, 0.0, 0.01], [0, 0, 1]))
    frame = render_frame(scene.client_id, view, scene.body_to_object)
    assert frame.rgb.shape == (120, 160, 3) and frame.depth_m.dtype == np.float32
    points_world, _, ids = frame_to_points(frame)
    for cube in scene.cubes:
        mine = ids == cube.object_id
        assert mine.sum() > 30
        assert cube.surface_distance_m(points_world[mine]).max() < 1e-3


def test_render_frame_rejects_bad_arguments(scene: Scene) -> None:
    view = default_rig(resolution=32)[2]
    with pytest.raises(ValueError, match="renderer"):
        render_frame(scene.client_id, view, {}, renderer="raytracer")
    with pytest.raises(ValueError, match="rng"):
        render_frame(scene.client_id, view, {}, noise=DepthNoise.default())
    with pytest.raises(ValueError, match="not connected"):
        render_frame(scene.client_id + 1000, view, {})


def test_empty_mapping_makes_everything_background(scene: Scene) -> None:
    frame = render_frame(scene.client_id, default_rig(resolution=64)[2], {})
    assert frame.instance_ids is not None
    assert np.all(frame.instance_ids == BACKGROUND_ID)
    assert np.all(frame.depth_m > 0)  # the plane fills the top view


# ---------------------------------------------------------------------------------------------
# Noise
# ---------------------------------------------------------------------------------------------


def test_noise_is_seeded_and_reproducible(scene: Scene) -> None:
    view = default_rig(resolution=RESOLUTION)[0]
    noise = DepthNoise.default()
    a = render_frame(
        scene.client_id, view, scene.body_to_object, noise=noise, rng=np.random.default_rng(5)
    )
    b = render_frame(
        scene.client_id, view, scene.body_to_object, noise=noise, rng=np.random.default_rng(5)
    )
    c = render_frame(
        scene.client_id, view, scene.body_to_object, noise=noise, rng=np.random.default_rng(6)
    )
    np.testing.assert_array_equal(a.depth_m, b.depth_m)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    assert not np.array_equal(a.depth_m, c.depth_m)
    np.testing.assert_array_equal(a.instance_ids, c.instance_ids)  # labels stay ground truth


def test_noise_magnitude_on_a_render(scene: Scene, frames: tuple[CameraFrame, ...]) -> None:
    clean = frames[0]
    noise = DepthNoise.default()
    noisy = render_frame(
        scene.client_id,
        clean.view,
        scene.body_to_object,
        noise=noise,
        rng=np.random.default_rng(0),
    )
    both = (clean.depth_m > 0) & (noisy.depth_m > 0)
    residual = (noisy.depth_m[both] - clean.depth_m[both]) / noise.sigma_m(clean.depth_m[both])
    assert abs(residual.mean()) < 0.02
    assert residual.std() == pytest.approx(1.0, rel=0.03)
    # Near the cubes the noise is sub-millimetre, as for a D4xx at 0.3 m.
    sigma_at_cube = noise.sigma_m(0.32)
    assert 0.5e-3 < sigma_at_cube < 1e-3
    # The cube silhouettes lose a band of pixels (flying-pixel removal).
    edges = noise.edge_mask(clean.depth_m)
    assert edges.sum() > 100
    assert np.all(noisy.depth_m[edges] == 0)
    colour_residual = noisy.rgb.astype(float) - clean.rgb.astype(float)
    assert colour_residual.std() == pytest.approx(noise.rgb_sigma, rel=0.1)


def test_noise_model_statistics_on_a_synthetic_plane() -> None:
    noise = DepthNoise(dropout_fraction=0.02)
    depth = np.full((200, 300), 0.3, dtype=np.float32)
    depth[:, 150:] = 0.6  # one vertical step edge
    out = noise.apply_depth(depth, np.random.default_rng(1))
    assert out.dtype == np.float32
    edges = noise.edge_mask(depth)
    np.testing.assert_array_equal(np.nonzero(edges.any(axis=0))[0], [149, 150])
    near = out[:, :149]
    assert np.std(near[near > 0]) == pytest.approx(noise.sigma_m(0.3), rel=0.05)
    far = out[:, 151:]
    assert np.std(far[far > 0]) == pytest.approx(noise.sigma_m(0.6), rel=0.05)
    dropped_share = np.mean(out[~edges] == 0)
    assert dropped_share == pytest.approx(0.02, abs=0.004)
    # No readings stay no readings.
    assert np.all(noise.apply_depth(np.zeros((8, 8)), np.random.default_rng(0)) == 0)


def test_noise_parameters_are_validated() -> None:
    with pytest.raises(ValueError):
        DepthNoise(sigma_base_m=-1.0)
    with pytest.raises(ValueError):
        DepthNoise(dropout_fraction=1.5)
    off = DepthNoise(0.0, 0.0, 0.0, 0.0, 0.0)
    depth = np.random.default_rng(0).uniform(0.2, 0.4, (16, 16)).astype(np.float32)
    np.testing.assert_array_equal(off.apply_depth(depth, np.random.default_rng(0)), depth)


# ---------------------------------------------------------------------------------------------
# Point clouds
# ---------------------------------------------------------------------------------------------


def test_frame_to_points_synthetic_pinhole() -> None:
    K = np.array([[100.0, 0.0, 1.5], [0.0, 50.0, 0.5], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    depth = np.array([[2.0, 2.0, 0.0, 2.0], [1.0, 1.0, 1.0, 1.0]], dtype=np.float32)
    rgb = np.arange(2 * 4 * 3, dtype=np.uint8).reshape(2, 4, 3)
    frame = CameraFrame(CameraView("s", 4, 2, K, T), rgb, depth, None)
    points_world, colors, ids = frame_to_points(frame)
    assert ids is None and points_world.shape == (7, 3)
    # Pixel (u=3, v=0) at depth 2: x = (3 - 1.5)·2/100, y = (0 - 0.5)·2/50.
    np.testing.assert_allclose(points_world[2], [1.0 + 0.03, 2.0 - 0.02, 5.0], atol=1e-6)
    np.testing.assert_array_equal(colors[2], rgb[0, 3])


def test_observation_to_cloud_drops_table_dedups_and_labels(
    scene: Scene, frames: tuple[CameraFrame, ...]
) -> None:
    obs = Observation(frames)
    classes = {7: 0, 3: 6}
    cloud = observation_to_cloud(obs, classes)
    assert cloud.object_ids is not None and cloud.class_ids is not None
    assert len(cloud) > 1000
    assert cloud.points_world[:, 2].min() >= 0.0015
    for object_id, class_id in classes.items():
        assert np.all(cloud.class_ids[cloud.object_ids == object_id] == class_id)
    assert np.all(cloud.class_ids[cloud.object_ids == BACKGROUND_ID] == -1)
    assert set(np.unique(cloud.object_ids).tolist()) == {BACKGROUND_ID, 3, 7}
    # Duplicated views add no points after de-duplication on the 0.1 mm grid.
    doubled = observation_to_cloud(Observation(frames + frames), classes)
    assert len(doubled) == len(cloud)
    no_dedup = observation_to_cloud(Observation(frames + frames), classes, dedup_voxel_m=None)
    assert len(no_dedup) > 1.9 * len(cloud)
    # Keeping the table gives many more points, all near z = 0.
    with_table = observation_to_cloud(obs, drop_table=False)
    assert with_table.class_ids is None
    assert np.sum(with_table.points_world[:, 2] < 0.0015) > 10 * len(cloud)
    # Workspace box: only the region around cube 7.
    lower, upper = np.array([-0.02, -0.05, -1.0]), np.array([0.04, 0.01, 1.0])
    boxed = observation_to_cloud(obs, classes, workspace_world=(lower, upper))
    assert len(boxed) > 100
    assert np.all((boxed.points_world >= lower) & (boxed.points_world <= upper))
    assert set(np.unique(boxed.object_ids).tolist()) <= {7, BACKGROUND_ID}


def test_observation_to_cloud_without_instance_masks(frames: tuple[CameraFrame, ...]) -> None:
    real = Observation(tuple(dataclasses.replace(f, instance_ids=None) for f in frames))
    cloud = observation_to_cloud(real, {7: 0})
    assert cloud.object_ids is None and cloud.class_ids is None
    assert len(cloud) > 1000
    empty = observation_to_cloud(Observation(()))
    assert len(empty) == 0


def test_opengl_request_on_direct_client_warns(scene: Scene) -> None:
    with pytest.warns(RuntimeWarning, match="TinyRenderer"):
        render_frame(scene.client_id, default_rig(resolution=16)[2], {}, renderer="opengl")


def test_render_capture_round_trip_keeps_geometry(scene: Scene, tmp_path: Path) -> None:
    obs = render_observation(scene.client_id, default_rig(resolution=128), scene.body_to_object)
    back = read_capture(write_capture(obs, tmp_path / "capture"))
    cloud = observation_to_cloud(back)
    assert cloud.object_ids is not None
    for cube in scene.cubes:
        mine = cloud.object_ids == cube.object_id
        assert mine.sum() > 50
        # 1 mm depth quantisation moves points by at most 0.5 mm along their rays.
        assert cube.surface_distance_m(cloud.points_world[mine]).max() < 0.7e-3


def test_analytic_table_matches_a_rasterised_table():
    """World.observe draws the table in closed form; it must equal rendering a real table."""
    from helpers import obj, scene
    from scl.sim.world import World

    with World() as world:
        world.spawn_scene(
            scene(obj(0, "cuboid", [0.01, 0.0, 0.03]), obj(1, "roof", [0.06, 0.02, 0.0085]))
        )
        views = default_rig(resolution=96)
        analytic = world.observe(views)
        cid = world.client_id
        vis = p.createVisualShape(
            p.GEOM_BOX,
            halfExtents=[1, 1, 0.001],
            visualFramePosition=[0, 0, -0.001],
            rgbaColor=[0.78, 0.74, 0.68, 1.0],
            physicsClientId=cid,
        )
        p.createMultiBody(0, -1, vis, physicsClientId=cid)
        for frame, view in zip(analytic.frames, views, strict=True):
            raster = render_frame(cid, view, world.body_to_object())
            assert ((raster.depth_m > 0) == (frame.depth_m > 0)).all()
            np.testing.assert_allclose(frame.depth_m, raster.depth_m, atol=5e-5)
            assert (np.abs(frame.rgb.astype(int) - raster.rgb).max(-1) > 3).mean() < 1e-3
            np.testing.assert_array_equal(frame.instance_ids, raster.instance_ids)
