"""Where a suction cup can seal on each catalog shape ("cup sites"), and the tool frames they give.

A vacuum cup holds only when its whole lip lies on one flat face. For every planar face of a
catalog mesh (its coplanar triangles) the points whose distance to the face's boundary is at
least the cup radius (plus a margin for placement error) are where the cup may go; a face with
no such point (the 10 mm strips beside the ccuboid's notch, the roof's curved top, a pyramid's
ridge, a cylinder's side) cannot be gripped. Each face contributes its deepest point and the two
extreme usable points along its long axis (useful when the grip point's height matters).

Frames: ``T_object_tool`` puts the tool tip (the cup face centre) on the site, tool z along the
inward face normal (the cup pushes into the face), tool x at angle ``psi_rad`` in the face plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from scl.core.geometry import Pose
from scl.objects.catalog import get_class

FloatArray = NDArray[np.float64]

SITE_GRID_M = 0.0005
"""Spacing of the candidate points on a face."""


@dataclass(frozen=True)
class CupSite:
    """A point of a flat face where the cup seals.

    Attributes:
        face: Index of the face (planar region) within the shape.
        normal_object: Outward unit normal of the face, object frame.
        point_object: The cup centre on the face, object frame (m).
        clearance_m: Distance from the point to the face boundary (≥ the cup radius + margin).
        u_object, v_object: Orthonormal in-plane axes (``u × v = normal``).
    """

    face: int
    normal_object: tuple[float, float, float]
    point_object: tuple[float, float, float]
    clearance_m: float
    u_object: tuple[float, float, float]
    v_object: tuple[float, float, float]

    def T_object_tool(self, psi_rad: float) -> FloatArray:
        """4×4 tool frame in the object frame for a cup rotation ``psi_rad`` about the face
        normal."""
        n = np.asarray(self.normal_object)
        u, v = np.asarray(self.u_object), np.asarray(self.v_object)
        x = math.cos(psi_rad) * u + math.sin(psi_rad) * v
        z = -n
        y = np.cross(z, x)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2] = x, y, z
        T[:3, 3] = self.point_object
        return T

    def tool_pose(self, T_world_object: Pose, psi_rad: float) -> Pose:
        """``T_world_tool`` with the object at ``T_world_object``."""
        return Pose.from_matrix(T_world_object.as_matrix() @ self.T_object_tool(psi_rad))


def _planar_regions(mesh) -> list[tuple[FloatArray, list[int], FloatArray]]:
    """(normal, triangle indices, boundary edges (E, 2) vertex ids) of every planar region."""
    regions = []
    used: set[int] = set()
    for k, facet in enumerate(mesh.facets):
        regions.append((np.asarray(mesh.facets_normal[k]), [int(i) for i in facet], None))
        used.update(int(i) for i in facet)
    for i in range(len(mesh.faces)):
        if i not in used:
            regions.append((np.asarray(mesh.face_normals[i]), [i], None))
    out = []
    for normal, tris, _ in regions:
        edges: dict[tuple[int, int], int] = {}
        for t in tris:
            a, b, c = (int(v) for v in mesh.faces[t])
            for e in ((a, b), (b, c), (c, a)):
                key = (min(e), max(e))
                edges[key] = edges.get(key, 0) + 1
        boundary = np.array([e for e, count in edges.items() if count == 1], dtype=np.int64)
        out.append((normal / np.linalg.norm(normal), tris, boundary))
    return out


def _in_plane_axes(normal: FloatArray) -> tuple[FloatArray, FloatArray]:
    helper = np.array([0.0, 0.0, 1.0]) if abs(normal[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(helper, normal)
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


def _segment_distance(points: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Distance of 2-D ``points`` (N, 2) to the segments ``a[k]–b[k]`` (E, 2): (N,) minimum."""
    ab = b - a
    length2 = np.maximum(np.sum(ab * ab, axis=1), 1e-18)
    ap = points[:, None, :] - a[None, :, :]
    t = np.clip(np.sum(ap * ab[None], axis=2) / length2[None], 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.min(np.linalg.norm(points[:, None, :] - closest, axis=2), axis=1)


def _inside_triangles(points: FloatArray, tri2d: FloatArray) -> NDArray[np.bool_]:
    """Whether each 2-D point lies in any of the triangles (T, 3, 2)."""
    inside = np.zeros(len(points), dtype=bool)
    for a, b, c in tri2d:
        v0, v1 = b - a, c - a
        det = v0[0] * v1[1] - v0[1] * v1[0]
        if abs(det) < 1e-18:
            continue
        d = points - a
        s = (d[:, 0] * v1[1] - d[:, 1] * v1[0]) / det
        t = (v0[0] * d[:, 1] - v0[1] * d[:, 0]) / det
        inside |= (s >= -1e-9) & (t >= -1e-9) & (s + t <= 1 + 1e-9)
    return inside


@lru_cache(maxsize=64)
def cup_sites(shape: str, cup_radius_m: float, margin_m: float = 0.0005) -> tuple[CupSite, ...]:
    """Every cup site of ``shape`` for a cup of ``cup_radius_m`` (see the module docstring)."""
    mesh = get_class(shape).mesh
    need = cup_radius_m + margin_m
    sites: list[CupSite] = []
    for face, (normal, tris, boundary) in enumerate(_planar_regions(mesh)):
        if float(np.sum(mesh.area_faces[tris])) < math.pi * need * need:
            continue
        u, v = _in_plane_axes(normal)
        origin = mesh.vertices[mesh.faces[tris[0]][0]]
        offset = float(origin @ normal)

        def to2d(points: FloatArray, o=origin, u=u, v=v) -> FloatArray:
            rel = np.asarray(points) - o
            return np.stack([rel @ u, rel @ v], axis=-1)

        tri2d = np.stack([to2d(mesh.vertices[mesh.faces[t]]) for t in tris])
        lo, hi = tri2d.reshape(-1, 2).min(axis=0), tri2d.reshape(-1, 2).max(axis=0)
        gu = np.arange(lo[0], hi[0] + 1e-12, SITE_GRID_M)
        gv = np.arange(lo[1], hi[1] + 1e-12, SITE_GRID_M)
        grid = np.stack(np.meshgrid(gu, gv, indexing="ij"), axis=-1).reshape(-1, 2)
        grid = grid[_inside_triangles(grid, tri2d)]
        if len(grid) == 0:
            continue
        a = to2d(mesh.vertices[boundary[:, 0]])
        b = to2d(mesh.vertices[boundary[:, 1]])
        clearance = _segment_distance(grid, a, b)
        ok = clearance >= need - 1e-9
        if not np.any(ok):
            continue
        usable, usable_clear = grid[ok], clearance[ok]
        centroid = usable.mean(axis=0)
        best = np.lexsort((np.linalg.norm(usable - centroid, axis=1), -np.round(usable_clear, 5)))
        chosen = [int(best[0])]
        if len(usable) > 1:
            centred = usable - centroid
            axis = np.linalg.svd(centred, full_matrices=False)[2][0]
            proj = centred @ axis
            for k in (int(np.argmin(proj)), int(np.argmax(proj))):
                if all(np.linalg.norm(usable[k] - usable[j]) > 0.003 for j in chosen):
                    chosen.append(k)
        for k in chosen:
            point = origin + usable[k][0] * u + usable[k][1] * v
            point = point + (offset - float(point @ normal)) * normal
            sites.append(
                CupSite(
                    face=face,
                    normal_object=tuple(float(x) for x in normal),
                    point_object=tuple(float(x) for x in point),
                    clearance_m=float(usable_clear[k]),
                    u_object=tuple(float(x) for x in u),
                    v_object=tuple(float(x) for x in v),
                )
            )
    return tuple(sites)


def grippable_faces(shape: str, cup_radius_m: float) -> list[tuple[float, float, float]]:
    """Outward normals (object frame) of the faces with at least one cup site."""
    seen: dict[int, tuple[float, float, float]] = {}
    for site in cup_sites(shape, cup_radius_m):
        seen.setdefault(site.face, site.normal_object)
    return list(seen.values())
