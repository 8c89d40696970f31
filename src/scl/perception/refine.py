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

**Colour seams** (:func:`colour_split`): two blocks of different colour that one fit explains
(two stacked cubes are one upright cuboid to the mesh) show as two colour regions in its
points. A fit whose points fall into two chromaticities, each a large and spatially coherent
part, is replaced by fits of the two parts when both fit; and two proposals of clearly
different colour are never merged. Blocks of one colour (or a mono-coloured set) give no seam:
geometry alone decides there.

Each round starts with **support** (:func:`settle_unsupported`): a block rests on the table or
on another block. An upright cylinder or cuboid whose top is hidden under the block above and
whose foot is hidden by the table slides along its axis at no cost to the fit, and a segment
that holds a bit of the block above pulls it up by millimetres to centimetres; the fit then
floats with nothing under its foot (the foot of its sides then shows under it, unexplained:
that is no support). A block seen only from the side between two others slides the other way,
into the block below, and one under another block, seen by a few points, sinks into the
table. Such a fit is moved onto the nearest support, the table or another block's top,
lowered or raised out of the block or the table it stands in, when the moved pose explains
nearly as many points no other block explains; the lowest feet go first, so that a block
settles on where its support now is, and what a fit let go of becomes a leftover in the same
round.

The result is a list of :class:`Hypothesis` with final point sets, classes and poses.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from scl.core.geometry import Pose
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
        colour_min_share, colour_min_separation, colour_min_contrast, colour_min_coherence:
            a colour seam needs two chromaticity clusters each holding this share of the
            points, their means this far apart (chromaticity units), this many within-cluster
            RMS apart, and this share of each point's spatial neighbours in its own cluster.
        colour_min_inliers: each part's fit must explain this share of its points.
        support_tolerance_m: a foot this close to the table or to another block's top rests
            on it.
        support_max_drop_m, support_max_rise_m: an unsupported fit is lowered by at most
            ``support_max_drop_m``, or raised by at most ``support_max_rise_m`` out of a
            block it stands in.
        support_min_points: seen points under a foot (inside its footprint) that support it.
        support_keep_share: the moved pose must explain at least this share of the points
            only the fit explained where it was.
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
    colour_min_share: float = 0.2
    colour_min_separation: float = 0.08
    colour_min_contrast: float = 3.0
    colour_min_coherence: float = 0.9
    colour_min_inliers: float = 0.8
    support_tolerance_m: float = 0.003
    support_max_drop_m: float = 0.035
    support_max_rise_m: float = 0.015
    support_min_points: int = 15
    support_keep_share: float = 0.8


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
        if _distinct_colours(cloud, ha, hb, cfg):
            continue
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


def chromaticity(colors: NDArray[np.uint8]) -> NDArray[np.float64]:
    """``(r, g) / (r + g + b)`` of each colour (N, 2): a block's hue and saturation without
    the brightness that shading changes from face to face."""
    c = np.asarray(colors, dtype=np.float64) + 1.0
    return c[:, :2] / c.sum(axis=1, keepdims=True)


@dataclass(frozen=True)
class ColourSeam:
    """Two colour regions of one point set: ``labels`` (N,) 0/1 per point, the clusters'
    mean chromaticities and their separation measures."""

    labels: NDArray[np.intp]
    means: NDArray[np.float64]
    minor_share: float
    separation: float
    contrast: float
    coherence: float


def colour_seam(
    points_world: NDArray[np.float64], colors: NDArray[np.uint8], knn: int = 8
) -> ColourSeam:
    """The best two-colour split of a point set (2-means on chromaticity, started from the
    two most distinct colours; deterministic) and how clearly it separates."""
    x = chromaticity(colors)
    first = x[np.argmax(np.linalg.norm(x - np.median(x, axis=0), axis=1))]
    means = np.stack([first, x[np.argmax(np.linalg.norm(x - first, axis=1))]])
    labels = np.zeros(len(x), dtype=np.intp)
    for _ in range(15):
        labels = np.argmin(np.linalg.norm(x[:, None, :] - means[None], axis=2), axis=1)
        for j in range(2):
            if np.any(labels == j):
                means[j] = x[labels == j].mean(axis=0)
    counts = np.bincount(labels, minlength=2)
    within = float(np.sqrt(np.mean(np.sum((x - means[labels]) ** 2, axis=1))))
    separation = float(np.linalg.norm(means[0] - means[1]))
    k = min(knn + 1, len(x))
    _, nn = cKDTree(points_world).query(points_world, k=k)
    nn = nn.reshape(len(x), k)
    coherence = float(np.mean(labels[nn[:, 1:]] == labels[:, None])) if k > 1 else 1.0
    return ColourSeam(
        labels,
        means,
        float(counts.min() / max(len(x), 1)),
        separation,
        separation / max(within, 1e-9),
        coherence,
    )


