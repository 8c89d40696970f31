"""Rotational symmetries of the catalog shapes and the symmetry-aware orientation error.

A symmetry is a proper rotation ``S`` of the object frame that maps the shape onto itself, so an
object at orientation ``R`` looks identical at ``R·S``. Each class has a finite group, and the
cylinder in addition a continuous rotation about its z axis.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from scl.core.geometry import (
    distance_from_abs_dot,
    matrix_to_quat,
    quat_conjugate,
    quat_from_axis_angle,
    quat_multiply,
)


@dataclass(frozen=True)
class SymmetryGroup:
    """``quaternions`` (K, 4) of the finite group; ``continuous_z``: free rotation about z."""

    quaternions: NDArray[np.float64]
    continuous_z: bool = False

    def __len__(self) -> int:
        return len(self.quaternions)


def _group(*rotations: tuple[tuple[float, float, float], float]) -> NDArray[np.float64]:
    qs = [np.array([0.0, 0.0, 0.0, 1.0])]
    qs += [quat_from_axis_angle(axis, angle) for axis, angle in rotations]
    return np.asarray(qs)


def _cube_group() -> NDArray[np.float64]:
    """The 24 rotations of the cube: signed permutation matrices with determinant +1."""
    qs = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            R = np.zeros((3, 3))
            for row, (col, sign) in enumerate(zip(perm, signs, strict=True)):
                R[row, col] = sign
            if np.linalg.det(R) > 0:
                qs.append(matrix_to_quat(R))
    return np.asarray(qs)


def _square_prism_group() -> NDArray[np.float64]:
    """Dihedral group of order 8: quarter turns about z, and half turns about x, y, diagonals."""
    qs = [quat_from_axis_angle([0, 0, 1], k * np.pi / 2) for k in range(4)]
    qs += [
        quat_from_axis_angle(axis, np.pi) for axis in ([1, 0, 0], [0, 1, 0], [1, 1, 0], [1, -1, 0])
    ]
    return np.asarray(qs)


PI = float(np.pi)
SYMMETRIES: dict[str, SymmetryGroup] = {
    "cube": SymmetryGroup(_cube_group()),
    "cylinder": SymmetryGroup(_group(((1, 0, 0), PI)), continuous_z=True),
    "ccuboid": SymmetryGroup(_group(((1, 0, 0), PI))),
    "scuboid": SymmetryGroup(_square_prism_group()),
    "tcuboid": SymmetryGroup(_group(((1, 0, 0), PI), ((0, 1, 0), PI), ((0, 0, 1), PI))),
    "roof": SymmetryGroup(_group(((0, 0, 1), PI))),
    "pyramid": SymmetryGroup(_group(((0, 0, 1), PI))),
    "cuboid": SymmetryGroup(_square_prism_group()),
}


def symmetric_orientation_error(shape: str, q_achieved: ArrayLike, q_target: ArrayLike) -> float:
    """Orientation error (CONTRACT.md §7) minimised over the shape's symmetries.

    With ``q_rel = q_target⁻¹ ⊗ q_achieved`` the error against the symmetric copy ``q_target ⊗ s``
    is a function of ``|q_rel · s|``. For the cylinder's continuous z symmetry the best ``s`` in
    ``{Rz(θ)}`` gives ``|q_rel·s| = √(z² + w²)`` and in ``{Rz(θ)·Rx(π)}`` gives ``√(x² + y²)``.
    """
    group = SYMMETRIES[shape]
    q_rel = quat_multiply(quat_conjugate(q_target), np.asarray(q_achieved, dtype=np.float64))
    q_rel = q_rel / np.linalg.norm(q_rel)
    if group.continuous_z:
        x, y, z, w = q_rel
        best = max(np.hypot(z, w), np.hypot(x, y))
    else:
        best = float(np.max(np.abs(group.quaternions @ q_rel)))
    return float(distance_from_abs_dot(best))


def canonicalize_orientation(shape: str, q: ArrayLike, q_reference: ArrayLike) -> NDArray:
    """The member of ``q``'s symmetry class closest to ``q_reference`` (finite groups only;
    for the cylinder the continuous part is resolved by the closest z rotation)."""
    q = np.asarray(q, dtype=np.float64)
    group = SYMMETRIES[shape]
    candidates = quat_multiply(q[None, :], group.quaternions)
    if group.continuous_z:
        # For each finite member, rotate about the object z axis to best match the reference.
        refined = []
        for c in candidates:
            rel = quat_multiply(quat_conjugate(c), q_reference)
            angle = 2.0 * np.arctan2(rel[2], rel[3])
            refined.append(quat_multiply(c, quat_from_axis_angle([0, 0, 1], angle)))
        candidates = np.asarray(refined)
    dots = np.abs(candidates @ np.asarray(q_reference, dtype=np.float64))
    best = candidates[int(np.argmax(dots))]
    return best if best[3] >= 0 else -best
