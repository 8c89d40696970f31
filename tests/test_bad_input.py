"""Bad input at the command line (issue 24): what a new user types wrong gets one line, the
right exit code (2: an option refused before any work; 1: an input refused while working) and
leaves nothing behind.

Each case runs the reproducing command in-process from an empty folder; a few that need a
process of their own (the entry point, the worker cap) run ``python -m scl.cli``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import obj, scene, without_progress
from scl.cli import main
from scl.core.capture import write_capture
from scl.core.errors import DatasetError
from scl.core.scene import write_scene
from scl.scenes.generator import GeneratorConfig, StructureGenerator
from scl.scenes.initial import generate_initial_layout

ON_LINUX_PROC = Path("/proc/self").exists()


@pytest.fixture
def empty_dir(tmp_path, monkeypatch):
    """An empty working folder, as a new user's (relative --out paths land here)."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.fixture(scope="module")
def scene_pair(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes")
    with StructureGenerator(GeneratorConfig(objects=(3, 4), levels=(2, 2))) as gen:
        target = gen.generate(5).scene
    write_scene(target, root / "target.json")
    write_scene(generate_initial_layout(target, 6), root / "initial.json")
    return root


def errors_of(capsys) -> list[str]:
    return without_progress(capsys.readouterr().err).splitlines()


def assert_refused(capsys, args, code, *needles, folder=None):
    """``scl ARGS`` exits ``code`` with exactly one line on stderr holding every needle, and
    (when ``folder`` is given) leaves that folder as empty as it found it."""
    before = sorted(p.name for p in folder.iterdir()) if folder is not None else None
    assert main(args) == code, args
    lines = errors_of(capsys)
    assert len(lines) == 1, (args, lines)
    assert lines[0].startswith(f"scl {args[0]}: error: "), lines
    for needle in needles:
        assert needle in lines[0], (args, lines[0])
    if folder is not None:
        assert sorted(p.name for p in folder.iterdir()) == before, args


def usage_error(capsys, args, *needles):
    """Like :func:`assert_refused` for argparse's own refusals (SystemExit 2)."""
    with pytest.raises(SystemExit) as exit_:
        main(args)
    assert exit_.value.code == 2
    lines = errors_of(capsys)
    assert len(lines) == 1 and lines[0].startswith(f"scl {args[0]}: error: "), lines
    for needle in needles:
        assert needle in lines[0], (args, lines[0])


def test_an_error_is_the_only_line_on_stderr(empty_dir):
    """No banner from a dependency (PyBullet prints its build time when first imported)."""
    result = subprocess.run(
        [sys.executable, "-m", "scl.cli", "plan", "--target", "nope.json", "--out", "p.json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 1 and result.stdout == ""
    assert result.stderr == "scl plan: error: nope.json: no such scene file or capture folder\n"


def test_an_unexpected_error_is_one_line_unless_debug(empty_dir, scene_pair, monkeypatch, capsys):
    import scl.run as run_module

    def defect(*args, **kwargs):
        raise ZeroDivisionError("division by zero\nsecond line")

    monkeypatch.setattr(run_module, "make_plan", defect)
    args = ["plan", "--target", str(scene_pair / "target.json"), "--out", "p.json"]
    assert main(args) == 70
    assert errors_of(capsys) == [
        "scl plan: internal error: ZeroDivisionError: division by zero (rerun with scl --debug "
        "for the traceback, and please report it)"
    ]
    with pytest.raises(ZeroDivisionError):
        main(["--debug", *args])


# -- 2. --workers ---------------------------------------------------------------------------
def test_workers_are_capped_at_the_tasks_and_cpus(empty_dir):
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "scl.cli",
            "generate",
            "--num-scenes",
            "1",
            "--seed",
            "0",
            "--out",
            "g",
            "--workers",
            "1000",
            "--no-observations",
            "--objects",
            "3-4",
            "--levels",
            "1-2",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert "note: --workers 1000 capped to 1 (1 task(s)" in result.stderr
    assert "with 1 worker(s)" in result.stdout
    manifest = json.loads((empty_dir / "g" / "manifest.json").read_text())
    assert manifest["counts"]["state"] == "complete"


def test_a_crash_during_generation_leaves_a_manifest_that_says_so(empty_dir, monkeypatch):
    from scl.data import generate as generate_module

    def broken(generator, settings, index):
        raise RuntimeError("renderer lost\nsecond line")

    monkeypatch.setattr(generate_module, "produce_record", broken)
    settings = generate_module.DatasetSettings(num_scenes=2, seed=0, observations=False)
    # every scene is tried 3 times, then the run ends with one line naming the first failure
    with pytest.raises(DatasetError, match=r"2 scene\(s\) failed after 3 attempt\(s\)"):
        generate_module.generate_dataset(empty_dir / "g", settings, progress=False)
    counts = json.loads((empty_dir / "g" / "manifest.json").read_text())["counts"]
    assert counts["state"] == "failed" and counts["error"] == "RuntimeError: renderer lost"
    assert counts["failed_indices"] == [0, 1]


# -- 3. --out checked first -----------------------------------------------------------------
@pytest.mark.parametrize(
    "command",
    [
        ["plan", "--target", "TARGET"],
        ["run", "--target", "TARGET", "--planner", "oracle"],
    ],
)
def test_a_file_output_that_is_a_folder_is_refused_first(command, empty_dir, scene_pair, capsys):
    (empty_dir / "adir").mkdir()
    args = [a.replace("TARGET", str(scene_pair / "target.json")) for a in command]
    assert_refused(capsys, [*args, "--out", "adir"], 2, "--out adir: is a folder", folder=empty_dir)
    assert not list((empty_dir / "adir").iterdir())  # and no adir.tmp beside it


def test_evaluate_output_must_be_a_folder(empty_dir, capsys):
    (empty_dir / "afile").write_text("keep me")
    base = ["evaluate", "--planner", "oracle", "--num-scenes", "1", "--seed", "0", "--json"]
    assert_refused(capsys, [*base, "--out", "afile"], 2, "exists and is not a folder")
    assert (empty_dir / "afile").read_text() == "keep me"
    assert_refused(capsys, [*base, "--out", "s.json"], 2, "names a folder", folder=empty_dir)


@pytest.mark.parametrize(
    "command",
    [
        ["render", "--scene", "TARGET"],
        ["plan", "--target", "TARGET"],
        ["run", "--target", "TARGET"],
        ["demo"],
        ["train", "segmenter", "--data", "."],
        ["evaluate", "--num-scenes", "1", "--seed", "0"],
        ["evaluate-perception", "--data", "."],
        ["generate", "--num-scenes", "1", "--seed", "0"],
    ],
)
def test_an_output_under_a_file_is_refused_before_any_work(command, empty_dir, scene_pair, capsys):
    (empty_dir / "blocker").write_text("x")
    args = [a.replace("TARGET", str(scene_pair / "target.json")) for a in command]
    out = "blocker/out.safetensors" if command[0] == "train" else "blocker/out"
    assert_refused(capsys, [*args, "--out", out], 2, "blocker is a file", folder=empty_dir)


@pytest.mark.skipif(not ON_LINUX_PROC, reason="needs Linux's /proc")
@pytest.mark.parametrize(
    "command",
    [
        ["render", "--scene", "TARGET", "--out", "/proc/x"],
        ["plan", "--target", "TARGET", "--out", "/proc/x"],
        ["run", "--target", "TARGET", "--out", "/proc/x"],
        ["demo", "--out", "/proc/x"],
        ["train", "segmenter", "--data", ".", "--out", "/proc/x.safetensors"],
    ],
)
def test_an_output_on_a_pseudo_file_system_is_refused(command, empty_dir, scene_pair, capsys):
    args = [a.replace("TARGET", str(scene_pair / "target.json")) for a in command]
    assert_refused(capsys, args, 2, "cannot write in /proc", folder=empty_dir)


def test_demo_into_a_file_is_refused(empty_dir, capsys):
    (empty_dir / "afile.txt").write_text("x")
    assert_refused(capsys, ["demo", "--out", "afile.txt"], 2, "exists and is not a folder")


# -- 5. ranges the generator cannot build ---------------------------------------------------
@pytest.mark.parametrize("command", ["generate", "evaluate"])
@pytest.mark.parametrize(
    ("ranges", "needle"),
    [
        (["--levels", "10-12"], "at most 7 levels can be built"),
        (["--objects", "300-300"], "at most 30 objects can be built"),
        (["--objects", "0-3"], "must satisfy 1 <= A <= B"),
        (["--levels", "3-2"], "must satisfy 1 <= A <= B"),
        (["--objects", "a-b"], "expected A-B with integers"),
    ],
)
def test_ranges_that_cannot_be_built_are_refused(command, ranges, needle, empty_dir, capsys):
    args = [command, "--num-scenes", "1", "--seed", "0", "--out", "o", *ranges]
    usage_error(capsys, args, needle)
    assert not (empty_dir / "o").exists()


@pytest.mark.parametrize("command", ["generate", "evaluate"])
def test_more_levels_than_objects_is_refused(command, empty_dir, capsys):
    args = [command, "--num-scenes", "1", "--seed", "0", "--out", "o"]
    assert_refused(capsys, [*args, "--objects", "3-9", "--levels", "5"], 2, "5 levels need")
    assert not (empty_dir / "o").exists()


# -- 6. evaluate resumes ------------------------------------------------------------------
def test_an_interrupted_evaluation_resumes_where_it_stopped(empty_dir, monkeypatch, capsys):
    import scl.run as run_module

    real = run_module.evaluate_episode
    calls = []

    def interrupted_after_one(gen, spec, models, **kwargs):
        if calls:
            raise KeyboardInterrupt
        calls.append(spec.index)
        return real(gen, spec, models, **kwargs)

    base = ["evaluate", "--planner", "oracle", "--num-scenes", "2", "--seed", "0",
            "--objects", "3-4", "--levels", "2", "--out", "ev"]  # fmt: skip
    monkeypatch.setattr(run_module, "evaluate_episode", interrupted_after_one)
    assert main(base) == 130
    assert "rerun the same command to resume" in errors_of(capsys)[-1]
    first = (empty_dir / "ev" / "episodes.jsonl").read_text().splitlines()
    assert len(first) == 1 and not (empty_dir / "ev" / "summary.json").exists()

    done = []
    monkeypatch.setattr(
        run_module,
        "evaluate_episode",
        lambda gen, spec, models, **kw: done.append(spec.index) or real(gen, spec, models, **kw),
    )
    assert main([*base, "--json"]) == 0
    assert done == [1]  # episode 0 was not run again
    lines = (empty_dir / "ev" / "episodes.jsonl").read_text().splitlines()
    assert lines[0] == first[0] and len(lines) == 2
    summary = json.loads(capsys.readouterr().out)
    assert summary == json.loads((empty_dir / "ev" / "summary.json").read_text())
    assert [e["index"] for e in summary["episodes"]] == [0, 1]
    # other settings into the same folder are refused: their episodes would not compare
    assert_refused(
        capsys, [*base[:-2], "--out", "ev", "--robots", "2"], 1, "other settings (robots)"
    )


def test_an_interrupted_command_without_records_says_nothing_was_written(
    empty_dir, scene_pair, monkeypatch, capsys
):
    import scl.run as run_module

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(run_module, "build", interrupt)
    args = ["run", "--target", str(scene_pair / "target.json"), "--planner", "oracle"]
    assert main([*args, "--out", "r.json"]) == 130
    assert errors_of(capsys)[-1] == "scl run: interrupted; no output was written"
    assert not list(empty_dir.iterdir())


def test_an_interrupt_during_execution_cleans_up_before_the_world_closes(
    empty_dir, scene_pair, monkeypatch, capsys
):
    """^C while the arm moves: the arm programs' clean-up runs while the physics client is
    still connected, not later in the garbage collector ("Exception ignored in: <generator
    ...>: pybullet.error: Not connected to physics server")."""
    import gc

    from scl.execution.executor import Episode

    real_step = Episode._step

    def interrupted_step(self):
        if any(held is not None for held in self.holding.values()):  # mid-transfer
            raise KeyboardInterrupt
        real_step(self)

    unraisable = []
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)
    monkeypatch.setattr(Episode, "_step", interrupted_step)
    args = ["run", "--target", str(scene_pair / "target.json"), "--planner", "oracle"]
    assert main([*args, "--out", "r.json"]) == 130
    gc.collect()
    assert unraisable == [], [str(u.exc_value) for u in unraisable]
    assert errors_of(capsys)[-1] == "scl run: interrupted; no output was written"
    assert not (empty_dir / "r.json").exists()


# -- 7. plans that come out short ------------------------------------------------------------
def _different_blocks(folder: Path) -> tuple[Path, Path]:
    write_scene(scene(obj(0, "cube", (0, 0, 0.015)), obj(1, "cube", (0.1, 0, 0.015))),
                folder / "t.json")  # fmt: skip
    write_scene(scene(obj(0, "cube", (0, 0.4, 0.015)), obj(1, "cylinder", (0.1, 0.4, 0.03))),
                folder / "i.json")  # fmt: skip
    return folder / "t.json", folder / "i.json"


def test_the_oracle_refuses_scenes_whose_blocks_differ(empty_dir, capsys):
    t, i = _different_blocks(empty_dir)
    args = ["plan", "--target", str(t), "--initial", str(i), "--planner", "oracle"]
    assert_refused(capsys, [*args, "--out", "p.json"], 1, "t.json needs 1 cube more than")
    assert not (empty_dir / "p.json").exists()


def test_the_learned_planner_warns_when_the_blocks_differ(empty_dir, capsys):
    t, i = _different_blocks(empty_dir)
    assert main(["plan", "--target", str(t), "--initial", str(i), "--out", "p.json"]) in (0, 1)
    lines = errors_of(capsys)
    assert any(
        line.startswith("warning: ") and "t.json needs 1 cube more than" in line for line in lines
    ), lines
    if not (empty_dir / "p.json").exists():  # every detection lacked a partner: one error line
        assert lines[-1].startswith("scl plan: error: nothing to plan"), lines


def _rendered_cube(resolution: int = 32):
    import numpy as np

    from scl.sim.camera import default_rig
    from scl.sim.world import World

    with World() as world:
        world.spawn_scene(scene(obj(0, "cube", (0, 0, 0.015))))
        return world.observe(default_rig(resolution=resolution), rng=np.random.default_rng(0))


def test_a_capture_with_fewer_views_is_warned_about():
    from scl.core.observation import Observation
    from scl.run import SceneInput, input_warnings

    two_views = Observation(frames=_rendered_cube().frames[:2])
    warnings = input_warnings(SceneInput(two_views, None), SceneInput(two_views, None), ("t", "i"))
    assert warnings == [
        f"{name}: 2 camera(s); the models were trained on 3 views, so blocks the missing views "
        "saw may be missed"
        for name in ("t", "i")
    ]


def test_a_capture_whose_depth_is_all_zero_is_a_one_line_error(empty_dir, capsys):
    """What a real camera gives when it sees nothing (defect 1)."""
    import numpy as np
    from PIL import Image

    write_capture(_rendered_cube(), empty_dir / "cap")
    for depth in (empty_dir / "cap").glob("camera_*/depth.png"):
        Image.fromarray(np.zeros((32, 32), dtype=np.uint16)).save(depth)
    args = ["plan", "--target", "cap", "--initial", "cap", "--out", "p.json"]
    assert_refused(capsys, args, 1, "no object detected (0 of 3072 depth pixels valid)")
    assert not (empty_dir / "p.json").exists()


def test_a_capture_with_a_camera_folder_missing_is_refused(empty_dir, capsys):
    import shutil

    write_capture(_rendered_cube(), empty_dir / "cap")
    shutil.rmtree(empty_dir / "cap" / "camera_1")
    args = ["plan", "--target", "cap", "--initial", "cap", "--out", "p.json"]
    assert_refused(capsys, args, 1, "camera_1 is missing")
    assert not (empty_dir / "p.json").exists()


# -- 8. numbers ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["evaluate", "--num-scenes", "1", "--seed", "0", "--wall-budget", "nan"], "finite"),
        (["evaluate", "--num-scenes", "1", "--seed", "0", "--wall-budget", "0"], "must be > 0"),
        (["evaluate", "--num-scenes", "1", "--seed", "0", "--wall-budget", "-5"], "must be > 0"),
        (["evaluate", "--num-scenes", "1", "--seed", "0", "--wall-budget", "inf"], "finite"),
        (["evaluate", "--num-scenes", "0", "--seed", "0"], "must be >= 1"),
        (["evaluate-graph", "--data", ".", "--threshold", "nan"], "finite"),
        (["evaluate-graph", "--data", ".", "--threshold", "1.5"], "must be <= 1"),
        (["evaluate-graph", "--data", ".", "--limit", "0"], "must be >= 1"),
        (["render", "--scene", "s.json", "--out", "c", "--center", "nan", "0"], "finite"),
        (["render", "--scene", "s.json", "--out", "c", "--center", "0", "1e300"], "<= 10"),
        (["render", "--scene", "s.json", "--out", "c", "--resolution", "100000"], "<= 2048"),
        (["render", "--scene", "s.json", "--out", "c", "--resolution", "8"], ">= 16"),
        (["train", "segmenter", "--data", ".", "--out", "w.safetensors", "--lr", "nan"], "finite"),
        (["train", "segmenter", "--data", ".", "--out", "w.safetensors", "--lr", "0"], "> 0"),
        (
            ["train", "dependency", "--data", ".", "--out", "w.safetensors", "--translate", "-1"],
            ">= 0",
        ),
        (
            ["train", "dependency", "--data", ".", "--out", "w.safetensors", "--epochs", "0"],
            ">= 1",
        ),
        (["generate", "--num-scenes", "1", "--seed", "0", "--out", "g", "--workers", "0"], ">= 1"),
        (["evaluate-perception", "--data", ".", "--noise-seed", "-3"], ">= 0"),
        (["train", "segmenter", "--data", ".", "--out", "w.safetensors", "--lr", "-1e-3"], "> 0"),
        (["evaluate", "--num-scenes", "1", "--seed", "0", "--wall-budget", "-inf"], "finite"),
    ],
)
def test_numbers_are_checked_before_any_work(args, needle, empty_dir, capsys):
    usage_error(capsys, args, needle)
    assert not list(empty_dir.iterdir())


