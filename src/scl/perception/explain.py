"""The target's interpretation made to explain the inventory the robot saw on the table.

A rearrangement builds the target from the blocks of the initial scene, where the blocks lie
apart and perception counts them right. In a compact structure blocks touch, and alike blocks of
one colour can be one block to the segmenter and to the mesh fit: two cubes side by side are a
lying cuboid, two tcuboids face to face an upright cuboid, a block whose points the neighbour's
fit took is not seen at all. So after perception, the target's detections are reconciled with
the inventory (the initial scene's detections: their classes and colours) in three stages:

1. **Classes** (:mod:`scl.perception.inventory`): a minimum-cost assignment of detections to
   inventory slots, on class probability and colour (a block keeps its colour), proposes class
   changes; a change is taken when the proposed mesh, refitted on the same points, explains
   them about as well.
2. **Colours** (:meth:`_Search.by_colour`): the target read again block by block, each
   inventory block fitted to the points of its colour; taken when it explains more points
   without moving the counts away from the inventory's, or as many points, more of them by a
   block of their colour's class.
3. **Counts**: while the target's class counts differ from the inventory's, hypotheses that
   bring them closer are tried, each judged by how well the meshes explain the observed points
   and whether they stand in space the cameras see as free:

   - *split*: one detection is two blocks (one mesh fitted fully to its points from anchored
     seeds, the other to what the first leaves);
   - *leftover*: points no detection explains are a missing block;
   - *merge*: two touching detections are one block.

   A hypothesis is taken when it explains the points at least about as well as what it
   replaces (the inventory breaks ties: two touching cubes of one colour and the cuboid they
   look like explain the points equally), its fits are good and free space is respected.

Nothing here reads a scene file: the inventory is what the cameras saw of the initial scene.
"""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cache

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, cKDTree
from scipy.spatial.distance import cdist

from scl.objects.catalog import get_class
from scl.perception.inventory import Colours, inventory_proposals
from scl.perception.pipeline import (
    DetectedObject,
    PerceptionConfig,
    PerceptionModels,
    PerceptionResult,
    classify_point_sets,
    detected_object,
    fit_hypothesis,
    majority_source_id,
    refit_as,
)
from scl.perception.pose import nudge_from_free_space, surface_distance
from scl.perception.refine import (
    Hypothesis,
    RefineConfig,
    chromaticity,
    colour_seam,
    explained_sets,
    finalize_ownership,
    settle_unsupported,
)
from scl.perception.segmentation import dbscan


