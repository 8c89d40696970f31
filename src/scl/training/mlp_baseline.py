r"""Training the paper's MLP selection baseline (``scl train mlp-baseline``).

The baseline picks the next object to move from the node features of the *current* scene and of
the *target* scene, both zero-padded to :math:`N_{max} = 10` slots
(:class:`scl.models.mlp_baseline.MLPSelectionBaseline`). It is trained on ground-truth plan
steps: for a scene with ground-truth plan :math:`p_0, \dots, p_{N-1}` (objects sorted by
hierarchy id, then id), sample :math:`i` shows the scene after steps :math:`p_0 \dots p_{i-1}`
(those objects at their target centroids, the others at their initial ones) and the label is the
object of :math:`p_i`.

``target="plan-step"`` (the paper) uses the single ground-truth object as the class;
``target="any-valid"`` maximises the total probability of every object that could correctly go
next (all its supports placed), since the order inside a level is arbitrary.

Initial centroids: the dataset's initial layout when the record has one; otherwise a seeded
staging layout (uniform in x ∈ [−0.2, 0.2], y ∈ [0.2, 0.5] m, at the object's lowest possible
centroid height, 0.0075 m … 0.03 m by class) — only "not yet placed" needs to be visible.
The embedding of an object is the same in both scenes (it is the same physical object).

Metrics on validation: ``valid_choice_rate`` (share of steps whose arg-max is an object that may
go next) and ``rollout_success`` (share of scenes in which following the model's own choices,
step after step, yields a valid complete plan).
"""

from __future__ import annotations

import dataclasses
import math
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn import functional

from scl.models.io import save_model
from scl.models.mlp_baseline import (
    MLPSelectionBaseline,
    MLPSelectionBaselineConfig,
    selection_slots,
)
from scl.models.posenc import PositionalEncoder
from scl.planning.graph import graph_from_edges
from scl.training.graph_data import SceneGraph

__all__ = ["MLPTrainConfig", "SelectionSample", "scene_samples", "train_mlp_baseline"]

_REST_Z = {0: 0.015, 1: 0.015, 2: 0.015, 3: 0.0075, 4: 0.0075, 5: 0.0085, 6: 0.01, 7: 0.015}


@dataclass(frozen=True)
class MLPTrainConfig:
    """Settings of :func:`train_mlp_baseline`.

    Attributes:
        model: Network configuration.
        epochs, batch_size, lr, weight_decay: Optimisation (AdamW, cosine decay).
        target: ``"plan-step"`` (the paper) or ``"any-valid"`` (see the module docstring).
        seed, device, threads: Reproducibility and placement.
    """

    model: MLPSelectionBaselineConfig = dataclasses.field(
        default_factory=MLPSelectionBaselineConfig
    )
    epochs: int = 60
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-4
    target: str = "plan-step"
    seed: int = 0
    device: str = "cpu"
    threads: int | None = None


@dataclass(frozen=True)
class SelectionSample:
    """One step of a ground-truth plan: inputs and labels over the scene's nodes."""

    current: np.ndarray  # (N, 3) centroids of the current scene
    target: np.ndarray  # (N, 3) target centroids
    embeddings: np.ndarray  # (N, 256)
    valid: np.ndarray  # (N,) bool: may go next
    choice: int  # node of the ground-truth step


def staging_centroids(g: SceneGraph, seed: int) -> np.ndarray:
    """Seeded staging-area centroids for the nodes of ``g`` (see the module docstring)."""
    rng = np.random.default_rng([seed, zlib.crc32(g.name.encode())])
    xy = np.column_stack([rng.uniform(-0.2, 0.2, g.num_nodes), rng.uniform(0.2, 0.5, g.num_nodes)])
    z = np.array([_REST_Z.get(int(c), 0.015) for c in g.classes])
    return np.column_stack([xy, z]).astype(np.float32)


def scene_samples(
    g: SceneGraph, initial: np.ndarray | None = None, seed: int = 0
) -> list[SelectionSample]:
    """The selection samples of every step of a scene's ground-truth plan (ground-truth nodes
    only; scenes with false detections are skipped by the caller)."""
    ids = [int(i) for i in g.node_ids]
    truth = [(int(a), int(b)) for a, b in g.gt_edges if int(a) in ids and int(b) in ids]
    level = graph_from_edges(ids, truth).level_of
    order = sorted(range(len(ids)), key=lambda k: (level[ids[k]], ids[k]))
    supports = {k: {ids.index(b) for a, b in truth if a == ids[k]} for k in range(len(ids))}
    start = staging_centroids(g, seed) if initial is None else np.asarray(initial, np.float32)
    placed: set[int] = set()
    out = []
    for k in order:
        cur = start.copy()
        for p in placed:
            cur[p] = g.centroids[p]
        valid = np.array(
            [n not in placed and supports[n] <= placed for n in range(len(ids))], dtype=bool
        )
        out.append(SelectionSample(cur, g.centroids, g.embeddings, valid, k))
        placed.add(k)
    return out


