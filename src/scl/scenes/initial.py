"""Initial layouts: the target's objects spread on the table in a staging area beside the build
area, in stable resting orientations (flat face down), random yaw, no stacking, no overlap;
settled in PyBullet.

Object ids in the layout are a random permutation of 0 … N−1 (so nothing downstream can recover
the correspondence from ids or spawn order, the reference release's shortcut); the true
correspondence is kept in ``meta["target_ids"]`` for evaluation only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scl.core.errors import SclError
from scl.core.scene import ObjectSpec, SceneSpec, as_stored
from scl.objects.catalog import RestingOrientation, get_class
from scl.objects.resting import rested_pose, table_orientations
from scl.scenes.placement import CollisionWorld, Placement
from scl.sim.physics_checks import check_stability
from scl.sim.world import World

STAGING_CENTER_XY_M = (0.0, 0.34)
"""Centre of the staging area: beside the build area (centred on the origin), +y side."""


@dataclass(frozen=True)
class LayoutConfig:
    """Knobs of the initial layout.

    Attributes:
        center_xy_m: centre of the staging area for up to 10 objects (the camera rig is shifted
            here to observe it); moved further out in +y when the structure or area is larger.
        half_extent_m: half sizes (x, y) of the staging area for up to 10 objects, scaled by
            √(N/10) beyond, and grown by 10% per failed pass when the objects do not fit.
        clearance_m: FCL distance kept between objects (room for the suction cup's approach).
        same_orientation_probability: chance an object rests as it does in the target (else a
            random stable resting orientation of its class).
    """

    center_xy_m: tuple[float, float] = STAGING_CENTER_XY_M
    half_extent_m: tuple[float, float] = (0.14, 0.08)
    clearance_m: float = 0.012
    same_orientation_probability: float = 0.5
    tries_per_object: int = 200
    max_passes: int = 6


class LayoutError(SclError, RuntimeError):
    """The objects could not be laid out stably."""


def _target_resting(meta_orientations, k: int, shape: str) -> RestingOrientation | None:
    if meta_orientations is not None and k < len(meta_orientations):
        for r in table_orientations(shape):
            if r.name == meta_orientations[k]:
                return r
    return None


def generate_initial_layout(
    target: SceneSpec, seed: int, config: LayoutConfig | None = None, world: World | None = None
) -> SceneSpec:
    """A settled, stable staging-area layout of ``target``'s objects (deterministic in seed)."""
    cfg = config or LayoutConfig()
    rng = np.random.default_rng(seed)
    own = world is None
    world = world or World()
    try:
        n = len(target.objects)
        new_ids = rng.permutation(n)
        orientations = target.meta.get("orientations") if target.meta else None
        scale = math.sqrt(max(n, 10) / 10.0)
        hx, hy = cfg.half_extent_m[0] * scale, cfg.half_extent_m[1] * scale
        target_max_y = max(o.pose.position[1] for o in target.objects) if n else 0.0
        cx = cfg.center_xy_m[0]
        cy = max(cfg.center_xy_m[1], target_max_y + 0.06 + hy)
        for _ in range(cfg.max_passes):
            placements = _try_layout(rng, target, orientations, new_ids, (cx, cy), (hx, hy), cfg)
            if placements is None:
                hx, hy = hx * 1.1, hy * 1.1
                continue
            by_new_id = sorted(placements, key=lambda pl: pl[0].object_id)
            objects = tuple(ObjectSpec(pl.object_id, pl.cls.name, pl.pose) for pl, _ in by_new_id)
            draft = SceneSpec(objects)
            world.reset()
            world.spawn_scene(draft)
            report = check_stability(world, settle_s=0.25, hold_s=0.5)
            if not report.stable:
                continue
            final = world.poses()
            meta = {
                "role": "initial",
                "seed": int(seed),
                "target_ids": [int(tid) for _, tid in by_new_id],
                "staging_center_xy": [cx, cy],
            }
            return as_stored(
                SceneSpec(tuple(ObjectSpec(o.id, o.shape, final[o.id]) for o in objects), (), meta)
            )
        raise LayoutError(f"seed {seed}: no stable layout for {n} objects")
    finally:
        if own:
            world.close()


def _try_layout(rng, target, orientations, new_ids, center, half, cfg):
    collisions = CollisionWorld()
    placements = []
    order = rng.permutation(len(target.objects))
    for k in order:
        obj = target.objects[int(k)]
        cls = get_class(obj.shape)
        rest = None
        if rng.random() < cfg.same_orientation_probability:
            rest = _target_resting(orientations, int(k), obj.shape)
        if rest is None:
            options = table_orientations(obj.shape)
            rest = options[int(rng.integers(len(options)))]
        for _ in range(cfg.tries_per_object):
            xy = np.array(center) + rng.uniform(-1, 1, size=2) * np.array(half)
            yaw = float(rng.uniform(-math.pi, math.pi))
            pose = rested_pose(cls, rest, yaw, np.array([xy[0], xy[1], 0.0005]))
            if collisions.min_distance(cls, pose) > cfg.clearance_m:
                placement = Placement(int(new_ids[int(k)]), cls, rest, pose, 0)
                collisions.add(placement)
                placements.append((placement, obj.id))
                break
        else:
            return None
    return placements