@dataclass(frozen=True)
class ExplainConfig:
    """Knobs of :func:`explain_inventory` (lengths in metres).

    Attributes:
        class_fit_slack: a proposed class is taken when its fit score is at most this below
            the detection's own.
        use_colours: the classes are matched with the inventory by colour too (a block keeps
            its colour, :class:`~scl.perception.inventory.Colours`), and the target is read
            once more block by block from the colours (:meth:`_Search.by_colour`).
        colour_point_match, colour_point_margin: a point belongs to the inventory block whose
            chromaticity is nearest to its own, when it is within ``colour_point_match`` of
            it and every other block's is at least ``colour_point_margin`` farther.
        colour_gain, colour_count_slack: the reading by colour is taken when it leaves the
            class counts as close to the inventory and explains more points, by at least
            ``colour_gain`` of them; or when it brings the counts closer and explains at most
            ``colour_count_slack`` of them fewer (a cube read as a cuboid takes a few of its
            neighbour's points, which the neighbour explains as well); or when it explains at
            most ``colour_count_slack`` fewer and ``colour_gain`` more of them by a block of
            the class their colour has on the table.
        max_rounds: count-repair rounds (each takes at most one hypothesis).
        explained_slack: a hypothesis may explain this share fewer of the points than what it
            replaces.
        min_inliers: every fit of a hypothesis explains at least this share of its points.
        max_free_space: … and the cameras see through at most this share of its surface.
        min_part_points: each part of a split owns at least this many points.
        leftover_eps_m, leftover_min_points: DBSCAN of the points no detection explains, and
            the smallest cluster tried as a missing block.
        max_tests: bound on fits per round.
        volume_check_inliers, volume_tolerance: a detection whose fit explains at least this
            share of its points is split only into blocks whose volumes add up to its own
            within this fraction, and only when the parts' colours differ by at least
            ``split_min_evidence`` of a clear seam (two alike blocks of one colour explain the
            points exactly as the one block they look like; splitting on the counts alone
            splits the wrong one as often as the right one).
        max_interpenetration: a new block may have at most this share of its volume inside
            another block (:func:`interpenetration`, with a margin for noise).
        drop_interpenetration, drop_explained: a detection of a class in excess is dropped
            when this share of it lies inside another block, or this share of its points is
            explained by the others.
        nudge_above_free_space: a fit whose model the cameras see through at more than this
            share of its points is moved a few millimetres along its axes where that scores
            better (:func:`~scl.perception.pose.nudge_from_free_space`).
    """

    class_fit_slack: float = 0.02
    use_colours: bool = True
    colour_point_match: float = 0.02
    colour_point_margin: float = 0.01
    colour_gain: float = 0.02
    colour_count_slack: float = 0.01
    max_rounds: int = 6
    explained_slack: float = 0.03
    min_inliers: float = 0.8
    max_free_space: float = 0.15
    min_part_points: int = 25
    leftover_eps_m: float = 0.005
    leftover_min_points: int = 25
    max_tests: int = 40
    volume_check_inliers: float = 0.95
    volume_tolerance: float = 0.35
    split_min_evidence: float = 0.5
    max_interpenetration: float = 0.05
    drop_interpenetration: float = 0.3
    drop_explained: float = 0.9
    nudge_above_free_space: float = 0.05


def explain_inventory(
    result: PerceptionResult,
    inventory: Sequence[DetectedObject],
    models: PerceptionModels,
    config: PerceptionConfig | None = None,
    explain: ExplainConfig | None = None,
) -> PerceptionResult:
    """``result`` (the target's perception) with classes and counts reconciled with the
    ``inventory`` (the initial scene's detections); see the module docstring. Without an
    inventory the result is returned unchanged."""
    cfg = config or PerceptionConfig()
    ecfg = explain or ExplainConfig()
    if not inventory or not result.objects:
        return result
    inventory_classes = [d.class_index for d in inventory]
    colours = Colours([d.chromaticity for d in result.objects], [d.chromaticity for d in inventory])
    objects = _reconcile_classes(result, inventory_classes, cfg, ecfg, colours)
    hyps = [
        Hypothesis(seg, d.class_index, d.class_probabilities, d.pose_fit, d.center_world)
        for d, seg in zip(objects, result.segments, strict=True)
        if d.pose_fit is not None
    ]
    if len(hyps) != len(objects):  # oracle modes carry no fits: nothing to search with
        return replace(result, objects=objects)
    search = _Search(result, models, cfg, ecfg, Counter(inventory_classes))
    changed = False
    if ecfg.use_colours:
        coloured = search.by_colour(hyps, inventory)
        if coloured is not None:
            hyps, changed = coloured, True
    for _ in range(ecfg.max_rounds):
        if search.distance(hyps) == 0:
            break
        better = search.improve(hyps)
        if better is None:
            break
        hyps, changed = better, True
    if not changed:
        return replace(result, objects=objects)
    return search.result(hyps)


def _reconcile_classes(
    result: PerceptionResult,
    inventory_classes: list[int],
    cfg: PerceptionConfig,
    ecfg: ExplainConfig,
    colours: Colours | None = None,
) -> list[DetectedObject]:
    """Stage 1: the class proposals of :func:`inventory_proposals`, each taken when its refit
    explains the points about as well."""
    objects = list(result.objects)
    proposals = inventory_proposals(
        [d.class_probabilities for d in objects],
        [d.class_index for d in objects],
        inventory_classes,
        colours if ecfg.use_colours else None,
    )
    for proposal in proposals:
        own = objects[proposal.index]
        alt = refit_as(result, proposal.index, proposal.class_index, cfg)
        if own.pose_fit is None or alt.pose_fit is None:
            continue
        if table_sink_m(alt.class_index, alt.pose_fit.T_world_object) > cfg.max_table_sink_m:
            continue  # no block stands in the table
        if alt.pose_fit.score >= own.pose_fit.score - ecfg.class_fit_slack:
            objects[proposal.index] = alt
    return objects


