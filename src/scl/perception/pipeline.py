"""The whole perception: an RGB-D observation → one :class:`DetectedObject` per physical object.

``perceive(observation, models)`` runs fusion → instance segmentation (PointNet++ class + centre
offsets, clustering) → classification and embedding (PointNet++ classifier) → pose estimation
against the predicted class's mesh. Where the classifier is unsure (a runner-up class above
``PerceptionConfig.candidate_probability``), each candidate class is fitted and the class whose
mesh explains the points best wins (score = fit − ``class_prior_weight`` · log-probability
penalty): the classifier sees unit-ball-normalised clouds and so cannot use absolute size, which
the mesh fit can.

Oracle modes, for ablations only (never the default): ``oracle="masks"`` replaces the segmenter by
the simulator's instance masks; ``oracle="classes"`` also takes the classes from the scene that
was rendered (so pose estimation is measured on its own); ``oracle="full"`` takes classes and
poses from the scene (embeddings are still computed when a classifier is given).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from numpy.typing import NDArray

from scl.core.geometry import Pose
from scl.core.observation import BACKGROUND_ID, Observation
from scl.core.scene import SceneSpec
from scl.models.io import load_model, shipped_weights_dir
from scl.models.pointnet2 import PointNet2Classifier, PointNet2Segmenter, normalize_to_unit_ball
from scl.perception.errors import PerceptionError
from scl.perception.fusion import (
    FusedCloud,
    FusionConfig,
    fuse_observation,
    validate_observation,
)
from scl.perception.pose import DepthView, PoseConfig, PoseEstimate, estimate_pose
from scl.perception.refine import (
    FitExtent,
    Hypothesis,
    RefineConfig,
    chromaticity,
    finalize_ownership,
    refine_instances,
)
from scl.perception.segmentation import (
    SegmentationConfig,
    SegmentationOutput,
    segment_cloud_detailed,
)
from scl.perception.selfcal import SelfCalibrationConfig, table_calibrated

OracleMode = Literal["none", "masks", "classes", "full"]

SEGMENTER_FILE = "segmenter.safetensors"
CLASSIFIER_FILE = "classifier.safetensors"


@dataclass(frozen=True)
class DetectedObject:
    """One perceived object.

    ``points_world`` (M, 3) its fused points (m, world frame); ``class_index`` the catalog class;
    ``class_probabilities`` (8,) the probabilities the class decision used (classifier combined
    with the segmenter's votes, see :func:`_combine`); ``classifier_probabilities`` (8,) the
    classifier's softmax alone (one-hot in the class/full oracle modes); ``embedding`` (256,)
    the classifier's penultimate activation (zeros without a classifier); ``pose`` /
    ``T_world_object`` the estimated object-frame pose (symmetry representative, CONTRACT.md
    §1); ``confidence`` in [0, 1]: class probability × pose-fit
    score; ``center_world`` the segmenter's centre estimate; ``source_object_id`` the simulator
    id the points mostly came from (only when masks were available, for evaluation);
    ``segmenter_class_votes`` (9,) the segmenter's per-point class shares (8 = background);
    ``chromaticity`` (2,) the median ``(r, g) / (r + g + b)`` of its points: the block's colour
    without the shading, which the same block keeps from the initial scene to the target.
    """

    index: int
    points_world: NDArray[np.float64]
    class_index: int
    class_probabilities: NDArray[np.float64]
    classifier_probabilities: NDArray[np.float64]
    embedding: NDArray[np.float32]
    pose: Pose
    T_world_object: NDArray[np.float64]
    confidence: float
    center_world: NDArray[np.float64]
    pose_fit: PoseEstimate | None = None
    source_object_id: int | None = None
    segmenter_class_votes: NDArray[np.float64] | None = None
    chromaticity: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class PerceptionConfig:
    """Knobs of :func:`perceive` (each stage has its own config).

    Attributes:
        self_calibration: every camera's pose corrected against the table before fusion
            (:mod:`scl.perception.selfcal`); ``None`` trusts the calibration as given.
        classifier_points: points per object fed to the classifier (sampled, seeded).
        candidate_probability: classes at least this probable are fitted when the top class is
            not certain (at most ``max_candidates``).
        class_prior_weight: weight of ``-log p(class)`` against the pose-fit score when several
            classes are fitted.
        refit_all_classes_below: when the best candidate explains less than this share of
            the points, it is refitted with anchored seeds (the segment may hold two objects).
        segmenter_vote_weight, segmenter_vote_epsilon: how the segmenter's per-point classes
            enter the class probabilities (0 ignores them; see :func:`_combine`).
        refine: instance refinement by model fitting (:mod:`scl.perception.refine`); ``None``
            keeps the segmenter's instances as they are.
        min_points: segments with fewer points are ignored.
        max_table_sink_m: a fit whose mesh reaches deeper than this below the table (z = 0)
            is no block: points the table removal left (noise at grazing angles) fit a block
            under the table; dropped.
        seed: seeds every sampling step.
    """

    fusion: FusionConfig = field(default_factory=FusionConfig)
    self_calibration: SelfCalibrationConfig | None = field(default_factory=SelfCalibrationConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    pose: PoseConfig = field(default_factory=PoseConfig)
    classifier_points: int = 512
    candidate_probability: float = 0.05
    max_candidates: int = 3
    class_prior_weight: float = 0.02
    refit_all_classes_below: float = 0.85
    segmenter_vote_weight: float = 1.0
    segmenter_vote_epsilon: float = 0.02
    min_points: int = 15
    max_table_sink_m: float = 0.006
    refine: RefineConfig | None = field(default_factory=RefineConfig)
    seed: int = 0


@dataclass(frozen=True)
class PerceptionModels:
    """The trained networks perception uses (either may be ``None`` in oracle modes)."""

    segmenter: PointNet2Segmenter | None
    classifier: PointNet2Classifier | None

    @staticmethod
    def load(
        folder: str | Path | None = None, device: str | torch.device = "cpu"
    ) -> PerceptionModels:
        """Load ``segmenter.safetensors`` and ``classifier.safetensors`` from ``folder`` (default:
        the weights shipped in the package, ``scl/weights/``)."""
        base = shipped_weights_dir() if folder is None else Path(folder)
        models = []
        for name in (SEGMENTER_FILE, CLASSIFIER_FILE):
            path = base / name
            if not path.exists():
                raise PerceptionError(f"{path}: missing model weights")
            models.append(load_model(path, device))
        seg, cls = models
        if not isinstance(seg, PointNet2Segmenter) or not isinstance(cls, PointNet2Classifier):
            raise PerceptionError(f"{base}: weights are not a segmenter and a classifier")
        return PerceptionModels(seg, cls)


@dataclass(frozen=True)
class PerceptionResult:
    """Detected objects with the fused cloud they came from, their point indices into it
    (``segments``, one per object), per-stage seconds, and the cameras as perception used
    them (``views``: after self-calibration)."""

    objects: list[DetectedObject]
    cloud: FusedCloud
    segments: list[NDArray[np.intp]]
    timings_s: dict[str, float]
    views: tuple[DepthView, ...] = ()


@torch.no_grad()
def classify_segments(
    classifier: PointNet2Classifier,
    clouds_world: list[NDArray[np.float64]],
    num_points: int,
    seed: int,
) -> tuple[NDArray[np.float64], NDArray[np.float32]]:
    """``(probabilities (K, 8), embeddings (K, 256))`` of K object clouds, in one batch."""
    if not clouds_world:
        return np.zeros((0, 8)), np.zeros((0, classifier.config.embedding_dim), np.float32)
    rng = np.random.default_rng(seed)
    sampled = []
    for c in clouds_world:
        pick = rng.choice(len(c), size=num_points, replace=len(c) < num_points)
        sampled.append(c[pick])
    pos = torch.from_numpy(np.concatenate(sampled).astype(np.float32))
    batch = torch.arange(len(sampled)).repeat_interleave(num_points)
    pos, _, _ = normalize_to_unit_ball(pos, batch)
    device = next(classifier.parameters()).device
    classifier.eval()
    logits, emb = classifier.logits_and_embedding(
        pos.to(device), batch.to(device), num_graphs=len(sampled)
    )
    probs = torch.softmax(logits, dim=1).cpu().double().numpy()
    return probs, emb.cpu().float().numpy()


def _oracle_segments(cloud: FusedCloud) -> tuple[list[NDArray[np.intp]], list[int]]:
    if cloud.object_ids is None:
        raise PerceptionError("oracle segmentation needs simulator instance masks")
    ids = [int(i) for i in np.unique(cloud.object_ids) if i != BACKGROUND_ID]
    return [np.flatnonzero(cloud.object_ids == i) for i in ids], ids


def majority_source_id(cloud: FusedCloud, idx: NDArray[np.intp]) -> int | None:
    """The simulator id most of the points ``idx`` came from, where the cloud carries instance
    masks (datasets, for scoring); ``None`` otherwise (cameras, captures)."""
    if cloud.object_ids is None or len(idx) == 0:
        return None
    ids, counts = np.unique(cloud.object_ids[idx], return_counts=True)
    return int(ids[np.argmax(counts)])


def perceive_detailed(
    observation: Observation,
    models: PerceptionModels,
    config: PerceptionConfig | None = None,
    *,
    oracle: OracleMode = "none",
    scene: SceneSpec | None = None,
) -> PerceptionResult:
    """:func:`perceive` with the fused cloud, segments and timings (see the module docstring)."""
    cfg = config or PerceptionConfig()
    if oracle not in ("none", "masks", "classes", "full"):
        raise ValueError(f"unknown oracle mode {oracle!r}")
    if oracle in ("classes", "full") and scene is None:
        raise PerceptionError(f"oracle={oracle!r} needs the rendered scene (ground truth)")
    if oracle == "none" and models.segmenter is None:
        raise PerceptionError("perception needs a segmenter (or an oracle mode)")
    if oracle in ("none", "masks") and models.classifier is None:
        raise PerceptionError("perception needs a classifier (or oracle='classes'/'full')")
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if cfg.self_calibration is not None:
        validate_observation(observation)  # a malformed one fails here with its own message
        observation = table_calibrated(observation, cfg.self_calibration)
    cloud = fuse_observation(observation, cfg.fusion)
    timings["fusion"] = time.perf_counter() - t0
    if len(cloud) == 0:
        return PerceptionResult([], cloud, [], {**timings, "total": timings["fusion"]})

    t1 = time.perf_counter()
    centres: list[NDArray[np.float64] | None]
    segout: SegmentationOutput | None = None
    if oracle == "none":
        assert models.segmenter is not None
        segout = segment_cloud_detailed(cloud, models.segmenter, cfg.segmentation)
        segments = [s.indices for s in segout.segments]
        centres = [s.center_world for s in segout.segments]
        source_ids = [majority_source_id(cloud, s) for s in segments]
    else:
        segments, ids = _oracle_segments(cloud)
        centres = [None] * len(segments)
        source_ids = list(ids)
    keep = [k for k, s in enumerate(segments) if len(s) >= cfg.min_points]
    segments = [segments[k] for k in keep]
    centres = [centres[k] for k in keep]
    source_ids = [source_ids[k] for k in keep]
    timings["segmentation"] = time.perf_counter() - t1

    def votes_of(idx: NDArray[np.intp]) -> NDArray[np.float64] | None:
        return None if segout is None else segout.class_votes(idx)

    t2 = time.perf_counter()
    cls_probs, embs = classify_point_sets(models, cloud, segments, cfg)
    gt = {o.id: o for o in scene.objects} if scene is not None else {}
    if oracle in ("classes", "full"):
        for k, oid in enumerate(source_ids):
            cls_probs[k] = np.eye(8)[gt[oid].class_index]
    probs = [_combine(cls_probs[k], votes_of(idx), cfg) for k, idx in enumerate(segments)]
    timings["classification"] = time.perf_counter() - t2

    t3 = time.perf_counter()
    views = DepthView.from_observation(observation)
    objects: list[DetectedObject] = []
    if oracle == "full":
        for k, idx in enumerate(segments):
            o = gt[source_ids[k]]
            objects.append(
                detected_object(
                    len(objects),
                    cloud,
                    idx,
                    o.class_index,
                    probs[k],
                    cls_probs[k],
                    embs[k],
                    o.pose,
                    1.0,
                    None,
                    None,
                    source_ids[k],
                    None,
                )
            )
        timings["pose"] = time.perf_counter() - t3
        timings["total"] = time.perf_counter() - t0
        return PerceptionResult(objects, cloud, segments, timings, views)

    hyps = [
        fit_hypothesis(cloud, idx, probs[k], centres[k], views, cfg, cfg.seed + k)
        for k, idx in enumerate(segments)
    ]
    timings["pose"] = time.perf_counter() - t3
    t4 = time.perf_counter()
    if oracle == "none" and cfg.refine is not None:
        counter = [len(hyps)]

        def fit_new(
            idx: NDArray[np.intp], hint: NDArray[np.float64] | None, quick: bool = False
        ) -> Hypothesis:
            p_new, _ = classify_point_sets(models, cloud, [idx], cfg)
            counter[0] += 1
            p_comb = _combine(p_new[0], votes_of(idx), cfg)
            return fit_hypothesis(
                cloud, idx, p_comb, hint, views, cfg, cfg.seed + counter[0], fallback=not quick
            )

        hyps = refine_instances(cloud, hyps, fit_new, views, cfg.pose, cfg.refine)
        # Final point sets: classify again (embeddings of what each object really owns) and let
        # a confident change of mind be tested against the fit.
        cls_probs, embs = classify_point_sets(models, cloud, [h.indices for h in hyps], cfg)
        probs = [_combine(cls_probs[k], votes_of(h.indices), cfg) for k, h in enumerate(hyps)]
        for k, h in enumerate(hyps):
            top = int(np.argmax(probs[k]))
            if top != h.class_index and probs[k][top] >= 0.5:
                alt = fit_hypothesis(
                    cloud,
                    h.indices,
                    probs[k],
                    h.center_hint_world,
                    views,
                    cfg,
                    cfg.seed + k,
                    classes=[top],
                )
                if _value(alt, probs[k], cfg) > _value(h, probs[k], cfg):
                    hyps[k] = alt
        hyps = finalize_ownership(cloud, hyps, cfg.refine)
        cls_probs, embs = classify_point_sets(models, cloud, [h.indices for h in hyps], cfg)
        probs = [_combine(cls_probs[k], votes_of(h.indices), cfg) for k, h in enumerate(hyps)]
    timings["refine"] = time.perf_counter() - t4
    kept: list[NDArray[np.intp]] = []
    for k, h in enumerate(hyps):
        if FitExtent.of(h).bottom_m < -cfg.max_table_sink_m:
            continue
        kept.append(h.indices)
        p = probs[k]
        conf = _confidence(p, h.class_index, h.fit)
        objects.append(
            detected_object(
                len(objects),
                cloud,
                h.indices,
                h.class_index,
                p,
                cls_probs[k],
                embs[k],
                h.fit.pose,
                conf,
                h.fit,
                h.center_hint_world,
                majority_source_id(cloud, h.indices),
                votes_of(h.indices),
            )
        )
    timings["total"] = time.perf_counter() - t0
    if not objects:
        warnings.warn("perception found no objects in the observation", UserWarning, stacklevel=2)
    return PerceptionResult(objects, cloud, kept, timings, views)


def _confidence(p: NDArray[np.float64], class_index: int, fit: PoseEstimate) -> float:
    """Class probability × pose-fit score, each clipped to [0, 1]."""
    return float(np.clip(p[class_index], 0, 1) * np.clip(fit.score, 0, 1))


def classify_point_sets(
    models: PerceptionModels,
    cloud: FusedCloud,
    segments: list[NDArray[np.intp]],
    cfg: PerceptionConfig,
) -> tuple[NDArray[np.float64], NDArray[np.float32]]:
    """``(probabilities (K, 8), embeddings (K, 256))`` of the point sets ``segments`` (indices
    into ``cloud``); zeros without a classifier (oracle modes)."""
    if models.classifier is None:
        return np.zeros((len(segments), 8)), np.zeros((len(segments), 256), dtype=np.float32)
    return classify_segments(
        models.classifier,
        [cloud.points_world[s] for s in segments],
        cfg.classifier_points,
        cfg.seed,
    )


def _combine(
    p_classifier: NDArray[np.float64],
    votes: NDArray[np.float64] | None,
    cfg: PerceptionConfig,
) -> NDArray[np.float64]:
    """Class probabilities for the decision: the classifier's softmax times the segmenter's
    class shares over the same points (``p ∝ p_cls · (v + ε)^w``), or the classifier's alone
    when no segmenter ran. The segmenter sees metric geometry (and colour), the classifier a
    unit-ball-normalised cloud; either alone errs on some shapes."""
    p = np.asarray(p_classifier, dtype=np.float64)
    if votes is None or cfg.segmenter_vote_weight <= 0 or not np.any(votes[:8]):
        return p
    v = votes[:8] / max(votes[:8].sum(), 1e-12)
    q = np.maximum(p, 1e-9) * (v + cfg.segmenter_vote_epsilon) ** cfg.segmenter_vote_weight
    return q / q.sum()


def _value(h: Hypothesis, p: NDArray[np.float64], cfg: PerceptionConfig) -> float:
    """Fit score plus the (weighted) log-probability of the hypothesis' class."""
    return h.fit.score + cfg.class_prior_weight * float(np.log(max(p[h.class_index], 1e-9)))


def fit_hypothesis(
    cloud: FusedCloud,
    idx: NDArray[np.intp],
    p: NDArray[np.float64],
    centre: NDArray[np.float64] | None,
    views: tuple[DepthView, ...],
    cfg: PerceptionConfig,
    seed: int,
    classes: list[int] | None = None,
    fallback: bool = True,
) -> Hypothesis:
    """Fit the candidate classes (the likely ones) and keep the best by fit score plus class
    prior; a poor best fit is retried with anchored seeds (``fallback``)."""
    pts = cloud.points_world[idx]
    dirs = cloud.view_dirs_world[idx]
    pose_cfg = replace(cfg.pose, seed=seed)
    if classes is None:
        order = np.argsort(-p)
        classes = [int(order[0])] + [
            int(c) for c in order[1 : cfg.max_candidates] if p[c] >= cfg.candidate_probability
        ]
    tried: dict[int, Hypothesis] = {}

    def attempt(cands: list[int], anchored: bool) -> None:
        for c in cands:
            est = estimate_pose(
                pts,
                dirs,
                c,
                views=views,
                center_hint_world=centre,
                config=pose_cfg,
                anchored_seeds=anchored,
            )
            h = Hypothesis(idx, c, p, est, centre)
            if c not in tried or _value(h, p, cfg) > _value(tried[c], p, cfg):
                tried[c] = h

    attempt(classes, False)
    best = max(tried.values(), key=lambda h: _value(h, p, cfg))
    if fallback and best.fit.inlier_fraction < cfg.refit_all_classes_below:
        # A poor fit: the segment may hold two objects — fit one of them fully (anchored
        # seeds); the refinement turns the rest into a proposal of its own.
        attempt(classes[:1], True)
        best = max(tried.values(), key=lambda h: _value(h, p, cfg))
    return best


def detected_object(index, cloud, idx, cls, p, p_cls, emb, pose, conf, fit, centre, source, votes):
    """A :class:`DetectedObject` from its parts (the fields in that order; ``idx`` the point
    indices into ``cloud``; ``centre`` the segmenter's centre, the pose's position when
    ``None``)."""
    center = centre if centre is not None else pose.position_array
    return DetectedObject(
        index=index,
        points_world=cloud.points_world[idx],
        class_index=int(cls),
        class_probabilities=p,
        classifier_probabilities=p_cls,
        embedding=emb,
        pose=pose,
        T_world_object=pose.as_matrix(),
        confidence=conf,
        center_world=np.asarray(center, dtype=np.float64),
        pose_fit=fit,
        source_object_id=source,
        segmenter_class_votes=votes,
        chromaticity=np.median(chromaticity(cloud.colors[idx]), axis=0) if len(idx) else None,
    )


def refit_as(
    result: PerceptionResult,
    k: int,
    class_index: int,
    config: PerceptionConfig | None = None,
) -> DetectedObject:
    """Detection ``k`` of ``result`` fitted again as class ``class_index`` on the same points
    with the same cameras (its probabilities and embedding kept; the fit's score says how well
    the class explains them)."""
    cfg = config or PerceptionConfig()
    det = result.objects[k]
    idx = result.segments[k]
    h = fit_hypothesis(
        result.cloud,
        idx,
        det.class_probabilities,
        det.center_world,
        result.views,
        cfg,
        cfg.seed + 1000 + k,
        classes=[class_index],
    )
    return replace(
        det,
        class_index=class_index,
        pose=h.fit.pose,
        T_world_object=h.fit.pose.as_matrix(),
        confidence=_confidence(det.class_probabilities, class_index, h.fit),
        pose_fit=h.fit,
    )


def perceive(
    observation: Observation,
    models: PerceptionModels,
    config: PerceptionConfig | None = None,
    *,
    oracle: OracleMode = "none",
    scene: SceneSpec | None = None,
) -> list[DetectedObject]:
    """Perceive the objects of one observation (see the module docstring).

    Malformed observations raise :class:`PerceptionError`; an observation with no object
    points (empty table) returns ``[]`` with a ``UserWarning``.
    """
    return perceive_detailed(observation, models, config, oracle=oracle, scene=scene).objects
