r"""The paper's baseline planners, on the same perceived objects and correspondences as ``scl``.

They differ from the learned method only in how the order of the pick-and-place steps is chosen
(Experiments, "Baselines", of the paper):

* ``classical-iterative`` (:func:`classical_order`, ``mode="iterative"``): go through the
  objects not yet placed in the initial scene's order; for each, check with rays at its target
  location whether it would stand there (:func:`scl.planning.support.stands`); if not, go on to
  the next; if so, place it and start again from the first object not yet placed.
* ``classical-random`` (``mode="random"``): pick an object not yet placed at random (seeded);
  if the check fails, take it out of the selection pool and pick again; if it passes, place it
  and reset the pool to every object not yet placed.
* ``mlp`` (:class:`MLPSelector`): the trained selection network picks the next object from the
  node features of the current scene and of the target scene (:mod:`scl.models.mlp_baseline`),
  step after step.

How steps are counted. Both classical planners get a budget of :math:`2N` *planning steps*
(:math:`N` the objects they can plan); each stability check is one step, passed or failed
(``plan.extra["attempts"]``). A failed check moves nothing: the check is made on the robot's
belief of the target location before any pick, so the robot executes only the checks that pass
(one pick-and-place each). A planner stops when every object is placed, when the budget is spent,
or when a whole round of checks fails on an unchanged belief (no later check can pass then).
``plan.extra["planning_steps"]`` is the paper's step count; the contract's steps per object
(pick-and-place actions executed) is measured by the executor as for every planner.

The plans are made before the first motion, open loop, as the paper's planners make them: after
a place the robot believes the block is where it put it (its estimated target pose); nothing is
observed again while planning. The classical and MLP plans have one step per level (the order is
all they know); the classical plans record the supports their ray checks found as dependencies,
the MLP plan none. Nothing here reads a scene file or the ground-truth graph.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scl.core.geometry import Pose
from scl.planning.features import object_centroid
from scl.planning.plan import Plan, PlanFormatError, PlanStep
from scl.planning.support import TABLE, BlockBelief, RayConfig, stands, support_rays

__all__ = [
    "CLASSICAL_MODES",
    "Attempt",
    "ClassicalOrder",
    "MLPSelector",
    "classical_order",
    "classical_plan",
    "mlp_plan",
    "sequence_plan",
]

CLASSICAL_MODES = ("iterative", "random")
BUDGET_PER_OBJECT = 2
"""The classical planners' budget: 2 planning steps per object (the paper's 2N)."""


@dataclass(frozen=True)
class Attempt:
    """One planning step of a classical planner: the object checked and the check's verdict."""

    target_object: int
    stands: bool


@dataclass(frozen=True)
class ClassicalOrder:
    """What a classical planner decided.

    Attributes:
        order: Target ids in the order they are to be placed.
        attempts: Every check, in order (each one planning step).
        budget: Planning steps allowed.
        stopped: ``"done"`` (all placed), ``"budget"`` (steps spent) or ``"stuck"`` (a whole
            round of checks failed).
    """

    order: tuple[int, ...]
    attempts: tuple[Attempt, ...]
    budget: int
    stopped: str


def classical_order(
    candidates: Sequence[int],
    can_place: Callable[[int, frozenset[int]], bool],
    mode: str,
    budget: int,
    rng: np.random.Generator | None = None,
) -> ClassicalOrder:
    """The order a classical planner places ``candidates`` in (see the module docstring).

    Args:
        candidates: The objects, in the initial scene's order (the iteration order).
        can_place: ``(object, placed objects) -> bool``: the stability check.
        mode: ``"iterative"`` or ``"random"``.
        budget: Planning steps (checks) allowed.
        rng: The random planner's generator (required for ``"random"``).
    """
    if mode not in CLASSICAL_MODES:
        raise ValueError(f"mode must be one of {CLASSICAL_MODES}, got {mode!r}")
    if mode == "random" and rng is None:
        raise ValueError("the random planner needs a seeded generator")
    placed: list[int] = []
    attempts: list[Attempt] = []

    def check(oid: int) -> bool:
        ok = bool(can_place(oid, frozenset(placed)))
        attempts.append(Attempt(int(oid), ok))
        if ok:
            placed.append(oid)
        return ok

    stopped = "done"
    while len(placed) < len(candidates):
        if len(attempts) >= budget:
            stopped = "budget"
            break
        left = [c for c in candidates if c not in placed]
        found = False
        if mode == "iterative":
            for oid in left:
                if len(attempts) >= budget:
                    break
                if check(oid):
                    found = True
                    break
        else:
            assert rng is not None
            pool = list(left)
            while pool and len(attempts) < budget:
                oid = pool.pop(int(rng.integers(len(pool))))
                if check(oid):
                    found = True
                    break
        if not found:
            stopped = "budget" if len(attempts) >= budget else "stuck"
            break
    return ClassicalOrder(tuple(placed), tuple(attempts), budget, stopped)


def sequence_plan(
    planner: str,
    order: Sequence[int],
    target_poses: Mapping[int, Pose],
    initial_poses: Mapping[int, Pose],
    correspondence: Mapping[int, int],
    shapes: Mapping[int, str],
    dependencies: Sequence[tuple[int, int]] = (),
    extra: Mapping[str, Any] | None = None,
) -> Plan:
    """A plan that places ``order`` one after another: step k on level k (an order and no
    graph). ``dependencies``: pairs ``(a, b)`` of target ids the planner found (a rests on b)."""
    steps = []
    seen: set[int] = set()
    for k, tid in enumerate(order):
        iid = int(correspondence[tid])
        if iid in seen:
            raise PlanFormatError(f"<plan>: initial object {iid} is moved twice")
        seen.add(iid)
        steps.append(
            PlanStep(
                step=k,
                level=k,
                target_object=int(tid),
                initial_object=iid,
                pick_pose=initial_poses[iid],
                place_pose=target_poses[tid],
                component=0,
                shape=shapes[tid],
            )
        )
    kept = set(order)
    deps = tuple(sorted((a, b) for a, b in dependencies if a in kept and b in kept))
    return Plan(planner, tuple(steps), deps, {}, dict(extra or {}))