@dataclass(frozen=True)
class _Change:
    """A candidate interpretation: all hypotheses after the change, the new ones among them,
    and the evidence for it beyond the counts (in [0, 1])."""

    hyps: list[Hypothesis]
    new: tuple[Hypothesis, ...]
    evidence: float


class _Search:
    """Stage 2: hypotheses that bring the class counts closer to the inventory."""

    def __init__(
        self,
        result: PerceptionResult,
        models: PerceptionModels,
        cfg: PerceptionConfig,
        ecfg: ExplainConfig,
        inventory: Counter[int],
    ) -> None:
        self.perceived = result
        self.cloud = result.cloud
        self.views = result.views
        self.models = models
        self.cfg = cfg
        self.ecfg = ecfg
        self.refine = cfg.refine or RefineConfig()
        self.inventory = inventory
        self.tree = cKDTree(self.cloud.points_world)
        self.seed = cfg.seed + 5000
        self.tests = 0

    def distance(self, hyps: list[Hypothesis]) -> int:
        """How far the hypotheses' class counts are from the inventory's."""
        return _distance(Counter(h.class_index for h in hyps), self.inventory)

    def improve(self, hyps: list[Hypothesis]) -> list[Hypothesis] | None:
        """The best hypothesis set one change away that is closer to the inventory, or
        ``None``: of the changes found, the one that leaves the counts closest, then the one
        with the most evidence (colour: blocks split apart differ in colour, blocks merged
        share one)."""
        got = Counter(h.class_index for h in hyps)
        missing = list((self.inventory - got).elements())
        extra = set((got - self.inventory).elements())
        if not missing and not extra:
            return None
        self.tests = 0
        base = self.distance(hyps)
        found: list[_Change] = []
        for kind in (self._drops, self._leftovers, self._merges, self._splits):
            found.extend(
                c
                for c in kind(hyps, missing, extra)
                if self.distance(c.hyps) < base and self._apart(c)
            )
            if any(self.distance(c.hyps) == 0 and c.evidence >= 1.0 for c in found):
                break  # decisive: the inventory explained, and colour agrees
        if not found:
            return None
        return min(found, key=lambda c: (self.distance(c.hyps), -c.evidence)).hyps

    def by_colour(
        self, hyps: list[Hypothesis], inventory: Sequence[DetectedObject]
    ) -> list[Hypothesis] | None:
        """The target read block by block from the colours, when that reads it better.

        Every point is given to the inventory block of its colour (nearest chromaticity, within
        ``colour_point_match`` and by ``colour_point_margin`` clear of every other block's);
        the largest connected cluster of each block's points, with the other parts one block
        could have made with it (:func:`_one_block`), is fitted with that block's class.
        The detections whose points the colour fits own for the most part give way to them; the
        rest stay. A colour fit that stands in another block is left out, the one with the
        fewest points first, until the rest stand apart. The reading is taken when its class
        counts are as close to the inventory and it explains more of the points
        (``colour_gain``), or when its counts are closer and it explains about as many
        (``colour_count_slack``), or when it explains about as many and more of them
        (``colour_gain``) by a block of the class of their colour's inventory block. It mends a
        wall of like blocks whose detections each straddle two of them, a cube and a cuboid of
        one column read as each other, and a column's two blocks read swapped. Without colours
        (one colour for all, or one per class) nothing changes.
        """
        ecfg = self.ecfg
        colours = [d.chromaticity for d in inventory]
        inventory_classes = [d.class_index for d in inventory]
        if len(inventory) < 2 or any(c is None for c in colours):
            return None
        inv = np.asarray(colours, dtype=np.float64)
        points = chromaticity(self.cloud.colors)
        dist = np.linalg.norm(points[:, None, :] - inv[None, :, :], axis=-1)
        order = np.argsort(dist, axis=1)
        nearest = order[:, 0]
        d1 = dist[np.arange(len(points)), nearest]
        d2 = dist[np.arange(len(points)), order[:, 1]]
        owned = (d1 <= ecfg.colour_point_match) & (d2 - d1 >= ecfg.colour_point_margin)
        fits: list[Hypothesis] = []
        for j, block in enumerate(inventory):
            members = np.flatnonzero(owned & (nearest == j))
            if len(members) < ecfg.leftover_min_points:
                continue
            points = self.cloud.points_world[members]
            labels = dbscan(points, ecfg.leftover_eps_m, 4)
            reach = np.linalg.norm(get_class(block.class_index).mesh.extents) + ecfg.leftover_eps_m
            cluster = members[_one_block(points, labels, reach, ecfg.leftover_min_points)]
            if len(cluster) < ecfg.leftover_min_points:
                continue
            h = self._fit(cluster, block.class_index, None, anchored=True)
            if h is not None and self._good(h):
                fits.append(h)
        # A fit that stands in another block goes, the least seen first (a block seen by a
        # few points fits anywhere along its hidden faces), until the rest stand apart.
        while fits:
            reading, taken = _giving_way(hyps, fits, len(self.cloud))
            clashing = [
                k for k, h in enumerate(fits) if not self._apart(_Change(reading, (h,), 1.0))
            ]
            if not clashing:
                break
            del fits[min(clashing, key=lambda k: len(fits[k].indices))]
        if not fits:
            return None
        if self.distance(reading) > self.distance(hyps):
            return None
        closer = self.distance(reading) < self.distance(hyps)
        everything = np.union1d(np.flatnonzero(taken), _all(hyps))
        before = self._explained_all(hyps, everything)
        after = self._explained_all(reading, everything)
        wanted = -ecfg.colour_count_slack if closer else ecfg.colour_gain
        if after >= before + wanted * len(everything):
            return reading
        # As many points explained, but by blocks of their colours' classes: a cube under a
        # scuboid and a scuboid under a cube show one column's surface alike.
        if after < before - ecfg.colour_count_slack * len(everything):
            return None
        point_class = np.where(owned, np.asarray(inventory_classes)[nearest], -1)
        gain = self._explained_all(reading, everything, point_class) - self._explained_all(
            hyps, everything, point_class
        )
        return reading if gain >= ecfg.colour_gain * len(everything) else None

    def _explained_all(
        self,
        hyps: list[Hypothesis],
        indices: NDArray[np.intp],
        point_class: NDArray[np.intp] | None = None,
    ) -> int:
        """How many of ``indices`` some hypothesis's mesh explains; with ``point_class`` (per
        cloud point, the class of the inventory block of its colour, -1 for none), only a
        hypothesis of that class counts."""
        hit = np.zeros(len(indices), dtype=bool)
        for h in hyps:
            explains = self._explains(h, indices)
            if point_class is not None:
                explains &= point_class[indices] == h.class_index
            hit |= explains
        return int(np.count_nonzero(hit))

    # -- the three kinds of change ------------------------------------------------------------

    def _drops(self, hyps: list[Hypothesis], missing: list[int], extra: set[int]) -> list[_Change]:
        """A detection of a class the target has too many of that is no block of its own: the
        other blocks explain its points, or it stands inside one of them."""
        changes = []
        for k, h in enumerate(hyps):
            if h.class_index not in extra:
                continue
            rest = [*hyps[:k], *hyps[k + 1 :]]
            near = [o for o in rest if _near(h, o)]
            inside = max((interpenetration(h, o) for o in near), default=0.0)
            explained = np.zeros(len(h.indices), dtype=bool)
            for o in near:
                explained |= self._explains(o, h.indices)
            share = float(np.mean(explained)) if len(h.indices) else 1.0
            if inside > self.ecfg.drop_interpenetration or share >= self.ecfg.drop_explained:
                changes.append(_Change(rest, (), max(share, inside)))
        return changes

    def _leftovers(
        self, hyps: list[Hypothesis], missing: list[int], extra: set[int]
    ) -> list[_Change]:
        """A missing block in the points no detection explains."""
        if not missing:
            return []
        sets, _ = explained_sets(self.cloud, hyps, self.refine.ownership_m, self.tree)
        covered = np.zeros(len(self.cloud), dtype=bool)
        for s in sets:
            covered[s] = True
        left = np.flatnonzero(~covered)
        if len(left) < self.ecfg.leftover_min_points:
            return []
        labels = dbscan(self.cloud.points_world[left], self.ecfg.leftover_eps_m, 4)
        changes = []
        for lab in np.unique(labels[labels >= 0]):
            members = left[labels == lab]
            if len(members) < self.ecfg.leftover_min_points:
                continue
            for c in sorted(set(missing)):
                h = self._fit(members, c, None, anchored=False)
                if h is not None and self._good(h):
                    changes.append(_Change([*hyps, h], (h,), 1.0))
        return changes

    def _splits(self, hyps: list[Hypothesis], missing: list[int], extra: set[int]) -> list[_Change]:
        """One detection that is two blocks: of a class the target has too many of, when
        there is one, else any (a block hidden inside another's detection)."""
        if not missing:
            return []
        candidates = [k for k, h in enumerate(hyps) if h.class_index in extra] or list(
            range(len(hyps))
        )
        candidates.sort(key=lambda k: (-self._seam(hyps[k].indices), -len(hyps[k].indices)))
        base = self.distance(hyps)
        changes = []
        for k in candidates:
            h = hyps[k]
            if len(h.indices) < 2 * self.ecfg.min_part_points:
                continue
            rest = [*hyps[:k], *hyps[k + 1 :]]
            for a, b in itertools.combinations_with_replacement(
                sorted(set(missing) | {h.class_index}), 2
            ):
                got = Counter(x.class_index for x in rest) + Counter((a, b))
                if _distance(got, self.inventory) >= base or self.tests >= self.ecfg.max_tests:
                    continue
                if not self._volume_fits(h, (a, b)):
                    continue
                parts = self._split(h, a, b)
                if parts is None:
                    continue
                evidence = self._colour_distance(parts[0].indices, parts[1].indices)
                if (
                    h.fit.inlier_fraction >= self.ecfg.volume_check_inliers
                    and evidence < self.ecfg.split_min_evidence
                ):
                    continue  # one good fit, one colour: nothing says it is two blocks
                changes.append(_Change([*rest, *parts], tuple(parts), evidence))
        return changes

    def _merges(self, hyps: list[Hypothesis], missing: list[int], extra: set[int]) -> list[_Change]:
        """Two touching detections that are one block."""
        if not extra or not missing:
            return []
        base = self.distance(hyps)
        changes = []
        for i, j in itertools.combinations(range(len(hyps)), 2):
            hi, hj = hyps[i], hyps[j]
            if hi.class_index not in extra and hj.class_index not in extra:
                continue
            if not self._touch(hi, hj):
                continue
            union = np.union1d(hi.indices, hj.indices)
            rest = [h for k, h in enumerate(hyps) if k not in (i, j)]
            for c in sorted(set(missing)):
                got = Counter(x.class_index for x in rest) + Counter((c,))
                if _distance(got, self.inventory) >= base or self.tests >= self.ecfg.max_tests:
                    continue
                h = self._fit(union, c, None, anchored=True)
                if h is None or not self._good(h):
                    continue
                if self._explained(h, union) >= self._explained_pair(hi, hj, union) - (
                    self.ecfg.explained_slack * len(union)
                ):
                    evidence = 1.0 - self._colour_distance(hi.indices, hj.indices)
                    changes.append(_Change([*rest, h], (h,), evidence))
        return changes

    # -- fitting and judging ------------------------------------------------------------------

    def _split(self, h: Hypothesis, a: int, b: int) -> list[Hypothesis] | None:
        """``h``'s points as a block of class ``a`` fitted fully (anchored seeds) plus one of
        class ``b`` fitted to what it leaves (either way round), when the pair explains them
        about as well as ``h`` and both fits are good."""
        own = self._explained(h, h.indices)
        for first, second in ((a, b), (b, a)) if a != b else ((a, b),):
            ha = self._fit(h.indices, first, None, anchored=True)
            if ha is None:
                continue
            d = surface_distance(
                first,
                ha.fit.T_world_object,
                self.cloud.points_world[h.indices],
                self.cloud.view_dirs_world[h.indices],
            )
            mine = h.indices[d <= self.refine.ownership_m]
            rest = h.indices[d > self.refine.ownership_m]
            if min(len(mine), len(rest)) < self.ecfg.min_part_points:
                continue
            ha = self._fit(mine, first, ha.fit.T_world_object[:3, 3], anchored=False)
            hb = self._fit(rest, second, None, anchored=True)
            if ha is None or hb is None or not (self._good(ha) and self._good(hb)):
                continue
            if self._explained_pair(ha, hb, h.indices) >= own - (
                self.ecfg.explained_slack * len(h.indices)
            ):
                return [ha, hb]
        return None

    def _fit(
        self,
        indices: NDArray[np.intp],
        class_index: int,
        hint: NDArray[np.float64] | None,
        anchored: bool,
    ) -> Hypothesis | None:
        if len(indices) < self.cfg.min_points:
            return None
        self.tests += 1
        self.seed += 1
        probabilities = np.full(8, 1e-3)
        probabilities[class_index] = 1.0
        probabilities /= probabilities.sum()
        h = fit_hypothesis(
            self.cloud,
            indices,
            probabilities,
            hint,
            self.views,
            self.cfg,
            self.seed,
            classes=[class_index],
            fallback=anchored,
        )
        if h.fit.free_space_violation > self.ecfg.nudge_above_free_space:
            nudged = nudge_from_free_space(
                self.cloud.points_world[indices],
                self.cloud.view_dirs_world[indices],
                class_index,
                h.fit.T_world_object,
                views=self.views,
                config=replace(self.cfg.pose, seed=self.seed),
            )
            if nudged.score > h.fit.score:
                h = replace(h, fit=nudged)
        return h

    def _good(self, h: Hypothesis) -> bool:
        """A fit worth keeping: it explains its points, stands in no space the cameras see
        free, and not in the table."""
        return (
            h.fit.inlier_fraction >= self.ecfg.min_inliers
            and h.fit.free_space_violation <= self.ecfg.max_free_space
            and table_sink_m(h.class_index, h.fit.T_world_object) <= self.cfg.max_table_sink_m
        )

    def _explained(self, h: Hypothesis, indices: NDArray[np.intp]) -> int:
        """How many of ``indices`` ``h``'s mesh explains."""
        return int(np.count_nonzero(self._explains(h, indices)))

    def _explained_pair(self, a: Hypothesis, b: Hypothesis, indices: NDArray[np.intp]) -> int:
        return int(np.count_nonzero(self._explains(a, indices) | self._explains(b, indices)))

    def _explains(self, h: Hypothesis, indices: NDArray[np.intp]) -> NDArray[np.bool_]:
        d = surface_distance(
            h.class_index,
            h.fit.T_world_object,
            self.cloud.points_world[indices],
            self.cloud.view_dirs_world[indices],
        )
        return d <= self.refine.ownership_m

    def _apart(self, change: _Change) -> bool:
        """Whether no new block of ``change`` interpenetrates another block."""
        for h in change.new:
            for other in change.hyps:
                if other is h:
                    continue
                if _near(h, other) and interpenetration(h, other) > self.ecfg.max_interpenetration:
                    return False
        return True

    def _volume_fits(self, h: Hypothesis, parts: tuple[int, int]) -> bool:
        """Whether blocks of classes ``parts`` could fill what ``h`` explains: when ``h``'s mesh
        explains its points well, their volumes add up to about its own (two cubes are one
        cuboid; a cube and a cuboid are not)."""
        if h.fit.inlier_fraction < self.ecfg.volume_check_inliers:
            return True
        own = get_class(h.class_index).volume_m3
        total = sum(get_class(c).volume_m3 for c in parts)
        return abs(total - own) <= self.ecfg.volume_tolerance * own

    def _seam(self, indices: NDArray[np.intp]) -> float:
        """How clearly a point set falls into two colour regions (0: one colour): the
        separation of its best two-colour split, counted only where the regions are spatially
        coherent."""
        if len(indices) < 2 * self.ecfg.min_part_points:
            return 0.0
        seam = colour_seam(self.cloud.points_world[indices], self.cloud.colors[indices])
        return seam.separation if seam.coherence >= self.refine.colour_min_coherence else 0.0

    def _colour_distance(self, a: NDArray[np.intp], b: NDArray[np.intp]) -> float:
        """Distance of two point sets' median chromaticities, scaled to [0, 1] (1: as far
        apart as a clear colour seam, :class:`RefineConfig`'s ``colour_min_separation``)."""
        ca = np.median(chromaticity(self.cloud.colors[a]), axis=0)
        cb = np.median(chromaticity(self.cloud.colors[b]), axis=0)
        gap = float(np.linalg.norm(ca - cb)) / max(self.refine.colour_min_separation, 1e-9)
        return min(gap, 1.0)

    def _touch(self, a: Hypothesis, b: Hypothesis) -> bool:
        d, _ = cKDTree(self.cloud.points_world[a.indices]).query(
            self.cloud.points_world[b.indices], distance_upper_bound=self.refine.merge_touch_m
        )
        return bool(np.any(np.isfinite(d)))

    # -- the result ---------------------------------------------------------------------------

    def result(self, hyps: list[Hypothesis]) -> PerceptionResult:
        """The hypotheses as a :class:`PerceptionResult`: settled on their supports (a block
        fitted again as another class may stand in the block below), final ownership (no duplicate
        suppression: every change was judged apart from the others), then every object
        classified again on what it owns (for its embedding); the class stays the one the
        inventory reconciliation chose."""
        hyps, _ = settle_unsupported(self.cloud, hyps, self.refine, self.tree)
        hyps = finalize_ownership(self.cloud, hyps, self.refine, self.tree, suppress=False)
        probs, embs = classify_point_sets(
            self.models, self.cloud, [h.indices for h in hyps], self.cfg
        )
        objects = []
        for k, h in enumerate(hyps):
            p = np.asarray(probs[k], dtype=np.float64)
            objects.append(
                detected_object(
                    k,
                    self.cloud,
                    h.indices,
                    h.class_index,
                    p,
                    p,
                    embs[k],
                    h.fit.pose,
                    float(np.clip(h.fit.score, 0, 1)),
                    h.fit,
                    h.center_hint_world,
                    majority_source_id(self.cloud, h.indices),
                    None,
                )
            )
        return replace(self.perceived, objects=objects, segments=[h.indices for h in hyps])


