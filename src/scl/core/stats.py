"""Confidence intervals for the reported rates."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a proportion (``z`` = 1.96: 95 %); NaNs for ``n`` = 0.
    Unlike the normal interval it stays inside [0, 1] and is not empty at 0 or n successes."""
    if n == 0:
        return (math.nan, math.nan)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def mean_interval(values: Sequence[float], z: float = 1.96) -> tuple[float, float]:
    """The normal interval of a mean (``z`` = 1.96: 95 %); NaNs for fewer than two values."""
    if len(values) < 2:
        return (math.nan, math.nan)
    mean = float(np.mean(values))
    half = z * float(np.std(values, ddof=1)) / math.sqrt(len(values))
    return (mean - half, mean + half)