def classical_plan(
    mode: str,
    blocks: Mapping[int, BlockBelief],
    initial_poses: Mapping[int, Pose],
    correspondence: Mapping[int, int],
    shapes: Mapping[int, str],
    seed: int,
    config: RayConfig | None = None,
) -> Plan:
    """The plan of ``classical-<mode>``: ``blocks`` are the target objects at their estimated
    target poses (target id → belief); the candidates are the target objects with an initial
    partner, in the order of their partners' initial ids."""
    cfg = config or RayConfig()
    candidates = sorted((t for t in blocks if t in correspondence), key=lambda t: correspondence[t])
    budget = BUDGET_PER_OBJECT * len(candidates)

    def can_place(oid: int, placed: frozenset[int]) -> bool:
        return stands(oid, blocks, placed, cfg)

    rng = np.random.default_rng(seed) if mode == "random" else None
    decided = classical_order(candidates, can_place, mode, budget, rng)
    deps = []
    for k, oid in enumerate(decided.order):
        rays = support_rays(oid, blocks, set(decided.order[:k]), cfg)
        deps += [
            (oid, s)
            for s in sorted({s for s in rays.support if s is not None and s != TABLE})
            if rays.lines_on(s) >= cfg.min_lines
        ]
    extra = {
        "attempts": [[a.target_object, a.stands] for a in decided.attempts],
        "planning_steps": len(decided.attempts),
        "budget": decided.budget,
        "stopped": decided.stopped,
        "unplaced_targets": [t for t in candidates if t not in decided.order],
    }
    poses = {t: b.pose for t, b in blocks.items()}
    return sequence_plan(
        f"classical-{mode}",
        decided.order,
        poses,
        initial_poses,
        correspondence,
        shapes,
        deps,
        extra,
    )


@dataclass
class MLPSelector:
    """The trained selection network (``scl train mlp-baseline``) and its positional encoder."""

    model: torch.nn.Module
    metadata: Mapping[str, Any] | None = None

    @staticmethod
    def load(path: str | Path, device: str = "cpu") -> MLPSelector:
        from scl.models.io import load_metadata, load_model
        from scl.models.mlp_baseline import MLPSelectionBaseline

        model = load_model(path, device)
        if not isinstance(model, MLPSelectionBaseline):
            raise PlanFormatError(f"{path}: not an MLP selection baseline")
        return MLPSelector(model.eval(), load_metadata(path))

    @property
    def max_objects(self) -> int:
        return int(self.model.config.max_objects)

    @torch.no_grad()
    def order(
        self,
        current_centroids_m: np.ndarray,
        target_centroids_m: np.ndarray,
        embeddings: np.ndarray,
    ) -> list[int]:
        """Node indices in the order the network picks them. Before each pick, the current
        scene shows the placed objects at their target centroids and the others where they lie
        in the initial scene; the placed ones are masked out, so every object is picked once."""
        from scl.models.mlp_baseline import selection_slots
        from scl.models.posenc import PositionalEncoder

        encoder = PositionalEncoder()
        start = np.asarray(current_centroids_m, np.float64).reshape(-1, 3)
        target = np.asarray(target_centroids_m, np.float64).reshape(-1, 3)
        n = start.shape[0]
        if n > self.max_objects:
            raise PlanFormatError(
                f"the MLP baseline has {self.max_objects} object slots; {n} objects to plan"
            )
        tgt, mask = selection_slots(target, embeddings, encoder, self.max_objects)
        placed: list[int] = []
        self.model.eval()
        for _ in range(n):
            now = start.copy()
            now[placed] = target[placed]
            cur, _ = selection_slots(now, embeddings, encoder, self.max_objects)
            free = mask.clone()
            free[placed] = False
            logits = self.model(cur[None], tgt[None], free[None])
            placed.append(int(logits.argmax(1)))
        return placed


def mlp_plan(
    selector: MLPSelector,
    blocks: Mapping[int, BlockBelief],
    embeddings: Mapping[int, np.ndarray],
    initial_blocks: Mapping[int, BlockBelief],
    correspondence: Mapping[int, int],
    shapes: Mapping[int, str],
) -> Plan:
    """The ``mlp`` plan: the network orders the target objects with an initial partner
    (``blocks``: target id → belief at its target pose; ``initial_blocks``: initial id →
    belief in the initial scene; node features from the catalog mesh centroid at each pose and
    the target detection's embedding, as in training)."""
    tids = sorted(t for t in blocks if t in correspondence)
    target_c = np.array(
        [object_centroid(blocks[t].class_index, blocks[t].pose.as_matrix()) for t in tids]
    )
    current_c = np.array(
        [
            object_centroid(
                initial_blocks[correspondence[t]].class_index,
                initial_blocks[correspondence[t]].pose.as_matrix(),
            )
            for t in tids
        ]
    )
    emb = np.array([np.asarray(embeddings[t], np.float32) for t in tids], np.float32)
    picks = selector.order(
        current_c.reshape(-1, 3), target_c.reshape(-1, 3), emb.reshape(len(tids), -1)
    )
    order = [tids[k] for k in picks]
    initial_poses = {i: b.pose for i, b in initial_blocks.items()}
    poses = {t: b.pose for t, b in blocks.items()}
    extra = {"planning_steps": len(order)}
    return sequence_plan("mlp", order, poses, initial_poses, correspondence, shapes, (), extra)
