r"""6-D pose of a segmented object against the known mesh of its class.

The paper aligns a sampled model cloud to each partial object cloud with TEASER++ (not installable
here). This module does the same job with a symmetry-aware multi-hypothesis search followed by a
visibility-aware, trimmed point-to-plane ICP, written in numpy/scipy:

1. **Hypotheses.** Every resting orientation of the class (:mod:`scl.objects.catalog`, all roles)
   × a yaw grid about world z, with duplicates under the class's symmetry group removed (a cube
   needs 3 yaws, a ccuboid 4 × 12). Translation: the segmenter's centre estimate when given, else
   the observed centroid pushed away from the cameras by a third of the object's smallest size.
2. **Coarse ICP** of all hypotheses at once on a small subsample of the points (batched 6×6
   Gauss–Newton steps). Closest model points come from a precomputed 1 mm grid over the object
   frame holding, per cell, the nearest dense surface sample (point + outward normal), so a
   lookup is an array index.
3. **Refinement** of the best few hypotheses on more points, with a shrinking gate.
4. **Scoring**: inlier share of the observed points, minus a penalty for *free-space
   violations* — model points facing a camera that the camera saw *through* (its depth reading
   lies clearly behind the model point) — and for sinking into the table.

Partial views: observed points only constrain the model where they are, matched observed→model,
so missing (self-occluded or neighbour-occluded) surfaces cost nothing; a correspondence whose
model normal faces away from the camera that saw the point is rejected (visibility-aware), and
residuals beyond the gate are trimmed (robust to points of neighbours that bled into the segment).

The point-to-plane step, with world-frame observed points :math:`p_i` (relative to their centroid),
matched model points :math:`q_i` and normals :math:`n_i`, solves

.. math::
    \min_{\omega,\, \tau} \sum_i w_i \big( n_i\cdot(p_i - q_i) - (p_i \times n_i)\cdot\omega
    - n_i\cdot\tau \big)^2 + \lambda \lVert(\omega, \tau)\rVert^2

(the model, not the observation, moves) and left-multiplies the pose by the small motion
:math:`(\exp[\omega]_\times, \tau)` about the centroid.

Poses are reported up to symmetry: the returned orientation is the member of its symmetry class
closest to the identity (:func:`scl.objects.symmetry.canonicalize_orientation`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from scl.core.geometry import Pose, matrix_to_quat, quat_to_matrix
from scl.core.observation import Observation
from scl.objects.catalog import get_class
from scl.objects.symmetry import SYMMETRIES, canonicalize_orientation

# ----------------------------------------------------------------------------------------------
# Model surfaces and closest-point grids
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ModelSurface:
    """A class's dense surface samples in its object frame and a nearest-sample grid.

    ``points_object`` (S, 3) m and ``normals_object`` (S, 3) outward unit normals; the grid has
    origin ``grid_origin`` (3,), pitch ``cell_m`` and shape ``grid_shape``; ``grid_nearest``
    holds, per cell (flattened, C order), the index of the sample nearest to the cell centre.
    ``extent_m``: bounding-box sizes; ``sample_spacing_m``: typical distance between samples.
    """

    class_index: int
    points_object: NDArray[np.float64]
    normals_object: NDArray[np.float64]
    grid_origin: NDArray[np.float64]
    cell_m: float
    grid_shape: tuple[int, int, int]
    grid_nearest: NDArray[np.int32]
    extent_m: NDArray[np.float64]
    sample_spacing_m: float

    def lookup(self, points_object: NDArray[np.float64]) -> NDArray[np.intp]:
        """Index of the (approximately) nearest surface sample of each ``(..., 3)`` point."""
        cell = np.floor((points_object - self.grid_origin) / self.cell_m).astype(np.intp)
        gx, gy, gz = self.grid_shape
        ix = np.clip(cell[..., 0], 0, gx - 1)
        iy = np.clip(cell[..., 1], 0, gy - 1)
        iz = np.clip(cell[..., 2], 0, gz - 1)
        return self.grid_nearest[(ix * gy + iy) * gz + iz]


@lru_cache(maxsize=16)
def model_surface(
    class_index: int, samples: int = 8000, cell_m: float = 0.001, pad_m: float = 0.015
) -> ModelSurface:
    """The (cached) :class:`ModelSurface` of a catalog class; deterministic."""
    cls = get_class(class_index)
    mesh = cls.mesh
    points, faces = trimesh.sample.sample_surface_even(mesh, samples, seed=1234 + class_index)
    if len(points) < samples // 2:  # sample_surface_even may reject many; top up uniformly
        extra, extra_faces = trimesh.sample.sample_surface(
            mesh, samples - len(points), seed=4321 + class_index
        )
        points = np.vstack([points, extra])
        faces = np.concatenate([faces, extra_faces])
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(mesh.face_normals[faces], dtype=np.float64)
    lo, hi = mesh.bounds
    origin = lo - pad_m
    shape = tuple(math.ceil(float(s)) for s in (hi - lo + 2 * pad_m) / cell_m)
    axes = [origin[k] + (np.arange(shape[k]) + 0.5) * cell_m for k in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    _, nearest = cKDTree(points).query(centres)
    spacing = math.sqrt(float(mesh.area) / len(points))
    return ModelSurface(
        class_index,
        points,
        normals,
        origin,
        cell_m,
        (shape[0], shape[1], shape[2]),
        nearest.astype(np.int32),
        hi - lo,
        spacing,
    )


# ----------------------------------------------------------------------------------------------
# Depth views for the free-space check
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DepthView:
    """One camera for visibility checks: ``K`` (3×3), ``T_camera_world`` (4×4), ``depth_m``
    (H, W) float32, 0 = no reading, and the camera centre ``eye_world`` (3,)."""

    K: NDArray[np.float64]
    T_camera_world: NDArray[np.float64]
    depth_m: NDArray[np.float32]
    eye_world: NDArray[np.float64]

    @staticmethod
    def from_observation(obs: Observation) -> tuple[DepthView, ...]:
        out = []
        for f in obs.frames:
            T = np.asarray(f.view.T_world_camera, dtype=np.float64)
            depth = np.nan_to_num(np.asarray(f.depth_m, dtype=np.float32), nan=0.0, posinf=0.0)
            out.append(DepthView(np.asarray(f.view.K, float), np.linalg.inv(T), depth, T[:3, 3]))
        return tuple(out)


def free_space_violation_batch(
    points_world: NDArray[np.float64],
    normals_world: NDArray[np.float64],
    views: tuple[DepthView, ...],
    margin_m: float,
) -> NDArray[np.float64]:
    """Share of violating model points per hypothesis: ``points_world``/``normals_world`` are
    ``(H, S, 3)``; see :func:`free_space_violation`. Hypotheses with nothing checked get 0."""
    h = points_world.shape[0]
    bad = np.zeros(h)
    checked = np.zeros(h)
    for view in views:
        facing = ((view.eye_world - points_world) * normals_world).sum(axis=2) > 0
        R, t = view.T_camera_world[:3, :3], view.T_camera_world[:3, 3]
        pc = points_world @ R.T + t
        z = pc[..., 2]
        ok = facing & (z > 1e-3)
        zs = np.where(ok, z, 1.0)
        u = np.rint(view.K[0, 0] * pc[..., 0] / zs + view.K[0, 2]).astype(np.intp)
        v = np.rint(view.K[1, 1] * pc[..., 1] / zs + view.K[1, 2]).astype(np.intp)
        hh, ww = view.depth_m.shape
        ok &= (u >= 0) & (u < ww) & (v >= 0) & (v < hh)
        d = view.depth_m[np.clip(v, 0, hh - 1), np.clip(u, 0, ww - 1)]
        ok &= d > 0
        checked += ok.sum(axis=1)
        bad += (ok & (d > z + margin_m)).sum(axis=1)
    return np.where(checked > 0, bad / np.maximum(checked, 1), 0.0)


def free_space_violation(
    points_world: NDArray[np.float64],
    normals_world: NDArray[np.float64],
    views: tuple[DepthView, ...],
    margin_m: float,
) -> tuple[int, int]:
    """``(violations, checked)`` over model points facing each camera: a violation is a point
    whose pixel holds a reading more than ``margin_m`` *behind* it (the camera saw through it)."""
    violations = checked = 0
    for view in views:
        facing = np.einsum("ij,ij->i", normals_world, view.eye_world - points_world) > 0
        if not np.any(facing):
            continue
        pc = points_world[facing] @ view.T_camera_world[:3, :3].T + view.T_camera_world[:3, 3]
        z = pc[:, 2]
        ok = z > 1e-3
        u = np.rint(view.K[0, 0] * pc[:, 0] / np.where(ok, z, 1) + view.K[0, 2]).astype(int)
        v = np.rint(view.K[1, 1] * pc[:, 1] / np.where(ok, z, 1) + view.K[1, 2]).astype(int)
        h, w = view.depth_m.shape
        ok &= (u >= 0) & (u < w) & (v >= 0) & (v < h)
        d = np.zeros(len(z))
        d[ok] = view.depth_m[v[ok], u[ok]]
        ok &= d > 0
        checked += int(np.count_nonzero(ok))
        violations += int(np.count_nonzero(ok & (d > z + margin_m)))
    return violations, checked


# ----------------------------------------------------------------------------------------------
# The estimator
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PoseConfig:
    """Knobs of :func:`estimate_pose` (lengths in metres).

    Attributes:
        yaw_steps: yaw grid size per resting orientation (before symmetry de-duplication).
        coarse_points, coarse_iterations: subsample size and ICP steps of the coarse stage.
        refine_top: hypotheses kept for refinement.
        refine_points, refine_iterations: subsample size and ICP steps of the refinement.
        gate_start_m, gate_end_m: correspondence gate, shrinking geometrically over iterations.
        inlier_m: point-to-surface distance counted as an inlier in the score.
        damping: Levenberg damping λ of the normal equations (relative to their trace).
        free_space_margin_m: depth margin of the free-space check.
        free_space_weight: score penalty per unit share of violating model points.
        table_penalty_per_m: score penalty per metre the model sinks below the table.
        free_space_samples: model points used for the free-space check.
        coarse_free_space_samples: the same, when ranking coarse hypotheses.
        seed: seed of the point subsampling.
    """

    yaw_steps: int = 12
    coarse_points: int = 96
    coarse_iterations: int = 10
    refine_top: int = 4
    refine_points: int = 500
    refine_iterations: int = 12
    gate_start_m: float = 0.02
    gate_end_m: float = 0.003
    inlier_m: float = 0.0025
    damping: float = 1e-6
    free_space_margin_m: float = 0.006
    free_space_weight: float = 1.0
    table_penalty_per_m: float = 100.0
    free_space_samples: int = 400
    coarse_free_space_samples: int = 150
    seed: int = 0


@dataclass(frozen=True)
class PoseEstimate:
    """An estimated object pose.

    ``T_world_object`` (4×4) and ``pose`` (canonical member of its symmetry class) place the
    object frame of CONTRACT.md §1 in the world; ``score`` = ``inlier_fraction`` −
    free-space and table penalties (higher is better, ≤ 1); ``rmse_m`` over inliers;
    ``free_space_violation``: share of checked model points the cameras saw through.
    """

    class_index: int
    T_world_object: NDArray[np.float64]
    pose: Pose
    score: float
    inlier_fraction: float
    rmse_m: float
    free_space_violation: float
    hypotheses: int
    details: dict[str, float] = field(default_factory=dict)


def _rot_z(angle: float) -> NDArray[np.float64]:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@lru_cache(maxsize=64)
def initial_rotations(class_index: int, yaw_steps: int) -> NDArray[np.float64]:
    """``(H, 3, 3)`` candidate ``R_world_object``: resting orientations × yaw grid, de-duplicated
    under the class's (finite) symmetry group."""
    cls = get_class(class_index)
    group = SYMMETRIES[cls.name]
    sym_R = quat_to_matrix(group.quaternions)
    kept: list[NDArray[np.float64]] = []
    for rest in cls.resting:
        for k in range(yaw_steps):
            R = _rot_z(2 * math.pi * k / yaw_steps) @ rest.R_rest
            duplicate = False
            for other in kept:
                # R ~ other if other^T R is (close to) a symmetry rotation.
                rel = other.T @ R
                if group.continuous_z:
                    # Only the object z axis matters (up to the flip in the group).
                    if abs(rel[2, 2]) > 0.999:
                        duplicate = True
                        break
                elif np.min(np.abs(sym_R - rel[None]).reshape(len(sym_R), -1).max(axis=1)) < 1e-6:
                    duplicate = True
                    break
            if not duplicate:
                kept.append(R)
    out = np.asarray(kept)
    out.setflags(write=False)
    return out


