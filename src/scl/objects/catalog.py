"""The catalog: one ``ObjectClass`` per contract class, with geometry, mass properties,
symmetries and resting orientations (which face is down, and in which structural roles the
orientation is allowed)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from functools import cached_property

import numpy as np
import trimesh
from numpy.typing import NDArray

from scl.core.geometry import matrix_to_quat
from scl.core.scene import SHAPE_NAMES
from scl.objects import shapes
from scl.objects.symmetry import SYMMETRIES, SymmetryGroup

DENSITY_KG_M3 = 600.0
"""Wooden blocks (CONTRACT.md §2)."""

FLAT_FACE_MIN_AREA_M2 = 4e-5
"""A top or bottom face smaller than this (e.g. an edge or a line contact) is not 'flat'."""


class Role(Enum):
    """Where in a structure an orientation may be used (facts file: allowed orientations)."""

    BASE = "base"  # level 0, on the table
    SUPPORT = "support"  # upper levels that carry further objects: flat-topped placements only
    TOP = "top"  # the top level: every stable resting orientation


ALL_ROLES = frozenset(Role)
UPPER_ROLES = frozenset({Role.SUPPORT, Role.TOP})


@dataclass(frozen=True)
class RestingOrientation:
    """A way to set a block down: the canonical-frame face normal that points down.

    ``R_rest``: rotation taking the canonical shape to this resting pose (minimal rotation
    sending ``down_normal`` to −z). Derived geometry is computed in the rested frame (origin still
    at the object-frame origin, axes world-aligned before yaw).
    """

    name: str
    down_normal: tuple[float, float, float]
    roles: frozenset[Role]

    @cached_property
    def R_rest(self) -> NDArray[np.float64]:
        n = np.asarray(self.down_normal, dtype=np.float64)
        n = n / np.linalg.norm(n)
        target = np.array([0.0, 0.0, -1.0])
        axis = np.cross(n, target)
        s, c = np.linalg.norm(axis), float(n @ target)
        if s < 1e-12:
            return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
        axis = axis / s
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        angle = np.arctan2(s, c)
        return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)

    @cached_property
    def q_rest(self) -> NDArray[np.float64]:
        return matrix_to_quat(self.R_rest)


@dataclass(frozen=True)
class RestedGeometry:
    """Geometry of a class in one resting orientation (rested frame, before yaw).

    ``bottom_offset_m``: height of the object-frame origin above the surface it rests on;
    ``top_offset_m``: height of its highest point above the origin; ``extent_m``: x, y, z sizes;
    ``top_face_points``/``bottom_face_points``: (M, 3) area-uniform samples of the horizontal
    top and bottom faces (empty when the face is not flat); ``top_area_m2``/``bottom_area_m2``.
    """

    bottom_offset_m: float
    top_offset_m: float
    extent_m: NDArray[np.float64]
    top_face_points: NDArray[np.float64]
    bottom_face_points: NDArray[np.float64]
    top_area_m2: float
    bottom_area_m2: float

    @property
    def flat_top(self) -> bool:
        return self.top_area_m2 >= FLAT_FACE_MIN_AREA_M2

    @property
    def height_m(self) -> float:
        return self.bottom_offset_m + self.top_offset_m


def _face_samples(
    mesh: trimesh.Trimesh, z_level: float, normal_sign: float, count: int, seed: int
) -> tuple[NDArray[np.float64], float]:
    """Area-uniform samples on the mesh triangles lying in the plane z = z_level with normal ±z."""
    tri = mesh.triangles
    on_plane = np.all(np.abs(tri[:, :, 2] - z_level) < 1e-7, axis=1)
    facing = mesh.face_normals[:, 2] * normal_sign > 1 - 1e-6
    keep = on_plane & facing
    areas = mesh.area_faces[keep]
    total = float(areas.sum())
    if total <= 0:
        return np.zeros((0, 3)), 0.0
    rng = np.random.default_rng(seed)
    chosen = rng.choice(np.flatnonzero(keep), size=count, p=areas / total)
    u, v = rng.random((2, count))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[chosen]
    points = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    return points, total


@dataclass(frozen=True)
class ObjectClass:
    """A catalog class: its contract index and name, geometry, mass, symmetry, orientations."""

    index: int
    name: str
    resting: tuple[RestingOrientation, ...]

    @cached_property
    def geometry(self) -> shapes.ShapeGeometry:
        return _GEOMETRY_BUILDERS[self.name]()

    @property
    def mesh(self) -> trimesh.Trimesh:
        return self.geometry.mesh

    @property
    def symmetry(self) -> SymmetryGroup:
        return SYMMETRIES[self.name]

    @cached_property
    def volume_m3(self) -> float:
        return float(self.mesh.volume)

    def mass_kg(self, density_kg_m3: float = DENSITY_KG_M3) -> float:
        return self.volume_m3 * density_kg_m3

    @cached_property
    def center_of_mass(self) -> NDArray[np.float64]:
        return np.asarray(self.mesh.center_mass, dtype=np.float64)

    def inertia_kg_m2(self, mass_kg: float) -> NDArray[np.float64]:
        """3×3 inertia tensor about the centre of mass (object axes) for the given mass."""
        unit = np.asarray(self.mesh.moment_inertia, dtype=np.float64) / self.volume_m3
        return unit * mass_kg

    def orientations(self, role: Role) -> tuple[RestingOrientation, ...]:
        return tuple(r for r in self.resting if role in r.roles)

    def rested(self, orientation: RestingOrientation, samples: int = 200) -> RestedGeometry:
        return _rested_geometry(self.name, orientation.name, samples)

    def sample_surface(self, count: int, rng: np.random.Generator) -> NDArray[np.float64]:
        """(count, 3) area-uniform points on the object's surface, object frame."""
        points, _ = trimesh.sample.sample_surface(self.mesh, count, seed=rng)
        return np.asarray(points, dtype=np.float64)


