"""The compact family: structures whose blocks touch, built from templates (issue 20).

Algorithm 1 (:mod:`scl.scenes.generator`) keeps level-0 blocks 2 cm apart, so its scenes hardly
ever hold blocks side by side. This family builds what people build instead: rows and walls,
pyramids, colonnades with lintels, arches on adjacent supports, towers of identical blocks, and
lintels on supports of different levels. Each template lays its blocks out exactly (neighbouring
faces 0–2 mm apart, supports exactly as high as designed) in its own frame, with x along the
structure and z up; every structure of a scene then gets a random yaw and position. When the
main structure has fewer blocks than the drawn object count, smaller structures of the family
are added beside it (2 cm apart, as Algorithm 1 keeps its base blocks).

The physics is Algorithm 1's (:func:`~scl.scenes.generator.certify_in_sim`): drop, stability
test of the rest poses, ground truth from contacts. A structure is kept only when that ground
truth is exactly the design's support relation and has the design's number of levels.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from scl.core.scene import ObjectSpec, SceneSpec, as_stored
from scl.objects.catalog import get_class
from scl.objects.resting import rested_pose
from scl.scenes.generator import (
    GenerationError,
    GenerationResult,
    GeneratorConfig,
    PhysicsSettings,
    StructureGenerator,
    WorldUser,
    bridge_ids,
    certify_in_sim,
    check_ranges,
)
from scl.scenes.placement import CollisionWorld, Placement
from scl.sim.robustness import robust_stability
from scl.sim.world import World

COMPACT_VERSION = "scl.scenes.compact/1"
FAMILIES = ("algorithm1", "compact", "mixed")
"""Generator families of :func:`make_generator` (and of ``scl generate --family``)."""

KINDS = ("row", "wall", "pyramid", "colonnade", "arch", "tower", "split_level")
"""The compact family's templates, in the order of ``meta["kind"]``'s documentation."""

MAX_LEVELS_BY_KIND = {
    "row": 1,
    "wall": 4,
    "pyramid": 5,
    "colonnade": 3,
    "arch": 3,
    "tower": 6,
    "split_level": 5,
}
"""The most levels each template can build (a request for more is refused up front)."""

MAX_LENGTH_M = 0.20
"""A structure longer than this (along its own x) is redrawn: its centres would not fit the
workspace bounds at most yaws."""

MAX_HEIGHT_M = 0.20
"""A structure taller than this is redrawn (the top camera of the rig is at 0.30 m)."""

SUPPORT_OVERLAP_M = 0.005
"""In a design, a block rests on a block below when their footprints overlap by more than this
along the structure (designed overlaps are ≥ 14 mm or none)."""

_MIX_STREAM = 20
"""Spawn key of the mixed family's per-seed draw of the family (issue 20)."""


# -- designs ------------------------------------------------------------------------------------
BlockType = tuple[str, str]
"""(catalog class, resting orientation name)."""

CUBE: BlockType = ("cube", "upright")
BRICK: BlockType = ("cuboid", "lying")  # 6 cm along x, 3 cm wide and high
TALL: tuple[BlockType, ...] = (
    ("cuboid", "upright"),
    ("cylinder", "upright"),
    ("ccuboid", "upright"),
)
"""Level-0 blocks 6 cm high on a 3 × 3 cm footprint (columns, tall supports)."""
LINTELS: tuple[tuple[BlockType, int], ...] = (
    (BRICK, 0),
    (("tcuboid", "edge"), 0),
    (("tcuboid", "flat"), 1),
)
"""Blocks 6 cm long (with the quarter turn that puts their length along x)."""


