"""Training the object classifier / embedder (``scl train classifier``).

Samples are the per-object clouds of the cached noisy fused scenes (ground-truth instance masks),
made to look like what the segmenter hands over: ``num_points`` points drawn from the object
(with replacement when it has fewer), with probability ``corrupt_probability`` a chunk cut off
by a random plane (0–25 %, as when a boundary goes wrong or a neighbour hides part of it) and a
few points (0–8 %) of the nearest neighbouring objects mixed in; then a random rotation about the
vertical, 0.3 mm jitter, and the release's normalisation to the unit ball
(:func:`scl.models.pointnet2.normalize_to_unit_ball`). Loss: cross-entropy over the 8 classes;
validation accuracy on uncorrupted held-out objects selects the kept checkpoint.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from torch.nn import functional as F  # noqa: N812

from scl.models.io import save_model
from scl.models.pointnet2 import (
    PointNet2Classifier,
    PointNet2ClassifierConfig,
    normalize_to_unit_ball,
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

MIN_OBJECT_POINTS = 20
"""Objects with fewer fused points are not used as samples."""


@dataclass(frozen=True)
class ClassifierTrainConfig:
    """What ``scl train classifier`` does (stored in the weights' sidecar)."""

    loop: LoopConfig = field(default_factory=lambda: LoopConfig(steps=3000, batch_size=32))
    num_points: int = 512
    light: bool = True
    corrupt_probability: float = 0.5
    val_objects: int = 1500
    init: str | None = None
    """Weights to start from (fine-tuning), instead of a fresh network."""


@dataclass(frozen=True)
class ObjectSamples:
    """Index of the per-object samples of some caches: ``(cache, cloud, object id, class)``."""

    cache: NDArray[np.int64]
    cloud: NDArray[np.int64]
    object_id: NDArray[np.int64]
    class_index: NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.cache)

    @staticmethod
    def of(caches: list[CloudCache]) -> ObjectSamples:
        rows = []
        for c, cache in enumerate(caches):
            for k in range(len(cache)):
                _, ids = cache.cloud(k)
                counts = dict(zip(*np.unique(ids, return_counts=True), strict=True))
                oid, ocls, _ = cache.objects(k)
                for i, cl in zip(oid, ocls, strict=True):
                    if counts.get(i, 0) >= MIN_OBJECT_POINTS:
                        rows.append((c, k, int(i), int(cl)))
        arr = np.asarray(rows, dtype=np.int64).reshape(-1, 4)
        return ObjectSamples(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3])


def object_points(
    cache: CloudCache,
    cloud: int,
    object_id: int,
    num_points: int,
    rng: np.random.Generator,
    corrupt: bool,
) -> NDArray[np.float64]:
    """``(num_points, 3)`` world points of one object, optionally corrupted (see module doc)."""
    pts, ids = cache.cloud(cloud)
    own = pts[ids == object_id].astype(np.float64)
    if corrupt:
        if rng.random() < 0.7:
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            proj = (own - own.mean(axis=0)) @ d
            cut = np.quantile(proj, 1.0 - rng.uniform(0.0, 0.25))
            kept = own[proj <= cut]
            if len(kept) >= MIN_OBJECT_POINTS:
                own = kept
        others = pts[(ids != object_id) & (ids >= 0)].astype(np.float64)
        if len(others) and rng.random() < 0.7:
            dist, _ = cKDTree(own).query(others, distance_upper_bound=0.008)
            near = others[np.isfinite(dist)]
            extra = int(rng.uniform(0.0, 0.08) * len(own))
            if len(near) and extra:
                own = np.vstack([own, near[rng.choice(len(near), size=extra)]])
    pick = rng.choice(len(own), size=num_points, replace=len(own) < num_points)
    return own[pick]


def prepare_object_batch(
    clouds: list[NDArray[np.float64]],
) -> tuple[torch.Tensor, torch.Tensor]:
    """Stack per-object world clouds into ``(pos (B·n, 3) unit-ball, batch (B·n,))``."""
    pos = torch.from_numpy(np.concatenate(clouds).astype(np.float32))
    batch = torch.cat([torch.full((len(c),), b, dtype=torch.long) for b, c in enumerate(clouds)])
    pos, _, _ = normalize_to_unit_ball(pos, batch)
    return pos, batch


def _augment(p: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.float64]:
    a = rng.uniform(-np.pi, np.pi)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    c = p.mean(axis=0)
    return (p - c) @ R.T + c + rng.normal(0, 0.0003, p.shape)


def _optimizer(model: torch.nn.Module, cfg: LoopConfig) -> torch.optim.Optimizer:
    return torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)