_GEOMETRY_BUILDERS = {
    "cube": lambda: shapes.box_geometry((0.03, 0.03, 0.03)),
    "cylinder": lambda: shapes.cylinder_geometry(0.015, 0.06),
    "ccuboid": shapes.ccuboid_geometry,
    "scuboid": lambda: shapes.box_geometry((0.03, 0.03, 0.015)),
    "tcuboid": lambda: shapes.box_geometry((0.03, 0.015, 0.06)),
    "roof": shapes.roof_geometry,
    "pyramid": shapes.pyramid_geometry,
    "cuboid": lambda: shapes.box_geometry((0.03, 0.03, 0.06)),
}

_DOWN = (0.0, 0.0, -1.0)
_S2 = float(np.sqrt(0.5))


def _r(name: str, down: tuple[float, float, float], roles: frozenset[Role]) -> RestingOrientation:
    return RestingOrientation(name, down, roles)


_BASE_SUPPORT_TOP = ALL_ROLES
_RESTING: dict[str, tuple[RestingOrientation, ...]] = {
    # Level 0 uses cube, cylinder, ccuboid and cuboid only (facts file); supporting upper levels
    # use flat-topped placements only; the top level uses every stable resting orientation.
    "cube": (_r("upright", _DOWN, _BASE_SUPPORT_TOP),),
    "cylinder": (
        _r("upright", _DOWN, _BASE_SUPPORT_TOP),
        _r("lying", (0.0, -1.0, 0.0), frozenset({Role.TOP})),
    ),
    "ccuboid": (
        _r("upright", _DOWN, _BASE_SUPPORT_TOP),
        _r("side", (0.0, -1.0, 0.0), _BASE_SUPPORT_TOP),
        _r("arch", (1.0, 0.0, 0.0), _BASE_SUPPORT_TOP),
        _r("cradle", (-1.0, 0.0, 0.0), frozenset({Role.TOP})),
    ),
    "scuboid": (
        _r("flat", _DOWN, UPPER_ROLES),
        _r("edge", (0.0, -1.0, 0.0), UPPER_ROLES),
    ),
    "tcuboid": (
        _r("upright", _DOWN, UPPER_ROLES),
        _r("flat", (0.0, -1.0, 0.0), UPPER_ROLES),
        _r("edge", (-1.0, 0.0, 0.0), UPPER_ROLES),
    ),
    "roof": (
        _r("flat", _DOWN, frozenset({Role.TOP})),
        _r("side", (0.0, -1.0, 0.0), frozenset({Role.TOP})),
    ),
    "pyramid": (
        _r("upright", _DOWN, frozenset({Role.TOP})),
        _r("lying", (0.0, -1.0, 0.0), UPPER_ROLES),
        _r("leaning", (-_S2, 0.0, _S2), frozenset({Role.TOP})),
    ),
    "cuboid": (
        _r("upright", _DOWN, _BASE_SUPPORT_TOP),
        _r("lying", (-1.0, 0.0, 0.0), _BASE_SUPPORT_TOP),
    ),
}

CATALOG: tuple[ObjectClass, ...] = tuple(
    ObjectClass(i, name, _RESTING[name]) for i, name in enumerate(SHAPE_NAMES)
)


def get_class(name_or_index: str | int) -> ObjectClass:
    """Look a class up by contract name or index (raises ``KeyError`` for unknown ones)."""
    if isinstance(name_or_index, int):
        return CATALOG[name_or_index]
    return CATALOG[SHAPE_NAMES.index(name_or_index)]


_RESTED_CACHE: dict[tuple[str, str, int], RestedGeometry] = {}


def _rested_geometry(shape: str, orientation: str, samples: int) -> RestedGeometry:
    key = (shape, orientation, samples)
    if key in _RESTED_CACHE:
        return _RESTED_CACHE[key]
    cls = get_class(shape)
    rest = next(r for r in cls.resting if r.name == orientation)
    mesh = cls.mesh.copy()
    T = np.eye(4)
    T[:3, :3] = rest.R_rest
    mesh.apply_transform(T)
    lo, hi = mesh.bounds
    seed = 1000 * cls.index + [r.name for r in cls.resting].index(orientation)
    top, top_area = _face_samples(mesh, hi[2], 1.0, samples, seed)
    bottom, bottom_area = _face_samples(mesh, lo[2], -1.0, samples, seed + 500)
    geo = RestedGeometry(-lo[2], hi[2], hi - lo, top, bottom, top_area, bottom_area)
    _RESTED_CACHE[key] = geo
    return geo
