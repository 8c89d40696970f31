"""The target's interpretation reconciled with the inventory: merged, split and missed blocks."""

from __future__ import annotations

import numpy as np
import pytest

from scl.core.scene import ObjectSpec, SceneSpec
from scl.perception.explain import ExplainConfig, explain_inventory
from scl.perception.fusion import fuse_observation
from scl.perception.pipeline import (
    PerceptionConfig,
    PerceptionModels,
    PerceptionResult,
    detected_object,
    fit_hypothesis,
)
from scl.perception.pose import DepthView
from scl.perception.refine import Hypothesis

from .scenes import _rested

NO_MODELS = PerceptionModels(None, None)  # classes come from the fits; embeddings are zeros


def _render_single_colour(scene: SceneSpec, seed: int = 3, colours: str = "single"):
    """The scene as the cameras see it with every block of one colour (no colour seams), or
    with ``colours="random"``, a random colour per block."""
    from scl.sim.camera import DepthNoise, default_rig
    from scl.sim.sensors import Appearance
    from scl.sim.world import World

    world = World(appearance=Appearance(colours, seed))
    try:
        world.spawn_scene(scene)
        return world.observe(
            default_rig(resolution=256), rng=np.random.default_rng(seed), noise=DepthNoise.default()
        )
    finally:
        world.close()


def _perceived(
    obs, proposals: list[tuple[np.ndarray, int]], certainty: float = 0.99
) -> PerceptionResult:
    """A perception result whose detections are ``(point indices, class)`` fitted as given,
    each with probability ``certainty`` for its class."""
    cloud = fuse_observation(obs)
    views = DepthView.from_observation(obs)
    cfg = PerceptionConfig()
    objects, segments = [], []
    for k, (idx, c) in enumerate(proposals):
        p = np.eye(8)[c] * certainty + (1.0 - certainty) / 8
        h = fit_hypothesis(cloud, idx, p, None, views, cfg, seed=k, classes=[c])
        objects.append(
            detected_object(
                k, cloud, idx, c, p, p, np.zeros(256, np.float32), h.fit.pose, 0.9, h.fit,
                None, None, None,
            )
        )  # fmt: skip
        segments.append(idx)
    return PerceptionResult(objects, cloud, segments, {}, views)


def _inventory(classes: list[int]):
    """Inventory detections of these classes (only the class matters)."""
    return [type("Seen", (), {"class_index": c, "chromaticity": None})() for c in classes]


def _near_truth(result: PerceptionResult, scene: SceneSpec, tol_m: float = 0.004) -> bool:
    """Every block of ``scene`` has a detection of its class within ``tol_m``, one each."""
    left = list(result.objects)
    for obj in scene.objects:
        hit = [
            d
            for d in left
            if d.class_index == obj.class_index
            and np.linalg.norm(d.pose.position_array - obj.pose.position_array) < tol_m
        ]
        if not hit:
            return False
        left.remove(hit[0])
    return not left


def _two_cubes_in_a_row() -> SceneSpec:
    """Two cubes side by side, 0.5 mm apart: one lying cuboid to the eye."""
    return SceneSpec(
        (
            ObjectSpec(0, "cube", _rested("cube", "upright", (-0.01525, 0.0), 0.0)),
            ObjectSpec(1, "cube", _rested("cube", "upright", (0.01525, 0.0), 0.0)),
        ),
        (),
    )


@pytest.fixture(scope="module")
def two_cubes_in_a_row():
    scene = _two_cubes_in_a_row()
    return scene, _render_single_colour(scene)


def test_two_touching_cubes_seen_as_one_cuboid_become_two_cubes_where_colours_differ():
    scene = _two_cubes_in_a_row()
    obs = _render_single_colour(scene, seed=1, colours="random")
    cloud = fuse_observation(obs)
    from scl.perception.refine import chromaticity

    medians = [np.median(chromaticity(cloud.colors[cloud.object_ids == k]), axis=0) for k in (0, 1)]
    assert np.linalg.norm(medians[0] - medians[1]) > 0.08  # the seed gives two clear colours
    both = np.flatnonzero(cloud.object_ids >= 0)
    merged = _perceived(obs, [(both, 7)])
    assert merged.objects[0].pose_fit.inlier_fraction > 0.9  # the cuboid explains them well
    out = explain_inventory(merged, _inventory([0, 0]), NO_MODELS)
    assert _near_truth(out, scene), [(d.class_index, d.pose.position) for d in out.objects]
    assert len(out.segments) == len(out.objects) == 2


