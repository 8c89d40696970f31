"""``scl train dependency|mlp-baseline`` and ``scl evaluate-graph``.

``scl train`` belongs to the perception trainers' parser (:mod:`scl.training.cli`);
:func:`extend_train_parser` adds the two model names and their options to it and dispatches them
here, leaving ``segmenter`` and ``classifier`` untouched.

Node features (``--features``):

* ``perceived`` (default): the perception pipeline on the noisy renders (shipped segmenter and
  classifier unless ``--segmenter`` / ``--classifier`` are given; ``--oracle masks`` swaps the
  segmenter for the simulator's instance masks);
* ``gt``: ground-truth-derived (true poses; classifier embedding of the true segments).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from scl.core.arguments import (
    base_seed,
    length_m,
    positive_float,
    positive_int,
    probability,
)
from scl.core.errors import DatasetError, SclError
from scl.data.seeds import EVAL_NOISE_SEED

_MINE = ("dependency", "mlp-baseline")


def shipped_weights(name: str) -> Path:
    """A file of the package's ``scl/weights/`` folder (may not exist)."""
    from scl.models.io import shipped_weights_dir  # torch: only when needed

    return shipped_weights_dir() / name


def _weights(path: str | None, name: str, flag: str) -> str:
    p = Path(path) if path else shipped_weights(name)
    if not p.exists():
        hint = "" if path else f" (no shipped {name}; pass {flag})"
        raise DatasetError(f"{p}: missing weights{hint}")
    return str(p)


def feature_source(
    args: argparse.Namespace,
    noise_seed: int,
    sensors: str | None = None,
    inventory: bool = False,
):
    """The :class:`~scl.training.graph_data.NodeFeatureSource` the options ask for
    (``sensors``, ``inventory``: those of ``scl evaluate-graph``)."""
    from scl.training.graph_data import GroundTruthFeatures, PerceivedFeatures

    classifier = _weights(args.classifier, "classifier.safetensors", "--classifier")
    label = args.weights_label or ("given" if args.classifier else "shipped")
    if args.features == "gt":
        if sensors or inventory:
            raise SclError("--sensors and --inventory are for --features perceived")
        return GroundTruthFeatures(classifier, label, noise_seed=noise_seed)
    if inventory and not sensors:
        raise SclError("--inventory needs --sensors (the preset both scenes are seen through)")
    segmenter = None
    if args.oracle == "none":
        segmenter = _weights(args.segmenter, "segmenter.safetensors", "--segmenter")
    return PerceivedFeatures(
        classifier,
        segmenter,
        args.oracle,
        weights_label=label,
        noise_seed=noise_seed,
        sensors=sensors,
        inventory=inventory,
    )


def _add_feature_options(p: argparse.ArgumentParser, train: bool) -> None:
    if not train:  # `train` already has --workers / --noise-seed
        from scl.sim.sensors import SENSOR_PRESETS

        p.add_argument(
            "--workers", type=positive_int, default=1, help="feature-extraction processes"
        )
        p.add_argument(
            "--noise-seed", type=base_seed, default=EVAL_NOISE_SEED, help="sensor-noise stream"
        )
        p.add_argument(
            "--sensors",
            choices=tuple(SENSOR_PRESETS),
            default=None,
            help="perceived features: see the renders through this sensor preset (noise and "
            "calibration error) instead of the training data's default depth noise",
        )
        p.add_argument(
            "--inventory",
            action="store_true",
            help="perceived features: interpret the target against the blocks perceived in its "
            "initial scene, as the method plans (needs --sensors)",
        )
    p.add_argument("--features", choices=("perceived", "gt"), default="perceived")
    p.add_argument("--classifier", help="classifier weights (default: shipped)")
    p.add_argument("--segmenter", help="segmenter weights (default: shipped)")
    p.add_argument(
        "--oracle",
        choices=("none", "masks"),
        default="none",
        help="perceived features: 'masks' replaces the segmenter by simulator masks",
    )
    p.add_argument("--weights-label", help="how to describe the perception weights")
    p.add_argument("--limit", type=positive_int, default=None, help="first N scenes of each folder")


