"""The intervals reported figures carry."""

from __future__ import annotations

import math

import pytest

from scl.core.stats import mean_interval, wilson_interval


def test_wilson_interval_matches_the_textbook_and_stays_inside_zero_one() -> None:
    low, high = wilson_interval(190, 200)  # 95 %
    assert low == pytest.approx(0.9102, abs=1e-3) and high == pytest.approx(0.9726, abs=1e-3)
    low, high = wilson_interval(20, 20)
    assert high == 1.0 and low == pytest.approx(0.8389, abs=1e-3)  # not empty at n of n
    assert wilson_interval(0, 10)[0] == 0.0
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


def test_mean_interval() -> None:
    low, high = mean_interval([1.0, 0.0, 1.0, 0.0])
    assert (low + high) / 2 == pytest.approx(0.5)
    assert high - low == pytest.approx(2 * 1.96 * math.sqrt(1 / 3) / 2)
    assert all(math.isnan(v) for v in mean_interval([1.0]))