@dataclass(frozen=True)
class Block:
    """One block of a design, in the structure's frame: its type, a yaw that is a multiple of a
    quarter turn, the centre of its footprint and the height of its resting face (exact, without
    drop gaps), its level and the indices of the blocks it rests on."""

    block_type: BlockType
    quarter_turns: int
    x_m: float
    y_m: float
    bottom_z_m: float
    level: int
    supports: tuple[int, ...] = ()

    @property
    def size_m(self) -> tuple[float, float, float]:
        """(length along x, width along y, height) in the structure's frame."""
        return block_size_m(self.block_type, self.quarter_turns)

    @property
    def top_z_m(self) -> float:
        return self.bottom_z_m + self.size_m[2]

    @property
    def x_span_m(self) -> tuple[float, float]:
        half = 0.5 * self.size_m[0]
        return self.x_m - half, self.x_m + half


def block_size_m(block_type: BlockType, quarter_turns: int) -> tuple[float, float, float]:
    """Extent of a rested block type after ``quarter_turns`` quarter turns about z."""
    shape, resting = block_type
    cls = get_class(shape)
    rest = next(r for r in cls.resting if r.name == resting)
    lx, ly, h = (float(v) for v in cls.rested(rest).extent_m)
    return (ly, lx, h) if quarter_turns % 2 else (lx, ly, h)


@dataclass(frozen=True)
class Design:
    """A template's structure: its kind and blocks (indices are the blocks' positions)."""

    kind: str
    blocks: tuple[Block, ...]

    @property
    def num_levels(self) -> int:
        return 1 + max(b.level for b in self.blocks)

    @property
    def length_m(self) -> float:
        return max(b.x_span_m[1] for b in self.blocks) - min(b.x_span_m[0] for b in self.blocks)

    @property
    def height_m(self) -> float:
        return max(b.top_z_m for b in self.blocks)


@dataclass(frozen=True)
class Limits:
    """What a template may build: at most ``max_objects`` blocks, a level count in
    [``min_levels``, ``max_levels``], neighbouring faces at most ``max_gap_m`` apart."""

    max_objects: int
    min_levels: int
    max_levels: int
    max_gap_m: float

    def admits(self, design: Design) -> bool:
        return (
            len(design.blocks) <= self.max_objects
            and self.min_levels <= design.num_levels <= self.max_levels
            and design.length_m <= MAX_LENGTH_M
            and design.height_m <= MAX_HEIGHT_M
        )


class _Builder:
    """Accumulates the blocks of a design; supports and levels follow from the geometry."""

    def __init__(self) -> None:
        self.blocks: list[Block] = []

    def place(self, block_type: BlockType, x_m: float, bottom_z_m: float, quarter: int = 0) -> int:
        """Add a block centred at ``x_m`` (y = 0) with its resting face at ``bottom_z_m``."""
        probe = Block(block_type, quarter, x_m, 0.0, bottom_z_m, 0)
        supports = self._under(probe)
        level = 1 + max((self.blocks[i].level for i in supports), default=-1)
        self.blocks.append(replace(probe, level=level, supports=supports))
        return len(self.blocks) - 1

    def on_top(self, block_type: BlockType, x_m: float, of: list[int], quarter: int = 0) -> int:
        """Add a block resting on the blocks ``of`` (whose tops must be level)."""
        return self.place(block_type, x_m, max(self.blocks[i].top_z_m for i in of), quarter)

    def _under(self, probe: Block) -> tuple[int, ...]:
        if probe.bottom_z_m < 1e-9:
            return ()
        lo, hi = probe.x_span_m
        found = []
        for i, b in enumerate(self.blocks):
            b_lo, b_hi = b.x_span_m
            touching = abs(b.top_z_m - probe.bottom_z_m) < 1e-6
            if touching and min(hi, b_hi) - max(lo, b_lo) > SUPPORT_OVERLAP_M:
                found.append(i)
        if not found:
            raise ValueError(f"a design block at x = {probe.x_m:.3f} m rests on nothing")
        return tuple(found)

    def design(self, kind: str) -> Design:
        """The design, shifted so that its footprint is centred on the origin."""
        lo = min(b.x_span_m[0] for b in self.blocks)
        hi = max(b.x_span_m[1] for b in self.blocks)
        shift = 0.5 * (lo + hi)
        return Design(kind, tuple(replace(b, x_m=b.x_m - shift) for b in self.blocks))