def test_alike_blocks_of_one_colour_are_not_split_on_the_counts_alone(two_cubes_in_a_row):
    """One good cuboid fit of one colour: the counts say two cubes, nothing else does (a real
    cuboid elsewhere would be split as readily), so the detection stays."""
    _, obs = two_cubes_in_a_row
    cloud = fuse_observation(obs)
    merged = _perceived(obs, [(np.flatnonzero(cloud.object_ids >= 0), 7)])
    out = explain_inventory(merged, _inventory([0, 0]), NO_MODELS)
    assert [d.class_index for d in out.objects] == [7]


def test_an_inventory_that_agrees_changes_nothing(two_cubes_in_a_row):
    _, obs = two_cubes_in_a_row
    cloud = fuse_observation(obs)
    both = np.flatnonzero(cloud.object_ids >= 0)
    merged = _perceived(obs, [(both, 7)])
    out = explain_inventory(merged, _inventory([7]), NO_MODELS)
    assert [d.class_index for d in out.objects] == [7]
    assert out.objects[0].pose == merged.objects[0].pose


def test_a_lying_cuboid_split_in_two_cube_detections_becomes_one_cuboid():
    scene = SceneSpec(
        (ObjectSpec(0, "cuboid", _rested("cuboid", "lying", (0.0, 0.0), 0.4)),),
        (),
    )
    obs = _render_single_colour(scene)
    cloud = fuse_observation(obs)
    idx = np.flatnonzero(cloud.object_ids == 0)
    # Split the cuboid's points across its long axis (x of the yawed frame).
    axis = np.array([np.cos(0.4), np.sin(0.4), 0.0])
    along = (cloud.points_world[idx] - cloud.points_world[idx].mean(axis=0)) @ axis
    split = _perceived(obs, [(idx[along < 0], 0), (idx[along >= 0], 0)])
    out = explain_inventory(split, _inventory([7]), NO_MODELS)
    assert _near_truth(out, scene)


def test_a_block_no_detection_covers_is_found_in_the_leftover_points():
    scene = SceneSpec(
        (
            ObjectSpec(0, "cube", _rested("cube", "upright", (-0.04, 0.0), 0.2)),
            ObjectSpec(1, "cylinder", _rested("cylinder", "upright", (0.04, 0.02), 0.0)),
        ),
        (),
    )
    obs = _render_single_colour(scene)
    cloud = fuse_observation(obs)
    seen = _perceived(obs, [(np.flatnonzero(cloud.object_ids == 0), 0)])
    out = explain_inventory(seen, _inventory([0, 1]), NO_MODELS)
    assert _near_truth(out, scene)
    # Without the cylinder in the inventory nothing is invented.
    assert len(explain_inventory(seen, _inventory([0]), NO_MODELS).objects) == 1


def test_no_inventory_leaves_the_result_as_it_is(two_cubes_in_a_row):
    _, obs = two_cubes_in_a_row
    cloud = fuse_observation(obs)
    merged = _perceived(obs, [(np.flatnonzero(cloud.object_ids >= 0), 7)])
    assert explain_inventory(merged, [], NO_MODELS) is merged


def _seen_in_colour(target: SceneSpec, initial: SceneSpec):
    """Both scenes seen with a random colour per block (the same block, the same colour in
    both), the target's fused cloud, and the inventory: each initial block's own points fitted
    as its class."""
    seen_target = _render_single_colour(target, seed=1, colours="random")
    seen_initial = _render_single_colour(initial, seed=1, colours="random")
    i_cloud = fuse_observation(seen_initial)
    blocks = [(np.flatnonzero(i_cloud.object_ids == o.id), o.class_index) for o in initial.objects]
    return seen_target, fuse_observation(seen_target), _perceived(seen_initial, blocks).objects


