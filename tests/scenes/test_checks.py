"""Scene checks before planning: the inventory difference and the stability warnings, on the
project's own generated scenes (no warning) and on hand-made bad scenes (one warning each)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from helpers import obj, scene
from scl.core.geometry import quat_from_axis_angle
from scl.core.scene import SceneSpec
from scl.scenes.checks import inventory_difference, stability_problems
from scl.scenes.generator import GeneratorConfig, StructureGenerator
from scl.scenes.initial import generate_initial_layout

LYING_X = quat_from_axis_angle([0, 1, 0], np.pi / 2)  # a cuboid lying along x


@pytest.fixture(scope="module")
def generated() -> list[SceneSpec]:
    """Six generated structures of 4–6 objects on 2–3 levels and the initial layouts of three."""
    with StructureGenerator(GeneratorConfig(objects=(4, 6), levels=(2, 3))) as gen:
        targets = [gen.generate(seed).scene for seed in range(6)]
        layouts = [
            generate_initial_layout(t, 100 + k, world=gen.world) for k, t in enumerate(targets[:3])
        ]
    return targets + layouts


def test_generated_scenes_and_layouts_have_no_problems(generated) -> None:
    for s in generated:
        assert stability_problems(s) == [], s.meta


def test_a_hand_written_tower_with_small_gaps_has_no_problems() -> None:
    """Catalog poses typed by hand, the blocks 0.5 mm apart: within the tolerances."""
    tower = scene(
        obj(0, "cuboid", (0.0, 0.0, 0.03)),
        obj(1, "cube", (0.0, 0.0, 0.0755)),
        obj(2, "scuboid", (0.0, 0.0, 0.0985)),
        obj(3, "cuboid", (0.0, 0.06, 0.0155), LYING_X),
        deps=[(1, 0), (2, 1)],
    )
    assert stability_problems(tower) == []


CUBE = obj(0, "cube", (0.0, 0.0, 0.015))

BAD_SCENES = {
    "overlap": (
        scene(CUBE, obj(1, "cube", (0.01, 0.001, 0.015))),
        r"^object 0 \(cube\) overlaps object 1 \(cube\) by about \d+ mm$",
    ),
    "sinks into the table": (
        scene(obj(4, "cuboid", (0.0, 0.0, 0.01))),
        r"^object 4 \(cuboid\) sinks 20 mm into the table$",
    ),
    "floats above an object": (
        scene(CUBE, obj(3, "roof", (0.0, 0.0, 0.03 + 0.0085 + 0.021))),
        r"^object 3 \(roof\) floats 21 mm above anything under it$",
    ),
    "floats above the table": (
        scene(obj(2, "cylinder", (0.1, 0.0, 0.08))),
        r"^object 2 \(cylinder\) floats 50 mm above anything under it$",
    ),
    "dependency the other way up": (
        scene(CUBE, obj(1, "cube", (0.0, 0.0, 0.045)), deps=[(0, 1)]),
        r"^dependency \[0, 1\]: object 0 \(cube\) is not above object 1 \(cube\) where they touch$",
    ),
    "dependency side by side": (
        scene(CUBE, obj(1, "cube", (0.0301, 0.0, 0.015)), deps=[(1, 0)]),
        r"^dependency \[1, 0\]: object 1 \(cube\) is not above object 0 \(cube\) where they touch$",
    ),
    "dependency apart": (
        scene(CUBE, obj(1, "cube", (0.1, 0.0, 0.015)), deps=[(1, 0)]),
        r"^dependency \[1, 0\]: object 1 \(cube\) does not touch object 0 \(cube\) "
        r"\(70 mm apart\)$",
    ),
    "topples": (
        scene(CUBE, obj(1, "cube", (0.025, 0.0, 0.045)), deps=[(1, 0)]),
        r"^object 1 \(cube\) does not stand: it moves \d+ mm within \d\.\d s of simulation$",
    ),
}


@pytest.mark.parametrize("kind", BAD_SCENES)
def test_each_problem_is_one_line_naming_the_object(kind: str) -> None:
    bad, pattern = BAD_SCENES[kind]
    problems = stability_problems(bad)
    assert len(problems) == 1, problems
    assert "\n" not in problems[0]
    assert re.match(pattern, problems[0]), problems[0]


def test_the_checks_are_deterministic_and_the_settle_can_be_left_out() -> None:
    toppling, _ = BAD_SCENES["topples"]
    assert stability_problems(toppling) == stability_problems(toppling)
    assert stability_problems(toppling, settle_s=0.0) == []


def test_geometric_problems_are_not_repeated_by_the_settle() -> None:
    """A floating block falls when simulated; the settle, which would only say so again, is
    not run, but a contradicted dependency is still reported beside the float."""
    floating = scene(CUBE, obj(3, "roof", (0.0, 0.0, 0.06)), deps=[(0, 3)])
    problems = stability_problems(floating)
    assert len(problems) == 2, problems
    assert problems[0].startswith("object 3 (roof) floats")
    assert problems[1].startswith("dependency [0, 3]: object 0 (cube) does not touch")


def test_inventory_difference_says_what_differs() -> None:
    target = scene(CUBE, obj(1, "roof", (0, 0, 0.04)), obj(2, "roof", (0, 0, 0.06)))
    same = scene(obj(5, "roof", (0, 0.3, 0.01)), obj(6, "roof", (0, 0.4, 0.01)), CUBE)
    assert inventory_difference(target, same) is None
    assert inventory_difference(target, scene()) == (
        "the target needs 2 roof, 1 cube more than the initial scene has"
    )
    other = scene(CUBE, obj(7, "cylinder", (0, 0.3, 0.03)), obj(8, "roof", (0, 0.4, 0.01)))
    assert inventory_difference(target, other, target_name="t.json", initial_name="i.json") == (
        "t.json needs 1 roof more than i.json has; i.json has 1 cylinder more than t.json needs"
    )


def test_designed_structures_whose_faces_touch_exactly_are_not_called_floating():
    """A lintel laid exactly on two supports (no settling, faces coplanar): Bullet's contact
    normal there can point anywhere, so the check must not read it as floating or resting on
    nothing."""
    lying = (0.0, 0.7071067811865476, 0.0, 0.7071067811865476)
    arch = scene(
        obj(0, "cuboid", (-0.02, 0, 0.03)),
        obj(1, "cuboid", (0.02, 0, 0.03)),
        obj(2, "cuboid", (0, 0, 0.075), lying),
        deps=[(2, 0), (2, 1)],
    )
    assert stability_problems(arch) == []
    row = scene(obj(0, "cube", (0, 0, 0.015)), obj(1, "cube", (0.03, 0, 0.015)), deps=[(1, 0)])
    assert stability_problems(row, settle_s=0) == [
        "dependency [1, 0]: object 1 (cube) is not above object 0 (cube) where they touch"
    ]