def _skew_exp(omega: NDArray[np.float64]) -> NDArray[np.float64]:
    """Batched Rodrigues: ``(H, 3)`` rotation vectors → ``(H, 3, 3)`` matrices."""
    theta = np.linalg.norm(omega, axis=1)
    k = omega / np.maximum(theta, 1e-12)[:, None]
    K = np.zeros((len(omega), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    return np.eye(3)[None] + s * K + (1 - c) * (K @ K)


@dataclass
class _Batch:
    """Hypotheses being refined: rotations ``R`` (H, 3, 3) and translations ``t`` (H, 3)."""

    R: NDArray[np.float64]
    t: NDArray[np.float64]


def _correspond(
    surface: ModelSurface, batch: _Batch, points: NDArray[np.float64]
) -> tuple[NDArray, NDArray, NDArray]:
    """Per hypothesis and point: world model point ``q`` (H, M, 3), world normal ``n``, and the
    point in the object frame (H, M, 3)."""
    local = np.matmul(points[None] - batch.t[:, None, :], batch.R)  # R^T (p - t), row form
    idx = surface.lookup(local)
    q_obj = surface.points_object[idx]
    n_obj = surface.normals_object[idx]
    Rt = batch.R.transpose(0, 2, 1)
    q = np.matmul(q_obj, Rt) + batch.t[:, None, :]
    n = np.matmul(n_obj, Rt)
    return q, n, local - q_obj


def _icp(
    surface: ModelSurface,
    batch: _Batch,
    points: NDArray[np.float64],
    view_dirs: NDArray[np.float64],
    iterations: int,
    gate_start_m: float,
    gate_end_m: float,
    damping: float,
) -> _Batch:
    """Batched, trimmed, visibility-aware point-to-plane ICP (in place on ``batch``)."""
    centroid = points.mean(axis=0)
    p = points - centroid
    for it in range(iterations):
        frac = it / max(iterations - 1, 1)
        gate = gate_start_m * (gate_end_m / gate_start_m) ** frac
        q, n, _ = _correspond(surface, batch, points)
        d = points[None] - q
        r = (n * d).sum(axis=2)
        dist = np.sqrt((d * d).sum(axis=2))
        visible = (n * view_dirs[None]).sum(axis=2) > 0.0
        w = (visible & (dist < gate)).astype(np.float64)
        # Huber-like down-weighting of large normal residuals inside the gate.
        scale = max(gate / 3.0, 5e-4)
        w *= 1.0 / np.maximum(1.0, np.abs(r) / scale)
        J = np.concatenate([np.cross(p[None], n), n], axis=2)  # (H, M, 6)
        Jw = J * w[..., None]
        A = np.matmul(Jw.transpose(0, 2, 1), J)
        b = (Jw * r[..., None]).sum(axis=1)
        lam = damping * np.trace(A, axis1=1, axis2=2)[:, None, None] + 1e-12
        A = A + lam * np.eye(6)[None]
        x = np.linalg.solve(A, b[..., None])[..., 0]
        dR = _skew_exp(x[:, :3])
        # Motion about the centroid: p' = dR (p - c) + c + tau.
        batch.R = dR @ batch.R
        batch.t = np.einsum("hij,hj->hi", dR, batch.t - centroid) + centroid + x[:, 3:]
    return batch


def _fit_stats(
    surface: ModelSurface, batch: _Batch, points: NDArray[np.float64], inlier_m: float
) -> tuple[NDArray, NDArray]:
    """Per hypothesis: inlier share and inlier RMS distance (approximate point-to-surface
    distance from the nearest sample's tangent plane, with slack for the sample spacing)."""
    q, n, _ = _correspond(surface, batch, points)
    d = points[None] - q
    r_n = (n * d).sum(axis=2)
    r_t = np.sqrt(np.maximum((d * d).sum(axis=2) - r_n**2, 0.0))
    slack = surface.sample_spacing_m + surface.cell_m
    dist = np.sqrt(r_n**2 + np.maximum(r_t - slack, 0.0) ** 2)
    inl = dist < inlier_m
    frac = inl.mean(axis=1)
    rmse = np.sqrt((np.where(inl, dist**2, 0.0)).sum(axis=1) / np.maximum(inl.sum(axis=1), 1))
    return frac, rmse


def _same_pose(
    R1: NDArray[np.float64],
    t1: NDArray[np.float64],
    R2: NDArray[np.float64],
    t2: NDArray[np.float64],
    class_index: int,
) -> bool:
    """Whether two poses coincide up to the class's symmetry (3 mm, ~6°)."""
    if np.linalg.norm(t1 - t2) > 0.003:
        return False
    group = SYMMETRIES[get_class(class_index).name]
    rel = R1.T @ R2
    if group.continuous_z:
        return abs(rel[2, 2]) > 0.995
    sym_R = _symmetry_matrices(class_index)
    cos_angle = (np.einsum("kij,ij->k", sym_R, rel) - 1.0) / 2.0  # trace(S^T rel) = 1 + 2cos
    return bool(cos_angle.max() > 0.995)


@lru_cache(maxsize=16)
def _symmetry_matrices(class_index: int) -> NDArray[np.float64]:
    return quat_to_matrix(SYMMETRIES[get_class(class_index).name].quaternions)


def _distinct_best(
    batch: _Batch, score: NDArray[np.float64], class_index: int, count: int
) -> NDArray[np.intp]:
    """Indices of the ``count`` best-scoring hypotheses that differ up to symmetry (many
    starting points converge to the same pose; keeping one of each leaves room for the
    runners-up)."""
    kept: list[int] = []
    for k in np.argsort(-score, kind="stable"):
        if all(
            not _same_pose(batch.R[k], batch.t[k], batch.R[j], batch.t[j], class_index)
            for j in kept
        ):
            kept.append(int(k))
            if len(kept) == count:
                break
    return np.asarray(kept, dtype=np.intp)


def estimate_pose(
    points_world: NDArray[np.float64],
    view_dirs_world: NDArray[np.float64],
    class_index: int,
    *,
    views: tuple[DepthView, ...] = (),
    center_hint_world: NDArray[np.float64] | None = None,
    config: PoseConfig | None = None,
    anchored_seeds: bool = False,
) -> PoseEstimate:
    """Estimate the pose of one segmented object (see the module docstring).

    Args:
        points_world: (M, 3) the object's observed points (m, world frame), M ≥ 3.
        view_dirs_world: (M, 3) unit directions from each point towards its camera.
        class_index: catalog class whose mesh is fitted.
        views: depth views for the free-space check (none: no check).
        center_hint_world: optional (3,) estimate of the object-frame origin (e.g. from the
            segmenter's centre offsets); the translation initialisation otherwise.
        config: knobs; ``config.seed`` drives the point subsampling.
        anchored_seeds: also seed translations that put the model's lowest / highest point and
            its two ends along the points' main horizontal axis at the points' extremes — for
            segments that may hold more than one object (a fit should explain one of them
            fully, not straddle both).
    """
    cfg = config or PoseConfig()
    points_world = np.asarray(points_world, dtype=np.float64)
    view_dirs_world = np.asarray(view_dirs_world, dtype=np.float64)
    if points_world.ndim != 2 or points_world.shape[1] != 3 or len(points_world) < 3:
        raise ValueError("estimate_pose needs an (M, 3) array of at least 3 points")
    rng = np.random.default_rng(cfg.seed)
    surface = model_surface(class_index)
    rotations = initial_rotations(class_index, cfg.yaw_steps)
    h = len(rotations)

    def subsample(count: int) -> NDArray[np.intp]:
        if len(points_world) <= count:
            return np.arange(len(points_world))
        return np.sort(rng.choice(len(points_world), size=count, replace=False))

    # Two translations per rotation: (a) the segmenter's centre, or the centroid pushed away
    # from the cameras; (b) the observed centroid matched to the centroid of the model's
    # camera-facing half in that rotation (what a partial view shows of it).
    mean_dir = view_dirs_world.mean(axis=0)
    mean_dir /= max(np.linalg.norm(mean_dir), 1e-12)
    centroid = points_world.mean(axis=0)
    if center_hint_world is not None:
        t_a = np.asarray(center_hint_world, dtype=np.float64).reshape(3)
    else:
        t_a = centroid - mean_dir * (surface.extent_m.min() / 3.0)
    facing = (rotations @ surface.normals_object.T).transpose(0, 2, 1) @ mean_dir > 0.1
    counts = np.maximum(facing.sum(axis=1, keepdims=True), 1)
    vis_obj = (facing[..., None] * surface.points_object[None]).sum(axis=1) / counts
    t_b = centroid - np.einsum("hij,hj->hi", rotations, vis_obj)
    seeds_R = [rotations, rotations]
    seeds_t = [np.repeat(t_a[None], h, axis=0), t_b]
    if anchored_seeds:
        model_w = np.matmul(surface.points_object[None], rotations.transpose(0, 2, 1))  # (H,S,3)
        xy = points_world[:, :2] - centroid[:2]
        _, _, vt = np.linalg.svd(xy, full_matrices=False)
        axis = np.array([vt[0, 0], vt[0, 1], 0.0])
        for direction, sign in (
            (np.array([0.0, 0.0, 1.0]), -1),
            (np.array([0.0, 0.0, 1.0]), 1),
            (axis, -1),
            (axis, 1),
        ):
            proj_obs = points_world @ direction
            proj_mod = model_w @ direction  # (H, S) before translation
            if sign < 0:
                shift = proj_obs.min() - (proj_mod.min(axis=1) + t_b @ direction)
            else:
                shift = proj_obs.max() - (proj_mod.max(axis=1) + t_b @ direction)
            seeds_R.append(rotations)
            seeds_t.append(t_b + shift[:, None] * direction[None])
    batch = _Batch(np.concatenate(seeds_R), np.concatenate(seeds_t))

    # Coarse stage: every hypothesis on a small subsample.
    idx = subsample(cfg.coarse_points)
    _icp(
        surface,
        batch,
        points_world[idx],
        view_dirs_world[idx],
        cfg.coarse_iterations,
        cfg.gate_start_m,
        cfg.gate_end_m * 2.0,
        cfg.damping,
    )
    frac, _ = _fit_stats(surface, batch, points_world[idx], cfg.inlier_m * 1.5)
    coarse_score = frac.copy()
    if views:
        # Free space already matters here: a hypothesis that fits the seen points but puts
        # material where the cameras saw through must not crowd out the right one.
        k = np.linspace(0, len(surface.points_object) - 1, cfg.coarse_free_space_samples)
        k = k.astype(np.intp)
        ms, mn = surface.points_object[k], surface.normals_object[k]
        mw = np.matmul(ms[None], batch.R.transpose(0, 2, 1)) + batch.t[:, None, :]
        nw = np.matmul(mn[None], batch.R.transpose(0, 2, 1))
        viol = free_space_violation_batch(mw, nw, views, cfg.free_space_margin_m)
        coarse_score -= cfg.free_space_weight * viol
    top = _distinct_best(batch, coarse_score, class_index, cfg.refine_top)

    # Refinement of the best few on more points.
    idx = subsample(cfg.refine_points)
    fine = _Batch(batch.R[top].copy(), batch.t[top].copy())
    return _refine_and_score(
        surface,
        fine,
        points_world[idx],
        view_dirs_world[idx],
        views,
        cfg,
        cfg.refine_iterations,
        cfg.gate_start_m / 2.0,
        hypotheses=h,
    )


def _refine_and_score(
    surface: ModelSurface,
    fine: _Batch,
    points: NDArray[np.float64],
    dirs: NDArray[np.float64],
    views: tuple[DepthView, ...],
    cfg: PoseConfig,
    iterations: int,
    gate_start_m: float,
    hypotheses: int,
) -> PoseEstimate:
    """ICP-refine a few hypotheses, score them (inliers − free-space and table penalties) and
    return the best as a :class:`PoseEstimate`."""
    class_index = surface.class_index
    _icp(surface, fine, points, dirs, iterations, gate_start_m, cfg.gate_end_m, cfg.damping)
    frac, rmse = _fit_stats(surface, fine, points, cfg.inlier_m)
    sample_idx = np.linspace(0, len(surface.points_object) - 1, cfg.free_space_samples)
    sample_idx = sample_idx.astype(np.intp)
    ms, mn = surface.points_object[sample_idx], surface.normals_object[sample_idx]
    scores, violations = [], []
    for k in range(len(fine.R)):
        mw = ms @ fine.R[k].T + fine.t[k]
        nw = mn @ fine.R[k].T
        viol = 0.0
        if views:
            bad, checked = free_space_violation(mw, nw, views, cfg.free_space_margin_m)
            viol = bad / checked if checked else 0.0
        sink = max(0.0, -float(mw[:, 2].min()) - 0.002)
        violations.append(viol)
        scores.append(frac[k] - cfg.free_space_weight * viol - cfg.table_penalty_per_m * sink)
    best = int(np.argmax(scores))
    q = matrix_to_quat(fine.R[best])
    shape = get_class(class_index).name
    q_canon = canonicalize_orientation(shape, q, np.array([0.0, 0.0, 0.0, 1.0]))
    pose = Pose.from_arrays(fine.t[best], q_canon)
    return PoseEstimate(
        class_index=class_index,
        T_world_object=pose.as_matrix(),
        pose=pose,
        score=float(scores[best]),
        inlier_fraction=float(frac[best]),
        rmse_m=float(rmse[best]),
        free_space_violation=float(violations[best]),
        hypotheses=hypotheses,
    )


def refine_pose(
    points_world: NDArray[np.float64],
    view_dirs_world: NDArray[np.float64],
    class_index: int,
    T_world_object: NDArray[np.float64],
    *,
    views: tuple[DepthView, ...] = (),
    config: PoseConfig | None = None,
    iterations: int = 8,
) -> PoseEstimate:
    """Refine a known pose on (changed) points: local ICP only, no global search."""
    cfg = config or PoseConfig()
    points_world = np.asarray(points_world, dtype=np.float64)
    if len(points_world) < 3:
        raise ValueError("refine_pose needs at least 3 points")
    points, dirs = _refine_subsample(points_world, view_dirs_world, cfg)
    T = np.asarray(T_world_object, dtype=np.float64)
    batch = _Batch(T[None, :3, :3].copy(), T[None, :3, 3].copy())
    return _refine_and_score(
        model_surface(class_index),
        batch,
        points,
        dirs,
        views,
        cfg,
        iterations,
        cfg.gate_end_m * 2.0,
        hypotheses=1,
    )


def _refine_subsample(
    points_world: NDArray[np.float64], view_dirs_world: NDArray[np.float64], cfg: PoseConfig
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """At most ``cfg.refine_points`` of the points and their view directions (seeded by
    ``cfg.seed``, in their order): what a local refinement fits to."""
    rng = np.random.default_rng(cfg.seed)
    idx = np.arange(len(points_world))
    if len(idx) > cfg.refine_points:
        idx = np.sort(rng.choice(len(idx), size=cfg.refine_points, replace=False))
    points = np.asarray(points_world, dtype=np.float64)[idx]
    return points, np.asarray(view_dirs_world, dtype=np.float64)[idx]


def nudge_from_free_space(
    points_world: NDArray[np.float64],
    view_dirs_world: NDArray[np.float64],
    class_index: int,
    T_world_object: NDArray[np.float64],
    *,
    views: tuple[DepthView, ...],
    config: PoseConfig | None = None,
    steps_m: tuple[float, ...] = (0.001, 0.002, 0.003, 0.004),
    rounds: int = 2,
) -> PoseEstimate:
    """A pose, or the pose moved by a few millimetres along one of the object's own axes,
    whichever scores best (inliers − free-space and table penalties, as the estimator ranks).

    ICP only pulls the model onto the points. A block seen in parts, such as a lying cuboid
    whose middle is hidden by the block standing on it, can slide along its hidden length
    until an end sticks out into space the cameras see as free; the score sees it, ICP does
    not. Each round tries every axis, both ways, every step, around the best so far."""
    cfg = config or PoseConfig()
    surface = model_surface(class_index)
    points, dirs = _refine_subsample(points_world, view_dirs_world, cfg)
    R = np.asarray(T_world_object, dtype=np.float64)[:3, :3]
    t = np.asarray(T_world_object, dtype=np.float64)[:3, 3]
    shifts = np.array([[0.0, 0.0, 0.0]] + [
        sign * step * R[:, axis] for axis in range(3) for sign in (-1.0, 1.0) for step in steps_m
    ])  # fmt: skip
    best = None
    for _ in range(rounds):
        batch = _Batch(np.repeat(R[None], len(shifts), axis=0), t + shifts)
        best = _refine_and_score(
            surface, batch, points, dirs, views, cfg, 0, cfg.gate_end_m, len(shifts)
        )
        if np.allclose(best.T_world_object[:3, 3], t):
            break
        t = best.T_world_object[:3, 3]
    return best


def surface_distance(
    class_index: int,
    T_world_object: NDArray[np.float64],
    points_world: NDArray[np.float64],
    view_dirs_world: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Approximate distance (m) from each point to the posed class mesh; ``inf`` where the
    nearest model surface faces away from the camera that saw the point (it could not have
    been seen there)."""
    surface = model_surface(class_index)
    T = np.asarray(T_world_object, dtype=np.float64)
    batch = _Batch(T[None, :3, :3], T[None, :3, 3])
    q, n, _ = _correspond(surface, batch, np.asarray(points_world, dtype=np.float64))
    d = points_world[None] - q
    r_n = (n * d).sum(axis=2)
    r_t = np.sqrt(np.maximum((d * d).sum(axis=2) - r_n**2, 0.0))
    slack = surface.sample_spacing_m + surface.cell_m
    dist = np.sqrt(r_n**2 + np.maximum(r_t - slack, 0.0) ** 2)[0]
    if view_dirs_world is not None:
        facing = (n[0] * view_dirs_world).sum(axis=1) > -0.2
        dist = np.where(facing, dist, np.inf)
    return dist
