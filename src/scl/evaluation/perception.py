"""Held-out evaluation of every perception stage (``scl evaluate-perception``).

For each dataset index, the stored clean renders of the target and the initial scene get the
noise and calibration error of a sensor preset (default ``realistic``,
:data:`scl.sim.sensors.SENSOR_PRESETS`; its own seeded stream, never the training one), are
perceived from the images alone and compared with the simulator's ground truth:

- **instance recovery**: a ground-truth object (one with fused points) is recovered when a
  predicted instance overlaps its points with IoU ≥ 0.5; predicted instances matching no object
  are false detections;
- **classification accuracy** over recovered objects;
- **pose error** of recovered objects: position error (m) and the contract's symmetry-aware
  orientation error (and the raw one);
- **correspondence accuracy** (scenes with both observations): the matcher's pairs (detections
  mapped to simulator ids) are compared with the optimal assignment computed from the true
  poses. Identical blocks are interchangeable, so the pairs of a class are all correct when
  every target object of the class got a distinct, recovered partner and their total true
  rotation is within ``CORRESPONDENCE_TOLERANCE_RAD`` per object of the optimum; otherwise only
  the pairs needing no more true rotation (within the tolerance) than the optimal partner count.
  Agreement with the true-pose assignment and with the generator's (arbitrary) pairing are
  reported too;
- **seconds per scene** for each stage.

A target is scored as the method interprets it: against the inventory of blocks perceived in
its initial scene (:mod:`scl.perception.explain`; ``inventory=False`` scores perception of the
target alone, an ablation).
"""

from __future__ import annotations

import sys
import time
import warnings
from collections import defaultdict
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from scl.core.errors import DatasetError
from scl.core.scene import ObjectSpec, SceneSpec
from scl.data.seeds import EVAL_NOISE_SEED
from scl.objects.catalog import get_class
from scl.objects.symmetry import symmetric_orientation_error
from scl.perception.correspondence import PosedObject, cost_matrix, match_objects
from scl.perception.layout import read_against_inventory
from scl.perception.metrics import match_instances
from scl.perception.pipeline import (
    DetectedObject,
    PerceptionConfig,
    PerceptionModels,
    PerceptionResult,
    perceive_detailed,
)

CORRESPONDENCE_TOLERANCE_RAD = 0.05
"""Slack (rad per object) on a class's total true rotation for its pairs to count as optimal."""


def quantiles(values: list[float]) -> dict[str, float]:
    """Count, mean, median, 95th percentile and maximum of ``values`` (``{"n": 0}`` if empty)."""
    if not values:
        return {"n": 0}
    a = np.asarray(values, dtype=np.float64)
    return {
        "n": len(a),
        "mean": float(a.mean()),
        "median": float(np.median(a)),
        "p95": float(np.percentile(a, 95)),
        "max": float(a.max()),
    }


def _score_observation(
    result: PerceptionResult, scene: SceneSpec, acc: dict[str, Any]
) -> dict[int, DetectedObject]:
    """Accumulate instance/class/pose measures; returns GT object id → its detection."""
    cloud = result.cloud
    assert cloud.object_ids is not None
    m = match_instances(cloud.object_ids, result.segments)
    acc["objects_seen"] += len(m.gt_ids)
    acc["objects_in_scene"] += len(scene.objects)
    acc["recovered"] += m.recovered
    acc["false_detections"] += m.false_detections
    by_gt: dict[int, DetectedObject] = {}
    for g, oid in enumerate(m.gt_ids):
        k = int(m.matched_pred[g])
        if k < 0:
            acc["missed"].append(int(oid))
            continue
        det = result.objects[k]
        obj = scene.object(int(oid))
        by_gt[int(oid)] = det
        ok = det.class_index == obj.class_index
        acc["class_correct"] += int(ok)
        acc["class_total"] += 1
        acc["classifier_only_correct"] += int(
            int(np.argmax(det.classifier_probabilities)) == obj.class_index
        )
        acc["confusion"][obj.class_index][det.class_index] += 1
        pe = float(np.linalg.norm(det.pose.position_array - obj.pose.position_array))
        oe = symmetric_orientation_error(
            obj.shape, det.pose.orientation_array, obj.pose.orientation_array
        )
        acc["position_error_m"].append(pe)
        acc["orientation_error_sym"].append(oe)
        acc["per_class_pos"][obj.shape].append(pe)
        acc["per_class_ori"][obj.shape].append(oe)
        if ok:
            acc["position_error_m_correct_class"].append(pe)
            acc["orientation_error_sym_correct_class"].append(oe)
    for key, value in result.timings_s.items():
        acc["seconds"][key].append(value)
    return by_gt


