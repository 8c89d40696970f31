"""``scl plan`` / ``scl run``: oracle and learned planners from scene files, bad input."""

from __future__ import annotations

import json

import pytest

from helpers import without_progress
from scl.cli import main
from scl.core.scene import write_scene
from scl.planning.plan import read_plan
from scl.scenes.generator import GeneratorConfig, StructureGenerator
from scl.scenes.initial import generate_initial_layout


@pytest.fixture(scope="module")
def scene_files(tmp_path_factory):
    root = tmp_path_factory.mktemp("run")
    with StructureGenerator(GeneratorConfig(objects=(3, 4), levels=(2, 2))) as gen:
        target = gen.generate(3).scene
    initial = generate_initial_layout(target, 4)
    write_scene(target, root / "target.json")
    write_scene(initial, root / "initial.json")
    return root, target, initial


def test_oracle_plan_and_run(scene_files, capsys):
    root, target, _ = scene_files
    args = ["--target", str(root / "target.json"), "--initial", str(root / "initial.json")]
    assert main(["plan", *args, "--planner", "oracle", "--out", str(root / "plan.json")]) == 0
    plan = read_plan(root / "plan.json")
    assert sorted(s.target_object for s in plan.steps) == sorted(target.ids)
    assert set(plan.dependencies) == set(target.dependencies)
    rc = main(["run", *args, "--planner", "oracle", "--out", str(root / "result.json")])
    assert rc == 0
    result = json.loads((root / "result.json").read_text())
    assert result["format"] == "scl.result/1" and result["success"] is True
    assert result["completion"] == 1.0 and len(result["objects"]) == len(target.objects)
    assert "success True" in capsys.readouterr().out


def test_learned_plan_from_images(scene_files):
    root, target, _ = scene_files
    out = root / "plan_scl.json"
    assert main(["plan", "--target", str(root / "target.json"), "--initial",
                 str(root / "initial.json"), "--out", str(out)]) == 0  # fmt: skip
    plan = read_plan(out)
    assert plan.planner == "scl" and plan.steps
    assert {s.target_object for s in plan.steps} <= set(target.ids)
    assert plan.timing_s["perception"] > 0


def test_bad_inputs_are_one_line_errors(scene_files, tmp_path, capsys):
    root, _, _ = scene_files
    rc = main(["plan", "--target", str(tmp_path / "nope.json"), "--out", str(tmp_path / "p")])
    assert rc == 1 and "no such scene file" in capsys.readouterr().err
    (tmp_path / "cap").mkdir()
    rc = main(["plan", "--target", str(tmp_path / "cap"), "--out", str(tmp_path / "p")])
    err = capsys.readouterr().err
    assert rc == 1 and err.count("\n") == 1
    rc = main(["run", "--target", str(root / "target.json"), "--initial", str(tmp_path / "cap"),
               "--planner", "oracle", "--out", str(tmp_path / "r.json")])  # fmt: skip
    assert rc == 1 and "scene files" in capsys.readouterr().err
    assert not (tmp_path / "p").exists() and not (tmp_path / "r.json").exists()


def test_a_scene_with_nothing_detected_is_a_one_line_error(scene_files, tmp_path, capsys):
    """An empty table (what real cameras give too): the learned planner says that it detected
    nothing and writes no plan, instead of crashing on an empty feature array."""
    from scl.core.scene import SceneSpec

    root, _, _ = scene_files
    write_scene(SceneSpec(()), tmp_path / "empty.json")
    for target, initial in (("empty.json", None), (None, "empty.json")):
        t = tmp_path / target if target else root / "target.json"
        i = tmp_path / initial if initial else root / "initial.json"
        out = tmp_path / "p.json"
        assert main(["plan", "--target", str(t), "--initial", str(i), "--out", str(out)]) == 1
        lines = without_progress(capsys.readouterr().err).splitlines()
        scene = "target" if target else "initial"
        # the scene files' blocks differ (a warning first); the error is one line
        assert [line.startswith("warning: ") for line in lines] == [True, False], lines
        assert f"{scene} scene: no object detected" in lines[-1], lines
        assert not out.exists()


