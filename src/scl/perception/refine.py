"""Instance refinement by model fitting ("explaining the points away").

The segmenter's instances are proposals. Once every proposal has a class and a fitted mesh pose,
the meshes say precisely which points each object explains, which fixes what the network got
wrong:

1. **Ownership.** Every fused point goes to the fitted object whose mesh surface is nearest, if
   within ``ownership_m`` and facing the camera that saw the point; other points are leftovers.
2. **Duplicates.** Non-maximum suppression: by decreasing explained points × fit score, a
   proposal survives when at least half of what its mesh explains is not explained by a
   survivor already (two proposals on one object — a split — both fit it; one remains).
3. **Leftovers.** Leftover points are clustered (DBSCAN on positions); clusters of at least
   ``leftover_min_points`` points are objects no proposal covered (typically two touching
   objects merged into one proposal, of which the fit took one): they become new proposals,
   classified and fitted like the others.
4. **Refit.** Poses are refined (local ICP) on the owned points.
5. **Splits.** Touching proposals whose segmenter centres nearly coincide are fitted together;
   when one mesh of a class likely there explains their union, they become one object (half a
   lying cuboid is a perfect cube, so a split cuboid would otherwise stay a cube and a shifted
   cuboid). Repeat from 1.

The result is a list of :class:`Hypothesis` with final point sets, classes and poses.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from scl.objects.catalog import get_class
from scl.perception.fusion import FusedCloud
from scl.perception.pose import (
    DepthView,
    PoseConfig,
    PoseEstimate,
    refine_pose,
    surface_distance,
)
from scl.perception.segmentation import dbscan


@dataclass(frozen=True)
class RefineConfig:
    """Knobs of :func:`refine_instances` (lengths in metres).

    Attributes:
        rounds: ownership → refit rounds.
        ownership_m: a point belongs to a mesh at most this far from it.
        min_points: proposals owning fewer points are dropped.
        leftover_eps_m, leftover_min_samples: DBSCAN of leftover points.
        leftover_min_points: leftover clusters at least this big become new proposals.
        refit_iterations: ICP steps of each refit.
        merge_hint_distance_m: two touching proposals whose segmenter centres lie closer than
            this (or one of which has none) are tested for being one object split in two.
        merge_touch_m: proposals "touch" when some of their points are this close.
        merge_min_inliers, merge_min_probability: the merged fit must explain this share of
            the union and its class be at least this probable there (two stacked cubes look
            like a cuboid; their colour and shape cues say "cube", so they stay two).
        max_merge_tests: bound on merge tests per round (each costs a classification + fit).
    """

    rounds: int = 2
    ownership_m: float = 0.003
    min_points: int = 25
    leftover_eps_m: float = 0.005
    leftover_min_samples: int = 4
    leftover_min_points: int = 60
    refit_iterations: int = 6
    merge_hint_distance_m: float = 0.02
    merge_touch_m: float = 0.005
    merge_min_inliers: float = 0.95
    merge_min_probability: float = 0.2
    max_merge_tests: int = 6


@dataclass(frozen=True)
class Hypothesis:
    """A fitted object: its points (indices into the fused cloud), class, class probabilities
    (8,), pose fit, and the segmenter's centre estimate (``None`` for leftover proposals)."""

    indices: NDArray[np.intp]
    class_index: int
    probabilities: NDArray[np.float64]
    fit: PoseEstimate
    center_hint_world: NDArray[np.float64] | None = None


FitFn = Callable[..., Hypothesis | None]
"""``fit_new(indices, centre_hint_or_None, quick=False)``: classifies and fits a new proposal;
``quick`` skips the poor-fit retries (merge tests only need a plain fit)."""


def _reach_m(class_index: int) -> float:
    ext = get_class(class_index).mesh.extents
    return 0.5 * float(np.linalg.norm(ext))


