"""The compact family (issue 20): every template stands, touches, round-trips and keeps the
ground truth of its design."""

import numpy as np
import pytest
import trimesh

from scl.core.scene import read_scene, scene_to_json, write_scene
from scl.objects import get_class
from scl.objects.catalog import Role
from scl.scenes.checks import stability_problems
from scl.scenes.compact import (
    KINDS,
    CompactConfig,
    CompactGenerator,
    Limits,
    MixedGenerator,
    check_family,
    make_generator,
    pyramid,
    tower,
)
from scl.scenes.generator import BASE_CLASSES, GeneratorConfig, StructureGenerator
from scl.scenes.initial import generate_initial_layout
from scl.sim.physics_checks import topological_levels
from scl.sim.world import World

RANGES = {
    "row": ((4, 6), (1, 1)),
    "wall": ((6, 12), (2, 3)),
    "pyramid": ((6, 6), (3, 3)),
    "colonnade": ((5, 9), (2, 3)),
    "arch": ((3, 4), (2, 3)),
    "tower": ((5, 5), (5, 5)),
    "split_level": ((4, 6), (3, 5)),
}
"""Object and level ranges per template, tight enough that each scene is one template."""

TOUCH_M = 0.0025


def config(kind: str) -> CompactConfig:
    objects, levels = RANGES[kind]
    return CompactConfig(objects=objects, levels=levels, kinds=(kind,))


@pytest.fixture(scope="module")
def world():
    with World() as w:
        yield w


@pytest.fixture(scope="module")
def generated(world):
    out = {}
    for kind in KINDS:
        with CompactGenerator(config(kind), world) as gen:
            out[kind] = gen.generate(11)
    return out


def _mesh_distance_m(scene, a, b) -> float:
    """FCL distance between the meshes of objects a and b (0 when they touch or overlap)."""
    manager = trimesh.collision.CollisionManager()
    oa, ob = scene.object(a), scene.object(b)
    manager.add_object("a", get_class(oa.shape).mesh, transform=oa.pose.as_matrix())
    T = ob.pose.as_matrix()
    if manager.in_collision_single(get_class(ob.shape).mesh, transform=T):
        return 0.0
    return float(manager.min_distance_single(get_class(ob.shape).mesh, transform=T))


def _min_side_gap_m(scene, include_dependencies: bool) -> float:
    related = {frozenset(d) for d in scene.dependencies}
    gaps = [
        _mesh_distance_m(scene, a, b)
        for i, a in enumerate(scene.ids)
        for b in scene.ids[i + 1 :]
        if include_dependencies or frozenset((a, b)) not in related
    ]
    return min(gaps)


@pytest.mark.parametrize("kind", KINDS)
def test_every_template_builds_touching_neighbours(generated, kind):
    scene = generated[kind].scene
    assert scene.meta["family"] == "compact" and scene.meta["kind"] == kind
    objects, levels = RANGES[kind]
    assert objects[0] <= len(scene.objects) <= objects[1]
    assert levels[0] <= scene.meta["num_levels"] <= levels[1]
    # a tower's blocks touch only the ones they rest on, and so do a split level's (its two
    # supports stand a few mm apart); elsewhere neighbours side by side touch
    gap_m = _min_side_gap_m(scene, include_dependencies=kind in ("tower", "split_level"))
    assert gap_m < TOUCH_M, f"{kind}: nearest side-by-side faces {gap_m * 1000:.2f} mm apart"
    for o in scene.objects:
        assert max(abs(o.pose.position[0]), abs(o.pose.position[1])) <= 0.10 + 0.003


def test_scene_files_round_trip(generated, tmp_path):
    for kind, result in generated.items():
        path = tmp_path / f"{kind}.json"
        write_scene(result.scene, path)
        again = read_scene(path)
        assert scene_to_json(again) == scene_to_json(result.scene)


def test_ground_truth_is_a_dag_that_matches_the_design(generated):
    for kind, result in generated.items():
        scene = result.scene
        deps = list(scene.dependencies)
        levels = topological_levels(scene.ids, deps)  # raises on a cycle
        assert sorted(deps) == sorted(result.intended_dependencies), kind
        assert scene.meta["levels"] == [levels[i] for i in scene.ids]
        assert scene.meta["levels"] == scene.meta["placed_levels"]
        assert 1 + max(scene.meta["levels"]) == scene.meta["num_levels"]
        assert result.attempts == 1 + sum(result.rejections.values())
        carriers = {b for _, b in deps}
        for o, level, orientation in zip(
            scene.objects, scene.meta["levels"], scene.meta["orientations"], strict=True
        ):
            rest = next(r for r in get_class(o.shape).resting if r.name == orientation)
            if level == 0:
                assert o.shape in BASE_CLASSES and Role.BASE in rest.roles, (kind, o)
            if o.id in carriers:
                assert Role.SUPPORT in rest.roles or level == 0, (kind, o)


