"""Evaluation measures of the perception stages (against simulator ground truth)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scl.core.observation import BACKGROUND_ID


@dataclass(frozen=True)
class InstanceMatch:
    """Matching of predicted instances to ground-truth objects of one cloud.

    ``gt_ids`` (G,) object ids with at least one point; ``best_iou`` (G,) best IoU of each;
    ``matched_pred`` (G,) index of the predicted instance with IoU ≥ 0.5 (−1: not recovered);
    ``false_detections``: predicted instances matching no object at IoU ≥ 0.5. IoU ≥ 0.5 makes
    the matching one-to-one by itself (two sets cannot both overlap one set by more than half).
    """

    gt_ids: NDArray[np.int32]
    best_iou: NDArray[np.float64]
    matched_pred: NDArray[np.intp]
    false_detections: int

    @property
    def recovered(self) -> int:
        return int(np.count_nonzero(self.matched_pred >= 0))


def match_instances(
    gt_object_ids: NDArray[np.int32], pred_indices: list[NDArray[np.intp]], iou: float = 0.5
) -> InstanceMatch:
    """Match predicted point sets (indices into the cloud) to ground-truth labels."""
    gt_object_ids = np.asarray(gt_object_ids)
    ids = np.unique(gt_object_ids[gt_object_ids != BACKGROUND_ID]).astype(np.int32)
    n = len(gt_object_ids)
    pred_label = np.full(n, -1, dtype=np.intp)
    for k, idx in enumerate(pred_indices):
        pred_label[idx] = k
    gt_index = np.searchsorted(ids, gt_object_ids)
    gt_index = np.where(gt_object_ids == BACKGROUND_ID, -1, gt_index)
    g, p = len(ids), len(pred_indices)
    inter = np.zeros((g, p))
    both = (gt_index >= 0) & (pred_label >= 0)
    np.add.at(inter, (gt_index[both], pred_label[both]), 1)
    gt_sizes = np.bincount(gt_index[gt_index >= 0], minlength=g)
    pred_sizes = np.array([len(i) for i in pred_indices], dtype=np.float64)
    union = gt_sizes[:, None] + pred_sizes[None, :] - inter
    ious = np.where(union > 0, inter / np.maximum(union, 1), 0.0)
    best = ious.max(axis=1) if p else np.zeros(g)
    matched = np.where(best >= iou, ious.argmax(axis=1) if p else -1, -1)
    used = set(matched[matched >= 0].tolist())
    return InstanceMatch(ids, best, matched.astype(np.intp), p - len(used))
