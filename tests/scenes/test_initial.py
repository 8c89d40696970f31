import numpy as np

from scl.scenes.generator import GeneratorConfig, StructureGenerator
from scl.scenes.initial import generate_initial_layout
from scl.sim.physics_checks import check_stability, support_graph
from scl.sim.world import World


def test_initial_layout_is_flat_stable_permuted_and_in_the_staging_area():
    with StructureGenerator(GeneratorConfig()) as gen:
        target = gen.generate(5).scene
        layout = generate_initial_layout(target, 11, world=gen.world)
        again = generate_initial_layout(target, 11, world=gen.world)
    assert layout == again
    assert sorted(layout.ids) == list(range(len(target.objects)))
    # Correspondence only in meta; shapes match one to one.
    tid = layout.meta["target_ids"]
    assert sorted(tid) == sorted(target.ids)
    for o, t in zip(layout.objects, tid, strict=True):
        assert o.shape == target.object(t).shape
    assert not layout.dependencies
    cx, cy = layout.meta["staging_center_xy"]
    xy = np.array([o.pose.position[:2] for o in layout.objects])
    assert (np.abs(xy[:, 0] - cx) < 0.2).all() and (np.abs(xy[:, 1] - cy) < 0.15).all()
    target_xy = np.array([o.pose.position[:2] for o in target.objects])
    assert xy[:, 1].min() > target_xy[:, 1].max()  # beside the build area, not on it
    with World() as world:
        world.spawn_scene(layout)
        assert check_stability(world).stable
        assert support_graph(world) == []  # no stacking
