"""The initial layout read as what it is: blocks lying apart on the table, each seen whole.

The target is read against the inventory, the detections of the initial scene
(:mod:`scl.perception.explain`), so an error in the inventory becomes an error in the
target. Two things the initial layout guarantees mend the inventory before it is used:

- its blocks lie apart, so two detections of which one stands for the most part inside the
  other are one block seen twice (:func:`one_detection_per_block`);
- every block stands on the table in view of the cameras, so the mesh that explains its points
  best names its class, whatever the classifier said: a detection whose fit is poor is fitted as
  every class, and a class whose mesh explains its points far better is taken
  (:func:`classes_from_geometry`; a tcuboid on its edge the classifier calls a cuboid).

A block's colour names it in both scenes. Where one colour is read as one class in the target
and another in the initial layout, one of the two readings is wrong, and often only one scene
shows what tells the classes apart (a ccuboid lying with its notch down looks like a cuboid
from above). Both detections are fitted as both classes, and where the target's class explains
the two scenes' points clearly better the inventory takes it (:func:`classes_from_target`).
The other way round is left to the reading of the target against the inventory, whose search
fits the target's blocks together (changing the target's class here first, with one refit,
took that search's reading by colour away, and its better poses, on a development scene).

Nothing here reads a scene file.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from scl.core.scene import SHAPE_NAMES
from scl.perception.explain import explain_inventory, table_sink_m, volume_inside, within_reach
from scl.perception.pipeline import (
    DetectedObject,
    PerceptionConfig,
    PerceptionModels,
    PerceptionResult,
    refit_as,
)


@dataclass(frozen=True)
class LayoutConfig:
    """What mends the inventory.

    Attributes:
        max_shared: two detections of which one has more than this share of its volume inside
            the other are one block.
        poor_score: a fit scoring below this is fitted as every class.
        good_score, score_gain: another class is taken when its fit scores at least
            ``good_score`` and ``score_gain`` more than the detection's own.
        pair_max_chroma: a target detection and an initial one are the same block when their
            chromaticities lie within this of each other and of no other detection of the
            other scene.
        joint_gain, joint_min_score: the initial detection of a pair takes the target's class
            when the sum of that class's two fits' scores beats the initial class's by more
            than ``joint_gain`` and each of its two fits scores at least ``joint_min_score``
            (a block seen poorly in one scene, far off at the edge of the view, decides
            nothing).
    """

    max_shared: float = 0.2
    poor_score: float = 0.8
    good_score: float = 0.95
    score_gain: float = 0.15
    pair_max_chroma: float = 0.01
    joint_gain: float = 0.05
    joint_min_score: float = 0.9


def read_against_inventory(
    target: PerceptionResult,
    initial: PerceptionResult,
    models: PerceptionModels,
    config: PerceptionConfig | None = None,
) -> tuple[PerceptionResult, PerceptionResult]:
    """``(target, initial)``: the initial scene's perception mended (:func:`read_layout`) and
    the target's reconciled with it (:func:`~scl.perception.explain.explain_inventory`), as
    the method reads the two scenes."""
    initial = classes_from_target(target, read_layout(initial, config), config)
    return explain_inventory(target, initial.objects, models, config), initial


def read_layout(
    result: PerceptionResult,
    perception: PerceptionConfig | None = None,
    config: LayoutConfig | None = None,
) -> PerceptionResult:
    """The initial scene's perception with its blocks seen twice kept once and its classes
    taken from the geometry where the fit was poor (see the module docstring)."""
    cfg = config or LayoutConfig()
    return classes_from_geometry(one_detection_per_block(result, cfg.max_shared), perception, cfg)


def one_detection_per_block(result: PerceptionResult, max_shared: float = 0.2) -> PerceptionResult:
    """``result`` without its blocks seen twice: two detections of which one has more than
    ``max_shared`` of its volume inside the other are one block; the one with fewer points goes
    (a part of a side face fitted again as a block of its own, sunk into the table)."""
    fitted = [k for k, d in enumerate(result.objects) if d.pose_fit is not None]
    gone: set[int] = set()
    by_points = sorted(fitted, key=lambda k: len(result.segments[k]))
    for i, k in enumerate(by_points):
        a = result.objects[k]
        for j in by_points[i + 1 :]:
            b = result.objects[j]
            pair = (a.class_index, a.T_world_object, b.class_index, b.T_world_object)
            if not within_reach(*pair):
                continue
            shared = max(volume_inside(*pair), volume_inside(*pair[2:], *pair[:2]))
            if shared > max_shared:
                gone.add(k)
                break
    if not gone:
        return result
    keep = [k for k in range(len(result.objects)) if k not in gone]
    objects = [replace(result.objects[k], index=n) for n, k in enumerate(keep)]
    return replace(result, objects=objects, segments=[result.segments[k] for k in keep])


def classes_from_geometry(
    result: PerceptionResult,
    perception: PerceptionConfig | None = None,
    config: LayoutConfig | None = None,
) -> PerceptionResult:
    """``result`` with every poorly fitted detection (score below ``poor_score``) fitted as
    every class, and the class taken whose fit scores at least ``good_score`` and
    ``score_gain`` above the detection's own (the best such)."""
    cfg = config or LayoutConfig()
    objects = list(result.objects)
    for k, d in enumerate(objects):
        if d.pose_fit is None or d.pose_fit.score >= cfg.poor_score:
            continue
        wanted = max(cfg.good_score, d.pose_fit.score + cfg.score_gain)
        refits = [
            refit_as(result, k, c, perception)
            for c in range(len(SHAPE_NAMES))
            if c != d.class_index
        ]
        best = max(refits, key=lambda r: r.pose_fit.score)
        if best.pose_fit.score >= wanted:
            objects[k] = best
    return replace(result, objects=objects)


