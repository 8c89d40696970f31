"""Robust stability (issue 20): does a structure still stand when a robot builds it imperfectly?

``check_stability`` certifies one exact pose at one friction. A robot places every block with a
small error, on wood whose friction is not known exactly. :func:`robust_stability` rebuilds a
scene several times, each *trial* a fresh world in which

* every block is **placed bottom-up in dependency order**, as a robot would build it, each one
  released onto what already stands there, allowed to come to rest, and only then the next;
* every block's **placement is off** by an independent error: x and y uniform in
  ±``position_noise_m``, roll, pitch and yaw each uniform in ±``angle_noise_rad``, and released
  from a height uniform in [0, ``position_noise_m``] above its supports (see :func:`_seat`);
* the **lateral friction** of every block and of the table is drawn uniformly from
  ``friction_range``.

A trial passes when, after the last block and a hold, no block has moved more than the
tolerances from the pose where it came to rest after its own release, no block came to rest
further than them from where it was released (it slid or toppled), and the contact dependency
graph is the scene's. The scene passes when every trial passes.

**The perturbation model.** x, y and the three angles are perturbed freely; z is not: a
perturbed block is moved along z (and, only if it would cut into a neighbour, out along the
contact normal) until its lowest point is a drawn gap of 0–1 mm above its supports, then
released. That is what a robot's error does: its lateral and angular errors put a block
off-centre and tilted, while its vertical error cannot push a block into the support (the
block stops on contact) and can only make it drop from up to 1 mm higher. Adding a free z error
instead would start blocks interpenetrating, and the solver's depenetration kick, not the
placement, would decide the outcome. Uniform rather than Gaussian errors: "off by ±1 mm" is a
bound, and uniform draws put as much weight at the bound as at the centre.

**Friction.** ``friction_range`` is the range of PyBullet's per-body lateral friction parameter,
the value the rest of the project calls "friction 0.5" (:data:`scl.sim.world.LATERAL_FRICTION`),
so the nominal world sits in the middle of the range. Bullet multiplies the two bodies'
parameters at a contact (measured: a cube sliding on the table, 0.5 on both, decelerates at
0.26 g): the nominal contact coefficient is 0.25 and the range gives 0.16–0.36.
``friction_model="contact"`` instead makes each contact's coefficient the geometric mean of
two draws from the range (each body gets the square root of its draw).

**Contact model.** Trials run in the executor's contact model, not the data engine's: friction
anchors and 0.5 mm rolling resistance on round blocks (:class:`~scl.sim.world.World`). The
question is whether the robot can build the structure, and without rolling resistance a lying
cylinder rolls away by itself, a solver artefact that would fail every scene holding one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import pybullet as p

from scl.core.geometry import Pose, quat_conjugate, quat_multiply, rotation_angle
from scl.core.scene import SceneSpec
from scl.objects.symmetry import SYMMETRIES
from scl.sim.physics_checks import support_graph, topological_levels
from scl.sim.world import World

ROBUST_POSITION_TOL_M = 0.005
ROBUST_ROTATION_TOL_RAD = 0.05
"""A trial fails when a block moves more than 5 mm or 0.05 rad (2.9°). Large enough for what a
correct placement does with the 1 mm / 0.5° errors: a drop of at most 1 mm, a block tilted by
0.5° falling flat (≤ 0.015 rad in all), a bridge re-seating on its contact edges; far below what
a slide or a topple does (centimetres, tenths of a radian). Small enough that a passing block
stays within the contract's in-place thresholds (10 mm, orientation distance 0.03 ≈ 0.085 rad)
even with its placement error added (≤ 1.4 mm + 5 mm, ≤ 0.015 + 0.05 rad)."""
EXECUTOR_ROLLING_RESISTANCE_M = 0.0005
"""Rolling resistance lever arm of the executor's world (``ExecutorConfig``; wood on wood)."""
REST_LINEAR_SPEED_M_S = 0.005
REST_ANGULAR_SPEED_RAD_S = 0.05
REST_CHECKS = 4
"""A just-released block has come to rest when every placed block is slower than this at
``REST_CHECKS`` checks in a row (0.1 s): a rocking block is still for an instant at the end of
each swing, and one slow check would take that tilted instant for its rest pose."""
SUPPORT_QUERY_M = 0.01
"""Supports further than this below a perturbed block are not looked for (it simply drops)."""
SEAT_TOLERANCE_M = 2e-5
SEAT_ITERATIONS = 8

