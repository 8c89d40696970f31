import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from scl.core.geometry import quat_from_axis_angle, quat_multiply, quat_to_matrix
from scl.core.scene import SHAPE_NAMES
from scl.objects import get_class
from scl.objects.symmetry import SYMMETRIES, canonicalize_orientation, symmetric_orientation_error

GROUP_SIZES = {
    "cube": 24,
    "cylinder": 2,
    "ccuboid": 2,
    "scuboid": 8,
    "tcuboid": 4,
    "roof": 2,
    "pyramid": 2,
    "cuboid": 8,
}


def surface_samples(name):
    mesh = get_class(name).mesh
    probe, _ = trimesh.sample.sample_surface(mesh, 300, seed=1)
    dense, _ = trimesh.sample.sample_surface(mesh, 60000, seed=2)
    return np.asarray(probe), cKDTree(dense)


@pytest.mark.parametrize("name", SHAPE_NAMES)
def test_every_symmetry_maps_the_mesh_onto_itself(name):
    group = SYMMETRIES[name]
    assert len(group) == GROUP_SIZES[name]
    pts, surface = surface_samples(name)
    for q in group.quaternions:
        dist, _ = surface.query(pts @ quat_to_matrix(q).T)
        assert dist.max() < 1.5e-3, (name, q)  # dense samples ~0.3 mm apart; arcs polygonised


def test_non_symmetries_are_not_in_the_groups():
    pts, surface = surface_samples("ccuboid")
    dist, _ = surface.query(pts @ quat_to_matrix(quat_from_axis_angle([0, 0, 1], np.pi)).T)
    assert dist.max() > 0.005  # turning the ccuboid about z moves its notch


def test_symmetric_error_is_zero_for_symmetric_copies_and_raw_error_is_not():
    from scl.core.geometry import quat_distance

    q = quat_from_axis_angle([0.3, -0.2, 0.9], 0.8)
    quarter = quat_multiply(q, quat_from_axis_angle([0, 0, 1], np.pi / 2))
    assert quat_distance(q, quarter) > 0.3
    assert symmetric_orientation_error("cube", quarter, q) < 1e-9
    assert symmetric_orientation_error("cuboid", quarter, q) < 1e-9
    assert symmetric_orientation_error("tcuboid", quarter, q) > 0.3
    spun = quat_multiply(q, quat_from_axis_angle([0, 0, 1], 1.234))
    assert symmetric_orientation_error("cylinder", spun, q) < 1e-9
    flipped = quat_multiply(spun, quat_from_axis_angle([1, 0, 0], np.pi))
    assert symmetric_orientation_error("cylinder", flipped, q) < 1e-9
    tilted = quat_multiply(q, quat_from_axis_angle([1, 0, 0], 0.1))
    assert symmetric_orientation_error("cylinder", tilted, q) == pytest.approx(
        quat_distance(q, tilted), abs=1e-9
    )


def test_canonicalize_picks_the_copy_nearest_the_reference():
    q = quat_from_axis_angle([0, 0, 1], 0.1)
    turned = quat_multiply(q, quat_from_axis_angle([0, 0, 1], np.pi / 2))
    best = canonicalize_orientation("scuboid", turned, q)
    np.testing.assert_allclose(np.abs(best @ q), 1.0, atol=1e-9)
