"""Training the instance segmenter (``scl train segmenter``).

Each step draws ``batch_size`` noisy fused scene clouds from the cache, samples ``num_points``
points of each, augments them (random rotation about the vertical through the cloud's centroid,
random mirror, 0.3 mm jitter: every catalog shape is mirror-symmetric, so mirrored scenes are
valid scenes), normalises them like inference does (:func:`scl.perception.segmentation.
normalize_scene`) and minimises

    cross-entropy(class) + offset_weight · smooth-L1(offset − (centre − point)) over object points

in network units. Validation runs the full instance pipeline (network + clustering + label
propagation) on held-out clouds and reports the share of objects recovered at IoU ≥ 0.5, false
detections per cloud and point accuracy; the best checkpoint by recovery is kept as ``--out``.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F  # noqa: N812

from scl.models.io import save_model
from scl.models.pointnet2 import PointNet2Segmenter, PointNet2SegmenterConfig
from scl.perception.fusion import FusedCloud, TablePlane
from scl.perception.metrics import match_instances
from scl.perception.segmentation import (
    BACKGROUND_CLASS,
    SCENE_SCALE_M,
    SegmentationConfig,
    normalize_scene,
    segment_cloud,
)
from scl.training.common import (
    Log,
    LoopConfig,
    load_checkpoint,
    lr_at,
    save_checkpoint,
    warm_start,
)
from scl.training.data import CloudCache


@dataclass(frozen=True)
class SegmenterTrainConfig:
    """What ``scl train segmenter`` does (stored in the weights' sidecar)."""

    loop: LoopConfig = field(default_factory=lambda: LoopConfig(steps=3000, batch_size=8))
    num_points: int = 2048
    offset_weight: float = 4.0
    light: bool = True
    color: bool = True
    val_clouds: int = 40
    init: str | None = None
    """Weights to start from (fine-tuning), instead of a fresh network."""


def _optimizer(model: torch.nn.Module, cfg: LoopConfig) -> torch.optim.Optimizer:
    return torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)


def _sample_batch(
    caches: list[CloudCache], index: list[tuple[int, int]], cfg: SegmenterTrainConfig, rng
) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor, torch.Tensor, torch.Tensor]:
    pos_all, x_all, cls_all, off_all, batch_all = [], [], [], [], []
    for b in range(cfg.loop.batch_size):
        c, k = index[int(rng.integers(len(index)))]
        pts, cls, centres = caches[c].point_targets(k)
        n = len(pts)
        pick = rng.choice(n, size=cfg.num_points, replace=n < cfg.num_points)
        p = pts[pick].astype(np.float64)
        ctr = centres[pick]
        # Augment: rotate about the vertical through the centroid, mirror, jitter.
        mid = np.array([*p[:, :2].mean(axis=0), 0.0])
        a = rng.uniform(-np.pi, np.pi)
        R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
        if rng.random() < 0.5:
            R = R @ np.diag([1.0, -1.0, 1.0])
        p = (p - mid) @ R.T + mid + rng.normal(0, 0.0003, p.shape)
        ctr = (ctr - mid) @ R.T + mid
        pn, _ = normalize_scene(p)
        pos_all.append(torch.from_numpy(pn))
        if cfg.color:
            rgb = caches[c].colors_of(k)[pick].astype(np.float64) / 255.0
            # Lighting / white-balance jitter and sensor noise.
            rgb = rgb * rng.uniform(0.85, 1.15) * rng.uniform(0.95, 1.05, size=3)
            rgb = np.clip(rgb + rng.normal(0, 0.02, rgb.shape), 0.0, 1.0)
            x_all.append(torch.from_numpy(rgb.astype(np.float32)))
        cls_all.append(torch.from_numpy(cls[pick]))
        off_all.append(torch.from_numpy(((ctr - p) / SCENE_SCALE_M).astype(np.float32)))
        batch_all.append(torch.full((cfg.num_points,), b, dtype=torch.long))
    x = torch.cat(x_all) if x_all else None
    return torch.cat(pos_all), x, torch.cat(cls_all), torch.cat(off_all), torch.cat(batch_all)


def cache_as_fused(cache: CloudCache, k: int) -> FusedCloud:
    """A cached cloud as a :class:`FusedCloud` (for running the inference pipeline on it)."""
    pts, ids = cache.cloud(k)
    a, b = cache.offsets[k], cache.offsets[k + 1]
    n = len(pts)
    colors = cache.colors_of(k) if cache.colors is not None else np.zeros((n, 3), np.uint8)
    return FusedCloud(
        pts.astype(np.float64),
        cache.view_dirs[a:b].astype(np.float64),
        colors,
        np.ones(n, dtype=np.int32),
        ids,
        TablePlane(0.0, 0.0, 0.0, 0.0, 0.0, False),
        np.zeros(3),
    )