def extend_train_parser(train: argparse.ArgumentParser) -> None:
    """Add ``dependency`` and ``mlp-baseline`` to the ``scl train`` parser."""
    for action in train._actions:
        if action.dest == "model" and action.choices is not None:
            action.choices = (*action.choices, *_MINE)
            action.help = "which network to train"
    train.description = "Train a network: perception (segmenter, classifier), the dependency " \
        "model or the MLP baseline."  # fmt: skip
    g = train.add_argument_group("dependency / mlp-baseline")
    g.add_argument("--config", choices=("paper", "light"), default="light", help="network size")
    g.add_argument("--residual", action="store_true", help="linear skip in each GATv2 layer")
    g.add_argument("--epochs", type=positive_int, default=None)
    g.add_argument(
        "--pos-weight", type=positive_float, default=None, help="default: negatives/positives"
    )
    g.add_argument("--translate", type=length_m, default=0.05, help="xy augmentation (m)")
    g.add_argument("--lift", type=length_m, default=0.0, help="z augmentation (m)")
    g.add_argument("--centroid-noise", type=length_m, default=0.0, help="centroid jitter std (m)")
    g.add_argument(
        "--patience", type=positive_int, default=None, help="early stop after N flat epochs"
    )
    g.add_argument(
        "--mlp-target",
        choices=("plan-step", "any-valid"),
        default="plan-step",
        help="mlp-baseline label: the ground-truth plan's object or any valid next object",
    )
    g.add_argument(
        "--mlp-hidden",
        default="192,128",
        help="mlp-baseline hidden widths, comma-separated (default keeps the file under 10 MB)",
    )
    _add_feature_options(g, train=True)
    g.add_argument(
        "--gt-data",
        action="append",
        default=[],
        help="extra training folder whose node features are ground-truth-derived (simulator "
        "masks and poses, same classifier); repeatable; validation stays on --features",
    )
    g.add_argument(
        "--gt-limit", type=positive_int, default=None, help="first N scenes of each --gt-data"
    )
    original = train.get_default("func")

    def dispatch(args: argparse.Namespace) -> int:
        if args.model in _MINE:
            return run_train_graph(args)
        return original(args)

    train.set_defaults(func=dispatch)


def _load_many(dirs: list[str], source, workers: int, limit: int | None, progress: bool):
    from scl.training.graph_data import load_graphs

    graphs = []
    for d in dirs:
        graphs += load_graphs(Path(d), source, workers, limit, progress)
    return graphs


def run_train_graph(args: argparse.Namespace) -> int:
    """``scl train dependency`` / ``scl train mlp-baseline``."""
    out = Path(args.out)
    if out.suffix != ".safetensors":
        raise DatasetError(f"{out}: --out must end in .safetensors")
    from scl.distributed.ddp import distributed_context, rank_device

    dist = distributed_context(args.device)  # under torchrun: join its process group
    if dist.is_distributed and args.model != "dependency":
        raise DatasetError(
            f"scl train {args.model} runs in one process; under torchrun only "
            "scl train dependency is distributed"
        )
    args.device = rank_device(args.device, dist)
    progress = not args.quiet and dist.is_main
    source = feature_source(args, args.noise_seed)
    t0 = time.perf_counter()
    # Rank 0 loads first (building the feature caches once), the others then read them.
    if not dist.is_main:
        dist.barrier()
    train = _load_many(args.data, source, args.workers, args.limit, progress)
    gt_source = None
    if args.gt_data:
        as_gt = argparse.Namespace(**{**vars(args), "features": "gt"})
        gt_source = feature_source(as_gt, args.noise_seed)
        train += _load_many(args.gt_data, gt_source, args.workers, args.gt_limit, progress)
    val = _load_many([args.val], source, args.workers, args.limit, progress) if args.val else None
    if dist.is_main:
        dist.barrier()
    feature_s = time.perf_counter() - t0
    out.parent.mkdir(parents=True, exist_ok=True)
    from scl.training.common import Log

    log = Log(out.with_suffix(".log.jsonl") if dist.is_main else None, quiet=not progress)
    extra: dict[str, Any] = {
        "data": list(args.data),
        "val": args.val,
        "features": source.describe(),
        "gt_data": list(args.gt_data),
        "gt_features": gt_source.describe() if gt_source else None,
        "feature_seconds": feature_s,
        "train_scenes": len(train),
        "val_scenes": len(val) if val else 0,
        **({"torchrun_processes": dist.world_size} if dist.is_distributed else {}),
    }
    if args.model == "dependency":
        from scl.training.dependency import (
            DependencyTrainConfig,
            model_config,
            train_dependency,
        )

        cfg = DependencyTrainConfig(
            model=model_config(args.config, args.residual),
            epochs=args.epochs or 40,
            batch_size=args.batch_size or 64,
            lr=args.lr,
            pos_weight=args.pos_weight,
            translate_xy=args.translate,
            lift_z=args.lift,
            centroid_noise=args.centroid_noise,
            seed=args.seed,
            device=args.device,
            threads=args.threads,
            patience=args.patience,
            init=args.init,
        )
        res = train_dependency(train, val, out, cfg, log, extra, dist)
        summary = {
            "out": str(out),
            "best_epoch": res.best_epoch,
            "threshold": res.threshold,
            "train_seconds": res.train_seconds,
            **({f"val_{k}": v for k, v in res.val.to_dict().items()} if res.val else {}),
        }
    else:
        from scl.models.mlp_baseline import MLPSelectionBaselineConfig
        from scl.training.mlp_baseline import MLPTrainConfig, train_mlp_baseline

        try:
            hidden = tuple(int(v) for v in args.mlp_hidden.split(",") if v.strip())
        except ValueError:
            raise DatasetError(
                f"--mlp-hidden: expected integers, got {args.mlp_hidden!r}"
            ) from None
        mcfg = MLPTrainConfig(
            model=MLPSelectionBaselineConfig(hidden_channels=hidden),
            epochs=args.epochs or 60,
            batch_size=args.batch_size or 64,
            lr=args.lr,
            target=args.mlp_target,
            seed=args.seed,
            device=args.device,
            threads=args.threads,
        )
        summary = train_mlp_baseline(train, val, out, mcfg, log, extra)
    if not args.quiet and dist.is_main:
        print(json.dumps(summary))
    return 0


