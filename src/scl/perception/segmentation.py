"""Instance segmentation of a fused scene cloud with the PointNet++ segmenter.

Objects touch in stacks and several share a class, so per-point class alone cannot separate
instances. The segmenter (:class:`scl.models.pointnet2.PointNet2Segmenter`) predicts, for every
point, a class (8 primitives + background) and the offset to its object's frame origin; points
shifted by their offsets collapse onto one tight blob per object, and blobs of touching objects
lie at least ~1.5 cm apart (the thinnest block), so density clustering of the shifted points
(DBSCAN, here in plain numpy/scipy) separates them.

Pipeline (:func:`segment_cloud`):

1. Sample a fixed number of points (``num_points``, seeded) from the fused cloud; normalise them
   to the network's scale: subtract the sample's horizontal centroid (z stays the height above
   the table) and divide by :data:`SCENE_SCALE_M`, so the PyG radii 0.2 / 0.4 mean 2 cm / 4 cm.
   Networks trained with colour take the points' RGB (in [0, 1]) as input features.
2. Run the network; shift foreground points by their offsets.
3. DBSCAN on the shifted points (``eps_m``, ``min_samples``); each cluster is an instance with
   the majority class and the median shifted point as its centre estimate.
4. Propagate instance labels to every point of the full cloud by a k-nearest-neighbour vote
   among the sampled points (points whose neighbours are background or noise stay unlabelled).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from scl.models.pointnet2 import PointNet2Segmenter
from scl.perception.fusion import FusedCloud

SCENE_SCALE_M = 0.1
"""Metres per network unit for scene clouds (see the module docstring)."""

BACKGROUND_CLASS = 8
"""Segmenter class index of background (table remnants, clutter)."""

NUM_SEGMENTER_CLASSES = 9


def normalize_scene(points_world: NDArray[np.float64]) -> tuple[NDArray[np.float32], NDArray]:
    """``(points in network units (N, 3) float32, offset (3,) m)`` with
    ``network = (world - offset) / SCENE_SCALE_M``; the offset is the horizontal centroid."""
    offset = np.zeros(3)
    if len(points_world):
        offset[:2] = points_world[:, :2].mean(axis=0)
    return ((points_world - offset) / SCENE_SCALE_M).astype(np.float32), offset


@dataclass(frozen=True)
class SegmentationConfig:
    """Knobs of :func:`segment_cloud` (lengths in metres).

    Attributes:
        num_points: points fed to the network (sampled without replacement; all if fewer).
        eps_m, min_samples: DBSCAN radius and core-point neighbour count on shifted points.
        min_points: instances with fewer sampled points are dropped (spurious blobs).
        knn: neighbours of the label propagation vote.
        max_propagation_m: full-cloud points farther than this from every sampled point stay
            unlabelled.
        seed: seed of the point sampling.
    """

    num_points: int = 2048
    eps_m: float = 0.004
    min_samples: int = 4
    min_points: int = 8
    knn: int = 3
    max_propagation_m: float = 0.01
    seed: int = 0


@dataclass(frozen=True)
class Segment:
    """One instance found in a fused cloud.

    ``indices``: indices into the fused cloud's points; ``class_votes`` (9,) share of the
    instance's sampled points per segmenter class (index 8 = background); ``center_world`` (3,)
    median offset-shifted point (an estimate of the object-frame origin, m).
    """

    indices: NDArray[np.intp]
    class_votes: NDArray[np.float64]
    center_world: NDArray[np.float64]
    sampled_points: int

    @property
    def class_index(self) -> int:
        return int(np.argmax(self.class_votes[:BACKGROUND_CLASS]))


def dbscan(points: NDArray[np.float64], eps: float, min_samples: int) -> NDArray[np.intp]:
    """DBSCAN labels (−1 = noise) of ``points``: core points have ≥ ``min_samples`` neighbours
    (themselves included) within ``eps``; clusters are connected components of core points;
    border points join the cluster of their nearest core neighbour."""
    n = len(points)
    labels = np.full(n, -1, dtype=np.intp)
    if n == 0:
        return labels
    tree = cKDTree(points)
    pairs = tree.query_pairs(eps, output_type="ndarray")
    degree = np.bincount(pairs.ravel(), minlength=n) + 1
    core = degree >= min_samples
    if not np.any(core):
        return labels
    core_pairs = pairs[core[pairs[:, 0]] & core[pairs[:, 1]]]
    core_idx = np.flatnonzero(core)
    remap = np.full(n, -1, dtype=np.intp)
    remap[core_idx] = np.arange(len(core_idx))
    graph = csr_matrix(
        (np.ones(len(core_pairs)), (remap[core_pairs[:, 0]], remap[core_pairs[:, 1]])),
        shape=(len(core_idx), len(core_idx)),
    )
    _, comp = connected_components(graph, directed=False)
    labels[core_idx] = comp
    border = np.flatnonzero(~core)
    if len(border):
        dist, nearest = cKDTree(points[core_idx]).query(points[border])
        ok = dist <= eps
        labels[border[ok]] = comp[nearest[ok]]
    return labels


@torch.no_grad()
def run_segmenter(
    model: PointNet2Segmenter,
    points_world: NDArray[np.float64],
    colors: NDArray[np.uint8] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-point class probabilities (N, 9) and predicted object centres (N, 3, world m).

    Networks trained with colour input (``config.in_channels == 3``) need ``colors`` (N, 3)
    uint8; they are fed as RGB in [0, 1]."""
    pos, _ = normalize_scene(points_world)
    device = next(model.parameters()).device
    model.eval()
    x = None
    if model.config.in_channels:
        if colors is None:
            raise ValueError("this segmenter needs per-point colours")
        x = torch.from_numpy(np.asarray(colors, dtype=np.float32) / 255.0).to(device)
    logits, offsets = model(torch.from_numpy(pos).to(device), x=x)
    probs = torch.softmax(logits, dim=1).cpu().double().numpy()
    centres = points_world + offsets.cpu().double().numpy() * SCENE_SCALE_M
    return probs, centres