def _one_block(
    points: NDArray[np.float64], labels: NDArray[np.intp], reach_m: float, min_points: int
) -> NDArray[np.bool_]:
    """Which of ``points`` (clustered as ``labels``, -1 for noise) one block of diameter
    ``reach_m`` could have made: the largest cluster, and every other of at least
    ``min_points`` that fits with it within the diameter, the largest first (a block seen in
    parts: the ends of a lying block with another on its middle)."""
    taken = np.zeros(len(points), dtype=bool)
    if not np.any(labels >= 0):
        return taken
    sizes = np.bincount(labels[labels >= 0])
    for label in np.argsort(-sizes, kind="stable"):
        part = labels == label
        if taken.any():
            if sizes[label] < min_points:
                break
            if cdist(points[part], points[taken]).max() > reach_m:
                continue
        taken |= part
    return taken


def _giving_way(
    hyps: list[Hypothesis], fits: list[Hypothesis], n_points: int
) -> tuple[list[Hypothesis], NDArray[np.bool_]]:
    """The reading of ``fits`` in place of the hypotheses whose points they own for the most
    part (the others stay), and the mask of the points the fits own."""
    taken = np.zeros(n_points, dtype=bool)
    for h in fits:
        taken[h.indices] = True
    kept = [h for h in hyps if np.mean(taken[h.indices]) < 0.5]
    return [*kept, *fits], taken


