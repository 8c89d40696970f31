"""Instance refinement by model fitting: splits are merged, merges split, points re-owned."""

from __future__ import annotations

import numpy as np

from scl.perception.fusion import fuse_observation
from scl.perception.metrics import match_instances
from scl.perception.pipeline import PerceptionConfig, fit_hypothesis
from scl.perception.pose import DepthView
from scl.perception.refine import RefineConfig, refine_instances, suppress_duplicates


def test_suppression_keeps_one_of_two_proposals_explaining_the_same_points():
    class _H:
        def __init__(self, score):
            self.fit = type("F", (), {"score": score})()

    sets = [np.arange(0, 100), np.arange(10, 100), np.arange(200, 260), np.arange(50, 120)]
    hyps = [_H(0.9), _H(0.99), _H(0.95), _H(0.9)]
    kept = suppress_duplicates(300, hyps, sets, min_points=25)
    # 0 is kept (largest); 1 explains nothing new; 2 is disjoint; 3 adds 20 of 70 (< half).
    assert kept == [0, 2]


def test_refinement_repairs_a_split_and_a_merge(scene_and_obs):
    scene, obs = scene_and_obs
    cloud = fuse_observation(obs)
    views = DepthView.from_observation(obs)
    cfg = PerceptionConfig()
    ids = cloud.object_ids

    def onehot(oid):
        return np.eye(8)[scene.object(oid).class_index]

    # Proposals: the tcuboid and the pyramid merged into one; the cylinder split in two halves;
    # the others correct. (A cube merged with the cuboid it stands on would be a different
    # matter: a column of the two looks like a cuboid over a cube as much as like a cube over
    # a cuboid — geometry alone cannot tell, which is why the segmenter sees colour too.)
    cyl = np.flatnonzero(ids == 2)
    order = np.argsort(cloud.points_world[cyl, 2])
    proposals = [
        (np.flatnonzero((ids == 4) | (ids == 5)), onehot(4)),
        (cyl[order[: len(cyl) // 2]], onehot(2)),
        (cyl[order[len(cyl) // 2 :]], onehot(2)),
    ] + [(np.flatnonzero(ids == k), onehot(k)) for k in (0, 1, 3)]
    hyps = [
        fit_hypothesis(cloud, idx, p, None, views, cfg, seed=k)
        for k, (idx, p) in enumerate(proposals)
    ]

    def fit_new(idx, hint, quick=False):
        # A perfect classifier: the class of the object most of the points belong to.
        major = int(np.bincount(ids[idx][ids[idx] >= 0]).argmax())
        return fit_hypothesis(
            cloud, idx, onehot(major), hint, views, cfg, seed=99, fallback=not quick
        )

    final = refine_instances(cloud, hyps, fit_new, views, cfg.pose, RefineConfig())
    m = match_instances(ids, [h.indices for h in final])
    assert m.recovered == len(scene.objects) and m.false_detections == 0
    for g, oid in enumerate(m.gt_ids):
        h = final[m.matched_pred[g]]
        obj = scene.object(int(oid))
        assert h.class_index == obj.class_index, obj.shape
        assert np.linalg.norm(h.fit.pose.position_array - obj.pose.position_array) < 0.003


def _render_colored(scene, mode: str, seed: int = 3):
    from scl.sim.camera import DepthNoise, default_rig
    from scl.sim.sensors import Appearance
    from scl.sim.world import World

    world = World(appearance=Appearance(mode, seed))
    try:
        world.spawn_scene(scene)
        rig = default_rig(resolution=256)
        return world.observe(rig, rng=np.random.default_rng(seed), noise=DepthNoise.default())
    finally:
        world.close()


def _perfect_fit_new(cloud, scene, views, cfg):
    ids = cloud.object_ids

    def fit_new(idx, hint, quick=False):
        major = int(np.bincount(ids[idx][ids[idx] >= 0]).argmax())
        p = np.eye(8)[scene.object(major).class_index]
        return fit_hypothesis(cloud, idx, p, hint, views, cfg, seed=99, fallback=not quick)

    return fit_new


def _stacked_cubes():
    from perception.scenes import _rested
    from scl.core.scene import ObjectSpec, SceneSpec

    return SceneSpec(
        (
            ObjectSpec(0, "cube", _rested("cube", "upright", (0.0, 0.0), 0.2)),
            ObjectSpec(1, "cube", _rested("cube", "upright", (0.0, 0.0), 0.2, z_base=0.03)),
        ),
        ((1, 0),),
    )


def test_colour_seam_separates_two_blocks_and_ignores_shading():
    from scl.perception.refine import colour_seam

    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.uniform(0, 0.03, (300, 3)), rng.uniform(0, 0.03, (300, 3))])
    pts[300:, 2] += 0.03  # the second block stands on the first
    red, teal = np.array([200, 60, 50]), np.array([40, 150, 160])
    shade = rng.uniform(0.5, 1.0, (600, 1))  # faces lit differently
    two = np.concatenate([np.tile(red, (300, 1)), np.tile(teal, (300, 1))]) * shade
    one = np.tile(red, (600, 1)) * shade
    seam = colour_seam(pts, np.clip(two + rng.normal(0, 3, two.shape), 0, 255).astype(np.uint8))
    assert seam.minor_share > 0.45 and seam.separation > 0.2 and seam.coherence > 0.9
    assert set(np.flatnonzero(seam.labels == seam.labels[0])) == set(range(300))
    flat = colour_seam(pts, np.clip(one + rng.normal(0, 3, one.shape), 0, 255).astype(np.uint8))
    assert flat.separation < 0.03 or flat.coherence < 0.7


def test_two_stacked_cubes_of_different_colour_are_told_apart_from_a_cuboid():
    """A column of two cubes is one upright cuboid to the mesh; their colours show the seam.
    With one colour for every block there is no seam, and the column stays one fit."""

    scene = _stacked_cubes()
    cfg = PerceptionConfig()
    results = {}
    for mode in ("random", "single"):
        obs = _render_colored(scene, mode)
        cloud = fuse_observation(obs)
        views = DepthView.from_observation(obs)
        both = np.flatnonzero(cloud.object_ids >= 0)
        cuboid = fit_hypothesis(cloud, both, np.eye(8)[7], None, views, cfg, seed=0)
        assert cuboid.fit.inlier_fraction > 0.95  # the merge explains the points perfectly
        fit_new = _perfect_fit_new(cloud, scene, views, cfg)
        results[mode] = refine_instances(cloud, [cuboid], fit_new, views, cfg.pose)
    colours = np.array(
        list(
            __import__("scl.sim.sensors", fromlist=["Appearance"])
            .Appearance("random", 3)
            .colors([(0, "cube"), (1, "cube")])
            .values()
        )
    )
    assert np.linalg.norm(colours[0, :3] - colours[1, :3]) > 0.2  # the premise: two colours
    split = results["random"]
    assert sorted(h.class_index for h in split) == [0, 0]
    truth = sorted(o.pose.position_array[2] for o in scene.objects)
    got = sorted(h.fit.pose.position_array[2] for h in split)
    assert np.allclose(got, truth, atol=0.003)
    assert [h.class_index for h in results["single"]] == [7]


def _a_cube_on_a_cylinder_fitted():
    """An upright cylinder with a cube on top, seen by one camera, each block fitted on its own
    points: the fused cloud, the two fits and their true positions."""
    from perception.scenes import _rested
    from scl.core.scene import ObjectSpec, SceneSpec

    scene = SceneSpec(
        (
            ObjectSpec(0, "cylinder", _rested("cylinder", "upright", (0.0, 0.0), 0.0)),
            ObjectSpec(1, "cube", _rested("cube", "upright", (0.0, 0.0), 0.4, z_base=0.06)),
        ),
        ((1, 0),),
    )
    obs = _render_colored(scene, "single")
    cloud = fuse_observation(obs)
    views = DepthView.from_observation(obs)
    cfg = PerceptionConfig()
    hyps = []
    for obj in scene.objects:
        idx = np.flatnonzero(cloud.object_ids == obj.id)
        hyps.append(
            fit_hypothesis(cloud, idx, np.eye(8)[obj.class_index], None, views, cfg, seed=1)
        )
    return cloud, hyps, [h.fit.pose.position_array.copy() for h in hyps]


def _moved(h, offset_m):
    """``h`` translated by ``offset_m`` (x, y, z)."""
    from dataclasses import replace

    from scl.core.geometry import Pose

    position = h.fit.pose.position_array + np.asarray(offset_m, dtype=np.float64)
    pose = Pose.from_arrays(position, h.fit.pose.orientation_array)
    return replace(h, fit=replace(h.fit, pose=pose, T_world_object=pose.as_matrix()))


def test_a_fit_floating_over_nothing_is_lowered_onto_the_table():
    """An upright cylinder whose top is hidden under a block slides along its axis at no cost
    to the fit; raised 12 mm with nothing under its foot, it is put back on the table, and
    the block on top, which rests on the cylinder, stays where it is."""
    from scipy.spatial import cKDTree

    from scl.perception.refine import settle_unsupported

    cloud, hyps, truth = _a_cube_on_a_cylinder_fitted()
    hyps[0] = _moved(hyps[0], (0, 0, 0.012))
    tree = cKDTree(cloud.points_world)
    settled, moved = settle_unsupported(cloud, hyps, RefineConfig(), tree)
    assert moved
    assert abs(settled[0].fit.pose.position_array[2] - truth[0][2]) < 0.002
    assert np.allclose(settled[1].fit.pose.position_array, truth[1])
    _, moved_again = settle_unsupported(cloud, settled, RefineConfig(), tree)
    assert not moved_again  # both rest on something now


def test_a_fit_standing_in_the_block_below_is_raised_onto_it():
    """A block seen from the side slides down into its support; 8 mm into the cylinder, the
    cube is put back on the cylinder's top, which stays where it is."""
    from scipy.spatial import cKDTree

    from scl.perception.refine import settle_unsupported

    cloud, hyps, truth = _a_cube_on_a_cylinder_fitted()
    hyps[1] = _moved(hyps[1], (0, 0, -0.008))
    tree = cKDTree(cloud.points_world)
    settled, moved = settle_unsupported(cloud, hyps, RefineConfig(), tree)
    assert moved
    assert abs(settled[1].fit.pose.position_array[2] - truth[1][2]) < 0.002
    assert np.allclose(settled[0].fit.pose.position_array, truth[0])


def test_a_fit_sunk_into_the_table_is_raised_onto_it():
    """A block seen by a few points under another sinks into the table by millimetres (less
    than the table check refuses); 5 mm down, the cylinder is put back on the table."""
    from scipy.spatial import cKDTree

    from scl.perception.refine import settle_unsupported

    cloud, hyps, truth = _a_cube_on_a_cylinder_fitted()
    hyps[0] = _moved(hyps[0], (0, 0, -0.005))
    tree = cKDTree(cloud.points_world)
    settled, moved = settle_unsupported(cloud, hyps, RefineConfig(), tree)
    assert moved
    assert abs(settled[0].fit.pose.position_array[2] - truth[0][2]) < 0.002
    _, untouched = settle_unsupported(cloud, settled, RefineConfig(), tree)
    assert not untouched


def test_both_blocks_of_a_raised_column_settle_from_the_lowest_foot_up():
    """The cylinder raised 10 mm and the cube on it raised with it: the cylinder goes back
    to the table first, then the cube onto where the cylinder's top now is."""
    from scipy.spatial import cKDTree

    from scl.perception.refine import settle_unsupported

    cloud, hyps, truth = _a_cube_on_a_cylinder_fitted()
    hyps = [_moved(h, (0, 0, 0.010)) for h in hyps]
    tree = cKDTree(cloud.points_world)
    settled, moved = settle_unsupported(cloud, hyps, RefineConfig(), tree)
    assert moved
    for h, z in zip(settled, truth, strict=True):
        assert abs(h.fit.pose.position_array[2] - z[2]) < 0.002


def test_final_ownership_suppresses_duplicates_unless_told_the_fits_are_apart():
    """Two fits of one cylinder 1.5 mm apart: by default one is suppressed; with
    ``suppress=False`` (the inventory search judged its blocks apart already) both stay and
    share the points by nearness."""
    from scl.perception.refine import finalize_ownership

    cloud, hyps, _ = _a_cube_on_a_cylinder_fitted()
    three = [*hyps, _moved(hyps[0], (0.0015, 0, 0))]
    assert len(finalize_ownership(cloud, three)) == 2
    kept = finalize_ownership(cloud, three, suppress=False)
    assert len(kept) == 3
    assert len(np.intersect1d(kept[0].indices, kept[2].indices)) == 0
