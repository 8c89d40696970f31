import json
import subprocess
import sys

import numpy as np
import pytest

from scl.cli import main
from scl.core.capture import read_capture
from scl.core.scene import write_scene
from scl.planning.plan import read_plan
from scl.scenes.generator import GeneratorConfig, StructureGenerator


def run(*args):
    return subprocess.run([sys.executable, "-m", "scl.cli", *args], capture_output=True, text=True)


def test_every_command_has_help(capsys):
    """In this process (the entry point itself runs as a program in the demo test)."""
    for cmd in ("generate", "render", "demo", "plan", "run", "train", "evaluate-graph"):
        with pytest.raises(SystemExit) as exit_:
            main([cmd, "--help"])
        assert exit_.value.code == 0
        assert "usage" in capsys.readouterr().out, cmd


def test_render_writes_a_capture_folder_that_reads_back(tmp_path):
    with StructureGenerator(GeneratorConfig(objects=(4, 5), levels=(2, 2))) as gen:
        scene = gen.generate(0).scene
    write_scene(scene, tmp_path / "s.json")
    out = tmp_path / "capture"
    args = ["render", "--scene", str(tmp_path / "s.json"), "--out", str(out), "--resolution", "64"]
    assert main(args) == 0
    obs = read_capture(out)
    assert len(obs.frames) == 3
    ids = np.unique(np.concatenate([f.instance_ids.ravel() for f in obs.frames]))
    assert set(scene.ids) <= set(ids.tolist())
    # A second render into the same folder is refused without --overwrite; nothing is lost.
    before = (out / "camera_0" / "color.png").read_bytes()
    assert main(args) == 1
    assert (out / "camera_0" / "color.png").read_bytes() == before
    assert main([*args, "--overwrite", "--noise"]) == 0


def test_render_of_a_malformed_scene_is_a_one_line_error(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "scl.scene/1", "objects": [{"id": 0, "shape": "blob"}]}')
    result = run("render", "--scene", str(bad), "--out", str(tmp_path / "c"))
    assert result.returncode == 1
    lines = [ln for ln in result.stderr.splitlines() if "pybullet build" not in ln]
    assert lines == [f"scl render: error: {bad}: objects[0].shape: unknown shape 'blob'"]
    assert not (tmp_path / "c").exists()


@pytest.mark.slow
def test_demo_runs_the_whole_pipeline(tmp_path):
    out = tmp_path / "demo"
    result = run("demo", "--out", str(out), "--seed", "1")
    assert result.returncode == 0, result.stderr
    for name in ("index.html", "target_cameras.png", "initial_cameras.png", "target.json",
                 "initial.json", "plan.json", "result.json", "metrics.json"):  # fmt: skip
        assert (out / name).exists(), name
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["closed_loop"] is True and metrics["observations"] > 0
    # how many blocks the plan covers is perception's accuracy, measured by the benchmarks
    # (docs/results/boundary.md); here: a plan, executed and scored over every target block
    assert 1 <= metrics["plan_steps"] <= metrics["target_detections"]
    assert metrics["sensors"] == "realistic" and metrics["colors"] == "random"
    assert 0.0 <= metrics["completion"] <= 1.0
    plan = read_plan(out / "plan.json")
    assert plan.planner == "scl" and plan.timing_s["perception"] > 0
    assert "completion" in result.stdout
    from scl.report.browser import check_page, chromium

    if chromium() is not None:  # the report in a real browser (tests/report for the pieces)
        check = check_page(out / "index.html")
        assert check["broken"] == [] and check["errors"] == [] and check["undrawn"] == []
        assert check["views"] == 2 and check["images"] >= 5, check


def test_a_negative_seed_is_refused_up_front(tmp_path, capsys):
    """numpy's seed sequences take no negative seed: every command with ``--seed`` says so in
    one line before doing anything, and leaves nothing behind."""
    out = tmp_path / "out"
    for args in (
        ["generate", "--num-scenes", "1", "--seed", "-1", "--out", str(out)],
        ["plan", "--target", str(tmp_path / "t.json"), "--seed", "-1", "--out", str(out)],
        ["evaluate", "--planner", "oracle", "--num-scenes", "1", "--seed", "-1"],
        ["demo", "--seed", "-1", "--out", str(out)],
        ["render", "--scene", str(tmp_path / "s.json"), "--seed", "-1", "--out", str(out)],
    ):
        with pytest.raises(SystemExit) as exit_:
            main(args)
        assert exit_.value.code == 2
        err = capsys.readouterr().err.strip()
        assert err.endswith("argument --seed: must be >= 0, got -1") and "\n" not in err, err
        assert not out.exists()


def test_demo_takes_the_scene_size_and_the_arms(tmp_path, capsys):
    out = tmp_path / "demo"
    args = ["demo", "--out", str(out), "--objects", "3-4", "--levels", "2", "--robots", "2"]
    assert main([*args, "--open-loop", "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert 3 <= metrics["objects"] <= 4 and metrics["levels"] == 2 and metrics["robots"] == 2
    assert metrics["closed_loop"] is False and (out / "index.html").exists()
    assert "... " not in capsys.readouterr().err  # --quiet: no stage lines


def test_demo_of_a_compact_structure_with_the_oracle(tmp_path):
    out = tmp_path / "demo"
    args = ["demo", "--out", str(out), "--family", "compact", "--objects", "4-6", "--levels", "2-3"]
    assert main([*args, "--planner", "oracle", "--open-loop", "--quiet", "--no-animation"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["family"] == "compact" and metrics["planner"] == "oracle"
    assert metrics["plan_steps"] == metrics["objects"]  # the oracle plans every block
    assert "target_detections" not in metrics and (out / "index.html").exists()