def _score_correspondence(
    target: SceneSpec,
    initial: SceneSpec,
    t_det: dict[int, DetectedObject],
    i_det: dict[int, DetectedObject],
    t_all: list[DetectedObject],
    i_all: list[DetectedObject],
    acc: dict[str, Any],
    index: int = -1,
) -> None:
    """Correspondence accuracy of one scene (see the module docstring); every wrong target is
    listed in ``acc["corr_failures"]`` with why."""
    target_of_initial = dict(
        zip([o.id for o in initial.objects], initial.meta["target_ids"], strict=True)
    )
    # Ground-truth optimal assignment from true poses, with the pipeline's own cost.
    t_gt = [PosedObject(o.class_index, o.pose) for o in target.objects]
    i_gt = [PosedObject(o.class_index, o.pose) for o in initial.objects]
    gt_match = match_objects(t_gt, i_gt).initial_for_target()
    _, true_angle, _ = cost_matrix(t_gt, i_gt)
    i_col = {o.id: c for c, o in enumerate(initial.objects)}
    # Predicted assignment on estimated poses, in ground-truth ids (None: no valid partner).
    pred = match_objects(
        [PosedObject(d.class_index, d.pose) for d in t_all],
        [PosedObject(d.class_index, d.pose) for d in i_all],
    ).initial_for_target()
    partner: dict[int, int | None] = {}
    for r, o in enumerate(target.objects):
        det = t_det.get(o.id)
        j = None
        if det is not None and det.index in pred:
            cand = i_all[pred[det.index]]
            sid = cand.source_object_id
            valid = sid is not None and sid in i_col and i_det.get(sid) is cand
            if valid and initial.object(sid).class_index == o.class_index:
                j = i_col[sid]
        partner[r] = j
    # Per class: the predicted pairs are right when the group's true turning is within the
    # tolerance (per object) of the optimum; otherwise a pair is right when it needs no more
    # true turning (within the tolerance) than the optimal partner of its target.
    for c in sorted({o.class_index for o in target.objects}):
        rows = [r for r, o in enumerate(target.objects) if o.class_index == c]
        acc["corr_total"] += len(rows)
        complete = all(partner[r] is not None for r in rows) and len(
            {partner[r] for r in rows}
        ) == len(rows)
        optimum = sum(true_angle[r, gt_match[r]] for r in rows if r in gt_match)
        if complete:
            achieved = sum(true_angle[r, partner[r]] for r in rows)
            group_ok = achieved <= optimum + CORRESPONDENCE_TOLERANCE_RAD * len(rows)
        else:
            group_ok = False
        for r in rows:
            j = partner[r]
            if j is None:
                acc["corr_failures"].append(
                    _no_partner(index, target.objects[r], t_det, pred, i_all, initial)
                )
                continue
            j_star = gt_match.get(r)
            no_worse = j_star is not None and (
                true_angle[r, j] <= true_angle[r, j_star] + CORRESPONDENCE_TOLERANCE_RAD
            )
            ok = group_ok or no_worse
            acc["corr_correct"] += int(ok)
            if not ok:
                acc["corr_failures"].append(
                    {
                        "scene": index,
                        "target_id": target.objects[r].id,
                        "class": target.objects[r].shape,
                        "reason": "a costlier partner of the class",
                        "true_rotation_rad": float(true_angle[r, j]),
                        "optimal_rotation_rad": float(true_angle[r, j_star])
                        if j_star is not None
                        else None,
                    }
                )
            acc["corr_gt_assignment_agree"] += int(j == gt_match.get(r))
            acc["corr_generator_agree"] += int(
                target_of_initial.get(initial.objects[j].id) == target.objects[r].id
            )
            acc["corr_true_rotation_rad"].append(float(true_angle[r, j]))