def _features(
    samples: Sequence[SelectionSample], encoder: PositionalEncoder, max_objects: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    b = len(samples)
    cur = torch.zeros(b, max_objects, 511)
    tgt = torch.zeros(b, max_objects, 511)
    mask = torch.zeros(b, max_objects, dtype=torch.bool)
    valid = torch.zeros(b, max_objects, dtype=torch.bool)
    choice = torch.zeros(b, dtype=torch.long)
    for k, s in enumerate(samples):
        n = len(s.valid)
        cur[k], mask[k] = selection_slots(s.current, s.embeddings, encoder, max_objects)
        tgt[k], _ = selection_slots(s.target, s.embeddings, encoder, max_objects)
        valid[k, :n] = torch.from_numpy(s.valid)
        choice[k] = s.choice
    return cur, tgt, mask, valid, choice


def _loss(logits, valid, choice, target: str):
    if target == "plan-step":
        return functional.cross_entropy(logits, choice)
    logp = torch.log_softmax(logits, dim=1)
    return -(torch.logsumexp(logp.masked_fill(~valid, -1e9), dim=1)).mean()


@torch.no_grad()
def _evaluate(model, graphs, encoder, cfg: MLPTrainConfig) -> dict[str, float]:
    model.eval()
    steps = good_steps = scenes = good_scenes = 0
    for g in graphs:
        samples = scene_samples(g, seed=cfg.seed + 1)
        cur, tgt, mask, valid, _ = _features(samples, encoder, cfg.model.max_objects)
        pick = model(cur, tgt, mask).argmax(1)
        ok = valid[torch.arange(len(samples)), pick]
        steps += len(samples)
        good_steps += int(ok.sum())
        # rollout with the model's own choices
        placed: list[int] = []
        start = samples[0].current
        supports = {
            k: {list(g.node_ids).index(b) for a, b in g.gt_edges if a == g.node_ids[k]}
            for k in range(g.num_nodes)
        }
        success = True
        for _ in range(g.num_nodes):
            c = start.copy()
            for p in placed:
                c[p] = g.centroids[p]
            s = SelectionSample(c, g.centroids, g.embeddings, np.zeros(g.num_nodes, bool), 0)
            x_cur, x_tgt, m, _, _ = _features([s], encoder, cfg.model.max_objects)
            m_free = m.clone()
            m_free[0, placed] = False  # never re-pick a placed object
            k = int(model(x_cur, x_tgt, m_free).argmax(1))
            if not supports[k] <= set(placed):
                success = False
                break
            placed.append(k)
        scenes += 1
        good_scenes += int(success)
    return {
        "valid_choice_rate": good_steps / max(steps, 1),
        "rollout_success": good_scenes / max(scenes, 1),
    }


def _usable(graphs: Sequence[SceneGraph], max_objects: int) -> list[SceneGraph]:
    return [
        g for g in graphs if g.num_nodes <= max_objects and g.false_nodes == 0 and g.missed == 0
    ]


def train_mlp_baseline(
    train: Sequence[SceneGraph],
    val: Sequence[SceneGraph] | None,
    out: Path,
    cfg: MLPTrainConfig,
    log: Callable[[dict[str, Any]], None] | None = None,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Train the baseline on the ground-truth plan steps of ``train``; keep the epoch with the
    best validation rollout success (then valid-choice rate). Returns the summary."""
    log = log or (lambda record: None)
    if cfg.target not in ("plan-step", "any-valid"):
        raise ValueError(f"target must be 'plan-step' or 'any-valid', got {cfg.target!r}")
    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)
    train_g = _usable(train, cfg.model.max_objects)
    val_g = _usable(val, cfg.model.max_objects) if val else []
    if not train_g:
        raise ValueError(f"no training scene with at most {cfg.model.max_objects} objects")
    encoder = PositionalEncoder()
    samples = [s for g in train_g for s in scene_samples(g, seed=cfg.seed)]
    torch.manual_seed(cfg.seed)
    model = MLPSelectionBaseline(cfg.model).to(cfg.device)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = math.ceil(len(samples) / cfg.batch_size)
    total = cfg.epochs * steps_per_epoch
    best: tuple[float, float] | None = None
    best_metrics: dict[str, float] = {}
    best_epoch = 0
    t0 = time.perf_counter()
    for epoch in range(cfg.epochs):
        rng = np.random.default_rng([cfg.seed, epoch])
        order = rng.permutation(len(samples))
        model.train()
        losses = []
        for b in range(steps_per_epoch):
            step = epoch * steps_per_epoch + b
            for group in opt.param_groups:
                group["lr"] = cfg.lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * step / total)))
            chunk = [samples[i] for i in order[b * cfg.batch_size : (b + 1) * cfg.batch_size]]
            cur, tgt, mask, valid, choice = _features(chunk, encoder, cfg.model.max_objects)
            logits = model(cur.to(cfg.device), tgt.to(cfg.device), mask.to(cfg.device))
            loss = _loss(logits, valid.to(cfg.device), choice.to(cfg.device), cfg.target)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        record: dict[str, Any] = {"epoch": epoch + 1, "loss": float(np.mean(losses))}
        metrics = _evaluate(model, val_g, encoder, cfg) if val_g else {}
        record.update({f"val_{k}": v for k, v in metrics.items()})
        score = (metrics.get("rollout_success", epoch), metrics.get("valid_choice_rate", 0.0))
        record["elapsed_s"] = time.perf_counter() - t0
        if best is None or score > best:
            best, best_metrics, best_epoch = score, metrics, epoch + 1
            save_model(
                model,
                out,
                metrics={f"val_{k}": v for k, v in metrics.items()},
                extra={
                    **(extra or {}),
                    "best_epoch": best_epoch,
                    "train_seconds": time.perf_counter() - t0,
                    "train_samples": len(samples),
                    "train_config": {
                        **dataclasses.asdict(cfg),
                        "model": dataclasses.asdict(cfg.model),
                    },
                },
            )
        log(record)
    return {
        "out": str(out),
        "best_epoch": best_epoch,
        "train_seconds": time.perf_counter() - t0,
        **{f"val_{k}": v for k, v in best_metrics.items()},
    }