FrictionModel = Literal["parameter", "contact"]


@dataclass(frozen=True)
class TrialTiming:
    """Simulated durations of one trial (s)."""

    settle_min_s: float = 0.1
    """Every released block is watched at least this long before the next is placed …"""
    settle_max_s: float = 0.5
    """… and at most this long (still moving then: the hold will tell)."""
    hold_s: float = 1.0
    """After the last block, the whole structure is watched this long (as ``check_stability``)."""
    check_every_s: float = 0.025


@dataclass(frozen=True)
class RobustTrial:
    """One perturbed build of a scene.

    ``max_displacement_m``/``max_rotation_rad``: the largest motion of any block away from the
    pose where it came to rest (checked while later blocks are placed and during the hold);
    ``seat_displacement_m``/``seat_rotation_rad``: the largest distance of a block's rest pose
    from its (perturbed) release pose, judged by the same tolerances once it has come to rest;
    ``seat_peak_rotation_rad``: the largest swing on the way (reported, not judged: Bullet's
    contact manifold forms over a few steps, so a block landing flat from 1 mm rocks by up to
    ~0.03 rad and comes back). A failing trial stops at the failure, so its figures are those
    at that moment. ``first_mover``: the block that first
    exceeded a tolerance (``None`` when none did, also when only the graph changed), and
    ``phase`` when: ``"release of <id>"`` or ``"hold"``."""

    index: int
    passed: bool
    reason: str
    max_displacement_m: float
    max_rotation_rad: float
    seat_displacement_m: float
    seat_rotation_rad: float
    seat_peak_rotation_rad: float = 0.0
    first_mover: int | None = None
    phase: str = ""
    table_friction: float = 0.0
    dependencies: tuple[tuple[int, int], ...] = ()


@dataclass(frozen=True)
class RobustStabilityReport:
    """Outcome of :func:`robust_stability`: passed ⇔ every trial passed."""

    passed: bool
    trials: tuple[RobustTrial, ...]
    reference_dependencies: tuple[tuple[int, int], ...]
    position_tol_m: float
    rotation_tol_rad: float

    @property
    def passed_trials(self) -> int:
        return sum(t.passed for t in self.trials)

    @property
    def worst_displacement_m(self) -> float:
        return max((t.max_displacement_m for t in self.trials), default=0.0)

    @property
    def worst_rotation_rad(self) -> float:
        return max((t.max_rotation_rad for t in self.trials), default=0.0)

    @property
    def first_failure(self) -> RobustTrial | None:
        return next((t for t in self.trials if not t.passed), None)


@dataclass(frozen=True)
class _Draw:
    """The random part of one trial, drawn before any physics (so it depends on the seed only)."""

    poses: dict[int, Pose]
    release_gaps_m: dict[int, float]
    frictions: dict[int, float]
    table_friction: float