def test_a_cuboid_and_a_ccuboid_read_as_each_other_are_swapped_back_by_their_colours():
    """The counts agree (one of each), so only the colours say the classes are swapped: each
    detection has the colour of the other class's block on the table."""
    target = SceneSpec(
        (
            ObjectSpec(0, "cuboid", _rested("cuboid", "lying", (-0.04, 0.0), 0.2)),
            ObjectSpec(1, "ccuboid", _rested("ccuboid", "arch", (0.04, 0.0), -0.3)),
        ),
        (),
    )
    initial = SceneSpec(
        (
            ObjectSpec(0, "cuboid", _rested("cuboid", "lying", (0.0, 0.08), 1.0)),
            ObjectSpec(1, "ccuboid", _rested("ccuboid", "upright", (0.0, -0.08), 0.5)),
        ),
        (),
    )
    seen_target, t_cloud, inventory = _seen_in_colour(target, initial)
    CUBOID, CCUBOID = 7, 2
    reads = [(np.flatnonzero(t_cloud.object_ids == 0), CCUBOID)]
    reads.append((np.flatnonzero(t_cloud.object_ids == 1), CUBOID))
    swapped = _perceived(seen_target, reads, certainty=0.8)  # the notch is out of sight
    out = explain_inventory(swapped, inventory, NO_MODELS)
    assert _near_truth(out, target), [(d.class_index, d.pose.position) for d in out.objects]
    colourless = ExplainConfig(use_colours=False)
    kept = explain_inventory(swapped, inventory, NO_MODELS, explain=colourless)
    assert [d.class_index for d in kept.objects] == [CCUBOID, CUBOID]


def _one_on_the_other(
    lower: tuple[str, str], upper: tuple[str, str], upper_base_m: float, upper_yaw: float
) -> tuple[SceneSpec, SceneSpec]:
    """A target of two blocks (class, resting orientation), the upper one's base at
    ``upper_base_m`` over the lower one's centre, and an initial scene with the two apart."""
    target = SceneSpec(
        (
            ObjectSpec(0, lower[0], _rested(*lower, (0.0, 0.0), 0.3)),
            ObjectSpec(1, upper[0], _rested(*upper, (0.0, 0.0), upper_yaw, z_base=upper_base_m)),
        ),
        ((1, 0),),
    )
    initial = SceneSpec(
        (
            ObjectSpec(0, lower[0], _rested(*lower, (0.0, 0.08), 1.0)),
            ObjectSpec(1, upper[0], _rested(*upper, (0.0, -0.08), 0.5)),
        ),
        (),
    )
    return target, initial


def _a_cuboid_and_a_cube_apart() -> SceneSpec:
    """The initial scene of the two column tests: a lying cuboid (id 0) and a cube (id 1)."""
    return SceneSpec(
        (
            ObjectSpec(0, "cuboid", _rested("cuboid", "lying", (0.0, 0.08), 1.0)),
            ObjectSpec(1, "cube", _rested("cube", "upright", (0.0, -0.08), 0.5)),
        ),
        (),
    )


def test_a_column_cut_at_the_wrong_height_is_read_again_block_by_block_from_the_colours():
    """A cube on an upright cuboid, segmented at the wrong height: the cube with the cuboid's
    top as one "cuboid", the cuboid's lower part as one "cube". The counts agree with the
    inventory; only the colours say where one block ends."""
    target = SceneSpec(
        (
            ObjectSpec(0, "cuboid", _rested("cuboid", "upright", (0.0, 0.0), 0.3)),
            ObjectSpec(1, "cube", _rested("cube", "upright", (0.0, 0.0), 0.5, z_base=0.06)),
        ),
        ((1, 0),),
    )
    CUBE, CUBOID = 0, 7
    _read_right_only_by_colour(target, _a_cuboid_and_a_cube_apart(), 0.045, CUBE, CUBOID)


