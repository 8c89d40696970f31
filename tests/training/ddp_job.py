"""What ``tests/training/test_ddp.py`` runs under ``torchrun``: the dependency trainer on the
synthetic towers of ``test_dependency.py``, each rank writing the loss curve it logged."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/, for the scenes

from scl.distributed.ddp import distributed_context
from scl.training.dependency import DependencyTrainConfig, train_dependency
from training.test_dependency import TINY, synthetic_scene

SCENES = 21
"""Not a multiple of the global batch: the last batch is short (one rank gets one scene)."""


def scenes():
    rng = np.random.default_rng(0)
    return [synthetic_scene(rng, f"s/{k}") for k in range(SCENES)]


def config(batch_size: int) -> DependencyTrainConfig:
    return DependencyTrainConfig(model=TINY, epochs=3, batch_size=batch_size, lr=3e-3, seed=4)


def main(out_dir: str, batch_size: int) -> None:
    dist = distributed_context("cpu")
    result = train_dependency(
        scenes(), None, Path(out_dir) / "dep.safetensors", config(batch_size), dist=dist
    )
    records = [{"epoch": r["epoch"], "loss": r["loss"]} for r in result.history]
    path = Path(out_dir) / f"curve-rank{dist.rank}.json"
    path.write_text(json.dumps({"world_size": dist.world_size, "curve": records}))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