def test_an_empty_graph_dataset_is_refused(empty_dir, capsys):
    from scl.data.generate import DatasetSettings, generate_dataset

    generate_dataset(
        empty_dir / "d",
        DatasetSettings(num_scenes=1, seed=0, objects=(3, 3), levels=(1, 1), resolution=32),
        progress=False,
    )
    (empty_dir / "d" / "scenes" / "000000.json").unlink()  # the index is no longer complete
    assert main(["evaluate-graph", "--data", "d", "--json"]) == 1
    lines = errors_of(capsys)
    assert len(lines) == 1 and "no scenes" in lines[0], lines


# -- 9. datasets made without observations --------------------------------------------------
def test_datasets_without_observations_are_refused_where_images_are_needed(empty_dir, capsys):
    from scl.data.generate import DatasetSettings, generate_dataset

    generate_dataset(
        empty_dir / "d",
        DatasetSettings(num_scenes=1, seed=0, objects=(3, 3), levels=(1, 1), observations=False),
        progress=False,
    )
    for args, purpose in (
        (["evaluate-perception", "--data", "d"], "evaluate perception on"),
        (["train", "segmenter", "--data", "d", "--out", "w.safetensors"], "train on"),
        (["train", "dependency", "--data", "d", "--out", "w.safetensors"], "node features"),
    ):
        assert_refused(capsys, args, 1, "generated with --no-observations", purpose)
    assert not (empty_dir / "d" / "cache").exists() and not (empty_dir / "w.safetensors").exists()