def test_designed_levels_pyramid_of_six_and_towers():
    pyramids = [pyramid(np.random.default_rng(s), Limits(6, 3, 3, 0.002)) for s in range(40)]
    cubes = [d for d in pyramids if d.blocks[0].block_type == ("cube", "upright")]
    assert cubes, "no pyramid of cubes in 40 draws"
    assert [b.level for b in cubes[0].blocks] == [0, 0, 0, 1, 1, 2]
    assert [len(b.supports) for b in cubes[0].blocks] == [0, 0, 0, 2, 2, 2]
    for n in range(2, 7):
        design = tower(np.random.default_rng(n), Limits(n, n, n, 0.002))
        assert design.num_levels == len(design.blocks) == n
        assert len({b.block_type for b in design.blocks}) == 1


def test_generated_pyramid_and_tower_have_their_levels(generated):
    assert sorted(generated["pyramid"].scene.meta["levels"]) == [0, 0, 0, 1, 1, 2]
    assert generated["tower"].scene.meta["levels"] == [0, 1, 2, 3, 4]
    assert len({o.shape for o in generated["tower"].scene.objects}) == 1


def _assert_same_scene(a, b):
    assert [o.shape for o in a.objects] == [o.shape for o in b.objects]
    assert sorted(a.dependencies) == sorted(b.dependencies)
    pa = np.array([o.pose.position for o in a.objects])
    pb = np.array([o.pose.position for o in b.objects])
    np.testing.assert_allclose(pa, pb, atol=1e-5)
    qa = np.array([o.pose.orientation for o in a.objects])
    qb = np.array([o.pose.orientation for o in b.objects])
    dots = np.abs(np.sum(qa * qb, axis=1))
    assert np.all(dots > 1 - 1e-6)


def test_same_seed_gives_the_same_scene(generated):
    for kind in ("wall", "split_level"):
        with CompactGenerator(config(kind)) as other:
            again = other.generate(11)
        _assert_same_scene(again.scene, generated[kind].scene)
        assert again.scene.meta["kind"] == kind


def test_stability_check_reports_nothing(generated, world):
    for kind, result in generated.items():
        assert stability_problems(result.scene, world=world) == [], kind


def test_initial_layouts_of_compact_scenes(generated, world):
    for kind, result in generated.items():
        initial = generate_initial_layout(result.scene, 5, world=world)
        assert sorted(o.shape for o in initial.objects) == sorted(
            o.shape for o in result.scene.objects
        ), kind
        assert sorted(initial.meta["target_ids"]) == sorted(result.scene.ids)


def test_default_ranges_compose_companion_structures(world):
    with CompactGenerator(CompactConfig(), world) as gen:
        scenes = [gen.generate(seed).scene for seed in range(3)]
    for scene in scenes:
        assert 8 <= len(scene.objects) <= 10 and scene.meta["num_levels"] == 3
        assert len(scene.meta["structures"]) == len(scene.objects)
        assert scene.meta["kinds"][0] == scene.meta["kind"]


def test_factory_and_mixed_family(world):
    with pytest.raises(ValueError, match="family"):
        check_family("bogus", (8, 10), (3, 3))
    with pytest.raises(ValueError, match="levels"):
        CompactConfig(objects=(8, 10), levels=(7, 7))
    with pytest.raises(ValueError, match="kinds"):
        CompactConfig(kinds=("igloo",))
    with pytest.raises(ValueError, match="robust_trials"):
        CompactConfig(robust_trials=-1)
    mixed = make_generator("mixed", (4, 6), (2, 2), world=world)
    assert isinstance(mixed, MixedGenerator)
    families = [mixed.family_of(seed) for seed in range(40)]
    assert 10 <= families.count("compact") <= 30  # half and half, by a seeded draw
    assert families == [mixed.family_of(seed) for seed in range(40)]
    a1 = families.index("algorithm1")
    scene = mixed.generate(a1).scene
    assert scene.meta["family"] == "algorithm1"
    with StructureGenerator(GeneratorConfig(objects=(4, 6), levels=(2, 2)), world) as plain:
        reference = plain.generate(a1).scene
    assert scene.objects == reference.objects  # Algorithm 1's scene, only tagged
    compact = mixed.generate(families.index("compact")).scene
    assert compact.meta["family"] == "compact" and compact.meta["num_levels"] == 2
    mixed.close()


def test_robust_acceptance_is_applied_when_asked(world):
    cfg = CompactConfig(objects=(3, 3), levels=(3, 3), kinds=("tower",), robust_trials=1)
    with CompactGenerator(cfg, world) as gen:
        result = gen.generate(4)
    assert result.scene.meta["robust_trials"] == 1
    assert set(result.rejections) <= {"not_robust", "unstable", "collapsed_on_drop"}
