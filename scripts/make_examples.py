"""Write the shipped examples: two capture folders (a generated structure and its initial layout,
rendered with the realistic sensor model: depth noise that grows with distance, readings lost
at edges and grazing angles, 1-2 mm camera calibration error, random block colours) under
``examples/captures/``. The hand-made structures in ``examples/structures/`` are written by
hand; this script only checks that they stand.

Usage::

    .venv/bin/python scripts/make_examples.py
"""

from __future__ import annotations

import shutil
from pathlib import Path

from scl.core.capture import write_capture
from scl.core.scene import read_scene, write_scene
from scl.data.seeds import scene_seed
from scl.run import Sensing, render_scene
from scl.scenes.checks import stability_problems
from scl.scenes.generator import GeneratorConfig, StructureGenerator
from scl.scenes.initial import generate_initial_layout

ROOT = Path(__file__).resolve().parents[1] / "examples"
#: a development-stream scene (never the held-out stream)
SEED, INDEX = 3, 0


def write_captures() -> None:
    with StructureGenerator(GeneratorConfig(objects=(6, 7), levels=(3, 3))) as gen:
        target = gen.generate(scene_seed(SEED, "test", INDEX)).scene
    initial = generate_initial_layout(target, scene_seed(SEED, "test", INDEX, "layout"))
    sensing = Sensing("realistic", "random", scene_seed(SEED, "test", INDEX, "sensing"))
    folder = ROOT / "captures"
    for name, scene, noise_seed in (("target", target, 1), ("initial", initial, 2)):
        out = folder / name
        if out.exists():
            shutil.rmtree(out)
        # no instances.png: a real camera has no simulator ids
        write_capture(render_scene(scene, noise_seed, sensing), out, write_instances=False)
        write_scene(scene, folder / f"{name}.ground-truth.json")  # for scoring, not planning
        print(f"{out}: {len(scene.objects)} blocks")


def check_structures() -> None:
    for path in sorted((ROOT / "structures").glob("*.json")):
        problems = stability_problems(read_scene(path))
        print(f"{path.name}: {problems or 'stands'}")


if __name__ == "__main__":
    write_captures()
    check_structures()