def _read_right_only_by_colour(
    target: SceneSpec, initial: SceneSpec, cut_m: float, low_class: int, high_class: int
) -> None:
    """``target``'s column detected cut at the height ``cut_m``, the upper part as
    ``high_class`` and the lower as ``low_class``: explained against ``initial``'s inventory it
    is read right with the colours, and not without them."""
    seen_target, t_cloud, inventory = _seen_in_colour(target, initial)
    z = t_cloud.points_world[:, 2]
    block = t_cloud.object_ids >= 0
    high, low = np.flatnonzero(block & (z > cut_m)), np.flatnonzero(block & (z <= cut_m))
    cut = _perceived(seen_target, [(high, high_class), (low, low_class)])
    out = explain_inventory(cut, inventory, NO_MODELS)
    assert _near_truth(out, target), [(d.class_index, d.pose.position) for d in out.objects]
    colourless = ExplainConfig(use_colours=False)
    kept = explain_inventory(cut, inventory, NO_MODELS, explain=colourless)
    assert not _near_truth(kept, target)


def test_a_column_read_with_its_two_blocks_swapped_is_read_again_by_the_colours_classes():
    """A scuboid on a cube, cut at the scuboid's height: a "scuboid" at the bottom, a "cube"
    over it. Both readings explain the column's surface alike and match the inventory's
    counts; only the colours say which block is which, so the reading by colour is taken for
    the points it gives to blocks of their colours' classes."""
    target, initial = _one_on_the_other(("cube", "upright"), ("scuboid", "flat"), 0.03, 0.4)
    CUBE, SCUBOID = 0, 3
    _read_right_only_by_colour(target, initial, 0.015, SCUBOID, CUBE)


def test_a_cube_read_as_a_cuboid_reaching_into_its_support_is_read_again_by_its_colour():
    """A cube on a lying cuboid, its detection holding the cuboid's points under it as well:
    one upright "cuboid" through both. The counts say a cube is missing and a cuboid too many;
    the colours say which points are the cube. The reading by colour (here the only stage)
    explains about as many points as the wrong one, and it is taken because it brings the
    counts to the inventory's."""
    target = SceneSpec(
        (
            ObjectSpec(0, "cuboid", _rested("cuboid", "lying", (0.0, 0.0), 0.0)),
            ObjectSpec(1, "cube", _rested("cube", "upright", (0.015, 0.0), 0.0, z_base=0.03)),
        ),
        ((1, 0),),
    )
    seen_target, t_cloud, inventory = _seen_in_colour(target, _a_cuboid_and_a_cube_apart())
    x = t_cloud.points_world[:, 0]
    ids = t_cloud.object_ids
    column = np.flatnonzero((ids == 1) | ((ids == 0) & (x > 0.0)))
    rest = np.flatnonzero((ids == 0) & (x <= 0.0))
    CUBOID = 7
    read = _perceived(seen_target, [(column, CUBOID), (rest, CUBOID)])
    by_colour_alone = ExplainConfig(class_fit_slack=-1.0, max_rounds=0)  # no other stage
    out = explain_inventory(read, inventory, NO_MODELS, explain=by_colour_alone)
    assert _near_truth(out, target), [(d.class_index, d.pose.position) for d in out.objects]


def test_colour_fits_replace_the_detections_whose_points_they_own_for_the_most_part():
    """The reading by colour: a detection gives way to the colour fits when they own more than
    half of its points, and stays otherwise."""
    from types import SimpleNamespace

    from scl.perception.explain import _giving_way

    def hyp(indices):
        return SimpleNamespace(indices=np.asarray(indices, dtype=np.intp))

    straddling, aside = hyp(range(0, 10)), hyp(range(20, 30))
    fit = hyp(range(4, 16))  # 6 of the straddling detection's 10 points, none of the other's
    reading, taken = _giving_way([straddling, aside], [fit], 40)
    assert [id(h) for h in reading] == [id(aside), id(fit)]
    assert np.flatnonzero(taken).tolist() == list(range(4, 16))
    fit = hyp(range(6, 16))  # 4 of 10: the detection stays beside the fit
    reading, _ = _giving_way([straddling, aside], [fit], 40)
    assert [id(h) for h in reading] == [id(straddling), id(aside), id(fit)]


