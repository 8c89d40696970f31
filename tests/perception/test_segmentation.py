"""Segmentation: DBSCAN, instance matching, the segment pipeline with a stand-in network."""

from __future__ import annotations

import numpy as np
import torch

from scl.models.pointnet2 import PointNet2SegmenterConfig
from scl.perception.fusion import fuse_observation
from scl.perception.metrics import match_instances
from scl.perception.segmentation import (
    BACKGROUND_CLASS,
    SCENE_SCALE_M,
    SegmentationConfig,
    dbscan,
    normalize_scene,
    segment_cloud,
)


def test_dbscan_separates_blobs_and_marks_noise():
    rng = np.random.default_rng(0)
    a = rng.normal([0, 0, 0], 0.001, (50, 3))
    b = rng.normal([0.015, 0, 0], 0.001, (50, 3))  # 1.5 cm away: the thinnest block
    noise = np.array([[0.1, 0.1, 0.1]])
    labels = dbscan(np.vstack([a, b, noise]), eps=0.004, min_samples=4)
    assert len(set(labels[:50])) == 1 and len(set(labels[50:100])) == 1
    assert labels[0] != labels[50] and labels[-1] == -1


def test_match_instances_iou_and_false_detections():
    gt = np.array([0, 0, 0, 0, 1, 1, 1, 1, -1, -1])
    preds = [np.array([0, 1, 2]), np.array([4, 5, 6, 7, 3]), np.array([8, 9])]
    m = match_instances(gt, preds)
    assert list(m.gt_ids) == [0, 1]
    assert np.isclose(m.best_iou[0], 3 / 4) and np.isclose(m.best_iou[1], 4 / 5)
    assert m.recovered == 2 and m.false_detections == 1


def test_normalize_scene_keeps_height_and_metric_scale():
    pts = np.array([[0.1, 0.3, 0.02], [0.3, 0.5, 0.06]])
    n, offset = normalize_scene(pts)
    assert np.allclose(offset, [0.2, 0.4, 0.0])
    assert np.allclose(n[:, 2], pts[:, 2] / SCENE_SCALE_M)
    assert np.allclose(n[1] - n[0], (pts[1] - pts[0]) / SCENE_SCALE_M)


class _PerfectSegmenter(torch.nn.Module):
    """Stands in for the network: answers with the ground truth of one known cloud."""

    def __init__(self, cloud, scene):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(1))
        self.config = PointNet2SegmenterConfig.light()  # geometry only
        self.cloud, self.scene = cloud, scene

    def forward(self, pos, x=None, batch=None, generator=None):
        # Undo the normalisation; the nearest fused point gives the label.
        world = self._offset + pos.double().numpy() * SCENE_SCALE_M
        d = np.linalg.norm(self.cloud.points_world[None] - world[:, None], axis=2)
        ids = self.cloud.object_ids[d.argmin(axis=1)]
        lut = {o.id: o for o in self.scene.objects}
        logits = torch.full((len(ids), 9), -10.0)
        offsets = torch.zeros(len(ids), 3)
        for k, i in enumerate(ids):
            if i in lut:
                logits[k, lut[i].class_index] = 10.0
                offsets[k] = torch.from_numpy(
                    (lut[i].pose.position_array - world[k]) / SCENE_SCALE_M
                )
            else:
                logits[k, BACKGROUND_CLASS] = 10.0
        return logits, offsets

    def set_offset(self, sample_pts):
        """The horizontal centroid that ``normalize_scene`` will subtract."""
        self._offset = np.array([*sample_pts[:, :2].mean(axis=0), 0.0])


def test_segment_cloud_recovers_touching_instances(scene_and_obs):
    scene, obs = scene_and_obs
    cloud = fuse_observation(obs)
    cfg = SegmentationConfig(num_points=1024, seed=3)
    net = _PerfectSegmenter(cloud, scene)
    rng = np.random.default_rng(cfg.seed)
    sample = np.sort(rng.choice(len(cloud), size=cfg.num_points, replace=False))
    net.set_offset(cloud.points_world[sample])
    segments = segment_cloud(cloud, net, cfg)
    m = match_instances(cloud.object_ids, [s.indices for s in segments])
    # The cube sits on the cuboid (touching), yet every object comes out separately.
    assert m.recovered == len(scene.objects) and m.false_detections == 0
    assert min(m.best_iou) > 0.9
    for g, oid in enumerate(m.gt_ids):
        seg = segments[m.matched_pred[g]]
        obj = scene.object(int(oid))
        assert seg.class_index == obj.class_index
        assert np.linalg.norm(seg.center_world - obj.pose.position_array) < 1e-6


def test_segment_cloud_of_empty_cloud_is_empty(empty_obs):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cloud = fuse_observation(empty_obs)
    assert segment_cloud(cloud, None) == []  # the network is never called
