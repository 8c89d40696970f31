import math

import numpy as np
import pytest

from scl.core.scene import scene_to_json
from scl.objects import get_class
from scl.objects.catalog import Role
from scl.scenes.generator import (
    BASE_CLASSES,
    GenerationError,
    GeneratorConfig,
    StructureGenerator,
    split_caps,
)
from scl.sim.physics_checks import check_stability, support_graph, topological_levels
from scl.sim.world import World


@pytest.fixture(scope="module")
def generated():
    with StructureGenerator(GeneratorConfig()) as gen:
        return [gen.generate(seed) for seed in range(6)]


def test_same_seed_gives_byte_identical_scene_files(generated):
    with StructureGenerator(GeneratorConfig()) as other:
        again = other.generate(3)
    assert scene_to_json(again.scene) == scene_to_json(generated[3].scene)
    assert scene_to_json(generated[2].scene) != scene_to_json(generated[3].scene)


def test_scenes_follow_the_requested_distribution(generated):
    for result in generated:
        scene = result.scene
        assert 8 <= len(scene.objects) <= 10
        levels = scene.meta["levels"]
        assert max(levels) == 2 and scene.meta["num_levels"] == 3
        assert levels == [
            topological_levels(scene.ids, list(scene.dependencies))[i] for i in scene.ids
        ]
        for o, level, orientation in zip(
            scene.objects, levels, scene.meta["orientations"], strict=True
        ):
            rest = next(r for r in get_class(o.shape).resting if r.name == orientation)
            if scene.meta["placed_levels"][scene.ids.index(o.id)] == 0:
                assert o.shape in BASE_CLASSES and Role.BASE in rest.roles
            elif level < 2:
                assert Role.SUPPORT in rest.roles
        assert result.attempts == 1 + sum(result.rejections.values())


def test_kept_scenes_are_stable_when_reloaded_and_keep_their_ground_truth(generated):
    for result in generated[:3]:
        with World() as world:
            world.spawn_scene(result.scene)
            report = check_stability(world)
            assert report.stable, report.reason
            assert sorted(support_graph(world)) == sorted(result.scene.dependencies)


def test_bridges_and_non_axis_aligned_placements_occur():
    with StructureGenerator(GeneratorConfig()) as gen:
        scenes = [gen.generate(seed).scene for seed in range(10, 22)]
    assert sum(len(s.meta["bridges"]) for s in scenes) >= 2
    for s in scenes:
        for a in s.meta["bridges"]:
            assert sum(1 for d in s.dependencies if d[0] == a) >= 2


def test_other_buckets_and_levels():
    with StructureGenerator(GeneratorConfig(objects=(4, 6), levels=(1, 1))) as gen:
        flat = gen.generate(0).scene
    assert not flat.dependencies and max(flat.meta["levels"]) == 0
    with StructureGenerator(GeneratorConfig(objects=(10, 12), levels=(5, 5))) as gen:
        tall = gen.generate(1).scene
    assert max(tall.meta["levels"]) == 4 and 10 <= len(tall.objects) <= 12


def test_impossible_requests_fail_clearly():
    with pytest.raises(ValueError, match="levels"):
        GeneratorConfig(objects=(2, 2), levels=(3, 3))
    with pytest.raises(ValueError):
        GeneratorConfig(objects=(5, 3))
    config = GeneratorConfig(objects=(30, 30), levels=(1, 1), bounds_half_m=0.05, max_attempts=2)
    with StructureGenerator(config) as gen, pytest.raises(GenerationError, match="2 attempts"):
        gen.generate(0)


def test_split_caps():
    assert split_caps(9, 3) == (5, 3, 1)
    for n in range(5, 26):
        for k in range(1, 6):
            if k <= n:
                caps = split_caps(n, k)
                assert (
                    sum(caps) == n and min(caps) >= 1 and list(caps) == sorted(caps, reverse=True)
                )


def test_level0_respects_bounds_and_clearance(generated):
    for result in generated:
        placed = result.scene.meta["placed_levels"]
        for o, level in zip(result.scene.objects, placed, strict=True):
            if level == 0:
                assert max(abs(o.pose.position[0]), abs(o.pose.position[1])) <= 0.1 + 0.003
    assert math.isclose(GeneratorConfig().level0_clearance_m, 0.02)
    assert np.isfinite([o.pose.position for o in generated[0].scene.objects]).all()


def test_level_caps_are_validated_and_respected():
    with pytest.raises(ValueError, match="level caps"):
        GeneratorConfig(levels=(3, 3), level_caps=(4, 2))
    config = GeneratorConfig(objects=(6, 6), levels=(3, 3), level_caps=(3, 2, 1))
    with StructureGenerator(config) as gen:
        scene = gen.generate(2).scene
    assert sorted(scene.meta["placed_levels"]) == [0, 0, 0, 1, 1, 2]
