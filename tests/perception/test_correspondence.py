"""Correspondence: symmetry-aware costs, optimal (not greedy) one-to-one assignment."""

from __future__ import annotations

import numpy as np

from scl.core.geometry import Pose, quat_from_axis_angle, quat_multiply
from scl.objects.catalog import get_class
from scl.perception.correspondence import (
    PosedObject,
    greedy_match,
    match_objects,
    rotation_between,
)

CUBOID = get_class("cuboid").index
CCUBOID = get_class("ccuboid").index
CUBE = get_class("cube").index


def _obj(cls: int, xyz, axis=(0, 0, 1), angle=0.0) -> PosedObject:
    return PosedObject(cls, Pose.from_arrays(xyz, quat_from_axis_angle(axis, angle)))


def test_rotation_between_respects_symmetry():
    q0 = np.array([0.0, 0, 0, 1])
    assert rotation_between("cube", q0, quat_from_axis_angle([0, 0, 1], np.pi / 2))[0] < 1e-6
    assert rotation_between("cuboid", q0, quat_from_axis_angle([1, 0, 0], np.pi))[0] < 1e-6
    ang, _ = rotation_between("cuboid", q0, quat_from_axis_angle([1, 0, 0], np.pi / 2))
    assert np.isclose(ang, np.pi / 2)
    # Cylinder: any turn about its axis is free; a 30° tilt is not.
    spin = quat_from_axis_angle([0, 0, 1], 1.234)
    assert rotation_between("cylinder", q0, spin)[0] < 1e-6
    tilt = quat_multiply(quat_from_axis_angle([1, 0, 0], np.radians(30)), spin)
    assert np.isclose(rotation_between("cylinder", q0, tilt)[0], np.radians(30), atol=1e-6)
    # ccuboid: only the x half-turn is a symmetry; a yaw half-turn is a real rotation.
    assert np.isclose(
        rotation_between("ccuboid", q0, quat_from_axis_angle([0, 0, 1], np.pi))[0], np.pi
    )


def test_greedy_counterexample_is_fixed():
    d = np.radians
    target = [_obj(CCUBOID, (0, 0, 0.03)), _obj(CCUBOID, (0.05, 0, 0.03), angle=d(90))]
    initial = [
        _obj(CCUBOID, (0, 0.3, 0.03), angle=d(45)),
        _obj(CCUBOID, (0, 0.35, 0.03), angle=d(-50)),
    ]
    # Greedy: target 0 takes initial 0 (45°), target 1 gets initial 1 (140°): 185°.
    # Optimal: target 0 ← initial 1 (50°), target 1 ← initial 0 (45°): 95°.
    assert greedy_match(target, initial) == {0: 0, 1: 1}
    m = match_objects(target, initial)
    assert m.initial_for_target() == {0: 1, 1: 0}
    assert np.isclose(sum(p.rotation_rad for p in m.pairs), d(95))


def test_classes_are_never_mixed_and_leftovers_reported():
    target = [_obj(CUBE, (0, 0, 0.015)), _obj(CUBOID, (0.1, 0, 0.03)), _obj(CUBE, (0, 0.1, 0.015))]
    initial = [_obj(CUBOID, (0, 0.3, 0.03)), _obj(CUBE, (0.1, 0.3, 0.015))]
    m = match_objects(target, initial)
    for p in m.pairs:
        assert target[p.target_index].class_index == initial[p.initial_index].class_index
    assert len(m.pairs) == 2 and len(m.unmatched_target) == 1 and m.unmatched_initial == ()


def test_position_breaks_ties_between_equivalent_objects():
    target = [_obj(CUBE, (0, 0, 0.015)), _obj(CUBE, (0.2, 0, 0.015))]
    initial = [_obj(CUBE, (0.2, 0.3, 0.015), angle=np.pi / 2), _obj(CUBE, (0, 0.3, 0.015))]
    assert match_objects(target, initial).initial_for_target() == {0: 1, 1: 0}


def test_place_pose_turns_as_little_as_possible():
    target = [_obj(CUBOID, (0, 0, 0.03), angle=np.pi)]  # a half-turn: same look as 0
    initial = [_obj(CUBOID, (0, 0.3, 0.03), angle=0.1)]
    p = match_objects(target, initial).pairs[0]
    q_place = p.place_pose.orientation_array
    q_init = initial[0].pose.orientation_array
    assert abs(abs(q_place @ q_init) - np.cos(0.05)) < 1e-6  # only the 0.1 rad difference
    assert np.allclose(p.place_pose.position_array, 0.0 + np.array([0, 0, 0.03]))


def test_resting_representative_is_a_yaw_of_a_resting_orientation():
    from scl.core.geometry import quat_conjugate, quat_from_axis_angle, quat_to_matrix
    from scl.objects.catalog import get_class
    from scl.objects.symmetry import SYMMETRIES, symmetric_orientation_error
    from scl.perception.correspondence import resting_representative

    rng = np.random.default_rng(0)
    for shape in ("cube", "cuboid", "ccuboid", "roof", "tcuboid"):
        cls = get_class(shape)
        group = SYMMETRIES[shape]
        for rest in cls.resting:
            q_true = quat_multiply(quat_from_axis_angle([0, 0, 1], rng.uniform(-3, 3)), rest.q_rest)
            member = group.quaternions[rng.integers(len(group.quaternions))]
            q = resting_representative(shape, quat_multiply(q_true, member))
            assert symmetric_orientation_error(shape, q, q_true) < 1e-6
            tilts = [
                quat_to_matrix(quat_multiply(q, quat_conjugate(r.q_rest)))[2, 2]
                for r in cls.resting
            ]
            assert max(tilts) > 1 - 1e-6  # a pure yaw of one resting orientation


def test_a_few_degrees_of_tilt_are_the_estimate_s_and_go():
    """Blocks rest in catalogued orientations: an estimate tilted by 6° about a horizontal axis
    becomes the resting orientation with its yaw, for every shape and rest; a tilt beyond the
    limit is kept as it is."""
    from scl.objects.symmetry import symmetric_orientation_error
    from scl.perception.correspondence import untilted

    for cls in range(8):
        shape = get_class(cls).name
        for rest in get_class(cls).resting:
            q_true = quat_multiply(quat_from_axis_angle([0, 0, 1], 0.7), rest.q_rest)
            assert symmetric_orientation_error(shape, untilted(shape, q_true), q_true) < 1e-6
            tilt = quat_from_axis_angle([np.cos(0.3), np.sin(0.3), 0.0], np.radians(6.0))
            seen = quat_multiply(tilt, q_true)
            assert symmetric_orientation_error(shape, seen, q_true) > 0.02
            assert symmetric_orientation_error(shape, untilted(shape, seen), q_true) < 1e-3
            leaning = quat_multiply(quat_from_axis_angle([1, 0, 0], np.radians(30.0)), q_true)
            assert np.allclose(untilted(shape, leaning, np.radians(15.0)), leaning)
