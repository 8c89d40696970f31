import numpy as np
import pytest

from scl.core.geometry import (
    Pose,
    matrix_to_quat,
    quat_distance,
    quat_from_axis_angle,
    quat_multiply,
    quat_to_matrix,
    rotation_angle,
)


def random_quats(n, seed=0):
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_matrix_round_trip():
    for q in random_quats(50):
        back = matrix_to_quat(quat_to_matrix(q))
        assert quat_distance(q, back) < 1e-9


def test_multiply_matches_matrix_product():
    a, b = random_quats(2, seed=1)
    np.testing.assert_allclose(
        quat_to_matrix(quat_multiply(a, b)), quat_to_matrix(a) @ quat_to_matrix(b), atol=1e-12
    )


def test_contract_orientation_error_range_and_sign_invariance():
    q = random_quats(1, seed=2)[0]
    assert quat_distance(q, -q) == pytest.approx(0.0)
    # A half turn is the largest error: ‖q1 − q2‖ = √2 → 1 after normalising.
    half_turn = quat_multiply(q, quat_from_axis_angle([0, 0, 1], np.pi))
    assert quat_distance(q, half_turn) == pytest.approx(1.0)
    assert rotation_angle(quat_from_axis_angle([1, 0, 0], 0.3)) == pytest.approx(0.3)


def test_pose_compose_inverse_and_points():
    pose = Pose.from_arrays([0.1, -0.2, 0.3], quat_from_axis_angle([1, 2, 3], 0.7))
    ident = pose.compose(pose.inverse())
    np.testing.assert_allclose(ident.as_matrix(), np.eye(4), atol=1e-12)
    pts = np.random.default_rng(3).normal(size=(5, 3))
    np.testing.assert_allclose(pose.inverse().transform_points(pose.transform_points(pts)), pts)
