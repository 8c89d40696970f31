"""``scl train segmenter|classifier`` (the perception trainers) and their dataset caches."""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from scl.core.errors import DatasetError


def cache_path(data_dir: Path, seed: int, sensors: str = "ideal") -> Path:
    """Where the labelled-cloud cache of a dataset folder lives (built on first use)."""
    tag = "" if sensors == "ideal" else f"{sensors}-"
    return Path(data_dir) / "cache" / f"perception-v2-{tag}seed{seed}.npz"


def ensure_cache(data_dir: Path, seed: int, workers: int, progress: bool, sensors: str = "ideal"):
    """Load (building it first if needed) the labelled-cloud cache of ``data_dir``."""
    from scl.training.data import CloudCache, build_cache

    path = cache_path(data_dir, seed, sensors)
    if not path.exists():
        if not (Path(data_dir) / "scenes").is_dir():
            raise DatasetError(f"{data_dir}: not a dataset folder (no scenes/)")
        build_cache(
            [Path(data_dir)], path, seed=seed, workers=workers, progress=progress, sensors=sensors
        )
    return CloudCache.load(path)


def add_train_parser(sub) -> None:
    """Register ``train`` on the ``scl`` sub-command parser."""
    from scl.core.arguments import base_seed, positive_float, positive_int
    from scl.core.outputs import Output

    train = sub.add_parser(
        "train", help="train a perception network (segmenter, classifier) on a dataset"
    )
    train.add_argument("model", choices=("segmenter", "classifier"))
    train.add_argument(
        "--data", action="append", required=True, help="dataset folder (repeat to add more)"
    )
    train.add_argument("--val", help="held-out dataset folder for validation / model selection")
    train.add_argument("--out", required=True, help="weights file (*.safetensors); resumable")
    train.add_argument("--steps", type=positive_int, default=None)
    train.add_argument("--batch-size", type=positive_int, default=None)
    train.add_argument("--lr", type=positive_float, default=1e-3)
    train.add_argument("--num-points", type=positive_int, default=None)
    train.add_argument("--eval-every", type=positive_int, default=250)
    train.add_argument("--seed", type=base_seed, default=0)
    train.add_argument(
        "--noise-seed", type=base_seed, default=0, help="sensor-noise stream of caches"
    )
    train.add_argument(
        "--sensors",
        choices=("realistic", "ideal"),
        default="realistic",
        help="sensor preset the caches see the renders through (scl.sim.sensors)",
    )
    train.add_argument("--device", default="cpu")
    train.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads")
    train.add_argument("--workers", type=positive_int, default=1, help="cache-building workers")
    train.add_argument("--full", action="store_true", help="paper-width network, not .light()")
    train.add_argument("--init", help="weights to fine-tune from (a fresh optimizer and schedule)")
    train.add_argument(
        "--geometry-only",
        action="store_true",
        help="segmenter: xyz only, no colour input features",
    )
    train.add_argument("--quiet", action="store_true")
    train.set_defaults(
        func=run_train, outputs={"out": Output("file", ".safetensors")}, resumable=True
    )


def run_train(args: argparse.Namespace) -> int:
    from scl.training.common import Log, LoopConfig

    out = Path(args.out)
    if out.suffix != ".safetensors":
        raise DatasetError(f"{out}: --out must end in .safetensors")
    if int(os.environ.get("WORLD_SIZE", "1") or 1) > 1:
        raise DatasetError(
            f"scl train {args.model} runs in one process; under torchrun only "
            "scl train dependency is distributed"
        )
    progress = not args.quiet
    caches = {"seed": args.noise_seed, "workers": args.workers, "progress": progress}
    train = [ensure_cache(Path(d), sensors=args.sensors, **caches) for d in args.data]
    val = ensure_cache(Path(args.val), sensors=args.sensors, **caches) if args.val else None
    out.parent.mkdir(parents=True, exist_ok=True)
    log = Log(out.with_suffix(".log.jsonl"), quiet=args.quiet)
    extra = {
        "data": [str(d) for d in args.data],
        "val": args.val,
        "noise_seed": args.noise_seed,
        "sensors": args.sensors,
    }
    t0 = time.perf_counter()
    if args.model == "segmenter":
        from scl.training.segmenter import SegmenterTrainConfig, train_segmenter

        loop = LoopConfig(
            steps=args.steps or 3000,
            batch_size=args.batch_size or 8,
            lr=args.lr,
            eval_every=args.eval_every,
            seed=args.seed,
            device=args.device,
            threads=args.threads,
        )
        cfg = SegmenterTrainConfig(
            loop=loop,
            num_points=args.num_points or 2048,
            light=not args.full,
            color=not args.geometry_only,
            init=args.init,
        )
        metrics = train_segmenter(train, val, out, cfg, log, extra)
    else:
        from scl.training.classifier import ClassifierTrainConfig, train_classifier

        loop = LoopConfig(
            steps=args.steps or 3000,
            batch_size=args.batch_size or 32,
            lr=args.lr,
            eval_every=args.eval_every,
            seed=args.seed,
            device=args.device,
            threads=args.threads,
        )
        cfg = ClassifierTrainConfig(
            loop=loop, num_points=args.num_points or 512, light=not args.full, init=args.init
        )
        metrics = train_classifier(train, val, out, cfg, log, extra)
    if not args.quiet:
        print(json.dumps({"out": str(out), "seconds": time.perf_counter() - t0, **metrics}))
    return 0
