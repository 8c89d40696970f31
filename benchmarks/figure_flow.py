"""Figures of docs/how-it-works.md: one scene through the method (docs/figures/).

``flow-cameras.png``: a generated target structure and its initial layout as the three cameras
see them (realistic sensors, random block colours): colour of each camera, then the top
camera's depth. ``flow-graph.png``: what the method makes of the images: the target's
detections drawn on the top camera's image (number and class), and the predicted dependency
graph in its levels, with the plan's step numbers.

Usage (under a minute on one CPU core):
    .venv/bin/python benchmarks/figure_flow.py --out docs/figures
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import numpy as np
from PIL import Image

from scl.core.scene import SHAPE_NAMES
from scl.data.seeds import scene_seed
from scl.pipeline import MethodModels, plan_from_observations
from scl.report.overlay import segmentation_overlay
from scl.run import Sensing, render_scene
from scl.scenes.generator import GeneratorConfig, StructureGenerator
from scl.scenes.initial import generate_initial_layout
from scl.viz import depth_to_rgb, montage, side_by_side

PANEL_PX = 208


def _save(image: np.ndarray, path: Path) -> None:
    """A 256-colour PNG: the figures stay well under 300 KB."""
    Image.fromarray(image).quantize(colors=256, dither=Image.Dither.NONE).save(path, optimize=True)


def _small(image: np.ndarray, px: int = PANEL_PX) -> np.ndarray:
    return np.asarray(Image.fromarray(image).resize((px, px), Image.Resampling.LANCZOS))


def _graph_png(outcome, height_px: int) -> np.ndarray:
    """The predicted graph: one row per level (level 0 at the bottom), edges a → b (a rests
    on b) labelled with their probability, each node with its plan step."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plan = outcome.plan
    step = {s.target_object: s for s in plan.steps}
    by_level: dict[int, list[int]] = {}
    for s in plan.steps:
        by_level.setdefault(s.level, []).append(s.target_object)
    xy = {}
    for level, ids in by_level.items():
        for j, k in enumerate(ids):
            xy[k] = (j - (len(ids) - 1) / 2, level)
    fig, ax = plt.subplots(figsize=(4.6, height_px / 100), dpi=100)
    confidence = {(a, b): c for a, b, c in plan.extra.get("graph", {}).get("edge_confidence", [])}
    for a, b in plan.dependencies:
        (xa, ya), (xb, yb) = xy[a], xy[b]
        ax.annotate(
            "", xy=(xb, yb + 0.18), xytext=(xa, ya - 0.18),
            arrowprops={"arrowstyle": "->", "color": "0.3", "lw": 1.2},
        )  # fmt: skip
        if (a, b) in confidence:
            ax.text((xa + xb) / 2 + 0.06, (ya + yb) / 2, f"{confidence[a, b]:.2f}", fontsize=7)
    colours = plt.get_cmap("viridis")
    top = max(by_level, default=0)
    for k, (x, y) in xy.items():
        d = outcome.target_objects[k]
        ax.text(
            x, y, f"{k}:{SHAPE_NAMES[d.class_index]}\nstep {step[k].step + 1}",
            ha="center", va="center", fontsize=7.5,
            bbox={"boxstyle": "round", "fc": colours(0.25 + 0.6 * y / max(1, top)), "ec": "none",
                  "alpha": 0.55},
        )  # fmt: skip
    xs = [p[0] for p in xy.values()] or [0.0]
    ax.set_xlim(min(xs) - 0.7, max(xs) + 0.7)
    ax.set_ylim(-0.6, top + 0.6)
    ax.set_yticks(range(top + 1), [f"level {k}" for k in range(top + 1)])
    ax.set_xticks([])
    for side in ("top", "right", "bottom"):
        ax.spines[side].set_visible(False)
    ax.set_title("predicted dependencies (a → b: a rests on b)", fontsize=8)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    return np.asarray(Image.open(buffer).convert("RGB"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/figures"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    with StructureGenerator(GeneratorConfig(objects=(8, 10), levels=(3, 3))) as gen:
        target = gen.generate(scene_seed(args.seed, "test", 0)).scene
    initial = generate_initial_layout(target, scene_seed(args.seed, "test", 0, "layout"))
    sensing = Sensing(seed=args.seed)
    obs_t = render_scene(target, args.seed, sensing)
    obs_i = render_scene(initial, args.seed + 1, sensing)

    rows = []
    for obs in (obs_t, obs_i):
        depth = _small(depth_to_rgb(obs.frames[2].depth_m))
        rows.append([_small(f.rgb) for f in obs.frames] + [depth])
    args.out.mkdir(parents=True, exist_ok=True)
    _save(montage(rows), args.out / "flow-cameras.png")

    outcome = plan_from_observations(obs_t, obs_i, MethodModels.load())
    labels = [f"{k}:{SHAPE_NAMES[d.class_index]}" for k, d in enumerate(outcome.target_objects)]
    clouds = [d.points_world for d in outcome.target_objects]
    overlay = segmentation_overlay(obs_t.frames[2], clouds, labels, height_px=380)
    _save(side_by_side([overlay, _graph_png(outcome, 380)]), args.out / "flow-graph.png")
    print(
        f"{len(target.objects)} blocks, {len(target.dependencies)} true dependencies; "
        f"{len(outcome.target_objects)} detected, plan of {len(outcome.plan.steps)} steps on "
        f"{outcome.plan.num_levels} levels; wrote {args.out}/flow-cameras.png, flow-graph.png"
    )


if __name__ == "__main__":
    main()