def _gap(rng: np.random.Generator, limits: Limits) -> float:
    return float(rng.uniform(0.0, limits.max_gap_m))


def _pick(rng: np.random.Generator, options: tuple):
    return options[int(rng.integers(len(options)))]


def _lay_row(
    rng: np.random.Generator,
    builder: _Builder,
    types: list[tuple[BlockType, int]],
    limits: Limits,
    bottom_z_m: float = 0.0,
    start_x_m: float = 0.0,
) -> list[int]:
    """Blocks side by side along x from ``start_x_m``, faces 0–``max_gap_m`` apart."""
    cursor = start_x_m
    placed = []
    for k, (block_type, quarter) in enumerate(types):
        if k:
            cursor += _gap(rng, limits)
        length = block_size_m(block_type, quarter)[0]
        placed.append(builder.place(block_type, cursor + 0.5 * length, bottom_z_m, quarter))
        cursor += length
    return placed


# -- templates ----------------------------------------------------------------------------------
ROW_TYPES: tuple[tuple[BlockType, int], ...] = (
    (CUBE, 0),
    (("cuboid", "upright"), 0),
    (("cylinder", "upright"), 0),
    (("ccuboid", "upright"), 0),
    (BRICK, 0),
    (BRICK, 1),
)


def row(rng: np.random.Generator, limits: Limits) -> Design:
    """A row of 2–6 level-0 blocks side by side (one class, or mixed); one block when the
    budget allows only one (a companion filling the object count)."""
    top = min(6, limits.max_objects)
    n = 1 if top < 2 else int(rng.integers(2, top + 1))
    if rng.random() < 0.5:
        types = [_pick(rng, ROW_TYPES)] * n
    else:
        types = [_pick(rng, ROW_TYPES) for _ in range(n)]
    builder = _Builder()
    _lay_row(rng, builder, types, limits)
    return builder.design("row")


def wall(rng: np.random.Generator, limits: Limits) -> Design:
    """A wall of 2–4 courses: stack bond (cubes, bricks or headers, each on the one below) or
    running bond (bricks over the joints of the course below, half-brick cubes at the ends)."""
    courses = int(rng.integers(2, 5))
    n = int(rng.integers(2, 5))
    builder = _Builder()
    if rng.random() < 0.5:
        unit = _pick(rng, ((CUBE, 0), (BRICK, 0), (BRICK, 1)))
        below = _lay_row(rng, builder, [unit] * n, limits)
        for _ in range(1, courses):
            z = builder.blocks[below[0]].top_z_m
            below = [builder.place(unit[0], builder.blocks[i].x_m, z, unit[1]) for i in below]
        return builder.design("wall")
    start = -0.5 * block_size_m(BRICK, 0)[0]
    below = _lay_row(rng, builder, [(BRICK, 0)] * n, limits, start_x_m=start)
    for course in range(1, courses):
        z = builder.blocks[below[0]].top_z_m
        types = [(BRICK, 0)] * n
        if course % 2:
            types = [(CUBE, 0)] + [(BRICK, 0)] * (n - 1) + [(CUBE, 0)]
        below = _lay_row(rng, builder, types, limits, bottom_z_m=z, start_x_m=start)
    return builder.design("wall")


PYRAMID_TYPES: tuple[tuple[BlockType, int], ...] = (
    (CUBE, 0),
    (("cuboid", "upright"), 0),
    (BRICK, 1),  # logs: lying cuboids across the pyramid
    (BRICK, 0),  # bricks end to end
)


