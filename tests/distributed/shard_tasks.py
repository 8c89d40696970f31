"""Cheap shard tasks for the backend tests (importable by spawned worker processes)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class SquareTask:
    """Squares its items; raises for ``bad`` items; with ``out``, appends every item it runs
    to ``out/runs.txt`` (to count how often each ran)."""

    bad: tuple[int, ...] = ()
    out: str | None = None

    def setup(self) -> dict:
        return {"pid": os.getpid()}

    def run(self, state: dict, items: tuple[int, ...]) -> list[tuple[int, int, int]]:
        for i in items:
            if i in self.bad:
                raise ValueError(f"item {i} is bad\nsecond line")
        if self.out is not None:
            with (Path(self.out) / "runs.txt").open("a") as f:
                f.write("".join(f"{i}\n" for i in items))
        return [(i, i * i, state["pid"]) for i in items]

    def close(self, state: dict) -> None:
        pass