def table_sink_m(class_index: int, T_world_object: NDArray[np.float64]) -> float:
    """How deep (m) the mesh of ``class_index`` at ``T_world_object`` reaches below the table
    (z = 0); 0 or less when it does not."""
    v = get_class(class_index).mesh.vertices @ T_world_object[:3, :3].T + T_world_object[:3, 3]
    return float(-v[:, 2].min())


def _all(hyps: list[Hypothesis]) -> NDArray[np.intp]:
    """Every point index some hypothesis holds."""
    if not hyps:
        return np.zeros(0, dtype=np.intp)
    return np.unique(np.concatenate([h.indices for h in hyps]))


def _near(a: Hypothesis, b: Hypothesis) -> bool:
    """Whether two fitted blocks are close enough to touch or overlap (bounding spheres)."""
    return within_reach(a.class_index, a.fit.T_world_object, b.class_index, b.fit.T_world_object)


def within_reach(
    class_a: int, T_world_a: NDArray[np.float64], class_b: int, T_world_b: NDArray[np.float64]
) -> bool:
    """Whether blocks ``class_a`` at ``T_world_a`` and ``class_b`` at ``T_world_b`` are close
    enough to touch or overlap (bounding spheres)."""
    gap = np.linalg.norm(T_world_a[:3, 3] - T_world_b[:3, 3])
    reach = 0.5 * sum(float(np.linalg.norm(get_class(c).mesh.extents)) for c in (class_a, class_b))
    return bool(gap <= reach)