def pyramid(rng: np.random.Generator, limits: Limits) -> Design:
    """A pyramid of identical cubes or cuboids: a base row of n touching blocks, each row above
    over the joints of the one below, up to a row of m (m = 1: complete, as Ravens' 3-2-1)."""
    shapes = [
        (n, m)
        for n in range(2, 6)
        for m in range(1, n)
        if limits.min_levels <= n - m + 1 <= limits.max_levels
        and sum(range(m, n + 1)) <= limits.max_objects
    ]
    if not shapes:
        shapes = [(2, 1)]  # the caller's limits reject it
    n, m = shapes[int(rng.integers(len(shapes)))]
    unit = _pick(rng, PYRAMID_TYPES)
    builder = _Builder()
    below = _lay_row(rng, builder, [unit] * n, limits)
    for size in range(n - 1, m - 1, -1):
        xs = [builder.blocks[i].x_m for i in below]
        below = [
            builder.on_top(unit[0], 0.5 * (xs[k] + xs[k + 1]), below[k : k + 2], unit[1])
            for k in range(size)
        ]
    return builder.design("pyramid")


COLUMNS: tuple[BlockType, ...] = (("cuboid", "upright"), ("ccuboid", "upright"))
"""Columns of colonnades. No cylinders: a chain loads its end columns on one side, and
cylinder columns rocked by more than the stability test allows in 5 of 40 designs."""


def colonnade(rng: np.random.Generator, limits: Limits) -> Design:
    """Columns (6 cm tall) carrying 6 cm lintels: a chain (columns 6 cm + gap apart, a lintel
    on every neighbouring pair, the lintels touching end to end) or pairs (a lintel on each
    pair, neighbouring pairs touching); optionally a further course on the lintels: a cube on
    each, or (chain) lintels over the joints of the lintels."""
    column = _pick(rng, COLUMNS)
    lintel, quarter = _pick(rng, LINTELS)
    length = block_size_m(lintel, quarter)[0]
    builder = _Builder()
    if rng.random() < 0.5:
        count = int(rng.integers(3, 6))
        xs = np.cumsum([0.0] + [length + _gap(rng, limits) for _ in range(count - 1)])
        columns = [builder.place(column, float(x), 0.0) for x in xs]
        lintels = [
            builder.on_top(lintel, float(0.5 * (xs[k] + xs[k + 1])), columns[k : k + 2], quarter)
            for k in range(count - 1)
        ]
        top = _pick(rng, ("none", "cubes", "lintels"))
        if top == "lintels":
            for k in range(count - 2):
                builder.on_top(lintel, float(xs[k + 1]), lintels[k : k + 2], quarter)
    else:
        pairs = int(rng.integers(2, 4))
        width = block_size_m(column, 0)[0]
        lintels, x = [], 0.0
        for _ in range(pairs):
            spacing = width + float(rng.uniform(0.005, 0.02))
            left = builder.place(column, x, 0.0)
            right = builder.place(column, x + spacing, 0.0)
            lintels.append(builder.on_top(lintel, x + 0.5 * spacing, [left, right], quarter))
            x += spacing + width + _gap(rng, limits)
        top = _pick(rng, ("none", "cubes"))
    if top == "cubes":
        for i in lintels:
            builder.on_top(CUBE, builder.blocks[i].x_m, [i])
    return builder.design("colonnade")


ARCH_SUPPORTS: tuple[BlockType, ...] = (CUBE, *TALL)
ARCH_SPANS: tuple[tuple[BlockType, int], ...] = (*LINTELS, (CUBE, 0))
CAPSTONES: tuple[tuple[BlockType, int], ...] = (
    (CUBE, 0),
    (("scuboid", "flat"), 0),
    (("roof", "flat"), 0),
    (("pyramid", "lying"), 0),
)


def arch(rng: np.random.Generator, limits: Limits) -> Design:
    """The paper's bridge: two identical supports side by side (0–2 mm apart) and a block
    across the joint; optionally a capstone on it."""
    support = _pick(rng, ARCH_SUPPORTS)
    span, quarter = _pick(rng, ARCH_SPANS)
    builder = _Builder()
    left, right = _lay_row(rng, builder, [(support, 0), (support, 0)], limits)
    x = 0.5 * (builder.blocks[left].x_m + builder.blocks[right].x_m)
    top = builder.on_top(span, x, [left, right], quarter)
    if rng.random() < 0.5:
        capstone, turn = _pick(rng, CAPSTONES)
        builder.on_top(capstone, x, [top], turn)
    return builder.design("arch")


