"""Association of detections with known objects: one-to-one, same class, gated."""

from __future__ import annotations

import pytest

from scl.core.geometry import Pose
from scl.perception.association import Detection, KnownObject, associate


def _pose(x: float, y: float = 0.0) -> Pose:
    return Pose((x, y, 0.02), (0.0, 0.0, 0.0, 1.0))


def test_nearest_same_class_partner_one_to_one():
    known = [KnownObject(10, 0, _pose(0.0)), KnownObject(11, 0, _pose(0.05)),
             KnownObject(12, 3, _pose(0.1))]  # fmt: skip
    dets = [Detection(0, 0, _pose(0.049)), Detection(1, 0, _pose(0.004)),
            Detection(2, 3, _pose(0.101))]  # fmt: skip
    assert associate(dets, known) == {0: 11, 1: 10, 2: 12}


def test_wrong_class_far_and_surplus_detections_stay_unnamed():
    known = [KnownObject(10, 0, _pose(0.0)), KnownObject(11, 1, _pose(0.2))]
    dets = [
        Detection(0, 2, _pose(0.0)),  # misclassified: no object of its class
        Detection(1, 1, _pose(0.3)),  # beyond the gate
        Detection(2, 0, _pose(0.001)),
        Detection(3, 0, _pose(0.002)),  # a duplicate: the object is taken
    ]
    assert associate(dets, known) == {2: 10}
    assert associate([], known) == {} and associate(dets, []) == {}
    with pytest.raises(ValueError, match="gate"):
        associate(dets, known, gate_m=0.0)
