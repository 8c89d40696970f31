"""Seed streams: every (split, index, purpose) gets its own independent seed.

Seeds are drawn from ``numpy.random.SeedSequence(base_seed, spawn_key=(split, index, purpose))``,
so the train, validation and test streams of one base seed never share a scene, and neither do
the structure, the initial layout and the render noise of a scene.
"""

from __future__ import annotations

import numpy as np

SPLITS: dict[str, int] = {"train": 0, "val": 1, "test": 2, "heldout": 3}
"""The streams. ``test`` is the development stream: the benchmark suites and the scenes the
code was debugged on. ``heldout`` is never looked at while developing; every reported figure
comes from it (docs/held-out.md). New splits are appended, so existing seeds never change."""
HELD_OUT_SPLIT = "heldout"
PURPOSES: dict[str, int] = {
    "structure": 0,
    "layout": 1,
    "noise": 2,
    "noise-target": 3,
    "noise-initial": 4,
    "observer": 5,
    "sensing": 6,
    "planner": 7,
}
"""Purposes of a scene's seeds; new ones are appended, so existing seeds never change."""


def scene_seed(base_seed: int, split: str, index: int, purpose: str = "structure") -> int:
    """A 63-bit seed for one purpose of one scene of one split."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; use one of {sorted(SPLITS)}")
    seq = np.random.SeedSequence(base_seed, spawn_key=(SPLITS[split], index, PURPOSES[purpose]))
    return int(seq.generate_state(1, np.uint64)[0] >> np.uint64(1))


EVAL_NOISE_SEED = 7_000_001
"""Sensor-noise stream of the evaluations of stored datasets (training caches use small
seeds)."""
