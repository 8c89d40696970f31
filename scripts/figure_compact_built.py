"""``docs/figures/compact-built.png``: compact structures as the robot built them (issue 20).

For each template shown (a wall, a pyramid, a colonnade, an arch) the first scene of the
``test`` stream (seed 7, development scenes) whose structure is only that template is built by
the simulated UR5e from the ground-truth plan (open loop, as ``scl evaluate --planner oracle
--family compact`` runs it); after the episode the world side renders the cell from a fixed
camera looking at the structure (the robot where it stopped), beside the target rendered alone.
Each panel is labelled with the template and the episode's score.

Usage::

    .venv/bin/python scripts/figure_compact_built.py --out docs/figures/compact-built.png
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from scl.core.observation import CameraView
from scl.core.rig import intrinsics_from_fov, look_at
from scl.data.seeds import scene_seed
from scl.execution.executor import Episode, ExecutorConfig
from scl.execution.gt_plan import ground_truth_plan
from scl.scenes.compact import CompactConfig, CompactGenerator
from scl.scenes.initial import generate_initial_layout
from scl.sim.camera import TablePlane, render_frame
from scl.sim.episode import cell_for, finish
from scl.sim.world import TABLE_HALF_SIZE_M, World
from scl.viz import montage

TEMPLATES = (("wall", (6, 8), (3, 3)), ("pyramid", (6, 6), (3, 3)), ("colonnade", (5, 7), (2, 2)))
"""(template, objects, levels) of each panel: one structure of that template per scene."""
ARCH = ("arch", (4, 6), (3, 3))
WIDTH_PX, HEIGHT_PX = 480, 360


def close_view(centre_xyz: np.ndarray, yaw_rad: float) -> CameraView:
    """A camera about 0.47 m from ``centre_xyz``, 30° down, looking across the structure's
    length (its x axis at ``yaw_rad``) 35° obliquely, from the side nearer the table's −y
    edge."""
    across = np.array([-math.sin(yaw_rad), math.cos(yaw_rad), 0.0])
    if across[1] > 0:
        across = -across
    along = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    side = math.cos(math.radians(35)) * across + math.sin(math.radians(35)) * along
    look = centre_xyz + np.array([0.0, 0.0, 0.01])
    eye = look + 0.40 * side + np.array([0.0, 0.0, 0.24])
    return CameraView(
        name="figure",
        width=WIDTH_PX,
        height=HEIGHT_PX,
        K=intrinsics_from_fov(WIDTH_PX, HEIGHT_PX, 34.0),
        T_world_camera=look_at(eye, look, (0.0, 0.0, 1.0)),
    )


def structure_axis(scene) -> tuple[np.ndarray, float]:
    """The main structure's centre and the yaw of its length (principal axis of its blocks)."""
    ids = [o.id for o in scene.objects if scene.meta["structures"][o.id] == 0]
    xyz = np.array([o.pose.position for o in scene.objects if o.id in ids])
    centre = xyz.mean(axis=0)
    spread = xyz[:, :2] - centre[:2]
    axis = np.linalg.svd(spread, full_matrices=False)[2][0] if len(ids) > 1 else np.array([1, 0])
    return centre, math.atan2(float(axis[1]), float(axis[0]))


def label(image: np.ndarray, text: str) -> np.ndarray:
    picture = Image.fromarray(image)
    draw = ImageDraw.Draw(picture)
    draw.rectangle((0, 0, WIDTH_PX, 22), fill=(255, 255, 255))
    draw.text((6, 5), text, fill=(0, 0, 0))
    return np.asarray(picture)


def panel(kind: str, objects: tuple[int, int], levels: tuple[int, int], tries: int = 12):
    """(target image, built image, text) of the first test-stream scene of ``kind`` alone."""
    config = CompactConfig(objects=objects, levels=levels, kinds=(kind,))
    with CompactGenerator(config) as gen:
        for k in range(tries):
            target = gen.generate(scene_seed(7, "test", 1000 + k)).scene
            if len(set(target.meta["kinds"])) == 1 and len(target.meta["kinds"]) == 1:
                break
    initial = generate_initial_layout(target, scene_seed(7, "test", 1000 + k, "layout"))
    centre, yaw = structure_axis(target)
    view = close_view(centre, yaw)
    table = TablePlane(half_size_m=TABLE_HALF_SIZE_M)
    with World() as world:
        world.spawn_scene(target)
        wanted = render_frame(world.client_id, view, {}, table=table).rgb
    plan = ground_truth_plan(target, initial)
    config = ExecutorConfig()
    cell = cell_for(plan, initial, config)
    try:
        result = Episode(plan, cell, config).run()
        result = finish(cell, result, target, config)
        built = render_frame(cell.world.client_id, view, {}, table=table).rgb
    finally:
        cell.close()
    placed = sum(o.in_place for o in result.objects)
    text = (
        f"{kind}, test scene {1000 + k}: {placed}/{len(result.objects)} in place"
        f"{'' if result.success else ' (not built)'}"
    )
    print(text, flush=True)
    return (
        label(wanted, f"{kind}: target (scene {1000 + k})"),
        label(built, text + ", built by the robot"),
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/figures/compact-built.png"))
    args = parser.parse_args(argv)
    rows = [list(panel(*spec)) for spec in (*TEMPLATES, ARCH)]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(montage(rows)).save(args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
