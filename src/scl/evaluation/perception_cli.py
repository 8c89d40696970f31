"""``scl evaluate-perception``: the command line of :mod:`scl.evaluation.perception` (kept
apart so that building the ``scl`` parser imports no network code)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from scl.core.outputs import write_text_atomic
from scl.data.seeds import EVAL_NOISE_SEED


def add_evaluate_parser(sub) -> None:
    """Register ``evaluate-perception`` on the ``scl`` sub-command parser."""
    from scl.core.arguments import base_seed, positive_int
    from scl.core.outputs import Output
    from scl.sim.sensors import DEFAULT_PRESET, SENSOR_PRESETS

    ev = sub.add_parser(
        "evaluate-perception",
        help="measure segmentation, classification, pose and correspondence on a dataset",
    )
    ev.add_argument("--data", required=True, help="held-out dataset folder")
    ev.add_argument("--weights", default=None, help="folder with segmenter/classifier weights")
    ev.add_argument("--limit", type=positive_int, default=None, help="first N scenes only")
    ev.add_argument("--oracle", choices=("none", "masks", "classes", "full"), default="none")
    ev.add_argument("--noise-seed", type=base_seed, default=EVAL_NOISE_SEED)
    ev.add_argument(
        "--sensors",
        choices=tuple(SENSOR_PRESETS),
        default=DEFAULT_PRESET,
        help="sensor preset the stored renders are seen through (default: realistic)",
    )
    ev.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads")
    ev.add_argument(
        "--no-refine", action="store_true", help="ablation: keep the segmenter's instances"
    )
    ev.add_argument(
        "--no-inventory",
        action="store_true",
        help="ablation: score each target as perceived alone, not against the blocks seen in "
        "its initial scene",
    )
    ev.add_argument("--out", default=None, help="also write the summary JSON here")
    ev.add_argument("--json", action="store_true", help="print only the summary JSON")
    ev.set_defaults(func=run_evaluate, outputs={"out": Output("file")})


def run_evaluate(args: argparse.Namespace) -> int:
    import torch

    from scl.evaluation.perception import evaluate_perception
    from scl.perception.errors import PerceptionError
    from scl.perception.pipeline import PerceptionConfig, PerceptionModels

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.oracle in ("classes", "full") and args.weights is None:
        try:
            models = PerceptionModels.load(None)
        except PerceptionError:
            models = PerceptionModels(None, None)
    else:
        models = PerceptionModels.load(args.weights)
    config = PerceptionConfig(refine=None) if args.no_refine else PerceptionConfig()
    summary = evaluate_perception(
        Path(args.data),
        models,
        limit=args.limit,
        oracle=args.oracle,
        noise_seed=args.noise_seed,
        config=config,
        progress=not args.json,
        sensors=args.sensors,
        inventory=not args.no_inventory,
    )
    summary["command"] = "scl " + " ".join(sys.argv[1:]) if sys.argv[1:] else None
    summary["refine"] = not args.no_refine
    text = json.dumps(summary, indent=1)
    if args.out:
        write_text_atomic(args.out, text + "\n")
    if args.json:
        print(text)
    else:
        s = summary
        print(
            f"{s['data']}: {s['scenes']} scenes / {s['observations']} observations "
            f"(oracle={s['oracle']})\n"
            f"  instance recovery IoU>=0.5: {s['instance_recovery_iou50']:.4f} "
            f"({s['objects_recovered']}/{s['objects_seen']}), false detections per "
            f"observation {s['false_detections_per_observation']:.3f}\n"
            + "".join(
                f"    {kind}: recovery {k['instance_recovery_iou50']:.4f} of {k['objects_seen']}, "
                f"false/observation {k['false_detections_per_observation']:.3f}, classes "
                f"{k['classification_accuracy']:.4f}\n"
                for kind, k in s["by_observation"].items()
            )
            + f"  classification accuracy: {s['classification_accuracy']:.4f} (classifier alone "
            f"{s['classifier_only_accuracy']:.4f})\n"
            f"  position error median {1000 * s['position_error_m'].get('median', np.nan):.2f} mm"
            f", p95 {1000 * s['position_error_m'].get('p95', np.nan):.2f} mm\n"
            f"  sym. orientation error median "
            f"{s['orientation_error_sym'].get('median', np.nan):.4f}"
            f", p95 {s['orientation_error_sym'].get('p95', np.nan):.4f}\n"
            f"  correspondence accuracy {s['correspondence']['accuracy']:.4f} "
            f"({s['correspondence']['target_objects']} target objects)\n"
            f"  seconds per observation: "
            + ", ".join(
                f"{k} {v.get('mean', np.nan):.3f}" for k, v in s["seconds_per_observation"].items()
            )
        )
    return 0
