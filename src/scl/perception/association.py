"""Association of perceived objects with a list of known objects (ids, classes, poses).

Perception names what it finds by its own detection index. Two users need those detections tied
to other ids:

- a scene *file* given as input (``scl run --target T.json``, ``scl demo``): the contract
  reports plans and results in the file's ids, so every detection is named after the file
  object it lies on (the file is the user's description of the scene; the robot still acts on
  the estimated poses only);
- a tracker that re-observes a scene it already knows (closed-loop execution): each new
  detection updates the object it most plausibly is.

Both are the same one-to-one assignment: the Hungarian method over the distance between
estimated and known object-frame origins, restricted to pairs of the same class and gated by a
maximum distance.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from scl.core.geometry import Pose

DEFAULT_GATE_M = 0.03
"""Largest distance between a detection and the object it is named after (m)."""

_FORBIDDEN = 1e6


@dataclass(frozen=True)
class KnownObject:
    """An object whose id, class and (believed) pose are known."""

    object_id: int
    class_index: int
    pose: Pose


@dataclass(frozen=True)
class Detection:
    """What association needs of a detection: its index, class and estimated pose."""

    index: int
    class_index: int
    pose: Pose


def associate(
    detections: Sequence[Detection],
    known: Sequence[KnownObject],
    gate_m: float = DEFAULT_GATE_M,
) -> dict[int, int]:
    """Detection index → known object id, one-to-one, same class only, each pair closer than
    ``gate_m``; detections without a partner are left out."""
    if gate_m <= 0:
        raise ValueError(f"gate_m must be positive, got {gate_m}")
    if not detections or not known:
        return {}
    det_xyz = np.array([d.pose.position_array for d in detections])
    known_xyz = np.array([k.pose.position_array for k in known])
    cost = np.linalg.norm(det_xyz[:, None, :] - known_xyz[None, :, :], axis=2)
    same = (
        np.array([d.class_index for d in detections])[:, None]
        == np.array([k.class_index for k in known])[None, :]
    )
    allowed = same & (cost <= gate_m)
    rows, cols = linear_sum_assignment(np.where(allowed, cost, _FORBIDDEN))
    return {
        detections[r].index: known[c].object_id
        for r, c in zip(rows, cols, strict=True)
        if allowed[r, c]
    }