TOWER_TYPES: tuple[BlockType, ...] = (CUBE, BRICK, *TALL)


def tower(rng: np.random.Generator, limits: Limits) -> Design:
    """A tower of 2–6 identical blocks, each centred on the one below, all at one yaw or
    turning a quarter turn per block (lying cuboids then cross like a log tower)."""
    block_type = _pick(rng, TOWER_TYPES)
    height = block_size_m(block_type, 0)[2]
    top = min(6, limits.max_levels, limits.max_objects, int(MAX_HEIGHT_M / height + 1e-9))
    low = max(2, limits.min_levels)
    n = int(rng.integers(low, max(low, top) + 1))
    crossing = rng.random() < 0.5
    builder = _Builder()
    below = builder.place(block_type, 0.0, 0.0)
    for k in range(1, n):
        below = builder.on_top(block_type, 0.0, [below], k % 2 if crossing else 0)
    return builder.design("tower")


STACKS: tuple[tuple[tuple[BlockType, int], ...], ...] = (
    ((CUBE, 0), (CUBE, 0)),
    ((CUBE, 0), (("scuboid", "flat"), 0), (("scuboid", "flat"), 0)),
    ((CUBE, 0), (BRICK, 1)),
)
"""Stacks 6 cm high on a 3 × 3 cm footprint: as high as a tall support, one or two levels more."""


SPLIT_GAP_M = (0.003, 0.012)
"""Range of the gap between the two supports of a split level. Not 0–2 mm: over touching
supports a lintel's centre of mass lies above the joint, where either support may carry it all,
and the stack, whose contacts in series sink a little more, then carries nothing (its dependency
vanished in 10 of 62 attempts)."""


def split_level(rng: np.random.Generator, limits: Limits) -> Design:
    """A lintel resting on supports at different levels: a tall block (level 0) beside a stack
    of the same height (its top block at level 1 or 2), a few mm apart; optionally a cube on
    the lintel."""
    tall = _pick(rng, TALL)
    stack = _pick(rng, STACKS)
    lintel, quarter = _pick(rng, LINTELS)
    builder = _Builder()
    pitch_m = 0.5 * (block_size_m(tall, 0)[0] + block_size_m(*stack[0])[0])
    pitch_m += float(rng.uniform(*SPLIT_GAP_M))
    tall_x, stack_x = (0.0, pitch_m) if rng.random() < 0.5 else (pitch_m, 0.0)
    tall_id = builder.place(tall, tall_x, 0.0)
    top = builder.place(stack[0][0], stack_x, 0.0, stack[0][1])
    for block_type, turn in stack[1:]:
        top = builder.on_top(block_type, stack_x, [top], turn)
    span = builder.on_top(lintel, 0.5 * pitch_m, [tall_id, top], quarter)
    if rng.random() < 0.5:
        builder.on_top(CUBE, 0.5 * pitch_m, [span])
    return builder.design("split_level")


Template = Callable[[np.random.Generator, Limits], Design]
TEMPLATES: dict[str, Template] = {
    "row": row,
    "wall": wall,
    "pyramid": pyramid,
    "colonnade": colonnade,
    "arch": arch,
    "tower": tower,
    "split_level": split_level,
}


def draw_design(
    kind: str, rng: np.random.Generator, limits: Limits, tries: int = 40
) -> Design | None:
    """A design of template ``kind`` within ``limits`` (redrawn up to ``tries`` times), or
    ``None`` when none fitted."""
    if limits.max_levels < 1 or limits.min_levels > MAX_LEVELS_BY_KIND[kind]:
        return None
    for _ in range(tries):
        design = TEMPLATES[kind](rng, limits)
        if limits.admits(design):
            return design
    return None


