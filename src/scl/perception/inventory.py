"""Classes of the target's blocks decided against the inventory the robot saw on the table.

A rearrangement builds the target from the blocks of the initial scene, and blocks spread on a
table are seen whole: there perception names every class right (`docs/perception.md`). In a
structure, a block is often seen in part, and some classes differ only by a face that may be
hidden (a ccuboid is a cuboid with a notch on one face; a partly hidden roof looks like a
scuboid). So the target's classes are decided jointly: every target detection is assigned a
class slot of the inventory (one per initial detection) or "no block" by a minimum-cost
assignment on ``−log p(class)``, the detection's own class probabilities. A detection whose
assigned class differs from its own is a *proposal*: the caller refits it as that class and
takes it only when the mesh explains the points as well.

A block keeps its colour from the table to the structure. With the colours of the detections
(:class:`Colours`, their chromaticity: colour without shading) every slot is the initial block
itself, and a detection pays for looking unlike it too. Then a swap is found where the counts
agree: a cuboid read as a ccuboid and a ccuboid read as a cuboid, each the colour of the other
class's block. Blocks of one colour (or of one colour per class) add no cost, and the classes
decide alone.

Nothing here reads a scene file: the inventory is what the cameras saw of the initial scene.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

NO_BLOCK_PROBABILITY = 1e-3
"""A detection is left without an inventory slot (a false detection, or a block of a class the
inventory lacks) when every slot left to it is less probable than this."""


@dataclass(frozen=True)
class ClassProposal:
    """Target detection ``index`` should be of class ``class_index`` (it was ``was``)."""

    index: int
    class_index: int
    was: int


@dataclass(frozen=True)
class Colours:
    """The chromaticities ``(r, g) / (r + g + b)`` (2,) of the target's detections and of the
    inventory's blocks (``None``: unknown), and how they cost: ``0.5 (d / sigma)²`` for a
    distance ``d``, at most ``max_cost`` (a detection whose points mix two blocks is unlike
    both; the cap keeps it from deciding alone)."""

    target: Sequence[NDArray[np.float64] | None]
    inventory: Sequence[NDArray[np.float64] | None]
    sigma: float = 0.01
    max_cost: float = 6.0

    def cost(self) -> NDArray[np.float64]:
        """(targets, inventory) colour costs."""
        out = np.zeros((len(self.target), len(self.inventory)))
        for i, a in enumerate(self.target):
            for j, b in enumerate(self.inventory):
                if a is not None and b is not None:
                    d = float(np.linalg.norm(np.subtract(a, b)))
                    out[i, j] = min(0.5 * (d / self.sigma) ** 2, self.max_cost)
        return out


def inventory_proposals(
    target_probabilities: Sequence[NDArray[np.float64]],
    target_classes: Sequence[int],
    inventory_classes: Sequence[int],
    colours: Colours | None = None,
) -> list[ClassProposal]:
    """Class changes that make the target's classes fit the inventory (see the module
    docstring). Without colours nothing changes when the counts per class already agree."""
    if not len(target_classes) or not len(inventory_classes):
        return []
    if colours is None and sorted(target_classes) == sorted(inventory_classes):
        return []
    p = np.asarray(target_probabilities, dtype=np.float64)
    slots = np.asarray(inventory_classes, dtype=np.intp)
    cost = -np.log(np.maximum(p[:, slots], 1e-12))
    if colours is not None:
        cost = cost + colours.cost()
    no_block = np.full((len(p), len(p)), -np.log(NO_BLOCK_PROBABILITY))
    rows, cols = linear_sum_assignment(np.concatenate([cost, no_block], axis=1))
    proposals = []
    for r, c in zip(rows, cols, strict=True):
        if c < len(slots) and int(slots[c]) != int(target_classes[r]):
            proposals.append(ClassProposal(int(r), int(slots[c]), int(target_classes[r])))
    return proposals
