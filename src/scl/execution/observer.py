"""Re-observation for closed-loop execution: what the executor asks, and what it is told.

The closed-loop executor asks an :class:`Observer` where the objects are after each place. The
method's observer looks through the cell's cameras and runs perception
(:class:`~scl.execution.perception_observer.PerceptionObserver`); the oracle ablation that
reads the simulator lives on the world side (:class:`scl.sim.oracle.OracleObserver`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from scl.core.geometry import Pose
from scl.core.observation import Observation
from scl.execution.hardware import Cell


@dataclass(frozen=True)
class Sighting:
    """What one observation says: object id (the plan's initial ids) → object-frame pose."""

    poses: dict[int, Pose]
    observation: Observation | None = None
    source: str = "oracle"


class Observer(Protocol):
    """Anything that can tell where the plan's objects are now."""

    calls: int

    def observe(self, cell: Cell) -> Sighting: ...

    def expect(self, object_id: int, pose: Pose) -> None:
        """The executor released ``object_id`` at ``pose``: a tracker's motion model (where to
        look for it next)."""
        ...
