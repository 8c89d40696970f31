"""Shared pieces of the training loops: checkpoints, learning-rate schedule, logging.

A checkpoint is a folder ``<out>.ckpt/`` next to the output weights holding ``model.safetensors``
(+ its JSON sidecar, via :mod:`scl.models.io`), ``optimizer.pt`` (tensors only, loaded with
``torch.load(weights_only=True)``) and ``state.json`` (step, best metric, elapsed seconds, RNG
seeds). A run started again with the same ``--out`` resumes from it.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from scl.core.outputs import write_text_atomic
from scl.models.io import load_model, save_model


@dataclass(frozen=True)
class LoopConfig:
    """Settings every trainer shares.

    Attributes:
        steps: optimisation steps.
        batch_size: clouds (segmenter) or objects (classifier) per step.
        lr: peak AdamW learning rate (cosine decay to 5% after a 3% warm-up).
        weight_decay: AdamW weight decay.
        eval_every: steps between validations / checkpoints.
        seed: seeds the sampling, augmentation and network initialisation.
        device: torch device.
        threads: torch intra-op threads (``None``: torch's default).
    """

    steps: int = 3000
    batch_size: int = 8
    lr: float = 1e-3
    weight_decay: float = 1e-4
    eval_every: int = 250
    seed: int = 0
    device: str = "cpu"
    threads: int | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def lr_at(step: int, cfg: LoopConfig) -> float:
    """Warm-up then cosine decay (to 5% of the peak)."""
    warm = max(1, int(0.03 * cfg.steps))
    if step < warm:
        return cfg.lr * (step + 1) / warm
    frac = (step - warm) / max(1, cfg.steps - warm)
    return cfg.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(frac, 1.0))))


def warm_start(path: str | Path, expected: type) -> torch.nn.Module:
    """The network of the weights file ``path``, to fine-tune from (a fresh optimizer and
    schedule); it must be an ``expected``."""
    from scl.models.io import load_model

    model = load_model(path)
    if not isinstance(model, expected):
        raise ValueError(f"{path}: a {type(model).__name__}, not a {expected.__name__}")
    return model


def checkpoint_dir(out: Path) -> Path:
    return Path(out).with_name(Path(out).stem + ".ckpt")


def save_checkpoint(
    out: Path, model: nn.Module, optimizer: torch.optim.Optimizer, state: dict[str, Any]
) -> None:
    """Write the resumable state of a run (atomically per file)."""
    ck = checkpoint_dir(out)
    ck.mkdir(parents=True, exist_ok=True)
    save_model(model, ck / "model.safetensors", metrics=state.get("metrics", {}))
    tmp = ck / "optimizer.pt.tmp"
    torch.save(optimizer.state_dict(), tmp)
    tmp.replace(ck / "optimizer.pt")
    write_text_atomic(ck / "state.json", json.dumps(state, indent=1, sort_keys=True))


def load_checkpoint(
    out: Path, optimizer_factory
) -> tuple[nn.Module, torch.optim.Optimizer, dict[str, Any]] | None:
    """The model, optimizer and state of an interrupted run, or ``None`` when there is none."""
    ck = checkpoint_dir(out)
    if not (ck / "state.json").exists():
        return None
    model = load_model(ck / "model.safetensors")
    model.train()
    optimizer = optimizer_factory(model)
    optimizer.load_state_dict(torch.load(ck / "optimizer.pt", weights_only=True))
    state = json.loads((ck / "state.json").read_text())
    return model, optimizer, state


class Log:
    """Progress lines to stdout (flushed: runs go to nohup log files) and a JSONL history."""

    def __init__(self, path: Path | None, quiet: bool = False) -> None:
        self.path = path
        self.quiet = quiet
        self.start = time.perf_counter()

    def __call__(self, record: dict[str, Any]) -> None:
        if self.path is not None:
            with open(self.path, "a", encoding="utf-8") as f:
                f.write(json.dumps(record, sort_keys=True) + "\n")
        if not self.quiet:
            parts = [
                f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in record.items()
            ]
            print(" ".join(parts), flush=True)