# -- 10, 11. hand-written scenes ------------------------------------------------------------
def test_the_oracle_plans_a_hand_written_initial_scene(empty_dir, capsys):
    write_scene(scene(obj(0, "cube", (0, 0, 0.015)), obj(1, "cube", (0, 0, 0.045)), deps=[(1, 0)]),
                empty_dir / "t.json")  # fmt: skip
    write_scene(scene(obj(5, "cube", (0.0, 0.4, 0.015)), obj(9, "cube", (0.1, 0.4, 0.015))),
                empty_dir / "i.json")  # fmt: skip
    args = ["plan", "--target", "t.json", "--initial", "i.json", "--planner", "oracle"]
    assert main([*args, "--out", "p.json"]) == 0
    plan = json.loads((empty_dir / "p.json").read_text())
    assert [s["target_object"] for s in plan["steps"]] == [0, 1]
    assert sorted(s["initial_object"] for s in plan["steps"]) == [5, 9]
    assert errors_of(capsys) == []  # a scene that stands gets no warning


def test_a_scene_that_cannot_stand_is_planned_with_a_warning(empty_dir, capsys):
    write_scene(scene(obj(0, "cube", (0, 0, 0.015)), obj(1, "cube", (0, 0, 0.2)), deps=[(1, 0)]),
                empty_dir / "t.json")  # fmt: skip
    args = ["plan", "--target", "t.json", "--planner", "oracle", "--out", "p.json"]
    assert main(args) == 0
    lines = errors_of(capsys)
    assert any(line.startswith("warning: t.json: object 1 (cube)") for line in lines), lines
    assert (empty_dir / "p.json").exists()


def test_coordinates_far_outside_the_workspace_are_refused(empty_dir, capsys):
    (empty_dir / "far.json").write_text(json.dumps({
        "format": "scl.scene/1",
        "objects": [{"id": 0, "shape": "cube", "position": [1e300, 0, 0.015],
                     "orientation": [0, 0, 0, 1]}],
    }))  # fmt: skip
    assert_refused(capsys, ["render", "--scene", "far.json", "--out", "c"], 1,
                   "far.json: objects[0].position", "outside the workspace")  # fmt: skip
    assert not (empty_dir / "c").exists()


def test_plan_shows_its_stages(scene_pair, empty_dir, capsys):
    args = ["plan", "--target", str(scene_pair / "target.json"), "--initial",
            str(scene_pair / "initial.json"), "--out", "p.json"]  # fmt: skip
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "... rendering the scene files" in err and "... perceiving both scenes" in err
    assert main([*args, "--quiet", "--json"]) == 0
    printed = capsys.readouterr()
    assert "... " not in printed.err
    assert json.loads(printed.out)["steps"] >= 1  # --json: only the summary on stdout