_KIND_COUNTERS = ("objects_seen", "recovered", "false_detections", "class_correct", "class_total")


def _kind_summary(counts: dict[str, int]) -> dict[str, Any]:
    """Recovery, false detections and classification of one kind of observation."""
    n = max(counts.get("observations", 0), 1)
    return {
        "observations": counts.get("observations", 0),
        "objects_seen": counts["objects_seen"],
        "instance_recovery_iou50": counts["recovered"] / max(counts["objects_seen"], 1),
        "false_detections_per_observation": counts["false_detections"] / n,
        "classification_accuracy": counts["class_correct"] / max(counts["class_total"], 1),
    }


def _no_partner(
    index: int,
    obj: ObjectSpec,
    t_det: dict[int, DetectedObject],
    pred: dict[int, int],
    i_all: list[DetectedObject],
    initial: SceneSpec,
) -> dict[str, Any]:
    """Why target ``obj`` got no valid partner (for the failure list)."""
    det = t_det.get(obj.id)
    if det is None:
        reason = "target object not recovered"
    elif det.class_index != obj.class_index:
        reason = f"target object classified as {get_class(det.class_index).name}"
    elif det.index not in pred:
        reason = "no initial detection of the class left"
    else:
        sid = i_all[pred[det.index]].source_object_id
        if sid is None:
            reason = "paired with a false initial detection"
        elif initial.object(sid).class_index != obj.class_index:
            reason = f"paired with a {initial.object(sid).shape} classified as {obj.shape}"
        else:
            reason = "paired with an initial detection owning the wrong points"
    return {"scene": index, "target_id": obj.id, "class": obj.shape, "reason": reason}


