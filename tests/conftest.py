"""Shared fixtures (helpers for building tiny scenes live in ``helpers.py``)."""

from __future__ import annotations

import pytest

from scl.sim.world import World


@pytest.fixture
def world():
    w = World()
    yield w
    w.close()