def colour_pairs(
    target: PerceptionResult, initial: PerceptionResult, max_chroma: float
) -> list[tuple[int, int]]:
    """``(target index, initial index)`` of the detections that one colour names in both
    scenes: chromaticities within ``max_chroma`` of each other and of no other detection of
    the other scene (with blocks of one colour, nothing pairs)."""

    def chroma(result: PerceptionResult) -> list[NDArray[np.float64] | None]:
        return [d.chromaticity for d in result.objects]

    a, b = chroma(target), chroma(initial)
    near = np.full((len(a), len(b)), False)
    for i, ca in enumerate(a):
        for j, cb in enumerate(b):
            if ca is not None and cb is not None:
                near[i, j] = float(np.linalg.norm(np.subtract(ca, cb))) <= max_chroma
    return [
        (int(i), int(j))
        for i, j in zip(*np.nonzero(near), strict=True)
        if near[i].sum() == 1 and near[:, j].sum() == 1
    ]


def classes_from_target(
    target: PerceptionResult,
    initial: PerceptionResult,
    perception: PerceptionConfig | None = None,
    config: LayoutConfig | None = None,
) -> PerceptionResult:
    """``initial`` with every detection that a colour pairs with a target detection of
    another class (:func:`colour_pairs`) refitted as the target's class, where that class's
    two fits decide against the initial class's: they score more together, by
    ``joint_gain``, and each at least ``joint_min_score`` (and the refit stays out of the
    table). The target is left to be read against the mended inventory
    (:func:`~scl.perception.explain.explain_inventory`)."""
    cfg = config or LayoutConfig()
    pcfg = perception or PerceptionConfig()
    objects = list(initial.objects)
    for i, j in colour_pairs(target, initial, cfg.pair_max_chroma):
        a, b = target.objects[i], objects[j]
        if a.class_index == b.class_index or a.pose_fit is None or b.pose_fit is None:
            continue
        b_as_a = refit_as(initial, j, a.class_index, pcfg)
        if b_as_a.pose_fit is None or not _stands(b_as_a, pcfg):
            continue
        a_as_b = refit_as(target, i, b.class_index, pcfg)
        if a_as_b.pose_fit is None:
            continue
        as_target = (a.pose_fit.score, b_as_a.pose_fit.score)
        as_initial = (a_as_b.pose_fit.score, b.pose_fit.score)
        if _beats(as_target, as_initial, cfg):
            objects[j] = b_as_a
    return replace(initial, objects=objects)


def _beats(scores: tuple[float, float], other: tuple[float, float], cfg: LayoutConfig) -> bool:
    """Whether one class's two fit scores (target, initial) decide against the other's."""
    return sum(scores) > sum(other) + cfg.joint_gain and min(scores) >= cfg.joint_min_score


def _stands(detection: DetectedObject, perception: PerceptionConfig) -> bool:
    """Whether the detection's fitted mesh stays out of the table."""
    assert detection.pose_fit is not None
    sink = table_sink_m(detection.class_index, detection.pose_fit.T_world_object)
    return sink <= perception.max_table_sink_m