# -- the generator ------------------------------------------------------------------------------
@dataclass(frozen=True)
class CompactConfig:
    """Knobs of the compact family.

    Attributes:
        objects, levels: inclusive ranges of the scene's object and level counts (as in
            :class:`~scl.scenes.generator.GeneratorConfig`); the main structure has the level
            count, smaller companions fill the object count.
        kinds: the templates to draw from (uniformly), a subset of :data:`KINDS`.
        bounds_half_m: object centres lie in [−b, b]²; ``None``: 0.10 m up to 10 objects,
            growing with √N to 0.13 m (as Algorithm 1's bounds).
        max_gap_m: neighbouring faces are designed 0 to this far apart.
        structure_clearance_m: FCL distance kept between the structures of one scene.
        placement_tries: random yaws and positions tried per structure.
        drop_gap_m: a block at level k is spawned (k + 1) × this above its designed height.
        max_attempts, acceptance_margin, drop_s, settle_s, hold_s, robust_trials: as in
            Algorithm 1 (``robust_trials`` > 0 also requires the perturbed rebuilds of
            :func:`~scl.sim.robustness.robust_stability` to stand; 0, the default, does not).
    """

    objects: tuple[int, int] = (8, 10)
    levels: tuple[int, int] = (3, 3)
    kinds: tuple[str, ...] = KINDS
    bounds_half_m: float | None = None
    max_gap_m: float = 0.002
    structure_clearance_m: float = 0.02
    placement_tries: int = 30
    drop_gap_m: float = 0.0005
    max_attempts: int = 200
    acceptance_margin: float = 0.5
    drop_s: float = 0.5
    settle_s: float = 0.25
    hold_s: float = 1.0
    robust_trials: int = 0

    def __post_init__(self) -> None:
        check_ranges(self.objects, self.levels, self.robust_trials)
        unknown = sorted(set(self.kinds) - set(KINDS))
        if unknown or not self.kinds:
            raise ValueError(f"compact kinds must be among {', '.join(KINDS)}: {unknown}")
        reach = max(MAX_LEVELS_BY_KIND[k] for k in self.kinds)
        if self.levels[0] > reach:
            raise ValueError(
                f"compact structures reach at most {reach} levels, asked {self.levels[0]}"
            )
        if not 0.0 <= self.max_gap_m <= 0.005:
            raise ValueError(f"max_gap_m must be in [0, 0.005], got {self.max_gap_m}")

    @property
    def physics(self) -> PhysicsSettings:
        """The settings of the drop and the stability test."""
        return PhysicsSettings(self.drop_s, self.settle_s, self.hold_s, self.acceptance_margin)


@dataclass
class _Layout:
    """The structures of one attempt, posed in the world."""

    designs: list[Design] = field(default_factory=list)
    placements: list[Placement] = field(default_factory=list)
    structure_of: list[int] = field(default_factory=list)


