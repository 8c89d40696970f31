"""Robust stability (issue 20): structures must stand when built with placement errors and
uncertain friction. Hand-built cases are clear-cut: a tower, a slab whose centre of mass is
0.5 mm inside its support's edge (perturbations of ±1 mm push it past the edge in some trials),
a bridge overlapping each support by 1 mm."""

import numpy as np
import pytest

from helpers import obj, scene
from scl.core.geometry import Pose, quat_from_axis_angle, yaw_quat
from scl.scenes import generator as generator_module
from scl.scenes.generator import GeneratorConfig, StructureGenerator
from scl.sim.physics_checks import check_stability
from scl.sim.robustness import (
    RobustStabilityReport,
    _motion,
    build_order,
    robust_stability,
)
from scl.sim.world import World

LYING_X = quat_from_axis_angle([0, 1, 0], np.pi / 2)

TOWER = scene(obj(0, "cube", [0, 0, 0.015]), obj(1, "cube", [0, 0, 0.045]))
SLAB_ON_EDGE = scene(obj(0, "cube", [0, 0, 0.015]), obj(1, "scuboid", [0.0145, 0, 0.0375]))
BRIDGE_1MM = scene(
    obj(0, "cuboid", [-0.044, 0, 0.03]),
    obj(1, "cuboid", [0.044, 0, 0.03]),
    obj(2, "cuboid", [0, 0, 0.075], LYING_X),
)


def stands_exactly(s) -> bool:
    with World() as world:
        world.spawn_scene(s)
        return check_stability(world).stable


def test_a_tower_of_two_cubes_passes():
    report = robust_stability(TOWER, trials=5, seed=0)
    assert report.passed and report.passed_trials == 5
    assert report.reference_dependencies == ((1, 0),)
    for t in report.trials:
        assert t.dependencies == ((1, 0),) and t.first_mover is None
        assert t.max_displacement_m < 0.001 and t.max_rotation_rad < 0.01
        assert t.seat_displacement_m < 0.003  # a drop of ≤ 1 mm plus the ±1 mm shift
    assert min(t.table_friction for t in report.trials) >= 0.4
    assert max(t.table_friction for t in report.trials) <= 0.6


@pytest.mark.parametrize("s, top", [(SLAB_ON_EDGE, 1), (BRIDGE_1MM, 2)], ids=["edge", "bridge"])
def test_structures_that_stand_only_in_their_exact_pose_fail(s, top):
    assert stands_exactly(s)
    report = robust_stability(s, trials=10, seed=0)
    assert not report.passed
    failed = [t for t in report.trials if not t.passed]
    assert failed and all(t.first_mover == top for t in failed)
    assert all(t.phase == f"release of {top}" for t in failed)
    assert report.first_failure is failed[0]


def test_reports_are_deterministic_for_a_seed_and_trials_do_not_depend_on_their_count():
    a = robust_stability(BRIDGE_1MM, trials=4, seed=7)
    b = robust_stability(BRIDGE_1MM, trials=4, seed=7)
    c = robust_stability(BRIDGE_1MM, trials=2, seed=7)
    assert [t.passed for t in a.trials] == [t.passed for t in b.trials]
    assert [t.passed for t in a.trials[:2]] == [t.passed for t in c.trials]
    for x, y in zip(a.trials, b.trials, strict=True):
        assert x.first_mover == y.first_mover
        assert x.table_friction == pytest.approx(y.table_friction)
        assert x.seat_displacement_m == pytest.approx(y.seat_displacement_m, abs=1e-4)
    other = robust_stability(TOWER, trials=2, seed=8)
    assert other.trials[0].table_friction != pytest.approx(a.trials[0].table_friction)


def test_stop_at_first_failure_and_argument_checks():
    report = robust_stability(BRIDGE_1MM, trials=10, seed=0, stop_at_first_failure=True)
    assert not report.passed and not report.trials[-1].passed
    assert all(t.passed for t in report.trials[:-1])
    with pytest.raises(ValueError):
        robust_stability(TOWER, trials=0, seed=0)
    with pytest.raises(ValueError):
        robust_stability(TOWER, trials=1, seed=0, friction_range=(0.6, 0.4))


def test_build_order_is_bottom_up():
    deps = [(3, 1), (3, 2), (1, 0), (2, 0)]
    order = build_order([3, 2, 1, 0, 4], deps)
    assert order.index(0) < order.index(1) < order.index(3)
    assert order.index(2) < order.index(3) and set(order) == {0, 1, 2, 3, 4}


def test_a_scene_without_dependencies_gets_those_of_its_exact_poses():
    report = robust_stability(TOWER.__class__(TOWER.objects), trials=1, seed=0)
    assert report.reference_dependencies == ((1, 0),) and report.passed


def test_the_generator_keeps_robust_scenes_and_counts_not_robust_rejections(monkeypatch):
    config = GeneratorConfig(objects=(4, 5), levels=(2, 2), robust_trials=2)
    with StructureGenerator(config) as gen:
        result = gen.generate(5)
    assert result.scene.meta["robust_trials"] == 2
    again = robust_stability(result.scene, trials=2, seed=(5, result.scene.meta["attempt"]))
    assert again.passed
    assert result.attempts == 1 + sum(result.rejections.values())

    # Every first check fails: the generator must count it and try again.
    calls: list[int] = []

    def first_fails(scene, *, trials, seed, **kwargs) -> RobustStabilityReport:
        calls.append(trials)
        return RobustStabilityReport(len(calls) > 1, (), (), 0.005, 0.05)

    monkeypatch.setattr(generator_module, "robust_stability", first_fails)
    with StructureGenerator(config) as gen:
        result = gen.generate(5)
    assert result.rejections.get("not_robust") == 1 and calls == [2, 2]
    assert result.attempts == 1 + sum(result.rejections.values())


def test_off_by_default():
    assert GeneratorConfig().robust_trials == 0
    with pytest.raises(ValueError):
        GeneratorConfig(robust_trials=-1)


def test_a_cylinder_spinning_about_its_axis_has_not_moved():
    a = Pose.from_arrays([0, 0, 0.03], [0, 0, 0, 1])
    b = Pose.from_arrays([0, 0, 0.03], yaw_quat(0.5))
    assert _motion(a, b, axisymmetric=True)[1] < 1e-6
    assert abs(_motion(a, b)[1] - 0.5) < 1e-6
    tilted = Pose.from_arrays([0, 0, 0.03], quat_from_axis_angle([1, 0, 0], 0.1))
    assert abs(_motion(a, tilted, axisymmetric=True)[1] - 0.1) < 1e-6
