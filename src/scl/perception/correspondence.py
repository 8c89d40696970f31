"""Initial ↔ target correspondence: which initial object goes where in the target.

Objects of one class are interchangeable, so for every class the target objects and the initial
objects are matched one-to-one by an optimal assignment (Hungarian algorithm,
:func:`scipy.optimize.linear_sum_assignment`) minimising the total

    cost(i, j) = θ_sym(initial j → target i) + position_weight · ‖p_target,i − p_initial,j‖

where θ_sym is the smallest rotation angle (rad) that turns initial object j into an orientation
indistinguishable from target object i (minimised over the class's symmetries, continuous for the
cylinder). The paper's goal is to avoid re-orienting objects with extra pick-and-place actions;
the small position term only breaks ties (e.g. between cubes, which always cost 0 rad) in favour
of shorter moves. Unlike choosing the best partner per target object in turn, the assignment
cannot give one initial object to two targets or leave a cheap pairing unused because an earlier
target took its partner.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from scl.core.geometry import (
    Pose,
    quat_conjugate,
    quat_from_axis_angle,
    quat_multiply,
    quat_to_matrix,
)
from scl.objects.catalog import RestingOrientation, get_class
from scl.objects.symmetry import (
    SYMMETRIES,
    canonicalize_orientation,
    symmetric_orientation_error,
)

POSITION_WEIGHT_RAD_PER_M = 0.05
"""Default tie-break weight: 20 cm of extra travel cost as much as 0.01 rad (0.6°) of turning."""


@dataclass(frozen=True)
class PosedObject:
    """What the matcher needs of a detected object: its class and estimated pose."""

    class_index: int
    pose: Pose


@dataclass(frozen=True)
class Correspondence:
    """Initial object ``initial_index`` goes to target object ``target_index``.

    ``rotation_rad``: symmetry-aware rotation angle between them; ``orientation_error_sym``: the
    contract's symmetry-aware orientation error between them (0 = no turning needed);
    ``place_pose``: the target pose written with the member of its symmetry class closest to the
    initial orientation (what the robot should place, turning as little as possible).
    """

    target_index: int
    initial_index: int
    class_index: int
    rotation_rad: float
    orientation_error_sym: float
    cost: float
    place_pose: Pose


@dataclass(frozen=True)
class Matching:
    """All correspondences, plus what stayed unmatched (class counts differed)."""

    pairs: tuple[Correspondence, ...]
    unmatched_target: tuple[int, ...]
    unmatched_initial: tuple[int, ...]

    def initial_for_target(self) -> dict[int, int]:
        return {c.target_index: c.initial_index for c in self.pairs}


def _nearest_rest(
    shape: str, q: NDArray[np.float64]
) -> tuple[np.ndarray, RestingOrientation, np.ndarray, float]:
    """``(c, rest, R, tilt)``: the member ``c`` of ``q``'s symmetry class (the finite part of
    the group) and the catalogued resting orientation ``rest`` closest to a pure yaw of it,
    ``R`` the rotation matrix of ``c · rest⁻¹`` and ``tilt`` (rad) its angle off the vertical."""
    best = (q, None, None, math.inf)
    candidates = quat_multiply(q[None, :], SYMMETRIES[shape].quaternions)
    for rest in get_class(shape).resting:
        q_rest_conj = quat_conjugate(rest.q_rest)
        for c in candidates:
            R = quat_to_matrix(quat_multiply(c, q_rest_conj))
            tilt = math.acos(min(1.0, max(-1.0, float(R[2, 2]))))
            if tilt < best[3] - 1e-9:
                best = (c, rest, R, tilt)
    return best


def resting_representative(shape: str, q: NDArray[np.float64] | Sequence[float]) -> np.ndarray:
    """The member of ``q``'s symmetry class that is closest to a pure yaw of one of the class's
    catalogued resting orientations — the form the generator writes poses in and the executor's
    grasp planning was built on (physically the same pose; only the object-frame label
    changes). The cylinder, whose group is continuous, is returned as it is."""
    q = np.asarray(q, dtype=np.float64)
    if SYMMETRIES[shape].continuous_z:
        return q
    best = _nearest_rest(shape, q)[0]
    return best if best[3] >= 0 else -best


MAX_REST_TILT_RAD = math.radians(15.0)
"""An estimate tilted by at most this much from a catalogued resting orientation is that
orientation (see :func:`untilted`)."""


def untilted(
    shape: str, q: NDArray[np.float64] | Sequence[float], max_tilt_rad: float = MAX_REST_TILT_RAD
) -> np.ndarray:
    """``q`` with its tilt removed: the pure yaw of the catalogued resting orientation nearest
    to it (over ``shape``'s symmetries), when that is at most ``max_tilt_rad`` away, else ``q``
    as it is. Every block of a structure rests in one of its catalogued orientations on the
    table or on flat tops, so a tilt of a few degrees is the estimate's (a block seen by few
    points), which the robot would place it with."""
    q = np.asarray(q, dtype=np.float64)
    _, rest, R, tilt = _nearest_rest(shape, q)
    if tilt > max_tilt_rad:
        return q
    yaw = math.atan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1])
    best = quat_multiply(quat_from_axis_angle([0.0, 0.0, 1.0], yaw), rest.q_rest)
    return best if best[3] >= 0 else -best


def resting_pose(class_index: int, pose: Pose) -> Pose:
    """``pose`` with its orientation labelled by :func:`resting_representative`."""
    shape = get_class(class_index).name
    return Pose.from_arrays(
        pose.position_array, resting_representative(shape, pose.orientation_array)
    )


def rotation_between(shape: str, q_from, q_to) -> tuple[float, float]:
    """``(angle rad, orientation error)`` of the smallest rotation from ``q_from`` to an
    orientation of ``shape`` that looks like ``q_to`` (up to symmetry)."""
    err = symmetric_orientation_error(shape, q_from, q_to)
    abs_dot = min(1.0, max(0.0, 1.0 - err * err))  # err = sqrt(1 - |q·q'|)
    return 2.0 * math.acos(abs_dot), err


def cost_matrix(
    target: Sequence[PosedObject],
    initial: Sequence[PosedObject],
    position_weight: float = POSITION_WEIGHT_RAD_PER_M,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(cost, angle, error)`` matrices (T × I); pairs of different classes cost ``inf``."""
    t, i = len(target), len(initial)
    cost = np.full((t, i), np.inf)
    angle = np.full((t, i), np.nan)
    error = np.full((t, i), np.nan)
    for a, tob in enumerate(target):
        shape = get_class(tob.class_index).name
        for b, iob in enumerate(initial):
            if iob.class_index != tob.class_index:
                continue
            ang, err = rotation_between(
                shape, iob.pose.orientation_array, tob.pose.orientation_array
            )
            dist = float(np.linalg.norm(tob.pose.position_array - iob.pose.position_array))
            angle[a, b], error[a, b] = ang, err
            cost[a, b] = ang + position_weight * dist
    return cost, angle, error


