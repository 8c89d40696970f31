"""The initial layout read as blocks lying apart on the table, each seen whole."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from scl.core.scene import ObjectSpec, SceneSpec
from scl.perception.fusion import fuse_observation
from scl.perception.layout import (
    classes_from_geometry,
    classes_from_target,
    one_detection_per_block,
)

from .scenes import _rested
from .test_explain import _perceived, _render_single_colour

CUBE, CCUBOID, TCUBOID, CUBOID = 0, 2, 4, 7


def _a_layout_fitted_as(blocks, classes):
    """The layout of ``blocks`` (``(shape, rest, xy, yaw)``), seen in random colours, each
    block's own points fitted as the class given for it: the scene and the perception
    result."""
    scene = SceneSpec(
        tuple(
            ObjectSpec(k, shape, _rested(shape, rest, xy, yaw))
            for k, (shape, rest, xy, yaw) in enumerate(blocks)
        ),
        (),
    )
    seen = _render_single_colour(scene, colours="random")
    ids = fuse_observation(seen).object_ids
    return scene, _perceived(seen, [(np.flatnonzero(ids == k), c) for k, c in enumerate(classes)])


def test_a_block_of_the_initial_layout_seen_twice_is_kept_once():
    """The initial layout's blocks lie apart: a second detection standing inside another
    (here a part of a cuboid fitted again, sunk 5 mm) is the same block and goes, the one
    with fewer points; blocks that only touch side by side both stay."""
    touching = [("cuboid", "lying", (0.0, 0.0), 0.0), ("cube", "upright", (0.0, 0.0306), 0.0)]
    _, result = _a_layout_fitted_as(touching, [CUBOID, CUBE])
    assert one_detection_per_block(result) is result  # touching blocks are two blocks
    cuboid = result.objects[0]
    T_sunk = cuboid.T_world_object.copy()
    T_sunk[2, 3] -= 0.005
    part = result.segments[0][::4]
    twice = replace(cuboid, index=2, T_world_object=T_sunk, points_world=cuboid.points_world[::4])
    seen_twice = replace(
        result, objects=[*result.objects, twice], segments=[*result.segments, part]
    )
    once = one_detection_per_block(seen_twice)
    assert [d.index for d in once.objects] == [0, 1]
    assert [d.class_index for d in once.objects] == [CUBOID, CUBE]
    assert np.allclose(once.objects[0].T_world_object, cuboid.T_world_object)
    assert [len(s) for s in once.segments] == [len(s) for s in result.segments]


def test_a_block_the_classifier_misnames_takes_the_class_whose_mesh_explains_it():
    """A tcuboid on its edge (30 mm high, 15 mm wide) fitted as a cuboid: the fit is poor, the
    tcuboid's mesh explains the points, so the detection becomes a tcuboid where it stands. A
    block fitted well keeps its class."""
    apart = [("tcuboid", "edge", (0.0, 0.0), 0.4), ("cube", "upright", (0.0, 0.09), 0.0)]
    scene, misnamed = _a_layout_fitted_as(apart, [CUBOID, CUBE])
    assert misnamed.objects[0].pose_fit.score < 0.8
    named = classes_from_geometry(misnamed)
    assert [d.class_index for d in named.objects] == [TCUBOID, CUBE]
    truth = scene.objects[0].pose.position_array
    assert np.linalg.norm(named.objects[0].pose.position_array - truth) < 0.003
    assert named.objects[1] is misnamed.objects[1]


def test_an_initial_block_read_as_another_class_than_its_colour_in_the_target_takes_it():
    """One colour per block in both scenes. The initial layout shows a cuboid whole, which it
    reads as a ccuboid (notch down, hidden); the target reads it a cuboid, and the ccuboid's
    mesh explains the target's points poorly: the inventory takes the cuboid. The other pair
    (the target misreads a ccuboid whose notch it shows as a cuboid; the initial layout's
    ccuboid explains the target's points better) is left for the reading against the
    inventory."""
    target_blocks = [("cuboid", "lying", (0.0, 0.0), 0.3), ("ccuboid", "cradle", (0.0, 0.1), 0.0)]
    initial_blocks = [("cuboid", "lying", (0.1, 0.0), 1.0), ("ccuboid", "arch", (0.1, 0.1), 0.5)]
    _, target = _a_layout_fitted_as(target_blocks, [CUBOID, CUBOID])
    _, initial = _a_layout_fitted_as(initial_blocks, [CCUBOID, CCUBOID])
    mended = classes_from_target(target, initial)
    assert [d.class_index for d in mended.objects] == [CUBOID, CCUBOID]
    assert mended.objects[1] is initial.objects[1]
    grey = np.array([1 / 3, 1 / 3])  # blocks of one colour: the colour names none of them
    target, initial = (
        replace(r, objects=[replace(d, chromaticity=grey) for d in r.objects])
        for r in (target, initial)
    )
    assert [d.class_index for d in classes_from_target(target, initial).objects] == [CCUBOID] * 2