def _distance(got: Counter[int], inventory: Counter[int]) -> int:
    return sum(((got - inventory) + (inventory - got)).values())


INTERIOR_SPACING_M = 0.003
"""Grid spacing of the interior samples of :func:`interior_samples`."""
INTERIOR_MARGIN_M = 0.0015
"""Samples closer than this to the surface are left out: estimated poses touch or graze their
neighbours by noise, and blocks designed to touch must not count as interpenetrating."""


@cache
def interior_samples(class_index: int) -> NDArray[np.float64]:
    """Object-frame points on a grid inside the solid, at least :data:`INTERIOR_MARGIN_M` from
    its surface (the union of its convex pieces)."""
    lo, hi = get_class(class_index).mesh.bounds
    axes = [np.arange(a + INTERIOR_MARGIN_M, b - INTERIOR_MARGIN_M + 1e-9, INTERIOR_SPACING_M)
            for a, b in zip(lo, hi, strict=True)]  # fmt: skip
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return grid[_inside(class_index, grid, INTERIOR_MARGIN_M)]


@cache
def _piece_planes(class_index: int) -> tuple[NDArray[np.float64], ...]:
    """Half-space equations ``n·x + d ≤ 0`` of each convex piece of the class's solid."""
    return tuple(
        ConvexHull(np.asarray(v, dtype=np.float64)).equations
        for v in get_class(class_index).geometry.convex_pieces
    )


