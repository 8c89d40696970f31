"""What holds a block up, judged with vertical rays against the known meshes at believed poses.

The model-free planners need the two questions a robot can answer without a learned graph:

* *would this block stand at its target pose, given what is already there?* (the classical
  baselines' "ray checks on the target location", :func:`stands`), and
* *which blocks does this one rest on?* (the ``geometric`` planner's graph,
  :func:`resting_on`).

Both come from the same test (:func:`support_rays`): a grid of vertical lines over the block's
footprint (``spacing_m`` apart, in the world xy plane) is cut with the block's own mesh at its
pose, which gives the block's underside along each line; each line is then followed down from
there. Where another block's surface (or the table, z = 0) lies within ``gap_m`` below the
underside, or at most ``overlap_m`` above it (estimated poses interpenetrate by millimetres),
that line is *supported* by that block. A block stands when the vertical line through its
centre of mass passes through the convex hull of its supported lines, at least ``margin_m``
inside it: one support under a bridge leaves the centre of mass over nothing.

Everything here is the robot's own knowledge: the catalog's meshes and the poses it believes
(perceived target poses; a placed block where it was put). Nothing reads a scene file.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError

from scl.core.geometry import Pose

__all__ = [
    "TABLE",
    "BlockBelief",
    "RayConfig",
    "SupportRays",
    "resting_on",
    "stands",
    "support_rays",
]

TABLE = -1
"""The support id of the table (z = 0)."""


@dataclass(frozen=True)
class RayConfig:
    """Tolerances of the ray test.

    Attributes:
        spacing_m: Distance between the vertical lines over a footprint.
        gap_m: How far below a block's underside a surface still holds it (estimated poses of
            stacked blocks leave gaps of a few millimetres).
        overlap_m: How far above the underside a surface may reach (estimates interpenetrate).
        margin_m: How far inside the support polygon the centre of mass must lie.
        min_lines: Fewest supported lines for a support to count (a single grazing line is
            noise).
        min_share: Smallest share of the block's lines a support must hold for
            :func:`resting_on`.
    """

    spacing_m: float = 0.003
    gap_m: float = 0.004
    overlap_m: float = 0.004
    margin_m: float = 0.001
    min_lines: int = 2
    min_share: float = 0.03


@dataclass(frozen=True)
class BlockBelief:
    """A block as the robot believes it: its catalog class and pose."""

    class_index: int
    pose: Pose


@dataclass(frozen=True)
class SupportRays:
    """The ray test of one block against the others.

    Attributes:
        xy_m: ``(L, 2)`` the lines' world xy.
        underside_z_m: ``(L,)`` where each line leaves the block downwards.
        support: ``(L,)`` the id holding each line up (:data:`TABLE` for the table), or
            ``None`` where nothing is within the tolerances.
        com_xy_m: ``(2,)`` the block's centre of mass in world xy.
    """

    xy_m: NDArray[np.float64]
    underside_z_m: NDArray[np.float64]
    support: tuple[int | None, ...]
    com_xy_m: NDArray[np.float64]

    def lines_on(self, oid: int) -> int:
        """How many lines ``oid`` holds up."""
        return sum(s == oid for s in self.support)


@cache
def _mesh_arrays(class_index: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    from scl.objects.catalog import get_class

    mesh = get_class(class_index).mesh
    return np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)


@cache
def _center_of_mass(class_index: int) -> NDArray[np.float64]:
    from scl.objects.catalog import get_class

    return get_class(class_index).center_of_mass


def _triangles(block: BlockBelief) -> NDArray[np.float64]:
    vertices, faces = _mesh_arrays(block.class_index)
    return block.pose.transform_points(vertices)[faces]


def vertical_hits(triangles: NDArray[np.float64], xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(L, T)`` the height at which the vertical line through each ``xy`` meets each triangle
    (NaN where it misses it; triangles seen edge-on from above are skipped)."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    e1, e2 = (b - a)[:, :2], (c - a)[:, :2]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    d = xy[:, None, :] - a[None, :, :2]
    u = (d[..., 0] * e2[:, 1] - d[..., 1] * e2[:, 0]) / det
    v = (e1[:, 0] * d[..., 1] - e1[:, 1] * d[..., 0]) / det
    eps = 1e-9
    inside = ok & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps)
    z = a[:, 2] + u * (b[:, 2] - a[:, 2]) + v * (c[:, 2] - a[:, 2])
    return np.where(inside, z, np.nan)


def support_rays(
    oid: int,
    blocks: Mapping[int, BlockBelief],
    present: set[int] | frozenset[int] | None = None,
    config: RayConfig | None = None,
) -> SupportRays:
    """The ray test of block ``oid`` of ``blocks`` against the blocks in ``present`` (default:
    all others) and the table (see the module docstring)."""
    cfg = config or RayConfig()
    block = blocks[oid]
    own = _triangles(block)
    lo, hi = own[..., :2].reshape(-1, 2).min(0), own[..., :2].reshape(-1, 2).max(0)
    nx = max(1, int(np.ceil((hi[0] - lo[0]) / cfg.spacing_m)))
    ny = max(1, int(np.ceil((hi[1] - lo[1]) / cfg.spacing_m)))
    # line centres of an nx × ny grid over the footprint's bounding box
    gx = lo[0] + (np.arange(nx) + 0.5) * (hi[0] - lo[0]) / nx
    gy = lo[1] + (np.arange(ny) + 0.5) * (hi[1] - lo[1]) / ny
    xy = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
    own_z = vertical_hits(own, xy)
    through = ~np.all(np.isnan(own_z), axis=1)
    xy, own_z = xy[through], own_z[through]
    underside = np.nanmin(own_z, axis=1)
    others = sorted(o for o in (present if present is not None else blocks) if o != oid)
    best_z = np.full(len(xy), -np.inf)
    best: list[int | None] = [None] * len(xy)
    table = underside <= cfg.gap_m
    for k in np.flatnonzero(table):
        best_z[k], best[k] = 0.0, TABLE
    for other in others:
        tri = _triangles(blocks[other])
        flat = tri[..., :2].reshape(-1, 2)
        if np.any(flat.min(0) > hi) or np.any(flat.max(0) < lo):
            continue  # footprints apart
        z = vertical_hits(tri, xy)
        window = (z >= (underside - cfg.gap_m)[:, None]) & (
            z <= (underside + cfg.overlap_m)[:, None]
        )
        top = np.where(window, z, -np.inf).max(axis=1)
        for k in np.flatnonzero(top > best_z):
            best_z[k], best[k] = float(top[k]), other
    com = block.pose.transform_points(_center_of_mass(block.class_index)[None])[0]
    return SupportRays(xy, underside, tuple(best), com[:2].copy())


def _inside_hull(points: NDArray[np.float64], q: NDArray[np.float64], margin: float) -> bool:
    """Whether ``q`` lies at least ``margin`` inside the convex hull of ``points`` (2-D)."""
    if len(points) < 3:
        return False
    try:
        hull = ConvexHull(points)
    except QhullError:  # collinear lines: a knife edge
        return False
    # equations: n·x + d <= 0 inside, n unit
    return bool(np.all(hull.equations[:, :2] @ q + hull.equations[:, 2] <= -margin))


def stands(
    oid: int,
    blocks: Mapping[int, BlockBelief],
    present: set[int] | frozenset[int],
    config: RayConfig | None = None,
) -> bool:
    """Whether block ``oid`` would stand at its pose with only the blocks of ``present`` (and
    the table) there: its centre of mass over the hull of its supported lines, counting only
    supports that hold at least ``min_lines`` lines."""
    cfg = config or RayConfig()
    rays = support_rays(oid, blocks, present, cfg)
    counted = {s for s in set(rays.support) if s is not None and rays.lines_on(s) >= cfg.min_lines}
    held = np.array([s in counted for s in rays.support], dtype=bool)
    return _inside_hull(rays.xy_m[held], rays.com_xy_m, cfg.margin_m)


def resting_on(
    blocks: Mapping[int, BlockBelief], config: RayConfig | None = None
) -> dict[int, tuple[int, ...]]:
    """For every block, the blocks it rests on (the table is not named): those holding at least
    ``min_lines`` of its lines and ``min_share`` of them, with every block present."""
    cfg = config or RayConfig()
    out: dict[int, tuple[int, ...]] = {}
    for oid in sorted(blocks):
        rays = support_rays(oid, blocks, None, cfg)
        lines = max(1, len(rays.support))
        below = {
            s
            for s in set(rays.support)
            if s is not None
            and s != TABLE
            and rays.lines_on(s) >= cfg.min_lines
            and rays.lines_on(s) / lines >= cfg.min_share
        }
        out[oid] = tuple(sorted(below))
    return out
