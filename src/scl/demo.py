"""``scl demo``: one command that shows what the pipeline does, end to end as far as it exists.

Today it generates a target structure and an initial layout, renders both from the camera rigs,
checks the structure's ground truth in physics, and writes a report folder (``index.html`` +
images + scene files). Perception, the dependency graph, planning and robot execution join the
report as their issues land; the report says which stages ran.
"""

from __future__ import annotations

import html
import json
import time
from pathlib import Path

from scl.core.scene import write_scene
from scl.data.seeds import scene_seed
from scl.scenes.generator import GeneratorConfig, StructureGenerator
from scl.scenes.initial import generate_initial_layout
from scl.sim.camera import default_rig
from scl.viz import frame_panels, montage, save_png


def run_demo(out: Path, seed: int = 0) -> dict:
    """Run the demo and write its report to ``out``; returns the printed metrics."""
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with StructureGenerator(GeneratorConfig()) as gen:
        result = gen.generate(scene_seed(seed, "test", 0))
        target = result.scene
        initial = generate_initial_layout(
            target, scene_seed(seed, "test", 0, "layout"), world=gen.world
        )
        t_gen = time.perf_counter()
        images = {}
        for name, scene, center in (
            ("target", target, (0.0, 0.0)),
            ("initial", initial, tuple(initial.meta["staging_center_xy"])),
        ):
            gen.world.reset()
            gen.world.spawn_scene(scene)
            obs = gen.world.observe(default_rig(center))
            path = out / f"{name}_cameras.png"
            save_png(montage([frame_panels(f) for f in obs.frames]), path)
            images[name] = path.name
    write_scene(target, out / "target.json")
    write_scene(initial, out / "initial.json")
    levels = target.meta["levels"]
    metrics = {
        "objects": len(target.objects),
        "levels": 1 + max(levels),
        "dependencies": len(target.dependencies),
        "bridges": len(target.meta["bridges"]),
        "generator_attempts": result.attempts,
        "generate_s": round(t_gen - t0, 3),
        "render_s": round(time.perf_counter() - t_gen, 3),
        "stages_run": ["generate", "physics ground truth", "render"],
        "stages_pending": ["perception", "dependency graph", "plan", "robot execution"],
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1) + "\n")
    _write_html(out, target, metrics, images)
    for key, value in metrics.items():
        print(f"{key:>20}: {value}")
    print(f"{'report':>20}: {out / 'index.html'}")
    return metrics


def _write_html(out: Path, target, metrics: dict, images: dict[str, str]) -> None:
    rows = "".join(
        f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>"
        for k, v in metrics.items()
    )
    deps = ", ".join(f"{a}→{b}" for a, b in target.dependencies) or "none"
    body = f"""<!doctype html><html><head><meta charset="utf-8"><title>scl demo</title>
<style>body{{font-family:sans-serif;margin:2em}}img{{max-width:100%}}th{{text-align:left;
padding-right:1em}}</style></head><body>
<h1>scl demo</h1>
<table>{rows}</table>
<p>Ground-truth dependencies (a rests on b): {html.escape(deps)}</p>
<h2>Target structure: cameras (RGB, depth, instances)</h2><img src="{images["target"]}">
<h2>Initial layout (staging area)</h2><img src="{images["initial"]}">
<p>Scene files: <a href="target.json">target.json</a>, <a href="initial.json">initial.json</a></p>
</body></html>
"""
    (out / "index.html").write_text(body, encoding="utf-8")