class CompactGenerator(WorldUser):
    """Generates stable compact structures; the interface of
    :class:`~scl.scenes.generator.StructureGenerator` (one instance per process: it owns a
    :class:`~scl.sim.world.World` unless given one)."""

    def __init__(self, config: CompactConfig | None = None, world: World | None = None):
        super().__init__(world)
        self.config = config or CompactConfig()

    def generate(self, seed: int) -> GenerationResult:
        """A stable compact scene for ``seed`` (the same seed always gives the same scene)."""
        cfg = self.config
        rng = np.random.default_rng(seed)
        rejections: Counter[str] = Counter()
        start = time.perf_counter()
        for attempt in range(1, cfg.max_attempts + 1):
            designs = self._designs(rng)
            if isinstance(designs, str):
                rejections[designs] += 1
                continue
            layout = self._lay_out(rng, designs)
            if layout is None:
                rejections["no_room"] += 1
                continue
            outcome = self._check_in_sim(layout, seed, attempt)
            if isinstance(outcome, str):
                rejections[outcome] += 1
                continue
            scene, intended, motion = outcome
            seconds = time.perf_counter() - start
            return GenerationResult(scene, attempt, dict(rejections), intended, seconds, motion)
        raise GenerationError(
            f"seed {seed}: no stable compact scene in {cfg.max_attempts} attempts "
            f"({dict(rejections)})"
        )

    # -- design ----------------------------------------------------------------------------
    def _designs(self, rng: np.random.Generator) -> list[Design] | str:
        """The main structure (with the level count) and companions up to the object count."""
        cfg = self.config
        target = int(rng.integers(cfg.objects[0], cfg.objects[1] + 1))
        kind = _pick(rng, cfg.kinds)
        main = draw_design(kind, rng, Limits(target, *cfg.levels, cfg.max_gap_m))
        if main is None:
            return "template_does_not_fit"
        designs = [main]
        count = len(main.blocks)
        for _ in range(8):
            if count >= target:
                break
            limits = Limits(target - count, 1, cfg.levels[1], cfg.max_gap_m)
            extra = draw_design(_pick(rng, cfg.kinds), rng, limits)
            if extra is not None:
                designs.append(extra)
                count += len(extra.blocks)
        if count < cfg.objects[0]:
            return "object_count_out_of_range"
        return designs

    def _bounds(self, count: int) -> float:
        if self.config.bounds_half_m is not None:
            return self.config.bounds_half_m
        return float(np.clip(0.10 * math.sqrt(max(count, 10) / 10.0), 0.10, 0.13))

    def _lay_out(self, rng: np.random.Generator, designs: list[Design]) -> _Layout | None:
        """Each structure at a random yaw and position: centres in the bounds, structures
        ``structure_clearance_m`` apart. ``None`` when one found no room."""
        cfg = self.config
        half = self._bounds(sum(len(d.blocks) for d in designs))
        layout = _Layout()
        collisions = CollisionWorld()
        for index, design in enumerate(designs):
            for _ in range(cfg.placement_tries):
                yaw_rad = float(rng.uniform(-math.pi, math.pi))
                centre_xy_m = rng.uniform(-half, half, size=2)
                posed = self._pose(design, yaw_rad, centre_xy_m, len(layout.placements))
                if any(np.max(np.abs(p.pose.position_array[:2])) > half for p in posed):
                    continue
                clear = all(
                    collisions.min_distance(p.cls, p.pose) > cfg.structure_clearance_m
                    for p in posed
                )
                if clear:
                    break
            else:
                return None
            for p in posed:
                collisions.add(p)
            layout.designs.append(design)
            layout.placements.extend(posed)
            layout.structure_of.extend([index] * len(posed))
        return layout

    def _pose(
        self, design: Design, yaw_rad: float, centre_xy_m: np.ndarray, first_id: int
    ) -> list[Placement]:
        """The design's blocks in the world (ids from ``first_id``), lifted for the drop."""
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        out = []
        for k, b in enumerate(design.blocks):
            cls = get_class(b.block_type[0])
            rest = next(r for r in cls.resting if r.name == b.block_type[1])
            xy = centre_xy_m + np.array([c * b.x_m - s * b.y_m, s * b.x_m + c * b.y_m])
            z = b.bottom_z_m + self.config.drop_gap_m * (b.level + 1)
            yaw = yaw_rad + b.quarter_turns * math.pi / 2
            pose = rested_pose(cls, rest, yaw, np.array([xy[0], xy[1], z]))
            supports = tuple(first_id + i for i in b.supports)
            out.append(Placement(first_id + k, cls, rest, pose, b.level, supports))
        return out

    # -- physics ---------------------------------------------------------------------------
    def _check_in_sim(self, layout: _Layout, seed: int, attempt: int):
        placements = layout.placements
        objects = tuple(ObjectSpec(p.object_id, p.cls.name, p.pose) for p in placements)
        outcome = certify_in_sim(self.world, objects, self.config.physics)
        if isinstance(outcome, str):
            return outcome
        deps, levels = outcome.dependencies, outcome.levels
        ids = [p.object_id for p in placements]
        num_levels = max(d.num_levels for d in layout.designs)
        if 1 + max(levels.values()) != num_levels:
            return "level_mismatch"
        intended = tuple(sorted((p.object_id, s) for p in placements for s in p.supports))
        if tuple(sorted(deps)) != intended:
            return "dependency_mismatch"
        meta = {
            "generator": COMPACT_VERSION,
            "family": "compact",
            "kind": layout.designs[0].kind,
            "kinds": [d.kind for d in layout.designs],
            "structures": list(layout.structure_of),
            "seed": int(seed),
            "attempt": attempt,
            "num_levels": num_levels,
            "levels": [levels[i] for i in ids],
            "placed_levels": [p.level for p in placements],
            "orientations": [p.resting.name for p in placements],
            "bridges": bridge_ids(ids, deps),
        }
        trials = self.config.robust_trials
        if trials > 0:
            meta["robust_trials"] = trials
        scene = as_stored(SceneSpec(outcome.objects, tuple(deps), meta))
        if trials > 0:
            report = robust_stability(
                scene, trials=trials, seed=(seed, attempt), stop_at_first_failure=True
            )
            if not report.passed:
                return "not_robust"
        return scene, intended, outcome.max_motion_m


