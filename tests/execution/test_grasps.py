"""Cup sites: where a cup of a given radius seals on each catalog shape."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from scl.core.geometry import Pose
from scl.execution.grasps import cup_sites, grippable_faces
from scl.objects.catalog import CATALOG, get_class

SMALL, LARGE = 0.006, 0.010


def normals(shape: str, radius: float) -> set[tuple[int, int, int]]:
    return {tuple(round(v * 10) for v in n) for n in grippable_faces(shape, radius)}


@pytest.mark.parametrize("cls", CATALOG, ids=lambda c: c.name)
def test_sites_lie_on_the_surface_with_the_cup_inside_the_face(cls) -> None:
    mesh: trimesh.Trimesh = cls.mesh
    for site in cup_sites(cls.name, SMALL):
        # On the face's plane, and inside the shape's bounds.
        n = np.asarray(site.normal_object)
        face_offsets = mesh.vertices @ n
        assert float(np.asarray(site.point_object) @ n) == pytest.approx(face_offsets.max())
        lo, hi = mesh.bounds
        assert np.all(np.asarray(site.point_object) >= lo - 1e-9)
        assert np.all(np.asarray(site.point_object) <= hi + 1e-9)
        assert site.clearance_m >= SMALL
        n, u, v = (np.asarray(a) for a in (site.normal_object, site.u_object, site.v_object))
        assert np.cross(u, v) == pytest.approx(n, abs=1e-9)
        # The tool frame puts the cup on the site, pushing into the face.
        T = site.T_object_tool(0.7)
        assert T[:3, 3] == pytest.approx(site.point_object)
        assert T[:3, 2] == pytest.approx(-n)
        assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)


def test_which_faces_a_cup_can_hold() -> None:
    assert len(normals("cube", LARGE)) == 6
    # 15 mm faces take the 12 mm cup but not the 20 mm one.
    assert len(normals("tcuboid", SMALL)) == 6 and len(normals("tcuboid", LARGE)) == 2
    # The ccuboid's notched face (two 10 mm strips) never seals.
    assert (10, 0, 0) not in normals("ccuboid", SMALL)
    assert (-10, 0, 0) in normals("ccuboid", SMALL)
    # The roof's curved top never seals; its flat chord and end faces do (small cup).
    assert normals("roof", SMALL) == {(0, 0, -10), (0, 10, 0), (0, -10, 0)}
    # A pyramid seals on its sloped faces, its base and its triangles; a cylinder on its ends.
    assert len(normals("pyramid", SMALL)) == 5
    assert normals("cylinder", SMALL) == {(0, 0, 10), (0, 0, -10)}


def test_tool_pose_composes_with_the_object_pose() -> None:
    site = cup_sites("cube", SMALL)[0]
    pose = Pose.from_arrays([0.1, 0.2, 0.015], [0.0, 0.0, np.sin(0.3), np.cos(0.3)])
    tool = site.tool_pose(pose, 0.0)
    assert tool.position_array == pytest.approx(pose.transform_points([site.point_object])[0])
    assert get_class("cube").name == "cube"
