"""Instance refinement by model fitting: splits are merged, merges split, points re-owned."""

from __future__ import annotations

import numpy as np

from scl.perception.fusion import fuse_observation
from scl.perception.metrics import match_instances
from scl.perception.pipeline import PerceptionConfig, _fit_hypothesis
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
        _fit_hypothesis(cloud, idx, p, None, views, cfg, seed=k)
        for k, (idx, p) in enumerate(proposals)
    ]

    def fit_new(idx, hint, quick=False):
        # A perfect classifier: the class of the object most of the points belong to.
        major = int(np.bincount(ids[idx][ids[idx] >= 0]).argmax())
        return _fit_hypothesis(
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
