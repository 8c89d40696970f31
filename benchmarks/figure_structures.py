"""Figure: a few generated structures as the three cameras see them (docs/figures/).

Usage:
    .venv/bin/python benchmarks/figure_structures.py --out docs/figures/structures.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

from scl.data.seeds import scene_seed
from scl.scenes.generator import GeneratorConfig, StructureGenerator
from scl.sim.camera import default_rig
from scl.viz import montage, save_png


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/figures/structures.png"))
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--resolution", type=int, default=320)
    args = parser.parse_args()
    buckets = [
        ((8, 10), (3, 3)),
        ((8, 10), (3, 3)),
        ((10, 15), (4, 4)),
        ((20, 25), (3, 3)),
        ((10, 14), (5, 5)),
    ]
    rows = []
    for k, (objects, levels) in enumerate(buckets):
        with StructureGenerator(GeneratorConfig(objects=objects, levels=levels)) as gen:
            scene = gen.generate(scene_seed(args.seed, "test", k)).scene
            gen.world.reset()
            gen.world.spawn_scene(scene)
            obs = gen.world.observe(default_rig(resolution=args.resolution))
        rows.append([f.rgb for f in obs.frames])
        print(
            f"row {k}: {len(scene.objects)} objects, {1 + max(scene.meta['levels'])} levels, "
            f"{len(scene.meta['bridges'])} bridges"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_png(montage(rows), args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
