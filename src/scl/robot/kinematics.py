"""Closed-form inverse kinematics of the UR5e (pure numpy), and rotation/pose error helpers.

The UR wrist is not spherical, but its three parallel middle axes (shoulder, elbow, wrist 1)
still give a closed form with up to 8 solutions: 2 for the base angle (shoulder left/right),
2 for wrist 2 (wrist up/down), 2 for the elbow (up/down). Derivation, in the DH frames of
:mod:`scl.robot.ur5e_model` (``p``: flange position, ``z6``: flange z axis, base frame):

* ``p5 = p − d6·z6`` is the wrist-2/wrist-3 axis intersection. It lies ``d4`` off the arm
  plane along the shoulder axis ``z1 = (sin θ1, −cos θ1, 0)``, hence
  ``sin(θ1 − atan2(p5y, p5x)) = d4 / |p5xy|``.
* The flange is ``d4 + d6·cos θ5`` off that plane, hence ``cos θ5 = (p·z1 − d4) / d6``.
* ``z1`` seen from the flange frame is ``(cos θ6·sin θ5, −sin θ6·sin θ5, cos θ5)``, which fixes θ6
  (undefined when ``sin θ5 = 0``, the wrist singularity: there the seed's θ6 is kept).
* With θ1, θ5, θ6 known, ``T_1_4 = T_0_1⁻¹ · T_0_6 · (T_4_5 · T_5_6)⁻¹`` is a planar two-link
  problem for θ2, θ3 (law of cosines) and θ4 is the remaining in-plane angle.

Every candidate is checked by forward kinematics, so numerical edge cases never leak out.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np
from numpy.typing import ArrayLike, NDArray

from scl.robot.ur5e_model import (
    UR5E_SPEC,
    FloatArray,
    UR5eSpec,
    dh_transform,
    forward_kinematics,
)

_TWO_PI = 2.0 * math.pi
_SINGULAR_SIN = 1e-9
_ACOS_SLACK = 1e-9


def rotation_error_rad(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """Angle (rad) of ``R_aᵀ · R_b``; accurate for tiny angles too (atan2, not arccos)."""
    R = np.asarray(R_a, dtype=np.float64).T @ np.asarray(R_b, dtype=np.float64)
    sin_vec = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    cos_angle = 0.5 * (np.trace(R) - 1.0)
    return float(math.atan2(np.linalg.norm(sin_vec), cos_angle))


def pose_error(T_a: ArrayLike, T_b: ArrayLike) -> tuple[float, float]:
    """``(position error m, orientation error rad)`` between two 4×4 transforms."""
    T_a = np.asarray(T_a, dtype=np.float64)
    T_b = np.asarray(T_b, dtype=np.float64)
    return (
        float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])),
        rotation_error_rad(T_a[:3, :3], T_b[:3, :3]),
    )


def _safe_acos(x: float) -> float | None:
    if x > 1.0 + _ACOS_SLACK or x < -1.0 - _ACOS_SLACK:
        return None
    return math.acos(min(1.0, max(-1.0, x)))


def _safe_asin(x: float) -> float | None:
    if x > 1.0 + _ACOS_SLACK or x < -1.0 - _ACOS_SLACK:
        return None
    return math.asin(min(1.0, max(-1.0, x)))


def _wrap_pi(angle: float) -> float:
    """Angle mapped to (−π, π]."""
    wrapped = math.remainder(angle, _TWO_PI)
    return math.pi if wrapped == -math.pi else wrapped


def ik_candidates(
    T_base_flange: ArrayLike,
    spec: UR5eSpec = UR5E_SPEC,
    theta6_when_singular_rad: float = 0.0,
) -> list[FloatArray]:
    """All closed-form solutions (each angle in (−π, π]) for a flange pose, unverified.

    Up to 8 arrays of shape (6,); fewer when the pose is out of reach or on a boundary.
    """
    T = np.asarray(T_base_flange, dtype=np.float64)
    dh = spec.dh
    d4, d6 = dh[3].d_m, dh[5].d_m
    a2, a3 = dh[1].a_m, dh[2].a_m
    p6 = T[:3, 3]
    x6, y6, z6 = T[:3, 0], T[:3, 1], T[:3, 2]
    p5 = p6 - d6 * z6
    radius = math.hypot(p5[0], p5[1])
    if radius < 1e-12:
        return []
    phi = math.atan2(p5[1], p5[0])
    shoulder = _safe_asin(d4 / radius)
    if shoulder is None:
        return []
    solutions: list[FloatArray] = []
    for theta1 in (phi + shoulder, phi + math.pi - shoulder):
        s1, c1 = math.sin(theta1), math.cos(theta1)
        z1 = np.array([s1, -c1, 0.0])
        wrist = _safe_acos((float(p6 @ z1) - d4) / d6)
        if wrist is None:
            continue
        for theta5 in (wrist, -wrist):
            s5 = math.sin(theta5)
            if abs(s5) < _SINGULAR_SIN:
                theta6 = theta6_when_singular_rad
            else:
                theta6 = math.atan2(-float(z1 @ y6) / s5, float(z1 @ x6) / s5)
            T_4_6 = dh_transform(theta5, dh[4]) @ dh_transform(theta6, dh[5])
            T_1_4 = _rigid_inverse(dh_transform(theta1, dh[0])) @ T @ _rigid_inverse(T_4_6)
            px, py = T_1_4[0, 3], T_1_4[1, 3]
            elbow = _safe_acos((px * px + py * py - a2 * a2 - a3 * a3) / (2.0 * a2 * a3))
            if elbow is None:
                continue
            for theta3 in (elbow, -elbow):
                theta2 = math.atan2(py, px) - math.atan2(
                    a3 * math.sin(theta3), a2 + a3 * math.cos(theta3)
                )
                theta234 = math.atan2(T_1_4[1, 0], T_1_4[0, 0])
                theta4 = theta234 - theta2 - theta3
                solutions.append(
                    np.array(
                        [_wrap_pi(a) for a in (theta1, theta2, theta3, theta4, theta5, theta6)]
                    )
                )
    return solutions


def nearest_within_limits(
    q_rad: ArrayLike, seed_q_rad: ArrayLike, spec: UR5eSpec = UR5E_SPEC
) -> FloatArray | None:
    """Shift each angle by a multiple of 2π to lie within the joint limits and as close to the
    seed as possible; ``None`` when some joint has no equivalent angle within its limits."""
    q = np.asarray(q_rad, dtype=np.float64)
    seed = np.asarray(seed_q_rad, dtype=np.float64)
    base = seed + np.remainder(q - seed + math.pi, _TWO_PI) - math.pi
    shifted = base[None, :] + _TWO_PI * np.arange(-2.0, 3.0)[:, None]  # (5, 6)
    lower, upper = spec.lower_array - 1e-12, spec.upper_array + 1e-12
    inside = (shifted >= lower) & (shifted <= upper)
    if not np.all(inside.any(axis=0)):
        return None
    cost = np.where(inside, np.abs(shifted - seed), np.inf)
    out = shifted[np.argmin(cost, axis=0), np.arange(6)]
    return np.clip(out, spec.lower_array, spec.upper_array)


def _nearest_within_limits_all(
    q_rad: FloatArray, seed: FloatArray, spec: UR5eSpec
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """:func:`nearest_within_limits` for the rows of ``q_rad`` (K, 6) at once, elementwise the
    same arithmetic: the shifted rows and which rows have an equivalent within the limits."""
    base = seed + np.remainder(q_rad - seed + math.pi, _TWO_PI) - math.pi  # (K, 6)
    shifted = base[:, None, :] + _TWO_PI * np.arange(-2.0, 3.0)[None, :, None]  # (K, 5, 6)
    lower, upper = spec.lower_array - 1e-12, spec.upper_array + 1e-12
    inside = (shifted >= lower) & (shifted <= upper)
    valid = inside.any(axis=1).all(axis=1)
    cost = np.where(inside, np.abs(shifted - seed), np.inf)
    pick = np.argmin(cost, axis=1)  # (K, 6)
    out = np.take_along_axis(shifted, pick[:, None, :], axis=1)[:, 0, :]
    return np.clip(out, spec.lower_array, spec.upper_array), valid


def _rigid_inverse(T: FloatArray) -> FloatArray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def ik_solutions(
    T_base_flange: ArrayLike,
    seed_q_rad: ArrayLike,
    spec: UR5eSpec = UR5E_SPEC,
    *,
    max_position_error_m: float = 1e-6,
    max_orientation_error_rad: float = 1e-6,
    joint_weights: ArrayLike = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0),
    accept: Callable[[FloatArray], bool] | None = None,
) -> Iterator[FloatArray]:
    """The closed-form solutions (up to 8), nearest to ``seed_q_rad`` first (weighted Euclidean
    distance in joint space), that respect the joint limits, reproduce the pose by forward
    kinematics within the tolerances and, when given, satisfy ``accept`` (e.g. "elbow up")."""
    seed = np.asarray(seed_q_rad, dtype=np.float64).reshape(6)
    weights = np.asarray(joint_weights, dtype=np.float64)
    T = np.asarray(T_base_flange, dtype=np.float64)
    candidates = ik_candidates(T, spec, theta6_when_singular_rad=float(seed[5]))
    if not candidates:
        return
    shifted, valid = _nearest_within_limits_all(np.stack(candidates), seed, spec)
    ranked: list[tuple[float, FloatArray]] = [
        (float(np.sum(weights * (q - seed) ** 2)), q)
        for q, ok in zip(shifted, valid, strict=True)
        if ok
    ]
    ranked.sort(key=lambda item: item[0])
    for _, q in ranked:
        dp, dr = pose_error(forward_kinematics(q, spec), T)
        if (
            dp <= max_position_error_m
            and dr <= max_orientation_error_rad
            and (accept is None or accept(q))
        ):
            yield q


def solve_ik_analytic(
    T_base_flange: ArrayLike,
    seed_q_rad: ArrayLike,
    spec: UR5eSpec = UR5E_SPEC,
    **options,
) -> FloatArray | None:
    """The first of :func:`ik_solutions` (the nearest to the seed), ``None`` when there is
    none; ``options`` are those of :func:`ik_solutions`."""
    return next(ik_solutions(T_base_flange, seed_q_rad, spec, **options), None)
