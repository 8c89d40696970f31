"""Exact block geometry built in code: watertight surface meshes and convex collision pieces.

Every shape is given in its object frame (origin at the centre of its canonical axis-aligned
bounding box, CONTRACT.md §1). Curved surfaces are polygonised with ``ARC_SEGMENTS`` segments per
half circle; the collision pieces tile the same polygonal solid exactly, so the ccuboid's concave
notch is represented by convex parts rather than by its (notch-filling) hull.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray

ARC_SEGMENTS = 24
"""Polygon segments per half circle for curved faces (ccuboid notch, roof arc)."""

CYLINDER_SECTIONS = 48
"""Polygon sections around the cylinder's visual/sampling mesh (its collision is exact)."""

ROOF_CHORD_M = 0.04
ROOF_SAGITTA_M = 0.017
ROOF_DEPTH_M = 0.03
ROOF_RADIUS_M = (ROOF_CHORD_M**2 / 4 + ROOF_SAGITTA_M**2) / (2 * ROOF_SAGITTA_M)  # 0.0202647

CCUBOID_NOTCH_RADIUS_M = 0.02
COLLISION_CHORDS_PER_QUARTER = 5


@dataclass(frozen=True)
class ShapeGeometry:
    """A block's geometry in its object frame.

    ``mesh``: watertight surface mesh (visual mesh, surface sampling, FCL collision checks).
    ``convex_pieces``: vertex arrays whose convex hulls tile the solid (PyBullet collision);
    ``primitive``: ``("box", extents)`` or ``("cylinder", radius, height)`` when PyBullet's exact
    primitive should be used instead of the pieces.
    """

    mesh: trimesh.Trimesh
    convex_pieces: tuple[NDArray[np.float64], ...]
    primitive: tuple | None = None


def _extrude_xz(
    polygon_xz: NDArray[np.float64], cap_triangles: NDArray[np.int64], depth_y: float
) -> trimesh.Trimesh:
    """Extrude an x–z polygon along y into a closed solid.

    ``polygon_xz`` (M, 2) lists the outline; ``cap_triangles`` (T, 3) index it and triangulate the
    cross-section. The solid spans y ∈ [−depth/2, depth/2]. Face winding is fixed up by trimesh so
    normals point outwards.
    """
    m = len(polygon_xz)
    half = depth_y / 2
    front = np.column_stack([polygon_xz[:, 0], np.full(m, -half), polygon_xz[:, 1]])
    back = np.column_stack([polygon_xz[:, 0], np.full(m, half), polygon_xz[:, 1]])
    vertices = np.vstack([front, back])
    faces = [cap_triangles, cap_triangles[:, ::-1] + m]
    k = np.arange(m)
    nk = (k + 1) % m
    faces.append(np.column_stack([k, nk, nk + m]))
    faces.append(np.column_stack([k, nk + m, k + m]))
    mesh = trimesh.Trimesh(vertices, np.vstack(faces), process=True)
    trimesh.repair.fix_normals(mesh)
    return mesh


def _prism_pieces(polygons_xz: list[NDArray[np.float64]], depth_y: float) -> list[np.ndarray]:
    half = depth_y / 2
    return [
        np.vstack(
            [
                np.column_stack([p[:, 0], np.full(len(p), -half), p[:, 1]]),
                np.column_stack([p[:, 0], np.full(len(p), half), p[:, 1]]),
            ]
        )
        for p in polygons_xz
    ]


def _fan(indices: list[int]) -> list[tuple[int, int, int]]:
    return [(indices[0], indices[i], indices[i + 1]) for i in range(1, len(indices) - 1)]


def box_geometry(extents: tuple[float, float, float]) -> ShapeGeometry:
    mesh = trimesh.creation.box(extents=extents)
    return ShapeGeometry(mesh, (np.asarray(mesh.vertices),), ("box", tuple(extents)))


def cylinder_geometry(radius: float, height: float) -> ShapeGeometry:
    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=CYLINDER_SECTIONS)
    return ShapeGeometry(mesh, (np.asarray(mesh.vertices),), ("cylinder", radius, height))