def evaluate_segmenter(
    model: PointNet2Segmenter,
    cache: CloudCache,
    clouds: int | None = None,
    seg: SegmentationConfig | None = None,
) -> dict[str, float]:
    """Instance recovery (IoU ≥ 0.5), false detections per cloud and point accuracy."""
    seg = seg or SegmentationConfig()
    model.eval()
    n = len(cache) if clouds is None else min(clouds, len(cache))
    objects = recovered = false = 0
    correct = total = 0
    t = 0.0
    for k in range(n):
        cloud = cache_as_fused(cache, k)
        t0 = time.perf_counter()
        segments = segment_cloud(cloud, model, seg)
        t += time.perf_counter() - t0
        m = match_instances(cloud.object_ids, [s.indices for s in segments])
        objects += len(m.gt_ids)
        recovered += m.recovered
        false += m.false_detections
        _, cls, _ = cache.point_targets(k)
        pred = np.full(len(cloud), BACKGROUND_CLASS)
        for s in segments:
            pred[s.indices] = s.class_index
        correct += int(np.count_nonzero(pred == cls))
        total += len(cls)
    return {
        "recovery_iou50": recovered / max(objects, 1),
        "false_per_cloud": false / max(n, 1),
        "point_accuracy": correct / max(total, 1),
        "seconds_per_cloud": t / max(n, 1),
        "clouds": float(n),
        "objects": float(objects),
    }


def train_segmenter(
    train_caches: list[CloudCache],
    val_cache: CloudCache | None,
    out: Path,
    cfg: SegmenterTrainConfig,
    log: Log | None = None,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Train (or resume) and write the best model to ``out``; returns the final metrics."""
    loop = cfg.loop
    log = log or Log(None)
    if loop.threads:
        torch.set_num_threads(loop.threads)
    torch.manual_seed(loop.seed)
    index = [(c, k) for c, cache in enumerate(train_caches) for k in range(len(cache))]
    if not index:
        raise ValueError("no training clouds")
    resumed = load_checkpoint(out, lambda m: _optimizer(m, loop))
    if resumed is None:
        channels = 3 if cfg.color else 0
        net_cfg = (
            PointNet2SegmenterConfig.light(in_channels=channels)
            if cfg.light
            else PointNet2SegmenterConfig(in_channels=channels)
        )
        model = (
            warm_start(cfg.init, PointNet2Segmenter) if cfg.init else PointNet2Segmenter(net_cfg)
        )
        optimizer = _optimizer(model, loop)
        state: dict[str, Any] = {"step": 0, "best": -1.0, "elapsed_s": 0.0, "metrics": {}}
    else:
        model, optimizer, state = resumed
    model.to(loop.device).train()
    rng = np.random.default_rng([loop.seed, state["step"]])
    gen = torch.Generator().manual_seed(loop.seed + state["step"])
    t_start = time.perf_counter() - state["elapsed_s"]
    running: list[float] = []
    for step in range(state["step"], loop.steps):
        for g in optimizer.param_groups:
            g["lr"] = lr_at(step, loop)
        pos, x, cls, off, batch = _sample_batch(train_caches, index, cfg, rng)
        pos, cls, off, batch = (t.to(loop.device) for t in (pos, cls, off, batch))
        x = None if x is None else x.to(loop.device)
        logits, pred_off = model(pos, x=x, batch=batch, generator=gen)
        fg = cls != BACKGROUND_CLASS
        loss_cls = F.cross_entropy(logits, cls)
        loss_off = F.smooth_l1_loss(pred_off[fg], off[fg], beta=0.05) if fg.any() else 0.0
        loss = loss_cls + cfg.offset_weight * loss_off
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        running.append(loss.item())
        done = step + 1
        if done % loop.eval_every == 0 or done == loop.steps:
            record: dict[str, Any] = {
                "step": done,
                "loss": float(np.mean(running)),
                "lr": lr_at(step, loop),
                "elapsed_s": time.perf_counter() - t_start,
            }
            running = []
            if val_cache is not None:
                metrics = evaluate_segmenter(model, val_cache, cfg.val_clouds)
                record.update({f"val_{k}": v for k, v in metrics.items()})
                score = metrics["recovery_iou50"] - 0.01 * metrics["false_per_cloud"]
                if score > state["best"]:
                    state["best"] = score
                    state["metrics"] = record
                    _save_final(model, out, cfg, record, extra)
                model.train()
            else:
                state["metrics"] = record
                _save_final(model, out, cfg, record, extra)
            log(record)
            state["step"] = done
            state["elapsed_s"] = record["elapsed_s"]
            save_checkpoint(out, model, optimizer, state)
    return state["metrics"]


def _save_final(model, out: Path, cfg: SegmenterTrainConfig, metrics, extra) -> None:
    save_model(
        model,
        out,
        metrics=metrics,
        extra={
            "trainer": "scl.training.segmenter",
            "train_config": asdict(cfg),
            "segmentation_defaults": asdict(SegmentationConfig(num_points=cfg.num_points)),
            "scene_scale_m": SCENE_SCALE_M,
            **(extra or {}),
        },
    )


def with_steps(cfg: SegmenterTrainConfig, **loop_changes: Any) -> SegmenterTrainConfig:
    """A copy with some loop settings changed."""
    return replace(cfg, loop=replace(cfg.loop, **loop_changes))
