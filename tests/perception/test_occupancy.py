"""Occupied columns: what the depth shows and no detected block explains."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from scl.core.geometry import Pose
from scl.objects.catalog import get_class
from scl.perception.occupancy import occupied_columns
from scl.planning.plan import Plan, PlanFormatError, plan_occupied

CUBE = get_class("cube")


def _seen_cube(x: float, y: float, rng) -> tuple[Pose, np.ndarray]:
    """A cube resting at (x, y) and the points a camera above sees of it (top and sides), with
    a millimetre of noise."""
    pose = Pose.from_arrays((x, y, 0.015), (0.0, 0.0, 0.0, 1.0))
    points, _ = trimesh.sample.sample_surface(CUBE.mesh, 3000, seed=1)
    points = pose.transform_points(points)
    points = points[points[:, 2] > 0.002]  # the bottom face is never seen
    return pose, points + rng.normal(0.0, 0.001, points.shape)


def test_a_detected_block_explains_its_points_and_a_missed_one_is_occupied_space() -> None:
    rng = np.random.default_rng(0)
    seen_pose, seen = _seen_cube(0.0, 0.0, rng)
    _, missed = _seen_cube(0.1, 0.05, rng)
    cloud = np.vstack([seen, missed])
    cube = CUBE.index
    assert occupied_columns(seen, [(cube, seen_pose)]) == []
    columns = occupied_columns(cloud, [(cube, seen_pose)])
    xy = np.array([[c.x_m, c.y_m] for c in columns])
    assert len(columns) >= 9  # the 3 x 3 cm cube covers at least 9 cells of 1 cm
    assert np.all(np.abs(xy - (0.1, 0.05)) < 0.02)
    assert max(c.top_m for c in columns) == pytest.approx(0.03, abs=0.003)


def test_occupied_columns_in_a_plan_are_checked() -> None:
    plan = Plan("scl", (), extra={"occupied": {"cell_m": 0.01, "columns": [[0.1, 0.0, 0.03]]}})
    assert plan_occupied(plan) == (0.01, [(0.1, 0.0, 0.03)])
    assert plan_occupied(Plan("scl", ())) == (0.01, [])
    below = Plan("scl", (), extra={"occupied": {"cell_m": 0.01, "columns": [[0.1, 0.0, -0.01]]}})
    with pytest.raises(PlanFormatError, match="not above the table"):
        plan_occupied(below)