def match_objects(
    target: Sequence[PosedObject],
    initial: Sequence[PosedObject],
    position_weight: float = POSITION_WEIGHT_RAD_PER_M,
) -> Matching:
    """One-to-one, per-class optimal assignment (see the module docstring)."""
    cost, angle, error = cost_matrix(target, initial, position_weight)
    pairs: list[Correspondence] = []
    classes = sorted({o.class_index for o in target} | {o.class_index for o in initial})
    for c in classes:
        ti = np.array([k for k, o in enumerate(target) if o.class_index == c], dtype=np.intp)
        ii = np.array([k for k, o in enumerate(initial) if o.class_index == c], dtype=np.intp)
        if len(ti) == 0 or len(ii) == 0:
            continue
        rows, cols = linear_sum_assignment(cost[np.ix_(ti, ii)])
        shape = get_class(c).name
        for r, k in zip(rows, cols, strict=True):
            a, b = int(ti[r]), int(ii[k])
            q_place = canonicalize_orientation(
                shape, target[a].pose.orientation_array, initial[b].pose.orientation_array
            )
            pairs.append(
                Correspondence(
                    target_index=a,
                    initial_index=b,
                    class_index=c,
                    rotation_rad=float(angle[a, b]),
                    orientation_error_sym=float(error[a, b]),
                    cost=float(cost[a, b]),
                    place_pose=Pose.from_arrays(target[a].pose.position_array, q_place),
                )
            )
    pairs.sort(key=lambda p: p.target_index)
    matched_t = {p.target_index for p in pairs}
    matched_i = {p.initial_index for p in pairs}
    return Matching(
        tuple(pairs),
        tuple(k for k in range(len(target)) if k not in matched_t),
        tuple(k for k in range(len(initial)) if k not in matched_i),
    )


def greedy_match(
    target: Sequence[PosedObject],
    initial: Sequence[PosedObject],
    position_weight: float = POSITION_WEIGHT_RAD_PER_M,
) -> dict[int, int]:
    """The greedy baseline (each target in turn takes its cheapest free partner) — kept only
    to measure what the assignment buys; not used by the pipeline."""
    cost, _, _ = cost_matrix(target, initial, position_weight)
    taken: set[int] = set()
    out: dict[int, int] = {}
    for a in range(len(target)):
        order = [b for b in np.argsort(cost[a]) if np.isfinite(cost[a, b]) and b not in taken]
        if order:
            out[a] = int(order[0])
            taken.add(int(order[0]))
    return out
