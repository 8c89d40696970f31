r"""Training the structural dependency model (GATv2 encoder + MLP edge decoder).

Loss: binary cross-entropy on the logits of every ordered pair ``i != j`` of every scene,
against the ground-truth adjacency. About one pair in ten is an edge, so positives are
up-weighted (``pos_weight``, default: negatives / positives of the training set).

Batching: scenes are PyG ``Data`` objects with explicit ``edge_index`` / ``pair_index``
(:func:`scl.training.graph_data.collate_graphs`); PyG offsets them per graph, so no message and
no decoded pair ever crosses two scenes (the reference release had a bug exactly here).

Augmentation: every scene of a batch is translated by a random horizontal offset (and, if
asked, lifted): the dependency graph is invariant to rigid translation, the absolute positional
encoding is not, so this teaches the model to reason on relative positions and is what lets it
face taller or wider structures than it was trained on.

Model selection: after every epoch the model is run on the validation scenes; the threshold
:math:`t^*` of highest edge F1 is chosen on a grid (:func:`scl.training.graph_metrics.
sweep_thresholds`), and the epoch with the best (F1, exact-graph rate) at its own :math:`t^*`
is kept. The output file holds those weights with :math:`t^*` and the validation metrics in its
sidecar. Everything is seeded (initialisation, order, augmentation) from ``seed`` and the epoch
number, so a run resumed from its checkpoint continues exactly as if never stopped.

Under ``torchrun`` (:mod:`scl.distributed.ddp`) ``batch_size`` is per process: every process
draws the same seeded order and augmentation of each global batch of ``batch_size × N`` scenes
and trains on its contiguous part, in DistributedDataParallel. (This is the job of torch's
``DistributedSampler``, done per batch instead of per epoch: that sampler strides over the whole
epoch and pads it, so its batches would not be the single process's.) Each process's loss is
its pairs' BCE sum over the global batch's pair count, times N, so the averaged gradient is the
one of the whole batch: N processes follow the loss curve of one process with N times the
batch. Only rank 0 writes the checkpoint, the weights and the log.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional

from scl.core.outputs import write_text_atomic
from scl.distributed.ddp import DistributedContext, wrap
from scl.models.dependency import DependencyModel, DependencyModelConfig
from scl.models.io import config_from_dict, config_to_dict, load_model, save_model
from scl.models.posenc import PositionalEncoder, PositionalEncoderConfig
from scl.training.common import warm_start
from scl.training.graph_data import SceneGraph, batch_logits, collate_graphs
from scl.training.graph_metrics import (
    GraphMetrics,
    choose_threshold,
    evaluate_graphs,
    sweep_thresholds,
)

__all__ = [
    "DependencyTrainConfig",
    "DependencyTrainResult",
    "model_config",
    "predict_probabilities",
    "train_dependency",
]


def model_config(name: str, residual: bool = False) -> DependencyModelConfig:
    """``"paper"`` (16 heads, 5.3 M parameters) or ``"light"`` (4 heads), optionally with the
    per-layer linear skip connection."""
    if name == "paper":
        base = DependencyModelConfig()
    elif name == "light":
        base = DependencyModelConfig.light()
    else:
        raise ValueError(f"unknown model config {name!r} (paper, light)")
    return dataclasses.replace(base, residual=residual)


@dataclass(frozen=True)
class DependencyTrainConfig:
    """Settings of :func:`train_dependency`.

    Attributes:
        model: Network configuration.
        epochs: Passes over the training scenes.
        batch_size: Scenes per step (64 in the release).
        lr: Peak AdamW learning rate (linear warm-up over the first epoch, cosine decay to 2 %).
        weight_decay: AdamW weight decay.
        pos_weight: Weight of positive pairs in the BCE; ``None``: negatives / positives.
        translate_xy: Scenes are shifted by a uniform offset in ``[-t, t]`` along x and y (m).
        lift_z: ... and lifted by a uniform offset in ``[0, lift_z]`` (m).
        centroid_noise: Std of Gaussian noise added to every centroid (m).
        grad_clip: Gradient-norm clip.
        seed: Seeds initialisation, order and augmentation.
        device: Torch device.
        threads: Torch intra-op threads (``None``: leave torch's setting).
        patience: Stop after this many epochs without a better validation score.
        posenc: Positional encoder of the centroids (the paper's: scale 1, no offset).
        init: Dependency weights to fine-tune from (their network configuration replaces
            ``model``; a fresh optimizer and schedule).
    """

    model: DependencyModelConfig = field(default_factory=DependencyModelConfig.light)
    epochs: int = 40
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-4
    pos_weight: float | None = None
    translate_xy: float = 0.05
    lift_z: float = 0.0
    centroid_noise: float = 0.0
    grad_clip: float = 5.0
    seed: int = 0
    device: str = "cpu"
    threads: int | None = None
    patience: int | None = None
    posenc: PositionalEncoderConfig = field(default_factory=PositionalEncoderConfig)
    init: str | None = None

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["model"] = config_to_dict(self.model)
        d["posenc"] = config_to_dict(self.posenc)
        return d


@dataclass(frozen=True)
class DependencyTrainResult:
    """What a run produced: best epoch, its threshold and validation metrics, timings."""

    out: Path
    best_epoch: int
    threshold: float
    val: GraphMetrics | None
    train_seconds: float
    epochs_run: int
    history: list[dict[str, Any]]


def _lr(step: int, total: int, warm: int, peak: float) -> float:
    if step < warm:
        return peak * (step + 1) / warm
    frac = min(1.0, (step - warm) / max(1, total - warm))
    return peak * (0.02 + 0.98 * 0.5 * (1.0 + math.cos(math.pi * frac)))


@torch.no_grad()
def predict_probabilities(
    model: DependencyModel,
    graphs: Sequence[SceneGraph],
    encoder: PositionalEncoder | None = None,
    batch_size: int = 128,
    device: str = "cpu",
) -> list[np.ndarray]:
    """``(N, N)`` edge probabilities of every scene (diagonal 0), in batches."""
    encoder = encoder or PositionalEncoder()
    model.eval()
    out: list[np.ndarray] = []
    for start in range(0, len(graphs), batch_size):
        chunk = graphs[start : start + batch_size]
        batch = collate_graphs(chunk, encoder).to(device)
        prob = torch.sigmoid(batch_logits(model, batch)).double().cpu().numpy()
        pairs = batch.pair_index.cpu().numpy()
        ptr = batch.ptr.cpu().numpy()
        graph_of_pair = batch.batch[batch.pair_index[0]].cpu().numpy()
        for k, g in enumerate(chunk):
            sel = graph_of_pair == k
            m = np.zeros((g.num_nodes, g.num_nodes))
            m[pairs[0, sel] - ptr[k], pairs[1, sel] - ptr[k]] = prob[sel]
            out.append(m)
    return out


def _pos_weight(graphs: Sequence[SceneGraph]) -> float:
    pos = sum(int(g.adjacency().sum()) for g in graphs)
    pairs = sum(g.num_nodes * (g.num_nodes - 1) for g in graphs)
    return float((pairs - pos) / max(pos, 1))


def _shifts(rng: np.random.Generator, n: int, cfg: DependencyTrainConfig) -> np.ndarray:
    s = np.zeros((n, 3))
    if cfg.translate_xy > 0:
        s[:, :2] = rng.uniform(-cfg.translate_xy, cfg.translate_xy, size=(n, 2))
    if cfg.lift_z > 0:
        s[:, 2] = rng.uniform(0.0, cfg.lift_z, size=n)
    return s


def _jitter(graphs: Sequence[SceneGraph], rng: np.random.Generator, std: float):
    if std <= 0:
        return list(graphs)
    return [
        dataclasses.replace(
            g,
            centroids=(g.centroids + rng.normal(0, std, g.centroids.shape)).astype(np.float32),
        )
        for g in graphs
    ]


class _PairLogits(nn.Module):
    """:func:`batch_logits` as a module's ``forward``, so that DistributedDataParallel (which
    synchronises gradients of what runs through its own ``forward``) sees the whole pass."""

    def __init__(self, model: DependencyModel) -> None:
        super().__init__()
        self.model = model

    def forward(self, batch) -> torch.Tensor:
        return batch_logits(self.model, batch)


def _ckpt_dir(out: Path) -> Path:
    return out.with_name(out.stem + ".ckpt")


def _save_ckpt(out: Path, model: nn.Module, opt: torch.optim.Optimizer, state: dict) -> None:
    ck = _ckpt_dir(out)
    ck.mkdir(parents=True, exist_ok=True)
    save_model(model, ck / "model.safetensors")
    torch.save(opt.state_dict(), ck / "optimizer.pt.tmp")
    (ck / "optimizer.pt.tmp").replace(ck / "optimizer.pt")
    write_text_atomic(ck / "state.json", json.dumps(state, indent=1, sort_keys=True))


def _make_optimizer(model: nn.Module, cfg: DependencyTrainConfig) -> torch.optim.Optimizer:
    return torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)


def train_dependency(
    train: Sequence[SceneGraph],
    val: Sequence[SceneGraph] | None,
    out: Path,
    cfg: DependencyTrainConfig,
    log: Callable[[dict[str, Any]], None] | None = None,
    extra: dict[str, Any] | None = None,
    dist: DistributedContext | None = None,
) -> DependencyTrainResult:
    """Train, select on validation, write ``out`` (+ sidecar); resumable from ``out``'s
    checkpoint folder (``<out>.ckpt/``) when it exists with the same configuration.

    Args:
        train: Training scenes.
        val: Validation scenes (``None``: the last epoch is kept, :math:`t^* = 0.5`).
        out: Weights file (``*.safetensors``).
        cfg: Settings.
        log: Receives one record per epoch.
        extra: Provenance stored in the sidecar.
        dist: The ``torchrun`` process group this process is part of (module docstring);
            ``None``: a single process.
    """
    out = Path(out)
    log = log or (lambda record: None)
    dist = dist or DistributedContext()
    if not dist.is_main:  # only rank 0 writes; the others keep the same state silently
        log = lambda record: None  # noqa: E731
    if not train:
        raise ValueError("no training scenes")
    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)
    encoder = PositionalEncoder(cfg.posenc).to(cfg.device)
    pos_weight = cfg.pos_weight if cfg.pos_weight is not None else _pos_weight(train)
    world = dist.world_size
    global_batch = cfg.batch_size * world
    steps_per_epoch = math.ceil(len(train) / global_batch)
    config = cfg.to_dict() | ({"world_size": world} if world > 1 else {})
    total_steps = cfg.epochs * steps_per_epoch

    torch.manual_seed(cfg.seed)
    if cfg.init is not None:
        model = warm_start(cfg.init, DependencyModel).to(cfg.device)
        cfg = dataclasses.replace(cfg, model=model.config)
    else:
        model = DependencyModel(cfg.model).to(cfg.device)
    opt = _make_optimizer(model, cfg)
    state: dict[str, Any] = {
        "config": config,
        "epoch": 0,
        "best_score": None,
        "best_epoch": -1,
        "best_threshold": 0.5,
        "best_val": None,
        "elapsed_s": 0.0,
        "history": [],
    }
    ck = _ckpt_dir(out)
    if (ck / "state.json").exists():
        saved = json.loads((ck / "state.json").read_text())
        if saved.get("config") == json.loads(json.dumps(config)):
            model = load_model(ck / "model.safetensors", cfg.device)
            opt = _make_optimizer(model, cfg)
            opt.load_state_dict(torch.load(ck / "optimizer.pt", weights_only=True))
            state = saved
            log({"resumed_at_epoch": state["epoch"]})
        else:
            log({"warning": f"{ck} holds another configuration; starting afresh"})
    run_start = time.perf_counter() - float(state["elapsed_s"])
    pw = torch.tensor(pos_weight, device=cfg.device)
    net = wrap(_PairLogits(model), dist, cfg.device) if world > 1 else None

    for epoch in range(int(state["epoch"]), cfg.epochs):
        t_epoch = time.perf_counter()
        rng = np.random.default_rng([cfg.seed, epoch])
        order = rng.permutation(len(train))
        model.train()
        losses = []
        for b in range(steps_per_epoch):
            step = epoch * steps_per_epoch + b
            for group in opt.param_groups:
                group["lr"] = _lr(step, total_steps, steps_per_epoch, cfg.lr)
            idx = order[b * global_batch : (b + 1) * global_batch]
            chunk = _jitter([train[i] for i in idx], rng, cfg.centroid_noise)
            shifts = _shifts(rng, len(chunk), cfg)
            if world == 1:
                batch = collate_graphs(chunk, encoder, shifts).to(cfg.device)
                logits = batch_logits(model, batch)
                loss = functional.binary_cross_entropy_with_logits(
                    logits, batch.pair_label, pos_weight=pw
                )
                reported = float(loss.detach())
            else:
                loss, reported = _part_loss(net, chunk, shifts, encoder, pw, dist, cfg.device)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            losses.append(reported)
        record: dict[str, Any] = {
            "epoch": epoch + 1,
            "loss": float(np.mean(losses)),
            "lr": opt.param_groups[0]["lr"],
            "epoch_s": time.perf_counter() - t_epoch,
        }
        improved = True
        if val:
            probs = predict_probabilities(model, val, encoder, device=cfg.device)
            sweep = sweep_thresholds(val, probs)
            t_star = choose_threshold(sweep)
            metrics = evaluate_graphs(val, probs, t_star)
            score = [metrics.edge_f1, metrics.exact_graph_rate]
            improved = state["best_score"] is None or score > state["best_score"]
            record.update(
                {
                    "val_threshold": t_star,
                    "val_f1": metrics.edge_f1,
                    "val_exact_graph": metrics.exact_graph_rate,
                    "val_exact_levels": metrics.exact_levels_rate,
                    "val_cycle_rate": metrics.cycle_rate,
                    "val_f1_at_0.5": float(sweep["f1"][np.argmin(abs(sweep["threshold"] - 0.5))]),
                }
            )
        else:
            t_star, metrics, score = 0.5, None, [float(epoch)]
        state["epoch"] = epoch + 1
        state["elapsed_s"] = time.perf_counter() - run_start
        record["elapsed_s"] = state["elapsed_s"]
        if improved:
            state.update(
                best_score=score,
                best_epoch=epoch + 1,
                best_threshold=t_star,
                best_val=metrics.to_dict() if metrics else None,
            )
            if dist.is_main:
                _write_output(model, out, state, cfg, pos_weight, extra)
        state["history"].append(record)
        if dist.is_main:
            _save_ckpt(out, model, opt, state)
        log(record)
        if (
            cfg.patience is not None
            and val
            and epoch + 1 - int(state["best_epoch"]) >= cfg.patience
        ):
            log({"early_stop_epoch": epoch + 1})
            break
    # refresh the sidecar with the final training time
    if dist.is_main:
        best = load_model(out, cfg.device)
        _write_output(best, out, state, cfg, pos_weight, extra)
    dist.barrier()  # the weights are written before any process returns
    return DependencyTrainResult(
        out=out,
        best_epoch=int(state["best_epoch"]),
        threshold=float(state["best_threshold"]),
        val=GraphMetrics(**state["best_val"]) if state["best_val"] else None,
        train_seconds=float(state["elapsed_s"]),
        epochs_run=int(state["epoch"]),
        history=list(state["history"]),
    )


def _part_loss(
    net: nn.Module,
    chunk: Sequence[SceneGraph],
    shifts: np.ndarray,
    encoder: PositionalEncoder,
    pos_weight: torch.Tensor,
    dist: DistributedContext,
    device: str,
) -> tuple[torch.Tensor, float]:
    """This rank's loss on its part of a global batch (scaled so that DistributedDataParallel's
    average of the gradients is the gradient of the whole batch's mean BCE) and the whole
    batch's mean BCE, summed over the ranks (for the log)."""
    pairs = sum(g.num_nodes * (g.num_nodes - 1) for g in chunk)
    mine = dist.part(len(chunk))
    weight = dist.world_size / pairs
    if len(mine) == 0:  # a short last batch left nothing here: a pass that adds nothing, so
        mine, weight = np.array([0]), 0.0  # that this rank still takes part in the all-reduce
    batch = collate_graphs([chunk[k] for k in mine], encoder, shifts[mine]).to(device)
    summed = functional.binary_cross_entropy_with_logits(
        net(batch), batch.pair_label, pos_weight=pos_weight, reduction="sum"
    )
    reported = dist.sum(float(summed.detach()) if weight else 0.0) / pairs
    return summed * weight, reported


def _write_output(
    model: nn.Module,
    out: Path,
    state: dict[str, Any],
    cfg: DependencyTrainConfig,
    pos_weight: float,
    extra: dict[str, Any] | None,
) -> None:
    save_model(
        model,
        out,
        metrics={f"val_{k}": v for k, v in (state["best_val"] or {}).items()},
        extra={
            **(extra or {}),
            "threshold": float(state["best_threshold"]),
            "best_epoch": int(state["best_epoch"]),
            "epochs_run": int(state["epoch"]),
            "train_seconds": float(state["elapsed_s"]),
            "pos_weight": pos_weight,
            "train_config": cfg.to_dict(),
            "positional_encoder": config_to_dict(cfg.posenc),
            "node_features": "[PositionalEncoder(positional_encoder)(centroid) 255 || PointNet++ "
            "embedding 256]",
        },
    )


def config_from_sidecar(meta: dict[str, Any]) -> DependencyModelConfig:
    """The model configuration stored in a sidecar (for reports)."""
    return config_from_dict(DependencyModelConfig, meta["config"])