def test_a_block_seen_in_parts_is_fitted_from_all_of_them():
    """The reading by colour fits a block from every part of its colour one block could have
    made (the two ends of a lying block with another on its middle), not from the largest
    part alone; a part farther than the block's diameter stays out."""
    from scl.perception.explain import _one_block

    rng = np.random.default_rng(0)
    end_a = rng.normal((0.0, 0.0, 0.0), 0.002, (60, 3))
    end_b = rng.normal((0.045, 0.0, 0.0), 0.002, (30, 3))
    far = rng.normal((0.2, 0.0, 0.0), 0.002, (40, 3))
    speck = rng.normal((0.02, 0.01, 0.0), 0.001, (3, 3))
    points = np.concatenate([end_a, end_b, far, speck])
    labels = np.repeat([0, 1, 2, 3], [60, 30, 40, 3])
    taken = _one_block(points, labels, reach_m=0.07, min_points=25)
    assert taken.tolist() == [True] * 90 + [False] * 43
    taken = _one_block(points, labels, reach_m=0.03, min_points=25)  # the ends are too far apart
    assert taken.tolist() == [True] * 60 + [False] * 73
    assert not _one_block(points, np.full(len(points), -1), 0.07, 25).any()


def test_a_lying_block_split_by_the_block_across_its_middle_is_read_again_by_its_colour():
    """A flat tcuboid with a cuboid lying across its middle, detected as two "cubes" (its two
    ends, which the cameras see apart) and the cuboid: the reading by colour fits the tcuboid
    from both ends."""
    target, initial = _one_on_the_other(("tcuboid", "flat"), ("cuboid", "lying"), 0.015, 0.3)
    seen_target, t_cloud, inventory = _seen_in_colour(target, initial)
    ids = t_cloud.object_ids
    xy = t_cloud.points_world[:, :2] - t_cloud.points_world[ids == 0, :2].mean(axis=0)
    long_axis = np.linalg.svd(xy[ids == 0], full_matrices=False)[2][0]
    along = xy @ long_axis
    CUBE, CUBOID = 0, 7
    read = _perceived(
        seen_target,
        [
            (np.flatnonzero((ids == 0) & (along > 0)), CUBE),
            (np.flatnonzero((ids == 0) & (along <= 0)), CUBE),
            (np.flatnonzero(ids == 1), CUBOID),
        ],
    )
    by_colour_alone = ExplainConfig(max_rounds=0)  # no other stage
    out = explain_inventory(read, inventory, NO_MODELS, explain=by_colour_alone)
    assert _near_truth(out, target), [(d.class_index, d.pose.position) for d in out.objects]


def test_the_search_result_settles_a_block_fitted_again_into_the_block_below():
    """A block the search fitted again (another class, a colour fit) may stand in the block
    below; the result puts it back on that block's top."""
    from collections import Counter
    from dataclasses import replace

    from scl.core.geometry import Pose
    from scl.perception.explain import _Search

    target = SceneSpec(
        (
            ObjectSpec(0, "cuboid", _rested("cuboid", "lying", (0.0, 0.0), 0.0)),
            ObjectSpec(1, "cube", _rested("cube", "upright", (0.015, 0.0), 0.0, z_base=0.03)),
        ),
        ((1, 0),),
    )
    seen, cloud, _ = _seen_in_colour(target, _a_cuboid_and_a_cube_apart())
    CUBE, CUBOID = 0, 7
    ids = cloud.object_ids
    read = _perceived(seen, [(np.flatnonzero(ids == 0), CUBOID), (np.flatnonzero(ids == 1), CUBE)])
    search = _Search(read, NO_MODELS, PerceptionConfig(), ExplainConfig(), Counter([CUBOID, CUBE]))
    hyps = [
        Hypothesis(seg, d.class_index, d.class_probabilities, d.pose_fit, d.center_world)
        for d, seg in zip(read.objects, read.segments, strict=True)
    ]
    sunk = Pose.from_arrays(
        hyps[1].fit.pose.position_array - (0.0, 0.0, 0.006), hyps[1].fit.pose.orientation_array
    )
    hyps[1] = replace(hyps[1], fit=replace(hyps[1].fit, pose=sunk, T_world_object=sunk.as_matrix()))
    out = search.result(hyps)
    assert _near_truth(out, target, tol_m=0.002), [d.pose.position for d in out.objects]