@torch.no_grad()
def evaluate_classifier(
    model: PointNet2Classifier,
    caches: list[CloudCache],
    samples: ObjectSamples,
    num_points: int,
    limit: int | None = None,
    seed: int = 12345,
) -> dict[str, float]:
    """Accuracy (and per-class accuracy) on uncorrupted objects; fixed sampling seed."""
    model.eval()
    rng = np.random.default_rng(seed)
    n = len(samples) if limit is None else min(limit, len(samples))
    order = rng.permutation(len(samples))[:n]
    preds = []
    for start in range(0, n, 64):
        chunk = order[start : start + 64]
        clouds = [
            object_points(
                caches[samples.cache[i]],
                int(samples.cloud[i]),
                int(samples.object_id[i]),
                num_points,
                rng,
                False,
            )
            for i in chunk
        ]
        pos, batch = prepare_object_batch(clouds)
        preds.append(model(pos, batch, num_graphs=len(clouds)).argmax(dim=1).numpy())
    pred = np.concatenate(preds) if preds else np.zeros(0, dtype=np.int64)
    truth = samples.class_index[order]
    out = {"accuracy": float(np.mean(pred == truth)) if n else 0.0, "objects": float(n)}
    for c in range(8):
        sel = truth == c
        if np.any(sel):
            out[f"accuracy_class{c}"] = float(np.mean(pred[sel] == c))
    return out


def train_classifier(
    train_caches: list[CloudCache],
    val_cache: CloudCache | None,
    out: Path,
    cfg: ClassifierTrainConfig,
    log: Log | None = None,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Train (or resume) and write the best model to ``out``; returns the kept metrics."""
    loop = cfg.loop
    log = log or Log(None)
    if loop.threads:
        torch.set_num_threads(loop.threads)
    torch.manual_seed(loop.seed)
    samples = ObjectSamples.of(train_caches)
    if len(samples) == 0:
        raise ValueError("no training objects")
    val_samples = ObjectSamples.of([val_cache]) if val_cache is not None else None
    resumed = load_checkpoint(out, lambda m: _optimizer(m, loop))
    if resumed is None:
        net = PointNet2ClassifierConfig.light() if cfg.light else PointNet2ClassifierConfig()
        model = warm_start(cfg.init, PointNet2Classifier) if cfg.init else PointNet2Classifier(net)
        optimizer = _optimizer(model, loop)
        state: dict[str, Any] = {"step": 0, "best": -1.0, "elapsed_s": 0.0, "metrics": {}}
    else:
        model, optimizer, state = resumed
    model.to(loop.device).train()
    rng = np.random.default_rng([loop.seed, state["step"], 1])
    gen = torch.Generator().manual_seed(loop.seed + state["step"])
    # Class-balanced sampling: every class equally often.
    by_class = [np.flatnonzero(samples.class_index == c) for c in range(8)]
    by_class = [b for b in by_class if len(b)]
    t_start = time.perf_counter() - state["elapsed_s"]
    running: list[float] = []
    for step in range(state["step"], loop.steps):
        for g in optimizer.param_groups:
            g["lr"] = lr_at(step, loop)
        picks = [by_class[int(rng.integers(len(by_class)))] for _ in range(loop.batch_size)]
        idx = [int(p[rng.integers(len(p))]) for p in picks]
        clouds = [
            _augment(
                object_points(
                    train_caches[samples.cache[i]],
                    int(samples.cloud[i]),
                    int(samples.object_id[i]),
                    cfg.num_points,
                    rng,
                    rng.random() < cfg.corrupt_probability,
                ),
                rng,
            )
            for i in idx
        ]
        pos, batch = prepare_object_batch(clouds)
        target = torch.from_numpy(samples.class_index[idx])
        logits = model(pos.to(loop.device), batch.to(loop.device), gen, num_graphs=len(idx))
        loss = F.cross_entropy(logits, target.to(loop.device))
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
            if val_samples is not None and val_cache is not None:
                metrics = evaluate_classifier(
                    model, [val_cache], val_samples, cfg.num_points, cfg.val_objects
                )
                record.update({f"val_{k}": v for k, v in metrics.items()})
                if metrics["accuracy"] > state["best"]:
                    state["best"] = metrics["accuracy"]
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


def _save_final(model, out: Path, cfg: ClassifierTrainConfig, metrics, extra) -> None:
    save_model(
        model,
        out,
        metrics=metrics,
        extra={
            "trainer": "scl.training.classifier",
            "train_config": asdict(cfg),
            "input": "per-object cloud, num_points points, normalize_to_unit_ball",
            **(extra or {}),
        },
    )