def test_evaluate_reports_the_contract_summary(capsys):
    rc = main(["evaluate", "--planner", "oracle", "--num-scenes", "2", "--objects", "3-4",
               "--levels", "2", "--seed", "0", "--json"])  # fmt: skip
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["format"] == "scl.evaluation/1" and s["num_scenes"] == 2
    assert s["objects"] == [3, 4] and s["levels"] == [2, 2]
    for key in ("success_rate", "completion_rate"):
        assert 0.0 <= s[key] <= 1.0
    lo, hi = s["success_wilson95"]  # 95 % intervals, and the code that ran
    assert 0.0 <= lo <= s["success_rate"] <= hi <= 1.0 and hi - lo > 0.1  # 2 episodes: wide
    lo, hi = s["completion_normal95"]
    assert lo <= s["completion_rate"] <= hi
    assert s["commit"] is None or len(s["commit"]) == 40
    for key in ("steps_per_object", "position_error", "orientation_error",
                "orientation_error_sym", "planning_time_s"):  # fmt: skip
        assert set(s[key]) == {"mean", "std"}
    assert len(s["episodes"]) == 2
    assert s["split"] == "test"  # the development stream unless --split heldout
    rc = main(["evaluate", "--planner", "oracle", "--num-scenes", "1", "--objects", "3-4",
               "--levels", "2", "--seed", "0", "--split", "heldout", "--json"])  # fmt: skip
    assert rc == 0
    held_out = json.loads(capsys.readouterr().out)
    assert held_out["split"] == "heldout"
    assert held_out["completion_normal95"] is None  # one episode gives no interval
    assert held_out["success_wilson95"] is not None


def test_evaluate_runs_the_robot_on_compact_structures(capsys):
    """``--family compact`` (issue 20): the scenes come from the compact generator, and the
    summary says so; a range the family cannot build is refused before any work."""
    rc = main(["evaluate", "--planner", "oracle", "--family", "compact", "--num-scenes", "1",
               "--objects", "3-4", "--levels", "2", "--seed", "0", "--json"])  # fmt: skip
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["family"] == "compact" and len(s["episodes"]) == 1
    assert s["episodes"][0]["objects"] in (3, 4)
    with pytest.raises(SystemExit) as refused:
        main(["evaluate", "--planner", "oracle", "--family", "nonsense", "--num-scenes", "1",
              "--seed", "0"])  # fmt: skip
    assert refused.value.code == 2


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--experiment", "table1"], "--experiment needs --out"),
        (["--experiment", "table1", "--planner", "mlp", "--out", "OUT"], "drop --planner"),
        (["--experiment", "levels", "--no-place-first", "--out", "OUT"], "drop --no-place-first"),
        (["--planner", "mlp", "--oracle", "graph"], "ablates the scl planner"),
    ],
)
def test_evaluate_refuses_ablations_and_experiments_that_do_not_go_together(
    argv, message, tmp_path, capsys
):
    argv = [str(tmp_path / "out") if a == "OUT" else a for a in argv]
    rc = main(["evaluate", "--num-scenes", "1", "--seed", "0", *argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_a_classical_plan_is_executed_by_the_robot(capsys):
    rc = main(["evaluate", "--planner", "classical-iterative", "--num-scenes", "1", "--objects",
               "3-4", "--levels", "2", "--seed", "0", "--sensors", "ideal", "--json"])  # fmt: skip
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    (episode,) = s["episodes"]
    assert s["planner"] == "classical-iterative"
    assert episode["planned"] >= 1 and episode["planning_steps"] >= episode["planned"]
    assert episode["planning_steps"] <= 2 * episode["objects"]  # the 2N budget
    assert episode["steps_per_object"] > 0  # real picks and places were executed
    assert s["planning_steps_per_object"]["mean"] >= episode["planned"] / episode["objects"]
