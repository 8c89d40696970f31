"""Evaluation episodes as shards (:mod:`scl.distributed.backends`): what ``scl evaluate
--workers K --backend local|ray`` and ``benchmarks/boundary.py`` run in their workers.

Each worker builds one structure generator and loads the models once (:meth:`EpisodeTask.setup`);
an episode's row depends only on its index (every episode draws its scene, layout, sensor noise
and observer from its own seeds, :func:`scl.data.seeds.scene_seed`), so the rows are the same
whichever worker, backend or order runs them, apart from the wall-clock fields
(:data:`WALL_CLOCK_FIELDS`).
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: fields of an episode row that measure this machine's clocks, not the episode
WALL_CLOCK_FIELDS = ("planning_s", "wall_time_s", "episode_wall_s", "episode_cpu_s")


@dataclass(frozen=True)
class EpisodeTask:
    """Generate, plan, execute and score episodes ``items`` of one evaluation's seed stream."""

    planner: str
    seed: int
    split: str
    objects: tuple[int, int]
    levels: tuple[int, int]
    sensors: str = "realistic"
    colors: str = "random"
    robots: int = 1
    closed_loop: bool = False
    weights: str | None = None
    wall_budget_s: float | None = None
    executor: tuple[tuple[str, Any], ...] = ()
    """:class:`~scl.execution.executor.ExecutorConfig` fields to change (ablations)."""
    family: str = "algorithm1"
    """The structure generator (:func:`scl.scenes.compact.make_generator`)."""
    oracle: str = "none"
    """Ablation: the stage of ``scl`` replaced by the truth (:data:`scl.run.ABLATION_ORACLES`)."""
    front_cache: dict | None = field(default=None, compare=False, repr=False)
    """Perception shared by the rows of an experiment (:func:`scl.run.evaluate_episode`); only
    where the task runs in the driver's process."""
    record_crashes: bool = False
    """An episode that raises becomes a row with ``error`` and ``traceback`` (a finding of a
    benchmark) instead of failing its shard (which is then retried)."""

    def setup(self) -> tuple[Any, Any, int]:
        """The generator and the models; torch on one thread, in every worker and in the
        driver alike, so that the networks' sums are reduced in the same order whatever the
        backend (another order can change a perceived pose in its last bits, and the physics
        of the episode after it). The driver's thread count is restored by :meth:`close`."""
        import torch

        from scl.pipeline import MethodModels
        from scl.scenes.compact import make_generator

        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        models = None
        if self.planner != "oracle" or self.closed_loop:
            models = MethodModels.load(Path(self.weights) if self.weights else None)
        gen = make_generator(self.family, self.objects, self.levels)
        return gen, models, threads

    def run(self, state: tuple[Any, Any, int], items: tuple[int, ...]) -> list[dict]:
        return [self.episode(state, index) for index in items]

    def episode(self, state: tuple[Any, Any, int], index: int) -> dict:
        """One episode's row (:func:`scl.run.evaluate_episode`), with ``episode_wall_s`` and
        ``episode_cpu_s`` (this process's CPU seconds)."""
        from scl.run import EpisodeSpec, evaluate_episode

        gen, models, _ = state
        spec = EpisodeSpec(
            self.planner,
            self.seed,
            self.split,
            index,
            self.sensors,
            self.colors,
            self.robots,
            self.closed_loop,
            self.oracle,
        )
        t0, cpu0 = time.perf_counter(), time.process_time()
        try:
            row = evaluate_episode(
                gen,
                spec,
                models,
                wall_budget_s=self.wall_budget_s,
                executor=dict(self.executor) or None,
                front_cache=self.front_cache,
            )
        except Exception as exc:
            if not self.record_crashes:
                raise
            row = {
                "index": index,
                "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc(limit=6),
            }
        row["episode_wall_s"] = round(time.perf_counter() - t0, 2)
        row["episode_cpu_s"] = round(time.process_time() - cpu0, 2)
        return row

    def close(self, state: tuple[Any, Any, int]) -> None:
        import torch

        state[0].close()
        torch.set_num_threads(state[2])


def without_wall_clock(row: dict) -> dict:
    """``row`` without the fields that depend on the machine's speed (to compare runs)."""
    return {k: v for k, v in row.items() if k not in WALL_CLOCK_FIELDS}