@dataclass(frozen=True)
class SegmentationOutput:
    """Instances plus the segmenter's class of every fused point (nearest sampled point's
    prediction, −1 beyond ``max_propagation_m``), for class votes over any point set."""

    segments: list[Segment]
    point_class: NDArray[np.intp]

    def class_votes(self, indices: NDArray[np.intp]) -> NDArray[np.float64]:
        """Share of the points per segmenter class (9,), zeros when none is known."""
        c = self.point_class[indices]
        counts = np.bincount(c[c >= 0], minlength=NUM_SEGMENTER_CLASSES).astype(np.float64)
        total = counts.sum()
        return counts / total if total else counts


def segment_cloud(
    cloud: FusedCloud, model: PointNet2Segmenter, config: SegmentationConfig | None = None
) -> list[Segment]:
    """Instances of a fused cloud (see the module docstring); empty for an empty cloud."""
    return segment_cloud_detailed(cloud, model, config).segments


def segment_cloud_detailed(
    cloud: FusedCloud, model: PointNet2Segmenter, config: SegmentationConfig | None = None
) -> SegmentationOutput:
    """:func:`segment_cloud` with per-point classes."""
    cfg = config or SegmentationConfig()
    n = len(cloud)
    if n == 0:
        return SegmentationOutput([], np.zeros(0, dtype=np.intp))
    rng = np.random.default_rng(cfg.seed)
    if n > cfg.num_points:
        sample = np.sort(rng.choice(n, size=cfg.num_points, replace=False))
    else:
        sample = np.arange(n)
    pts = cloud.points_world[sample]
    probs, centres = run_segmenter(model, pts, cloud.colors[sample])
    cls = probs.argmax(axis=1)
    fg = np.flatnonzero(cls != BACKGROUND_CLASS)
    labels_sample = np.full(len(sample), -1, dtype=np.intp)
    if len(fg):
        labels_sample[fg] = dbscan(centres[fg], cfg.eps_m, cfg.min_samples)
    # Drop tiny clusters; renumber the rest 0..K-1.
    valid, counts = np.unique(labels_sample[labels_sample >= 0], return_counts=True)
    keep = valid[counts >= cfg.min_points]
    remap = np.full(int(labels_sample.max()) + 2 if len(labels_sample) else 1, -1, dtype=np.intp)
    remap[keep] = np.arange(len(keep))
    labels_sample = np.where(labels_sample >= 0, remap[labels_sample], -1)
    k = len(keep)
    # Propagate to the full cloud: vote among the nearest sampled points.
    knn = min(cfg.knn, len(sample))
    dist, nn = cKDTree(pts).query(cloud.points_world, k=knn)
    if knn == 1:
        dist, nn = dist[:, None], nn[:, None]
    point_class = np.where(dist[:, 0] <= cfg.max_propagation_m, cls[nn[:, 0]], -1)
    if k == 0:
        return SegmentationOutput([], point_class)
    votes = labels_sample[nn]  # (N, knn)
    votes = np.where(dist <= cfg.max_propagation_m, votes, -1)
    tally = np.zeros((n, k + 1), dtype=np.int32)
    for j in range(knn):
        np.add.at(tally, (np.arange(n), votes[:, j] + 1), 1)
    tally[:, 0] = 0  # unlabelled neighbours do not vote, unless nothing else does
    full_labels = np.where(tally.max(axis=1) > 0, tally.argmax(axis=1) - 1, -1)
    segments = []
    for j in range(k):
        members = np.flatnonzero(labels_sample == j)
        votes_j = np.bincount(cls[members], minlength=9).astype(np.float64)
        segments.append(
            Segment(
                indices=np.flatnonzero(full_labels == j),
                class_votes=votes_j / votes_j.sum(),
                center_world=np.median(centres[members], axis=0),
                sampled_points=len(members),
            )
        )
    return SegmentationOutput([s for s in segments if len(s.indices) >= 3], point_class)