# -- families -----------------------------------------------------------------------------------
class SceneGenerator(Protocol):
    """What dataset generation needs of a generator (both families and the mix provide it)."""

    world: World

    def generate(self, seed: int) -> GenerationResult: ...

    def close(self) -> None: ...


class MixedGenerator(WorldUser):
    """Algorithm 1 and the compact family, chosen per seed by a seeded draw (a share
    ``compact_share`` of the seeds is compact). Both share one world. Algorithm 1's scenes are
    its own, with ``meta["family"] = "algorithm1"`` added."""

    def __init__(
        self,
        algorithm1: GeneratorConfig,
        compact: CompactConfig,
        compact_share: float = 0.5,
        world: World | None = None,
    ):
        super().__init__(world)
        self.compact_share = compact_share
        self._algorithm1 = StructureGenerator(algorithm1, self.world)
        self._compact = CompactGenerator(compact, self.world)

    @property
    def config(self) -> tuple[GeneratorConfig, CompactConfig, float]:
        """Both families' settings and the compact share (what decides its scenes)."""
        return (self._algorithm1.config, self._compact.config, self.compact_share)

    def family_of(self, seed: int) -> str:
        """The family that generates ``seed``."""
        draw = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_MIX_STREAM,)))
        return "compact" if draw.random() < self.compact_share else "algorithm1"

    def generate(self, seed: int) -> GenerationResult:
        if self.family_of(seed) == "compact":
            return self._compact.generate(seed)
        result = self._algorithm1.generate(seed)
        scene = replace(result.scene, meta={**result.scene.meta, "family": "algorithm1"})
        return replace(result, scene=scene)


def check_family(family: str, objects: tuple[int, int], levels: tuple[int, int]) -> None:
    """Raise ``ValueError`` where :func:`make_generator` would refuse these arguments (an
    unknown family, ranges the family cannot build); builds no world."""
    if family not in FAMILIES:
        raise ValueError(f"unknown generator family {family!r}; use one of {', '.join(FAMILIES)}")
    if family in ("algorithm1", "mixed"):
        GeneratorConfig(objects=objects, levels=levels)
    if family in ("compact", "mixed"):
        CompactConfig(objects=objects, levels=levels)


def make_generator(
    family: str,
    objects: tuple[int, int] = (8, 10),
    levels: tuple[int, int] = (3, 3),
    world: World | None = None,
) -> SceneGenerator:
    """A generator of ``family`` (one of :data:`FAMILIES`) for these object and level ranges.
    Raises ``ValueError`` for an unknown family or ranges the family cannot build."""
    check_family(family, objects, levels)
    if family == "algorithm1":
        return StructureGenerator(GeneratorConfig(objects=objects, levels=levels), world)
    if family == "compact":
        return CompactGenerator(CompactConfig(objects=objects, levels=levels), world)
    return MixedGenerator(
        GeneratorConfig(objects=objects, levels=levels),
        CompactConfig(objects=objects, levels=levels),
        world=world,
    )
