"""Target classes reconciled with the inventory seen on the table."""

from __future__ import annotations

import numpy as np

from scl.perception.inventory import ClassProposal, inventory_proposals

CUBE, CCUBOID, CUBOID, ROOF, SCUBOID = 0, 2, 7, 5, 3


def _p(**shares):
    names = {"cube": CUBE, "ccuboid": CCUBOID, "cuboid": CUBOID, "roof": ROOF, "scuboid": SCUBOID}
    p = np.full(8, 1e-4)
    for name, v in shares.items():
        p[names[name]] = v
    return p / p.sum()


def test_counts_that_agree_change_nothing():
    probs = [_p(cuboid=0.6, ccuboid=0.4), _p(ccuboid=0.9, cuboid=0.1)]
    assert inventory_proposals(probs, [CUBOID, CCUBOID], [CCUBOID, CUBOID]) == []


def test_the_less_certain_of_two_cuboids_becomes_the_missing_ccuboid():
    probs = [_p(cuboid=0.9, ccuboid=0.1), _p(cuboid=0.6, ccuboid=0.4), _p(cube=1.0)]
    proposals = inventory_proposals(probs, [CUBOID, CUBOID, CUBE], [CUBOID, CCUBOID, CUBE])
    assert proposals == [ClassProposal(1, CCUBOID, CUBOID)]


def test_a_partly_hidden_roof_read_as_a_scuboid():
    probs = [_p(scuboid=0.7, roof=0.3), _p(cube=1.0)]
    proposals = inventory_proposals(probs, [SCUBOID, CUBE], [ROOF, CUBE])
    assert proposals == [ClassProposal(0, ROOF, SCUBOID)]


def test_a_detection_no_slot_explains_is_left_alone():
    """A false detection (one more than the inventory holds) keeps its class, and no one is
    forced into a class the detection finds implausible."""
    probs = [_p(cube=1.0), _p(cube=0.99, cuboid=0.01), _p(cuboid=1.0)]
    proposals = inventory_proposals(probs, [CUBE, CUBE, CUBOID], [CUBE, CUBOID])
    assert proposals == []
    assert inventory_proposals([_p(cube=1.0)], [CUBE], []) == []