@dataclass
class _Watch:
    """Running maxima of a trial and its first failure."""

    position_tol_m: float
    rotation_tol_rad: float
    max_displacement_m: float = 0.0
    max_rotation_rad: float = 0.0
    seat_displacement_m: float = 0.0
    seat_rotation_rad: float = 0.0
    seat_peak_rotation_rad: float = 0.0
    axisymmetric: frozenset[int] = frozenset()
    """Blocks whose spin about their own axis does not count (cylinders)."""
    failed_object: int | None = None
    phase: str = ""

    def _motion(self, object_id: int, a: Pose, b: Pose) -> tuple[float, float]:
        return _motion(a, b, object_id in self.axisymmetric)

    def _ratio(self, dp: float, dq: float) -> float:
        return max(dp / self.position_tol_m, dq / self.rotation_tol_rad)

    def _fail(self, object_id: int, phase: str) -> bool:
        self.failed_object, self.phase = object_id, phase
        return True

    def rested(
        self,
        rest: dict[int, Pose],
        now: dict[int, Pose],
        phase: str,
        releasing: tuple[int, Pose] | None = None,
    ) -> bool:
        """Measure every block that has come to rest against its rest pose. True when one went
        too far. The first mover is the block furthest out relative to the tolerances, the
        block being released included (a bridge that slips off drags its support with it)."""
        worst_ratio, worst_id = 0.0, -1
        for oid, ref in rest.items():
            dp, dq = self._motion(oid, ref, now[oid])
            self.max_displacement_m = max(self.max_displacement_m, dp)
            self.max_rotation_rad = max(self.max_rotation_rad, dq)
            if self._ratio(dp, dq) > worst_ratio:
                worst_ratio, worst_id = self._ratio(dp, dq), oid
        if worst_ratio <= 1.0:
            return False
        if releasing is not None:
            oid, released = releasing
            if self._ratio(*self._motion(oid, released, now[oid])) > worst_ratio:
                worst_id = oid
        return self._fail(worst_id, phase)

    def rocking(self, object_id: int, released: Pose, now: Pose) -> None:
        """Record how far a block being released swings on its way to rest (reported only)."""
        swing = self._motion(object_id, released, now)[1]
        self.seat_peak_rotation_rad = max(self.seat_peak_rotation_rad, swing)

    def seated(self, object_id: int, released: Pose, now: Pose, phase: str) -> bool:
        """Judge a released block where it came to rest. True when it ended too far from where
        it was released (it slid or toppled)."""
        dp, dq = self._motion(object_id, released, now)
        self.seat_displacement_m = max(self.seat_displacement_m, dp)
        self.seat_rotation_rad = max(self.seat_rotation_rad, dq)
        return self._ratio(dp, dq) > 1.0 and self._fail(object_id, phase)


def _motion(a: Pose, b: Pose, axisymmetric: bool = False) -> tuple[float, float]:
    """(distance m, rotation angle rad) between two poses of one block; for an axisymmetric
    block (the cylinder) a spin about its own axis is no rotation."""
    dp = float(np.linalg.norm(a.position_array - b.position_array))
    q_rel = quat_multiply(quat_conjugate(a.orientation_array), b.orientation)
    if axisymmetric:
        x, y, z, w = q_rel
        return dp, 2.0 * math.acos(min(1.0, max(math.hypot(z, w), math.hypot(x, y))))
    return dp, float(rotation_angle(q_rel))