def _seam_is_clear(seam: ColourSeam, cfg: RefineConfig) -> bool:
    return (
        seam.minor_share >= cfg.colour_min_share
        and seam.separation >= cfg.colour_min_separation
        and seam.contrast >= cfg.colour_min_contrast
        and seam.coherence >= cfg.colour_min_coherence
    )


def colour_split(
    cloud: FusedCloud, hyps: list[Hypothesis], fit_new: FitFn, cfg: RefineConfig
) -> tuple[list[Hypothesis], bool]:
    """Replace fits whose points show a clear colour seam by fits of the two parts (see the
    module docstring); ``(hypotheses, whether any split)``."""
    out: list[Hypothesis] = []
    split = False
    for h in hyps:
        if len(h.indices) < 2 * cfg.leftover_min_points:
            out.append(h)
            continue
        seam = colour_seam(cloud.points_world[h.indices], cloud.colors[h.indices])
        parts = None
        if _seam_is_clear(seam, cfg):
            parts = [fit_new(h.indices[seam.labels == j], None) for j in (0, 1)]
            if any(p is None or p.fit.inlier_fraction < cfg.colour_min_inliers for p in parts):
                parts = None
        if parts is None:
            out.append(h)
        else:
            out.extend(parts)
            split = True
    return out, split


def _distinct_colours(cloud: FusedCloud, a: Hypothesis, b: Hypothesis, cfg: RefineConfig) -> bool:
    """Whether two proposals' median chromaticities are a clear seam apart."""
    ca = np.median(chromaticity(cloud.colors[a.indices]), axis=0)
    cb = np.median(chromaticity(cloud.colors[b.indices]), axis=0)
    return float(np.linalg.norm(ca - cb)) >= cfg.colour_min_separation


@dataclass(frozen=True)
class FitExtent:
    """A fit's world-frame bounds: the lowest and highest point of its mesh and its
    horizontal bounding box ``(x_min, y_min, x_max, y_max)``."""

    bottom_m: float
    top_m: float
    box_xy: NDArray[np.float64]

    @staticmethod
    def of(h: Hypothesis) -> FitExtent:
        T = h.fit.T_world_object
        v = get_class(h.class_index).mesh.vertices @ T[:3, :3].T + T[:3, 3]
        box = np.concatenate([v[:, :2].min(axis=0), v[:, :2].max(axis=0)])
        return FitExtent(float(v[:, 2].min()), float(v[:, 2].max()), box)

    def overlaps(self, other: FitExtent, margin_m: float) -> bool:
        lo = np.maximum(self.box_xy[:2], other.box_xy[:2])
        hi = np.minimum(self.box_xy[2:], other.box_xy[2:])
        return bool(np.all(hi - lo >= margin_m))


def _support(
    k: int, extents: list[FitExtent], cloud: FusedCloud, own: NDArray[np.intp], cfg: RefineConfig
) -> str | None:
    """What fit ``k``'s foot rests on: ``"block"`` (the table or another fit's top),
    ``"points"`` (seen points, not its own, inside its footprint just under its foot: a block
    no fit explains, or the foot of its own sides when it was raised), or ``None`` (also for a
    foot sunk into the table)."""
    e = extents[k]
    tol = cfg.support_tolerance_m
    if e.bottom_m < -tol:
        return None
    if e.bottom_m <= tol:
        return "block"
    for j, other in enumerate(extents):
        if j != k and abs(other.top_m - e.bottom_m) <= tol and e.overlaps(other, 0.004):
            return "block"
    inner = e.box_xy + np.array([0.005, 0.005, -0.005, -0.005])
    p = cloud.points_world
    under = (
        (p[:, 0] >= inner[0])
        & (p[:, 0] <= inner[2])
        & (p[:, 1] >= inner[1])
        & (p[:, 1] <= inner[3])
        & (p[:, 2] >= e.bottom_m - 0.005)
        & (p[:, 2] <= e.bottom_m + 0.0015)
    )
    under[own] = False
    return "points" if int(np.count_nonzero(under)) >= cfg.support_min_points else None


