import numpy as np
import pytest

from scl.core.scene import SHAPE_NAMES
from scl.objects import CATALOG, get_class
from scl.objects.catalog import Role
from scl.objects.shapes import ROOF_RADIUS_M

EXTENTS = {
    "cube": (0.03, 0.03, 0.03),
    "cylinder": (0.03, 0.03, 0.06),
    "ccuboid": (0.03, 0.03, 0.06),
    "scuboid": (0.03, 0.03, 0.015),
    "tcuboid": (0.03, 0.015, 0.06),
    "roof": (0.04, 0.03, 0.017),
    "pyramid": (0.06, 0.02, 0.03),
    "cuboid": (0.03, 0.03, 0.06),
}


def exact_volume(name):
    if name == "cylinder":
        return np.pi * 0.015**2 * 0.06
    if name == "ccuboid":
        return 0.03 * 0.03 * 0.06 - 0.5 * np.pi * 0.02**2 * 0.03
    if name == "roof":
        R, s = ROOF_RADIUS_M, 0.017
        return (R * R * np.arccos((R - s) / R) - (R - s) * np.sqrt(2 * R * s - s * s)) * 0.03
    if name == "pyramid":
        return 0.5 * 0.06 * 0.03 * 0.02
    return float(np.prod(EXTENTS[name]))


def test_names_and_indices_follow_the_contract():
    assert tuple(c.name for c in CATALOG) == SHAPE_NAMES
    assert [c.index for c in CATALOG] == list(range(8))
    assert get_class("roof") is get_class(5)


@pytest.mark.parametrize("name", SHAPE_NAMES)
def test_geometry_is_exact_and_centred(name):
    cls = get_class(name)
    mesh = cls.mesh
    assert mesh.is_watertight
    lo, hi = mesh.bounds
    np.testing.assert_allclose(hi - lo, EXTENTS[name], atol=1e-9)
    np.testing.assert_allclose((hi + lo) / 2, 0.0, atol=1e-9)  # object frame at the AABB centre
    # Polygonised arcs lose at most ~1% of the volume.
    assert cls.volume_m3 == pytest.approx(exact_volume(name), rel=0.012)
    assert cls.mass_kg() == pytest.approx(600 * cls.volume_m3)


def test_ccuboid_notch_is_concave_in_the_mesh_and_collision_pieces():
    cls = get_class("ccuboid")
    # The mesh outlines the notch: vertices lie on its arc (r = 0.02 about (0.015, y, 0)) and none
    # inside it, and its deepest point (−0.005, y, 0) is a vertex.
    v = np.asarray(cls.mesh.vertices)
    r = np.hypot(v[:, 0] - 0.015, v[:, 2])
    assert (r > 0.02 - 1e-9).all()
    assert np.isclose(r, 0.02).sum() >= 20
    assert np.any(np.all(np.isclose(v[:, [0, 2]], [-0.005, 0.0]), axis=1))
    # Convex pieces must not fill the notch (a hull would).
    from scipy.spatial import Delaunay

    inside = [
        Delaunay(p).find_simplex([[0.005, 0.0, 0.0]])[0] >= 0 for p in cls.geometry.convex_pieces
    ]
    assert not any(inside)
    assert len(cls.geometry.convex_pieces) > 1


def test_roles_follow_the_facts_file():
    base = {c.name for c in CATALOG if c.orientations(Role.BASE)}
    assert base == {"cube", "cylinder", "ccuboid", "cuboid"}
    assert not get_class("roof").orientations(Role.SUPPORT)
    pyramid_support = [r.name for r in get_class("pyramid").orientations(Role.SUPPORT)]
    assert pyramid_support == ["lying"]
    for cls in CATALOG:
        for rest in cls.orientations(Role.SUPPORT):
            assert cls.rested(rest).flat_top, (cls.name, rest.name)
        assert cls.orientations(Role.TOP) == cls.resting


@pytest.mark.parametrize("name", SHAPE_NAMES)
def test_resting_orientation_puts_the_named_face_down(name):
    cls = get_class(name)
    for rest in cls.resting:
        down = rest.R_rest @ np.asarray(rest.down_normal)
        np.testing.assert_allclose(down / np.linalg.norm(down), [0, 0, -1], atol=1e-12)
        geo = cls.rested(rest)
        assert geo.bottom_offset_m > 0 and geo.height_m == pytest.approx(geo.extent_m[2])
