"""The shipped examples: hand-made structures that stand, and capture folders that plan."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest

from scl.cli import main
from scl.core.capture import read_capture
from scl.core.scene import read_scene
from scl.scenes.checks import stability_problems

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
STRUCTURES = sorted((EXAMPLES / "structures").glob("*.json"))


def test_the_hand_made_structures_are_there():
    assert {p.stem for p in STRUCTURES} >= {
        "arch",
        "two_tower_bridge",
        "pyramid_of_six_cubes",
        "lintel_across_levels",
    }


@pytest.mark.parametrize("path", STRUCTURES, ids=lambda p: p.stem)
def test_a_hand_made_structure_stands_as_written(path):
    assert stability_problems(read_scene(path)) == []


def test_the_example_captures_plan_without_a_simulator(tmp_path):
    captures = EXAMPLES / "captures"
    for name in ("target", "initial"):
        frames = read_capture(captures / name).frames
        assert len(frames) == 3 and all(f.instance_ids is None for f in frames)  # as a camera's
    out = tmp_path / "plan.json"
    args = ["plan", "--target", str(captures / "target"), "--initial", str(captures / "initial")]
    assert main([*args, "--out", str(out)]) == 0
    plan = json.loads(out.read_text())
    truth = read_scene(captures / "target.ground-truth.json")
    shapes = Counter(s["shape"] for s in plan["steps"])
    # how many blocks perception gets right is measured by the benchmarks; here: a real plan of
    # blocks the structure has
    assert len(plan["steps"]) >= len(truth.objects) - 2
    assert not shapes - Counter(o.shape for o in truth.objects)