def explained_sets(
    cloud: FusedCloud, hyps: list[Hypothesis], ownership_m: float, tree: cKDTree
) -> tuple[list[NDArray[np.intp]], list[NDArray[np.float64]]]:
    """For every hypothesis, the cloud points its mesh explains (within ``ownership_m``,
    facing their camera) and their distances."""
    sets, dists = [], []
    for h in hyps:
        centre = h.fit.T_world_object[:3, 3]
        near = np.asarray(
            tree.query_ball_point(centre, _reach_m(h.class_index) + 2 * ownership_m),
            dtype=np.intp,
        )
        if len(near) == 0:
            sets.append(near)
            dists.append(np.zeros(0))
            continue
        d = surface_distance(
            h.class_index,
            h.fit.T_world_object,
            cloud.points_world[near],
            cloud.view_dirs_world[near],
        )
        ok = d <= ownership_m
        sets.append(near[ok])
        dists.append(d[ok])
    return sets, dists


def suppress_duplicates(
    n_points: int, hyps: list[Hypothesis], sets: list[NDArray[np.intp]], min_points: int
) -> list[int]:
    """Indices of the hypotheses kept by non-maximum suppression: by decreasing explained
    points × fit score, a hypothesis is kept when at least half of what it explains (and at
    least ``min_points``) is not explained by a kept one already."""
    order = sorted(range(len(hyps)), key=lambda k: -len(sets[k]) * max(hyps[k].fit.score, 1e-3))
    covered = np.zeros(n_points, dtype=bool)
    kept = []
    for k in order:
        novel = int(np.count_nonzero(~covered[sets[k]]))
        if novel >= max(min_points, 0.5 * len(sets[k])):
            kept.append(k)
            covered[sets[k]] = True
    return sorted(kept)


def ownership(
    n_points: int, sets: list[NDArray[np.intp]], dists: list[NDArray[np.float64]]
) -> NDArray[np.intp]:
    """Owner (index into the lists) of every cloud point: the nearest explaining mesh; −1 for
    leftovers."""
    best = np.full(n_points, np.inf)
    owner = np.full(n_points, -1, dtype=np.intp)
    for k, (idx, d) in enumerate(zip(sets, dists, strict=True)):
        better = d < best[idx]
        best[idx[better]] = d[better]
        owner[idx[better]] = k
    return owner


def _own(cloud, hyps, cfg, tree) -> tuple[list[Hypothesis], NDArray[np.intp]]:
    sets, dists = explained_sets(cloud, hyps, cfg.ownership_m, tree)
    keep = suppress_duplicates(len(cloud), hyps, sets, cfg.min_points)
    hyps = [hyps[k] for k in keep]
    owner = ownership(len(cloud), [sets[k] for k in keep], [dists[k] for k in keep])
    return hyps, owner


def _merge_splits(
    cloud: FusedCloud, hyps: list[Hypothesis], fit_new: FitFn, cfg: RefineConfig
) -> list[Hypothesis] | None:
    """Replace pairs of proposals that are one object split in two by one fit of their union
    (``None`` when nothing merged)."""
    pairs = []
    for a in range(len(hyps)):
        for b in range(a + 1, len(hyps)):
            ha, hb = hyps[a], hyps[b]
            if ha.center_hint_world is not None and hb.center_hint_world is not None:
                gap = float(np.linalg.norm(ha.center_hint_world - hb.center_hint_world))
                if gap > cfg.merge_hint_distance_m:
                    continue
            else:
                ta, tb = ha.fit.T_world_object[:3, 3], hb.fit.T_world_object[:3, 3]
                reach = _reach_m(ha.class_index) + _reach_m(hb.class_index)
                if np.linalg.norm(ta - tb) > reach:
                    continue
                gap = float(np.linalg.norm(ta - tb))
            pairs.append((gap, a, b))
    pairs.sort()
    used: set[int] = set()
    merged: list[Hypothesis] = []
    for _, a, b in pairs[: cfg.max_merge_tests]:
        if a in used or b in used:
            continue
        ha, hb = hyps[a], hyps[b]
        d, _ = cKDTree(cloud.points_world[ha.indices]).query(
            cloud.points_world[hb.indices], distance_upper_bound=cfg.merge_touch_m
        )
        if not np.any(np.isfinite(d)):
            continue
        union = np.union1d(ha.indices, hb.indices)
        hints = [h.center_hint_world for h in (ha, hb) if h.center_hint_world is not None]
        h = fit_new(union, np.mean(hints, axis=0) if hints else None, True)
        if h is None:
            continue
        ok = (
            h.fit.inlier_fraction >= cfg.merge_min_inliers
            and h.probabilities[h.class_index] >= cfg.merge_min_probability
            and h.fit.free_space_violation
            <= max(ha.fit.free_space_violation, hb.fit.free_space_violation) + 0.02
            and h.fit.score >= min(ha.fit.score, hb.fit.score) - 0.02
        )
        if ok:
            used.update((a, b))
            merged.append(h)
    if not merged:
        return None
    return [h for k, h in enumerate(hyps) if k not in used] + merged