def ccuboid_geometry() -> ShapeGeometry:
    """0.03 × 0.03 × 0.06 block with a half-disc notch (r 0.02) centred on the x = +0.015 face.

    Cross-section outline (x–z, counter-clockwise): bottom-left → bottom-right → up the right face
    to the notch → around the notch arc (centre (0.015, 0), through its deepest point
    (−0.005, 0)) → top-right → top-left. The cap is triangulated by fanning the upper arc from the
    top-left corner and the lower arc from the bottom-left corner (every arc point is visible from
    those corners). The convex collision pieces are described below.
    """
    hx, hz, r = 0.015, 0.03, CCUBOID_NOTCH_RADIUS_M
    n = ARC_SEGMENTS // 2  # segments per quarter circle
    theta = np.linspace(np.pi / 2, 3 * np.pi / 2, 2 * n + 1)  # notch top → deepest → bottom
    arc = np.column_stack([hx + r * np.cos(theta), r * np.sin(theta)])
    arc[np.abs(arc) < 1e-12] = 0.0
    outline = np.vstack([[[-hx, -hz], [hx, -hz]], arc[::-1], [[hx, hz], [-hx, hz]]])

    def at(j: int) -> int:  # outline index of arc[j]
        return 2 + (2 * n - j)

    bl, br, tr, tl = 0, 1, len(outline) - 2, len(outline) - 1
    triangles = [(at(0), tr, tl), (at(2 * n), bl, br), (tl, bl, at(n))]
    triangles += [(at(j + 1), at(j), tl) for j in range(n)]
    triangles += [(at(j + 1), at(j), bl) for j in range(n, 2 * n)]
    mesh = _extrude_xz(outline, np.asarray(triangles, dtype=np.int64), 0.03)

    # Collision: coarser chords (≤ 18° each, so they cut at most 0.25 mm into the notch), each
    # piece reaching left to the wall so that none is thinner than ~1 cm (PyBullet shrinks and
    # re-pads hulls by its 1 mm margin, which would erase thin slivers).
    coarse = np.linspace(np.pi / 2, np.pi, COLLISION_CHORDS_PER_QUARTER + 1)
    upper = np.column_stack([hx + r * np.cos(coarse), r * np.sin(coarse)])
    upper[np.abs(upper) < 1e-12] = 0.0
    pieces_xz = []
    for (xa, za), (xb, zb) in itertools.pairwise(upper):
        top = np.array([[xb, zb], [xa, za], [xa, hz], [-hx, hz], [-hx, zb]])
        pieces_xz += [top, top * np.array([1.0, -1.0])]
    return ShapeGeometry(mesh, tuple(_prism_pieces(pieces_xz, 0.03)))


def roof_geometry() -> ShapeGeometry:
    """Circular segment (chord 0.04 at z = −0.0085, sagitta 0.017) extruded 0.03 along y.

    Outline (counter-clockwise in x–z): from the chord's +x end over the arc to its −x end; the
    chord closes the loop. The segment is convex, so it is its own collision piece.
    """
    R, half_chord = ROOF_RADIUS_M, ROOF_CHORD_M / 2
    z_bottom = -ROOF_SAGITTA_M / 2
    zc = z_bottom + ROOF_SAGITTA_M - R  # circle centre height (below the chord)
    phi = np.arcsin(half_chord / R)  # half the arc's opening angle
    angles = np.linspace(phi, -phi, ARC_SEGMENTS + 1)  # measured from +z, positive towards +x
    outline = np.column_stack([R * np.sin(angles), zc + R * np.cos(angles)])
    outline[0] = [half_chord, z_bottom]
    outline[-1] = [-half_chord, z_bottom]
    tri = np.asarray(_fan(list(range(len(outline)))), dtype=np.int64)
    mesh = _extrude_xz(outline, tri, ROOF_DEPTH_M)
    return ShapeGeometry(mesh, tuple(_prism_pieces([outline], ROOF_DEPTH_M)))


def pyramid_geometry() -> ShapeGeometry:
    """Right-isosceles triangular prism: (−0.03, −0.015), (0.03, −0.015), (0, 0.015), depth 0.02."""
    outline = np.array([[-0.03, -0.015], [0.03, -0.015], [0.0, 0.015]])
    mesh = _extrude_xz(outline, np.array([[0, 1, 2]]), 0.02)
    return ShapeGeometry(mesh, tuple(_prism_pieces([outline], 0.02)))