def add_evaluate_graph_parser(sub) -> None:
    """Register ``scl evaluate-graph``."""
    p = sub.add_parser(
        "evaluate-graph",
        help="dependency-graph metrics of trained weights on held-out dataset folders",
        description="Edge precision/recall/F1, exact-graph rate, exact-levels rate and cycle "
        "rate of a dependency model (threshold from its sidecar unless --threshold).",
    )
    p.add_argument("--data", action="append", required=True, help="dataset folder (repeatable)")
    p.add_argument("--weights", default=None, help="dependency weights (default: shipped)")
    p.add_argument("--threshold", type=probability, default=None, help="override t* (0-1)")
    p.add_argument("--no-repair", action="store_true", help="score raw thresholded graphs")
    p.add_argument("--json", action="store_true", help="print only the JSON summary")
    p.add_argument("--quiet", action="store_true")
    _add_feature_options(p, train=False)
    p.set_defaults(func=run_evaluate_graph)


def run_evaluate_graph(args: argparse.Namespace) -> int:
    from scl.models.io import portable_path
    from scl.planning.planner import DependencyPredictor
    from scl.training.dependency import predict_probabilities
    from scl.training.graph_metrics import evaluate_graphs

    weights = _weights(args.weights, "dependency.safetensors", "--weights")
    try:
        predictor = DependencyPredictor.load(weights)
    except (OSError, ValueError, KeyError) as exc:
        raise SclError(f"{weights}: cannot load dependency weights ({exc})") from None
    threshold = predictor.threshold if args.threshold is None else args.threshold
    source = feature_source(args, args.noise_seed, args.sensors, args.inventory)
    progress = not (args.quiet or args.json)
    report: dict[str, Any] = {
        "format": "scl.graph-evaluation/1",
        "weights": portable_path(weights),
        "threshold": threshold,
        "features": source.describe(),
        "noise_seed": args.noise_seed,
        "repair": not args.no_repair,
        "datasets": {},
    }
    for d in args.data:
        graphs = _load_many([d], source, args.workers, args.limit, progress)
        if not graphs:
            raise DatasetError(f"{d}: no scenes to evaluate")
        t0 = time.perf_counter()
        probs = predict_probabilities(predictor.model, graphs, predictor.encoder)
        infer_s = time.perf_counter() - t0
        m = evaluate_graphs(graphs, probs, threshold, repair=not args.no_repair)
        nodes = [g.num_nodes for g in graphs]
        report["datasets"][d] = {
            **m.to_dict(),
            "mean_objects": float(sum(len(g.gt_ids) for g in graphs) / max(len(graphs), 1)),
            "max_nodes": max(nodes, default=0),
            "batched_inference_s_per_scene": infer_s / max(len(graphs), 1),
        }
        if not args.json:
            print(
                f"{d}: {m.scenes} scenes, F1 {m.edge_f1:.4f} (P {m.edge_precision:.4f}, "
                f"R {m.edge_recall:.4f}), exact graph {m.exact_graph_rate:.3f}, exact levels "
                f"{m.exact_levels_rate:.3f}, cycles {m.cycle_rate:.3f}, t*={threshold:g}",
                file=sys.stderr if args.json else sys.stdout,
            )
    print(json.dumps(report, indent=None if args.json else 1, allow_nan=False))
    return 0
