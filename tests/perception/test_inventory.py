"""Target classes reconciled with the inventory seen on the table."""

from __future__ import annotations

import numpy as np

from scl.perception.inventory import ClassProposal, Colours, inventory_proposals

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


RED, BLUE, GREEN = np.array([0.6, 0.2]), np.array([0.2, 0.2]), np.array([0.2, 0.6])


def test_colours_find_a_swap_the_counts_cannot_see():
    """A cuboid read as a ccuboid and a ccuboid read as a cuboid: the counts agree, but each
    has the colour of the other class's block on the table."""
    probs = [_p(ccuboid=0.7, cuboid=0.3), _p(cuboid=0.6, ccuboid=0.4), _p(cube=1.0)]
    classes, inventory = [CCUBOID, CUBOID, CUBE], [CUBOID, CCUBOID, CUBE]
    colours = Colours([RED, BLUE, GREEN], [RED, BLUE, GREEN])
    proposals = inventory_proposals(probs, classes, inventory, colours)
    assert sorted(proposals, key=lambda c: c.index) == [
        ClassProposal(0, CUBOID, CCUBOID),
        ClassProposal(1, CCUBOID, CUBOID),
    ]


def test_colours_that_say_nothing_leave_the_classes_to_decide():
    probs = [_p(ccuboid=0.7, cuboid=0.3), _p(cuboid=0.6, ccuboid=0.4)]
    classes, inventory = [CCUBOID, CUBOID], [CUBOID, CCUBOID]
    for colours in (Colours([RED, RED], [RED, RED]), Colours([None, None], [RED, BLUE])):
        assert inventory_proposals(probs, classes, inventory, colours) == []


def test_a_certain_class_outweighs_a_colour_that_mixes_two_blocks():
    """A detection whose points come from two blocks is unlike both: the capped colour cost
    does not overturn a class the classifier is sure of."""
    mixed = (RED + BLUE) / 2
    probs = [_p(cuboid=0.999, ccuboid=0.001), _p(ccuboid=0.999, cuboid=0.001)]
    colours = Colours([mixed, BLUE], [BLUE, RED])
    assert inventory_proposals(probs, [CUBOID, CCUBOID], [CUBOID, CCUBOID], colours) == []