def _inside(class_index: int, points: NDArray[np.float64], margin_m: float) -> NDArray[np.bool_]:
    """Whether each object-frame point lies inside the solid, at least ``margin_m`` deep."""
    inside = np.zeros(len(points), dtype=bool)
    for eq in _piece_planes(class_index):
        inside |= np.all(points @ eq[:, :3].T + eq[:, 3] <= -margin_m, axis=1)
    return inside


def interpenetration(a: Hypothesis, b: Hypothesis) -> float:
    """Share of ``a``'s interior samples that lie inside ``b`` (0: apart or touching)."""
    return volume_inside(a.class_index, a.fit.T_world_object, b.class_index, b.fit.T_world_object)


def volume_inside(
    class_a: int, T_world_a: NDArray[np.float64], class_b: int, T_world_b: NDArray[np.float64]
) -> float:
    """Share of the volume of block ``class_a`` at ``T_world_a`` that lies inside block
    ``class_b`` at ``T_world_b`` (from interior samples; 0: apart or touching)."""
    samples = interior_samples(class_a)
    if len(samples) == 0:
        return 0.0
    T_b_a = np.linalg.inv(T_world_b) @ T_world_a
    in_b = samples @ T_b_a[:3, :3].T + T_b_a[:3, 3]
    return float(np.mean(_inside(class_b, in_b, 0.0)))