def _rotation(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """World-frame rotation Rz(yaw) · Ry(pitch) · Rx(roll)."""
    return np.asarray(
        p.getMatrixFromQuaternion(p.getQuaternionFromEuler([roll_rad, pitch_rad, yaw_rad]))
    ).reshape(3, 3)


def _perturbed(pose: Pose, rng: np.random.Generator, position_m: float, angle_rad: float) -> Pose:
    """``pose`` shifted in x, y and rotated about its own origin by small world-frame angles."""
    dx, dy = rng.uniform(-position_m, position_m, size=2)
    angles = rng.uniform(-angle_rad, angle_rad, size=3)
    T = pose.as_matrix()
    T[:3, :3] = _rotation(*angles) @ T[:3, :3]
    T[:2, 3] += (dx, dy)
    return Pose.from_matrix(T)


def _draw(
    scene: SceneSpec,
    rng: np.random.Generator,
    position_noise_m: float,
    angle_noise_rad: float,
    friction_range: tuple[float, float],
    friction_model: FrictionModel,
) -> _Draw:
    lo, hi = friction_range
    transform = math.sqrt if friction_model == "contact" else float
    table = transform(float(rng.uniform(lo, hi)))
    frictions = {o.id: transform(float(rng.uniform(lo, hi))) for o in scene.objects}
    poses = {
        o.id: _perturbed(o.pose, rng, position_noise_m, angle_noise_rad) for o in scene.objects
    }
    gaps = {o.id: float(rng.uniform(0.0, position_noise_m)) for o in scene.objects}
    return _Draw(poses, gaps, frictions, table)


def _set_friction(world: World, body_id: int, friction: float) -> None:
    p.changeDynamics(body_id, -1, lateralFriction=friction, physicsClientId=world.client_id)


def _closest(world: World, body: int, other: int, within_m: float) -> list:
    return p.getClosestPoints(body, other, within_m, physicsClientId=world.client_id)


def _seat(world: World, oid: int, supports: Sequence[int], gap_m: float) -> None:
    """Move a just-spawned block so that it starts where a robot would release it: its lowest
    point ``gap_m`` above its nearest support (the table for a level-0 block), and out of any
    other block it would cut into (along that contact's normal)."""
    body = world.objects[oid].body_id
    support_bodies = [world.objects[s].body_id for s in supports] or [world.table_id]
    others = [o.body_id for i, o in world.objects.items() if i != oid and i not in supports]
    if supports:
        others.append(world.table_id)
    pose = world.pose(oid)
    for _ in range(SEAT_ITERATIONS):
        shift = np.zeros(3)
        for other in others:
            for c in _closest(world, body, other, 0.0):
                if c[8] < -SEAT_TOLERANCE_M:
                    shift += (SEAT_TOLERANCE_M - c[8]) * np.asarray(c[7])
        below = [c[8] for s in support_bodies for c in _closest(world, body, s, SUPPORT_QUERY_M)]
        if below and abs(min(below) - gap_m) > SEAT_TOLERANCE_M:
            shift[2] += gap_m - min(below)
        if not shift.any():
            return
        pose = Pose.from_arrays(pose.position_array + shift, pose.orientation)
        world.set_pose(oid, pose)


def _watch_until(
    world: World,
    watch: _Watch,
    rest: dict[int, Pose],
    *,
    releasing: tuple[int, Pose] | None,
    phase: str,
    min_s: float,
    max_s: float,
    check_every_s: float,
) -> bool:
    """Step the world for ``min_s`` … ``max_s`` (stopping early, after ``min_s``, once every block
    has been at rest for ``REST_CHECKS`` checks), checking the blocks at ``rest`` every
    ``check_every_s`` and, at the end, the block being released (``releasing``: its id and
    release pose). True when a block failed."""
    per_check = max(1, round(check_every_s / world.time_step_s))
    min_steps, max_steps = round(min_s / world.time_step_s), round(max_s / world.time_step_s)
    done = still = 0
    while done < max_steps:
        n = min(per_check, max_steps - done)
        world.step(n)
        done += n
        now = world.poses()
        if releasing is not None:
            watch.rocking(releasing[0], releasing[1], now[releasing[0]])
        if watch.rested(rest, now, phase, releasing):
            return True
        still = still + 1 if _at_rest(world) else 0
        if done >= min_steps and still >= REST_CHECKS:
            break
    if releasing is None:
        return False
    oid, released = releasing
    return watch.seated(oid, released, world.pose(oid), phase)


def _at_rest(world: World) -> bool:
    return all(
        v < REST_LINEAR_SPEED_M_S and w < REST_ANGULAR_SPEED_RAD_S
        for v, w in world.speeds().values()
    )


def build_order(ids: Sequence[int], dependencies: Sequence[tuple[int, int]]) -> list[int]:
    """The order a robot builds a structure in: by level (table first), then by id."""
    levels = topological_levels(list(ids), list(dependencies))
    return sorted(ids, key=lambda i: (levels[i], i))


def _run_trial(
    world: World,
    scene: SceneSpec,
    reference: tuple[tuple[int, int], ...],
    draw: _Draw,
    index: int,
    watch: _Watch,
    timing: TrialTiming,
) -> RobustTrial:
    world.reset()
    _set_friction(world, world.table_id, draw.table_friction)
    supports: dict[int, list[int]] = {i: [] for i in scene.ids}
    for a, b in reference:
        supports[a].append(b)
    rest: dict[int, Pose] = {}
    failed = False
    for oid in build_order(scene.ids, reference):
        spawned = world.spawn_object(replace(scene.object(oid), pose=draw.poses[oid]))
        _set_friction(world, spawned.body_id, draw.frictions[oid])
        _seat(world, oid, supports[oid], draw.release_gaps_m[oid])
        failed = _watch_until(
            world,
            watch,
            rest,
            releasing=(oid, world.pose(oid)),
            phase=f"release of {oid}",
            min_s=timing.settle_min_s,
            max_s=timing.settle_max_s,
            check_every_s=timing.check_every_s,
        )
        if failed:
            break
        rest[oid] = world.pose(oid)
    if not failed:
        failed = _watch_until(
            world,
            watch,
            rest,
            releasing=None,
            phase="hold",
            min_s=timing.hold_s,
            max_s=timing.hold_s,
            check_every_s=timing.check_every_s,
        )
    deps: tuple[tuple[int, int], ...] = ()
    reason = "moved" if failed else ""
    if not failed:
        deps = tuple(sorted(support_graph(world)))
        if set(deps) != set(reference):
            reason = "dependencies changed"
    return RobustTrial(
        index=index,
        passed=not reason,
        reason=reason,
        max_displacement_m=watch.max_displacement_m,
        max_rotation_rad=watch.max_rotation_rad,
        seat_displacement_m=watch.seat_displacement_m,
        seat_rotation_rad=watch.seat_rotation_rad,
        seat_peak_rotation_rad=watch.seat_peak_rotation_rad,
        first_mover=watch.failed_object,
        phase=watch.phase,
        table_friction=draw.table_friction,
        dependencies=deps,
    )


def _reference_dependencies(world: World, scene: SceneSpec) -> tuple[tuple[int, int], ...]:
    """The scene's dependencies, or (a scene without any) those its exact poses make."""
    if scene.dependencies:
        return tuple(sorted(scene.dependencies))
    world.reset()
    world.spawn_scene(scene)
    return tuple(sorted(support_graph(world)))


def robust_stability(
    scene: SceneSpec,
    *,
    trials: int,
    seed: int | Sequence[int],
    position_noise_m: float = 0.001,
    angle_noise_rad: float = math.radians(0.5),
    friction_range: tuple[float, float] = (0.4, 0.6),
    friction_model: FrictionModel = "parameter",
    position_tol_m: float = ROBUST_POSITION_TOL_M,
    rotation_tol_rad: float = ROBUST_ROTATION_TOL_RAD,
    timing: TrialTiming | None = None,
    stop_at_first_failure: bool = False,
    world: World | None = None,
) -> RobustStabilityReport:
    """Rebuild ``scene`` ``trials`` times with perturbed placements and frictions (the module
    doc gives the model); it passes when every trial does.

    ``scene``'s poses are the nominal placements (a generator's settled rest poses); its
    dependencies give the build order and the graph every trial must reproduce (a scene without
    any gets those of its exact poses). ``seed`` (an int or a tuple of ints) fixes every draw:
    trial k is the same whatever ``trials`` is. ``world``: a world to reuse (it is reset; it
    should have the executor's contact model, as the default one does); by default one is made
    and closed. ``stop_at_first_failure`` skips the remaining trials once one fails (an
    acceptance test needs no more)."""
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    lo, hi = friction_range
    if not 0.0 < lo <= hi:
        raise ValueError(f"friction range must satisfy 0 < low <= high, got {friction_range}")
    timing = timing or TrialTiming()
    own = world is None
    if world is None:
        world = World(friction_anchors=True, rolling_resistance_m=EXECUTOR_ROLLING_RESISTANCE_M)
    try:
        reference = _reference_dependencies(world, scene)
        axisymmetric = frozenset(o.id for o in scene.objects if SYMMETRIES[o.shape].continuous_z)
        children = np.random.SeedSequence(seed).spawn(trials)
        results = []
        for k, child in enumerate(children):
            rng = np.random.default_rng(child)
            draw = _draw(
                scene, rng, position_noise_m, angle_noise_rad, friction_range, friction_model
            )
            watch = _Watch(position_tol_m, rotation_tol_rad, axisymmetric=axisymmetric)
            results.append(_run_trial(world, scene, reference, draw, k, watch, timing))
            if stop_at_first_failure and not results[-1].passed:
                break
    finally:
        if own:
            world.close()
    return RobustStabilityReport(
        passed=all(t.passed for t in results) and len(results) == trials,
        trials=tuple(results),
        reference_dependencies=reference,
        position_tol_m=position_tol_m,
        rotation_tol_rad=rotation_tol_rad,
    )