def evaluate_perception(
    data_dir: Path,
    models: PerceptionModels,
    *,
    limit: int | None = None,
    oracle: str = "none",
    noise_seed: int = EVAL_NOISE_SEED,
    config: PerceptionConfig | None = None,
    progress: bool = True,
    sensors: str = "realistic",
    inventory: bool = True,
) -> dict[str, Any]:
    """Run perception on every index of ``data_dir`` and summarise (see the module docstring).
    With ``inventory`` (the method's way), a target is interpreted against the blocks perceived
    in its initial scene (:func:`scl.perception.layout.read_against_inventory`) before it is
    scored."""
    from scl.data.storage import DatasetPaths, read_record, require_observations
    from scl.training.data import sensed_observation

    require_observations(data_dir, "evaluate perception on")
    paths = DatasetPaths(Path(data_dir))
    indices = sorted(int(p.stem) for p in (Path(data_dir) / "scenes").glob("*.json"))
    if not indices:
        raise DatasetError(f"{data_dir}: no scenes (not a dataset folder?)")
    if limit is not None:
        indices = indices[:limit]
    n = len(indices)
    acc: dict[str, Any] = {
        "objects_seen": 0,
        "objects_in_scene": 0,
        "recovered": 0,
        "false_detections": 0,
        "missed": [],
        "class_correct": 0,
        "class_total": 0,
        "classifier_only_correct": 0,
        "confusion": np.zeros((8, 8), dtype=np.int64),
        "position_error_m": [],
        "orientation_error_sym": [],
        "position_error_m_correct_class": [],
        "orientation_error_sym_correct_class": [],
        "per_class_pos": defaultdict(list),
        "per_class_ori": defaultdict(list),
        "seconds": defaultdict(list),
        "corr_total": 0,
        "corr_correct": 0,
        "corr_generator_agree": 0,
        "corr_gt_assignment_agree": 0,
        "corr_true_rotation_rad": [],
        "corr_failures": [],
    }
    observations = scenes_with_initial = 0
    by_kind: dict[str, dict[str, int]] = {}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, unit="scene", desc="evaluate", file=sys.stderr)
    t_start = time.perf_counter()
    for index in indices:
        rec = read_record(paths, index)
        dets: dict[str, tuple[dict[int, DetectedObject], list[DetectedObject]]] = {}
        perceived: dict[str, tuple[SceneSpec, PerceptionResult]] = {}
        for which, scene, obs in rec.observed():
            noisy = sensed_observation(obs, sensors, noise_seed, index, which)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                perceived[which] = (
                    scene,
                    perceive_detailed(noisy, models, config, oracle=oracle, scene=scene),
                )
        if inventory and "target" in perceived and "initial" in perceived:
            t_explain = time.perf_counter()
            scene, target = perceived["target"]
            initial_scene, initial = perceived["initial"]
            target, initial = read_against_inventory(target, initial, models, config)
            perceived["initial"] = (initial_scene, initial)
            seconds = time.perf_counter() - t_explain
            timings = {**target.timings_s, "inventory": seconds}
            timings["total"] = timings.get("total", 0.0) + seconds
            perceived["target"] = (scene, replace(target, timings_s=timings))
        for which, (scene, result) in perceived.items():
            observations += 1
            before = {k: acc[k] for k in _KIND_COUNTERS}
            dets[which] = (_score_observation(result, scene, acc), result.objects)
            kind = by_kind.setdefault(which, dict.fromkeys(_KIND_COUNTERS, 0))
            for k in _KIND_COUNTERS:
                kind[k] += acc[k] - before[k]
            kind["observations"] = kind.get("observations", 0) + 1
        if "target" in dets and "initial" in dets and rec.initial is not None:
            scenes_with_initial += 1
            _score_correspondence(
                rec.target,
                rec.initial,
                dets["target"][0],
                dets["initial"][0],
                dets["target"][1],
                dets["initial"][1],
                acc,
                index,
            )
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    names = [get_class(c).name for c in range(8)]
    return {
        "format": "scl.perception-evaluation/1",
        "data": str(data_dir),
        "scenes": n,
        "observations": observations,
        "oracle": oracle,
        "inventory": inventory,
        "sensors": sensors,
        "noise_seed": noise_seed,
        "instance_recovery_iou50": acc["recovered"] / max(acc["objects_seen"], 1),
        "objects_seen": acc["objects_seen"],
        "objects_in_scenes": acc["objects_in_scene"],
        "objects_recovered": acc["recovered"],
        "false_detections_per_observation": acc["false_detections"] / max(observations, 1),
        "false_detections_total": acc["false_detections"],
        "classification_accuracy": acc["class_correct"] / max(acc["class_total"], 1),
        "by_observation": {k: _kind_summary(v) for k, v in by_kind.items()},
        "classifier_only_accuracy": acc["classifier_only_correct"] / max(acc["class_total"], 1),
        "confusion": {"classes": names, "rows_true_cols_pred": acc["confusion"].tolist()},
        "position_error_m": quantiles(acc["position_error_m"]),
        "orientation_error_sym": quantiles(acc["orientation_error_sym"]),
        "position_error_m_correct_class": quantiles(acc["position_error_m_correct_class"]),
        "orientation_error_sym_correct_class": quantiles(
            acc["orientation_error_sym_correct_class"]
        ),
        "per_class": {
            s: {
                "position_error_m": quantiles(acc["per_class_pos"][s]),
                "orientation_error_sym": quantiles(acc["per_class_ori"][s]),
            }
            for s in names
            if acc["per_class_pos"][s]
        },
        "correspondence": {
            "scenes": scenes_with_initial,
            "target_objects": acc["corr_total"],
            "accuracy": acc["corr_correct"] / max(acc["corr_total"], 1),
            "agrees_with_gt_pose_assignment": acc["corr_gt_assignment_agree"]
            / max(acc["corr_total"], 1),
            "agrees_with_generator_pairing": acc["corr_generator_agree"]
            / max(acc["corr_total"], 1),
            "true_rotation_rad": quantiles(acc["corr_true_rotation_rad"]),
            "tolerance_rad": CORRESPONDENCE_TOLERANCE_RAD,
            "failures": acc["corr_failures"],
        },
        "seconds_per_observation": {k: quantiles(v) for k, v in acc["seconds"].items()},
        "wall_s": time.perf_counter() - t_start,
    }