def _shifted(h: Hypothesis, dz_m: float) -> Hypothesis:
    """``h`` moved vertically by ``dz_m``."""
    position = h.fit.pose.position_array + np.array([0.0, 0.0, dz_m])
    pose = Pose.from_arrays(position, h.fit.pose.orientation_array)
    return replace(h, fit=replace(h.fit, T_world_object=pose.as_matrix(), pose=pose))


def settle_unsupported(
    cloud: FusedCloud, hyps: list[Hypothesis], cfg: RefineConfig, tree: cKDTree
) -> tuple[list[Hypothesis], bool]:
    """Put fits with nothing under their foot onto the nearest support (see the module
    docstring), from the lowest foot up so that a block settles on where its support now
    is; ``(hypotheses, whether any moved)``."""
    if not hyps:
        return hyps, False
    sets, _ = explained_sets(cloud, hyps, cfg.ownership_m, tree)
    count = np.zeros(len(cloud), dtype=np.int32)
    for idx in sets:
        count[idx] += 1
    extents = [FitExtent.of(h) for h in hyps]
    out = list(hyps)
    moved = False
    for k in sorted(range(len(hyps)), key=lambda k: extents[k].bottom_m):
        e = extents[k]
        support = _support(k, extents, cloud, sets[k], cfg)
        if support == "block":
            continue
        others = count.copy()
        others[sets[k]] -= 1
        novel = int(np.count_nonzero(others[sets[k]] == 0))
        # Held up by seen points, a fit moves only where it explains more of them (they may
        # be the foot of its own sides); with nothing under it, where it explains about as many.
        wanted = novel + cfg.support_min_points if support else cfg.support_keep_share * novel
        heights = [0.0] + [
            o.top_m for j, o in enumerate(extents) if j != k and e.overlaps(o, 0.004)
        ]
        reachable = (
            z
            for z in heights
            if -cfg.support_max_drop_m <= z - e.bottom_m <= cfg.support_max_rise_m
        )
        for z in sorted(reachable, key=lambda z: abs(z - e.bottom_m)):
            settled = _shifted(out[k], z - e.bottom_m)
            (idx,), _ = explained_sets(cloud, [settled], cfg.ownership_m, tree)
            if np.count_nonzero(others[idx] == 0) >= wanted:
                out[k] = settled
                extents[k] = FitExtent.of(settled)
                count[sets[k]] -= 1
                count[idx] += 1
                sets[k] = idx
                moved = True
                break
    return out, moved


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
        hyps, lowered = settle_unsupported(cloud, hyps, cfg, tree)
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
        hyps, seams = colour_split(cloud, kept, fit_new, cfg)
        hyps = hyps + new
        merged = _merge_splits(cloud, hyps, fit_new, cfg)
        if merged is not None:
            hyps = merged
        if not (new or changed or suppressed or lowered or seams or merged is not None):
            break
    hyps, _ = settle_unsupported(cloud, hyps, cfg, tree)  # the last refit may float again
    return finalize_ownership(cloud, hyps, cfg, tree)


def finalize_ownership(
    cloud: FusedCloud,
    hyps: list[Hypothesis],
    config: RefineConfig | None = None,
    tree: cKDTree | None = None,
    *,
    suppress: bool = True,
) -> list[Hypothesis]:
    """Duplicate suppression (unless ``suppress`` is false: hypotheses already judged apart,
    of which a thin block between two others would lose its points to their meshes) and
    ownership once more, so that point sets match the poses."""
    cfg = config or RefineConfig()
    if not hyps or len(cloud) == 0:
        return []
    tree = tree if tree is not None else cKDTree(cloud.points_world)
    if suppress:
        hyps, owner = _own(cloud, hyps, cfg, tree)
    else:
        sets, dists = explained_sets(cloud, hyps, cfg.ownership_m, tree)
        owner = ownership(len(cloud), sets, dists)
    final = []
    for k, h in enumerate(hyps):
        idx = np.flatnonzero(owner == k)
        if len(idx) >= cfg.min_points:
            final.append(replace(h, indices=idx))
    return final
