"""The multi-level structure generator: the paper's Algorithm 1, made complete and physics-checked.

Level 0 objects are dropped at random in the bounds without collision (FCL mesh distance). Each
upper level first bridges pairs of objects of the level below (a plane fitted by SVD to the
closest points of their top faces, so bridges may tilt and are yawed along the line between the
supports), then stacks objects on single flat-topped supports. Classes and orientations are
restricted by role (base, supporting level, top level). Every kept scene is spawned in PyBullet,
must pass the stability test, and its ground-truth dependencies come from contacts; its poses are
the settled ones (at rest after the drop: the poses the stability test certified). Rejected
attempts are counted by reason.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Self

import numpy as np

from scl.core.errors import SclError
from scl.core.geometry import Pose
from scl.core.scene import ObjectSpec, SceneSpec, as_stored
from scl.objects.catalog import CATALOG, ObjectClass, RestingOrientation, Role
from scl.objects.resting import rested_pose
from scl.scenes.placement import (
    FACE_NORMAL_TOL,
    CollisionWorld,
    Placement,
    fit_plane,
    rotation_z_to,
)
from scl.sim.physics_checks import (
    STABLE_ORIENTATION_TOL,
    STABLE_POSITION_TOL_M,
    check_stability,
    drop,
    support_graph,
    topological_levels,
)
from scl.sim.robustness import robust_stability
from scl.sim.world import World

GENERATOR_VERSION = "scl.scenes.generator/1"
BASE_CLASSES = ("cube", "cylinder", "ccuboid", "cuboid")
"""Level 0 uses these classes only (facts file)."""


@dataclass(frozen=True)
class GeneratorConfig:
    """Knobs of the generator. Defaults give the paper's training distribution (3 levels,
    8–10 objects, ~9 on average); the evaluation buckets change ``objects`` and ``levels``.

    Attributes:
        objects: inclusive range of the number of objects in a scene.
        levels: inclusive range of the number of levels K (levels 0 … K−1).
        bounds_half_m: level-0 objects lie in [−b, b]²; ``None`` scales b with the level-0 count
            (0.10 m, the facts file's bounds, up to 5 base objects; growing to 0.13 m, which
            the side cameras still see: denser big scenes, as in the paper's occluded buckets).
        level_caps: the paper's L_i (max objects per level); ``None`` splits the sampled object
            count over the levels in proportion K, K−1, …, 1.
        level0_clearance_m: level-0 objects keep this FCL distance apart (facts file: 0.02 m).
        upper_clearance_m: upper-level objects keep this distance from everything but supports.
        max_support_penetration_m: allowed FCL penetration into a support (facts: 1 mm).
        bridge_margin_m: a bridge is longer than the span between its supports by at least this.
        max_tilt_rad: bridges on a plane tilted more than this are not attempted (wood on wood
            slides beyond atan(0.5) ≈ 26.6°; the stability test is the final judge).
        pair_probability: chance that a level-0 object is dropped at bridging distance next to an
            existing one rather than uniformly (0 reproduces the release's uniform drops; > 0
            makes bridges common enough to learn from).
        aligned_stack_probability: chance that an object on a single support takes the support's
            yaw (plus a quarter turn multiple) instead of a uniformly random yaw.
        drop_gap_m: objects are spawned this far above their support surface, then dropped.
        drop_s: how long placed objects may fall and come to rest before the stability test
            (which then starts from those rest poses, as a reload of the scene file would).
        settle_s, hold_s: the stability test's settling and holding times.
        acceptance_margin: the generator keeps a scene only if it passes the stability test with
            tolerances scaled by this factor (1 mm / 0.005 by default), so that a reload of the
            file, which starts from rounded rest poses without the solver's warm contacts, passes
            the contract test (2 mm / 0.01) with room to spare.
        max_attempts: attempts before giving up on a seed.
        robust_trials: when > 0, a scene is kept only if it also passes
            :func:`~scl.sim.robustness.robust_stability` in this many perturbed rebuilds
            (placements off by ±1 mm / 0.5°, friction 0.4–0.6; issue 20), else the attempt is
            rejected as ``"not_robust"``. 0 (the default) leaves every seed's scene unchanged.
    """

    objects: tuple[int, int] = (8, 10)
    levels: tuple[int, int] = (3, 3)
    bounds_half_m: float | None = None
    level_caps: tuple[int, ...] | None = None
    level0_clearance_m: float = 0.02
    upper_clearance_m: float = 0.002
    max_support_penetration_m: float = 0.001
    bridge_margin_m: float = 0.002
    max_tilt_rad: float = math.radians(15.0)
    pair_probability: float = 0.75
    aligned_stack_probability: float = 0.5
    drop_gap_m: float = 0.0005
    level0_tries: int = 100
    max_attempts: int = 200
    acceptance_margin: float = 0.5
    drop_s: float = 0.5
    settle_s: float = 0.25
    hold_s: float = 1.0
    robust_trials: int = 0

    def __post_init__(self) -> None:
        check_ranges(self.objects, self.levels, self.robust_trials)
        khi = self.levels[1]
        if self.level_caps is not None:
            if any(c < 1 for c in self.level_caps):
                raise ValueError("level caps must be >= 1")
            if len(self.level_caps) < khi:
                raise ValueError(f"{len(self.level_caps)} level caps given for up to {khi} levels")

    @property
    def physics(self) -> PhysicsSettings:
        """The settings of the drop and the stability test."""
        return PhysicsSettings(self.drop_s, self.settle_s, self.hold_s, self.acceptance_margin)


def check_ranges(objects: tuple[int, int], levels: tuple[int, int], robust_trials: int = 0) -> None:
    """Raise ``ValueError`` for ranges no generator can draw from: ``1 <= A <= B`` for both, and
    at least as many objects as levels in every draw (the object count is drawn first)."""
    if robust_trials < 0:
        raise ValueError(f"robust_trials must be >= 0, got {robust_trials}")
    lo, hi = objects
    if not (1 <= lo <= hi):
        raise ValueError(f"objects range {lo}-{hi} must satisfy 1 <= A <= B")
    klo, khi = levels
    if not (1 <= klo <= khi):
        raise ValueError(f"levels range {klo}-{khi} must satisfy 1 <= A <= B")
    if klo > lo:
        raise ValueError(f"{klo} levels need at least {klo} objects, range is {lo}-{hi}")


@dataclass(frozen=True)
class GenerationResult:
    """A kept scene (settled, stable, with ground truth) and the cost of finding it."""

    scene: SceneSpec
    attempts: int
    rejections: dict[str, int]
    intended_dependencies: tuple[tuple[int, int], ...]
    seconds: float
    stability_max_motion_m: float = 0.0


class GenerationError(SclError, RuntimeError):
    """No stable scene was found within ``max_attempts``."""


@dataclass
class _Attempt:
    placements: list[Placement] = field(default_factory=list)
    collisions: CollisionWorld = field(default_factory=CollisionWorld)

    def add(self, placement: Placement) -> None:
        self.placements.append(placement)
        self.collisions.add(placement)


def split_caps(num_objects: int, num_levels: int) -> tuple[int, ...]:
    """Per-level caps L_i summing to ``num_objects``, about in proportion K, K−1, …, 1, each
    ≥ 1 and non-increasing upwards (every level needs supports below it)."""
    weights = np.arange(num_levels, 0, -1, dtype=np.float64)
    raw = weights / weights.sum() * num_objects
    caps = np.maximum(np.floor(raw).astype(int), 1)
    order = np.argsort(-(raw - np.floor(raw)))
    k = 0
    while caps.sum() < num_objects:
        caps[order[k % num_levels]] += 1
        k += 1
    while caps.sum() > num_objects:
        j = int(np.argmax(caps))
        caps[j] -= 1
    return tuple(sorted((int(c) for c in caps), reverse=True))


def _choices(role: Role, classes: tuple[str, ...] | None = None):
    out: list[tuple[ObjectClass, RestingOrientation]] = []
    for cls in CATALOG:
        if classes is not None and cls.name not in classes:
            continue
        out.extend((cls, r) for r in cls.orientations(role))
    return out


def _class_balanced_order(rng: np.random.Generator, options: list) -> np.ndarray:
    """A random order of (class, orientation, …) options in which every class is equally likely
    to come first, whatever its number of orientations (uniform over pairs would favour the
    ccuboid's four orientations over the roof's two)."""
    per_class = Counter(o[0].name for o in options)
    weights = np.array([1.0 / per_class[o[0].name] for o in options])
    return rng.choice(len(options), size=len(options), replace=False, p=weights / weights.sum())


def _long_axis(cls: ObjectClass, rest: RestingOrientation) -> tuple[float, float]:
    """(length along the longer horizontal axis, yaw offset that puts it along x)."""
    ext = cls.rested(rest).extent_m
    return (float(ext[0]), 0.0) if ext[0] >= ext[1] else (float(ext[1]), math.pi / 2)


class WorldUser:
    """A generator's PyBullet world: its own (closed with it) or one it was given (left open);
    a context manager."""

    def __init__(self, world: World | None = None):
        self._own_world = world is None
        self.world = world or World()

    def close(self) -> None:
        if self._own_world:
            self.world.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class StructureGenerator(WorldUser):
    """Generates stable multi-level structures; one instance per process (it owns a World
    unless given one)."""

    def __init__(self, config: GeneratorConfig | None = None, world: World | None = None):
        super().__init__(world)
        self.config = config or GeneratorConfig()

    # -- public ----------------------------------------------------------------------------
    def generate(self, seed: int) -> GenerationResult:
        """A stable scene for ``seed`` (the same seed always gives the same scene)."""
        cfg = self.config
        rng = np.random.default_rng(seed)
        rejections: Counter[str] = Counter()
        start = time.perf_counter()
        for attempt in range(1, cfg.max_attempts + 1):
            num_objects = int(rng.integers(cfg.objects[0], cfg.objects[1] + 1))
            num_levels = int(rng.integers(cfg.levels[0], min(cfg.levels[1], num_objects) + 1))
            caps = cfg.level_caps or split_caps(num_objects, num_levels)
            caps = tuple(caps[:num_levels])
            built = self._build(rng, caps, num_levels)
            total = len(built.placements)
            reached = 1 + max((p.level for p in built.placements), default=-1)
            if reached < num_levels:
                rejections["too_few_levels"] += 1
                continue
            if not (cfg.objects[0] <= total <= cfg.objects[1]):
                rejections["object_count_out_of_range"] += 1
                continue
            outcome = self._check_in_sim(built, num_levels, seed, attempt)
            if isinstance(outcome, str):
                rejections[outcome] += 1
                continue
            scene, intended, motion = outcome
            return GenerationResult(
                scene, attempt, dict(rejections), intended, time.perf_counter() - start, motion
            )
        raise GenerationError(
            f"seed {seed}: no stable scene in {cfg.max_attempts} attempts ({dict(rejections)})"
        )

    # -- geometry --------------------------------------------------------------------------
    def _build(self, rng: np.random.Generator, caps: tuple[int, ...], num_levels: int) -> _Attempt:
        attempt = _Attempt()
        self._place_level0(rng, attempt, caps[0])
        for level in range(1, num_levels):
            role = Role.TOP if level == num_levels - 1 else Role.SUPPORT
            supports = [p for p in attempt.placements if p.level == level - 1]
            supports = [s for s in supports if self._flat_top(s)]
            placed = self._place_bridges(rng, attempt, supports, level, role, caps[level])
            used = {sid for p in placed for sid in p.supports}
            remaining = [s for s in supports if s.object_id not in used]
            self._place_singles(rng, attempt, remaining, level, role, caps[level] - len(placed))
            if not any(p.level == level for p in attempt.placements):
                break
        return attempt

    @staticmethod
    def _flat_top(p: Placement) -> bool:
        n = p.top_normal_world()
        return p.cls.rested(p.resting).flat_top and n[2] > 1.0 - FACE_NORMAL_TOL

    def _bounds(self, count: int) -> float:
        if self.config.bounds_half_m is not None:
            return self.config.bounds_half_m
        return float(np.clip(0.10 * math.sqrt(max(count, 5) / 5.0), 0.10, 0.13))

    def _place_level0(self, rng: np.random.Generator, attempt: _Attempt, count: int) -> None:
        cfg = self.config
        half = self._bounds(count)
        options = _choices(Role.BASE, BASE_CLASSES)
        for _ in range(count):
            for _ in range(cfg.level0_tries):
                cls, rest = options[int(_class_balanced_order(rng, options)[0])]
                yaw = float(rng.uniform(-math.pi, math.pi))
                pose = self._level0_pose(rng, attempt, cls, rest, yaw, half)
                if pose is None:
                    continue
                if attempt.collisions.min_distance(cls, pose) <= cfg.level0_clearance_m:
                    continue
                oid = len(attempt.placements)
                attempt.add(Placement(oid, cls, rest, pose, 0))
                break

    def _level0_pose(self, rng, attempt, cls, rest, yaw, half) -> Pose | None:
        """A level-0 pose: uniform in the bounds, or (with ``pair_probability``) face to face
        with an existing base object, parallel to it, at a gap a 6 cm bridge can span."""
        cfg = self.config
        lift = np.array([0.0, 0.0, cfg.drop_gap_m])
        if attempt.placements and rng.random() < cfg.pair_probability:
            anchor = attempt.placements[int(rng.integers(len(attempt.placements)))]
            M = anchor.pose.rotation_matrix @ anchor.resting.R_rest.T  # = Rz(anchor yaw)
            anchor_yaw = math.atan2(M[1, 0], M[0, 0])
            quarter = int(rng.integers(4))
            yaw = anchor_yaw + quarter * math.pi / 2
            a_ext = anchor.cls.rested(anchor.resting).extent_m[:2]
            n_ext = cls.rested(rest).extent_m[:2]
            if quarter % 2:
                n_ext = n_ext[::-1]
            axis = int(rng.integers(2))
            sign = 1.0 if rng.random() < 0.5 else -1.0
            gap = float(rng.uniform(cfg.level0_clearance_m + 1e-3, cfg.level0_clearance_m + 7e-3))
            along = sign * (0.5 * a_ext[axis] + 0.5 * n_ext[axis] + gap)
            offset_local = np.zeros(2)
            offset_local[axis] = along
            offset_local[1 - axis] = float(rng.uniform(-0.003, 0.003))
            xy = anchor.pose.position_array[:2] + M[:2, :2] @ offset_local
        else:
            xy = rng.uniform(-half, half, size=2)
        pose = rested_pose(cls, rest, yaw, np.array([xy[0], xy[1], 0.0]) + lift)
        if np.any(np.abs(pose.position_array[:2]) > half):
            return None
        return pose

    def _fits(self, attempt: _Attempt, cls, pose: Pose, supports: frozenset[int]) -> bool:
        cfg = self.config
        if attempt.collisions.min_distance(cls, pose, exclude=supports) <= cfg.upper_clearance_m:
            return False
        depth = attempt.collisions.penetration_depth(cls, pose, supports)
        return depth <= cfg.max_support_penetration_m

    def _place_bridges(self, rng, attempt, supports, level, role, cap) -> list[Placement]:
        cfg = self.config
        placed: list[Placement] = []
        if cap <= 0 or len(supports) < 2:
            return placed
        options = [(c, r, *_long_axis(c, r)) for c, r in _choices(role)]
        max_len = max(o[2] for o in options)
        pairs = [(a, b) for i, a in enumerate(supports) for b in supports[i + 1 :]]
        order = rng.permutation(len(pairs))
        used: set[int] = set()
        for k in order:
            if len(placed) >= cap:
                break
            a, b = pairs[int(k)]
            if a.object_id in used or b.object_id in used:
                continue
            top_a, top_b = a.top_points_world(), b.top_points_world()
            mean_a, mean_b = top_a.mean(axis=0), top_b.mean(axis=0)
            span = float(np.linalg.norm(mean_b - mean_a))
            if span + cfg.bridge_margin_m > max_len:
                continue
            d2 = ((top_a[:, None, :] - top_b[None, :, :]) ** 2).sum(-1)
            flat = np.argsort(d2, axis=None)[:10]
            ia, ib = np.unravel_index(flat, d2.shape)
            centre, normal = fit_plane(np.vstack([top_a[ia], top_b[ib]]))
            if math.acos(min(1.0, normal[2])) > cfg.max_tilt_rad:
                continue
            fitting = [o for o in options if o[2] >= span + cfg.bridge_margin_m]
            if not fitting:
                continue
            line = mean_b - mean_a
            yaw_line = math.atan2(line[1], line[0])
            R_tilt = rotation_z_to(normal)
            for j in _class_balanced_order(rng, fitting):
                cls, rest, _, yaw_offset = fitting[int(j)]
                yaw = yaw_line + yaw_offset + (math.pi if rng.random() < 0.5 else 0.0)
                bottom = centre + cfg.drop_gap_m * normal
                pose = rested_pose(cls, rest, yaw, bottom, R_tilt)
                ids = frozenset({a.object_id, b.object_id})
                if self._fits(attempt, cls, pose, ids):
                    p = Placement(len(attempt.placements), cls, rest, pose, level, tuple(ids))
                    attempt.add(p)
                    placed.append(p)
                    used |= ids
                    break
        return placed

    def _place_singles(self, rng, attempt, supports, level, role, cap) -> None:
        cfg = self.config
        options = _choices(role)
        count = 0
        for k in rng.permutation(len(supports)):
            if count >= cap:
                break
            s = supports[int(k)]
            top = s.top_points_world()
            centre = top.mean(axis=0) + np.array([0.0, 0.0, cfg.drop_gap_m])
            axis_x = (
                s.pose.rotation_matrix @ np.linalg.inv(s.resting.R_rest) @ np.array([1.0, 0.0, 0.0])
            )
            support_yaw = math.atan2(axis_x[1], axis_x[0])
            for j in _class_balanced_order(rng, options)[:8]:
                cls, rest = options[int(j)]
                if rng.random() < cfg.aligned_stack_probability:
                    yaw = support_yaw + int(rng.integers(4)) * math.pi / 2
                else:
                    yaw = float(rng.uniform(-math.pi, math.pi))
                pose = rested_pose(cls, rest, yaw, centre)
                if self._fits(attempt, cls, pose, frozenset({s.object_id})):
                    attempt.add(
                        Placement(len(attempt.placements), cls, rest, pose, level, (s.object_id,))
                    )
                    count += 1
                    break

    # -- physics ---------------------------------------------------------------------------
    def _check_in_sim(self, built: _Attempt, num_levels: int, seed: int, attempt: int):
        cfg = self.config
        objects = tuple(ObjectSpec(p.object_id, p.cls.name, p.pose) for p in built.placements)
        outcome = certify_in_sim(self.world, objects, cfg.physics)
        if isinstance(outcome, str):
            return outcome
        deps, levels = outcome.dependencies, outcome.levels
        ids = [p.object_id for p in built.placements]
        if 1 + max(levels.values()) != num_levels:
            return "level_mismatch"
        intended = tuple(sorted((p.object_id, s) for p in built.placements for s in p.supports))
        meta = {
            "generator": GENERATOR_VERSION,
            "seed": int(seed),
            "attempt": attempt,
            "num_levels": num_levels,
            "levels": [levels[i] for i in ids],
            "placed_levels": [p.level for p in built.placements],
            "orientations": [p.resting.name for p in built.placements],
            "bridges": bridge_ids(ids, deps),
        }
        if cfg.robust_trials > 0:
            meta["robust_trials"] = cfg.robust_trials
        scene = as_stored(SceneSpec(outcome.objects, tuple(deps), meta))
        if cfg.robust_trials > 0 and not self._robust(scene, seed, attempt):
            return "not_robust"
        return scene, intended, outcome.max_motion_m

    def _robust(self, scene: SceneSpec, seed: int, attempt: int) -> bool:
        """The robust-stability acceptance test, seeded by the scene's seed and attempt."""
        trials = self.config.robust_trials
        report = robust_stability(
            scene, trials=trials, seed=(seed, attempt), stop_at_first_failure=True
        )
        return report.passed


@dataclass(frozen=True)
class PhysicsSettings:
    """How a placed structure is certified in PyBullet (see :func:`certify_in_sim`); the
    fields mean what the :class:`GeneratorConfig` fields of the same names mean."""

    drop_s: float = 0.5
    settle_s: float = 0.25
    hold_s: float = 1.0
    acceptance_margin: float = 0.5


@dataclass(frozen=True)
class Certified:
    """A structure that came to rest and passed the stability test.

    ``objects``: the rest poses, rounded as the scene file stores them; ``dependencies``: the
    contact ground truth ``(a, b)``, *a rests on b*; ``levels``: topological level per id;
    ``max_motion_m``: the largest displacement seen by the stability test.
    """

    objects: tuple[ObjectSpec, ...]
    dependencies: list[tuple[int, int]]
    levels: dict[int, int]
    max_motion_m: float


def certify_in_sim(
    world: World, objects: tuple[ObjectSpec, ...], physics: PhysicsSettings
) -> Certified | str:
    """Drop just-placed ``objects`` in ``world``, then test the rest poses for stability and
    read the ground truth from contacts. Returns the rejection reason (``collapsed_on_drop``,
    ``unstable``) when the structure does not stand. Shared by every generator family."""
    world.reset()
    world.spawn_scene(SceneSpec(objects))
    dropped = drop(world, physics.drop_s)
    if not dropped.ok:
        return "collapsed_on_drop"
    # The scene's poses are the rest poses after the drop, rounded as the file stores them;
    # the stability test starts from exactly those, in a fresh world, so reloading the file
    # replays the very test that certified it (PyBullet is deterministic).
    at_rest = as_stored(
        SceneSpec(tuple(ObjectSpec(o.id, o.shape, dropped.poses[o.id]) for o in objects))
    )
    world.reset()
    world.spawn_scene(at_rest)
    report = check_stability(
        world,
        settle_s=physics.settle_s,
        hold_s=physics.hold_s,
        position_tol_m=physics.acceptance_margin * STABLE_POSITION_TOL_M,
        orientation_tol=physics.acceptance_margin * STABLE_ORIENTATION_TOL,
    )
    if not report.stable:
        return "unstable"
    deps = support_graph(world)
    levels = topological_levels([o.id for o in objects], deps)
    motion = max(report.max_settle_displacement_m, report.max_hold_displacement_m)
    return Certified(at_rest.objects, deps, levels, motion)


def bridge_ids(ids: list[int], deps: list[tuple[int, int]]) -> list[int]:
    """The objects that rest on two or more others (``meta["bridges"]``)."""
    return sorted(a for a in ids if sum(1 for d in deps if d[0] == a) >= 2)


def generate_scene(
    config: GeneratorConfig, seed: int, world: World | None = None
) -> GenerationResult:
    """One-shot convenience wrapper around ``StructureGenerator``."""
    gen = StructureGenerator(config, world)
    try:
        return gen.generate(seed)
    finally:
        gen.close()