def refine_instances(
    cloud: FusedCloud,
    hyps: list[Hypothesis],
    fit_new: FitFn,
    views: tuple[DepthView, ...],
    pose_config: PoseConfig,
    config: RefineConfig | None = None,
) -> list[Hypothesis]:
    """Run the refinement rounds (see the module docstring)."""
    cfg = config or RefineConfig()
    if len(cloud) == 0:
        return []
    tree = cKDTree(cloud.points_world)
    for _ in range(cfg.rounds):
        before = len(hyps)
        hyps, owner = _own(cloud, hyps, cfg, tree)
        suppressed = len(hyps) < before
        # Leftovers → new proposals.
        left = np.flatnonzero(owner < 0)
        new: list[Hypothesis] = []
        if len(left) >= cfg.leftover_min_points:
            labels = dbscan(cloud.points_world[left], cfg.leftover_eps_m, cfg.leftover_min_samples)
            for lab in np.unique(labels[labels >= 0]):
                members = left[labels == lab]
                if len(members) >= cfg.leftover_min_points:
                    h = fit_new(members, None)
                    if h is not None:
                        new.append(h)
        # Refit the kept proposals on what they own (those whose points barely changed keep
        # their fit).
        kept: list[Hypothesis] = []
        changed = False
        for k, h in enumerate(hyps):
            idx = np.flatnonzero(owner == k)
            if len(idx) < cfg.min_points:
                changed = True
                continue
            same = len(np.intersect1d(idx, h.indices, assume_unique=True))
            if same >= 0.98 * max(len(idx), len(h.indices)):
                kept.append(replace(h, indices=idx))
                continue
            changed = True
            fit = refine_pose(
                cloud.points_world[idx],
                cloud.view_dirs_world[idx],
                h.class_index,
                h.fit.T_world_object,
                views=views,
                config=pose_config,
                iterations=cfg.refit_iterations,
            )
            kept.append(replace(h, indices=idx, fit=fit))
        hyps = kept + new
        merged = _merge_splits(cloud, hyps, fit_new, cfg)
        if merged is not None:
            hyps = merged
        if not (new or changed or suppressed or merged is not None):
            break
    return finalize_ownership(cloud, hyps, cfg, tree)


def finalize_ownership(
    cloud: FusedCloud,
    hyps: list[Hypothesis],
    config: RefineConfig | None = None,
    tree: cKDTree | None = None,
) -> list[Hypothesis]:
    """Duplicate suppression and ownership once more, so that point sets match the poses."""
    cfg = config or RefineConfig()
    if not hyps or len(cloud) == 0:
        return []
    tree = tree if tree is not None else cKDTree(cloud.points_world)
    hyps, owner = _own(cloud, hyps, cfg, tree)
    final = []
    for k, h in enumerate(hyps):
        idx = np.flatnonzero(owner == k)
        if len(idx) >= cfg.min_points:
            final.append(replace(h, indices=idx))
    return final
