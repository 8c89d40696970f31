"""Issue 24's exercise, repeated: bad inputs a new user makes, through the real ``scl`` program,
each from an empty folder.

Every case runs ``scl ARGS`` as its own process in a fresh copy of a folder of prepared inputs
(scene files, capture folders, a dataset without images, a file and a folder in the way) and
records the exit code, the lines on stderr (progress removed), whether a Python traceback
appeared, and which files the command left behind. A case passes when no traceback appears, a
refusal is one error line with a non-zero exit code, and a refused command leaves nothing.
Expected successes (a warning, a capped worker count) are listed too, with their warning.

Usage::

    .venv/bin/python benchmarks/bad_input_sweep.py --out docs/results/bad_input.json
"""

from __future__ import annotations

import argparse
import json
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scl.core.provenance import git_commit, portable_command


@dataclass(frozen=True)
class Case:
    """One command: ``defect`` is the item of issue 24 it reproduces ("" for other bad input);
    ``refused``: whether the right answer is a refusal (else a success, maybe with a warning)."""

    defect: str
    args: tuple[str, ...]
    refused: bool = True
    interrupt_after_s: float | None = None  # ^C (SIGINT) this long after the start


def _cases() -> list[Case]:
    c = []

    def add(defect: str, *args: str, refused: bool = True, interrupt: float | None = None) -> None:
        c.append(Case(defect, args, refused, interrupt))

    # 1. nothing detected
    add("1", "plan", "--target", "zero.json", "--out", "p.json")
    add("1", "plan", "--target", "cap_zero", "--initial", "cap", "--out", "p.json")
    # 2. workers
    add("2", "generate", "--num-scenes", "1", "--seed", "0", "--out", "g", "--workers", "1000",
        "--no-observations", "--objects", "3-4", "--levels", "1-2", refused=False)  # fmt: skip
    # 3. outputs
    add("3", "plan", "--target", "t.json", "--out", "adir")
    add("3", "run", "--target", "t.json", "--planner", "oracle", "--out", "adir")
    add("3", "evaluate", "--planner", "oracle", "--num-scenes", "1", "--seed", "0", "--out",
        "afile.txt", "--json")  # fmt: skip
    add("3", "evaluate", "--planner", "oracle", "--num-scenes", "1", "--seed", "0", "--out",
        "summary.json")  # fmt: skip
    for cmd in (["render", "--scene", "t.json"], ["plan", "--target", "t.json"],
                ["run", "--target", "t.json"], ["demo"]):  # fmt: skip
        add("3", *cmd, "--out", "/proc/x")
        add("3", *cmd, "--out", "afile.txt/sub")
    add("3", "train", "segmenter", "--data", "noobs", "--out", "/proc/x.safetensors")
    add("3", "train", "segmenter", "--data", "noobs", "--out", "w.pt")
    add("3", "demo", "--out", "afile.txt")
    add("3", "generate", "--num-scenes", "1", "--seed", "0", "--out", "afile.txt")
    # 4. negative seeds
    add("4", "generate", "--num-scenes", "1", "--seed", "-1", "--out", "g")
    add("4", "plan", "--target", "t.json", "--seed", "-1", "--out", "p.json")
    add("4", "evaluate", "--num-scenes", "1", "--seed", "-1")
    add("4", "demo", "--seed", "-1")
    add("4", "run", "--target", "t.json", "--seed", "-1", "--out", "r.json")
    # 5. ranges
    for cmd in (["generate", "--out", "g"], ["evaluate"]):
        base = [*cmd, "--num-scenes", "1", "--seed", "0"]
        add("5", *base, "--levels", "10-12")
        add("5", *base, "--objects", "300-300")
        add("5", *base, "--objects", "3-9", "--levels", "5")
        add("5", *base, "--objects", "10-8")
    # 6. ^C: resumable commands keep what is done, the others write nothing
    add("6", "evaluate", "--planner", "oracle", "--num-scenes", "20", "--seed", "0", "--objects",
        "3-4", "--levels", "2", "--out", "ev", interrupt=15.0)  # fmt: skip
    add("6", "evaluate", "--planner", "oracle", "--num-scenes", "4", "--seed", "0", interrupt=8.0)
    add("6", "run", "--target", "t.json", "--planner", "oracle", "--out", "r.json", interrupt=4.0)
    add("6", "plan", "--target", "t.json", "--out", "p.json", interrupt=5.0)
    add("6", "generate", "--num-scenes", "50", "--seed", "0", "--out", "g", "--workers", "2",
        interrupt=8.0)  # fmt: skip
    # 7. short plans
    add("7", "plan", "--target", "differ_t.json", "--initial", "differ_i.json", "--planner",
        "oracle", "--out", "p.json")  # fmt: skip
    add("7", "plan", "--target", "cap_missing", "--initial", "cap", "--out", "p.json")
    # 8. numbers
    ev = ["evaluate", "--planner", "oracle", "--num-scenes", "1", "--seed", "0"]
    for value in ("nan", "0", "-1", "inf"):
        add("8", *ev, "--wall-budget", value)
    for value in ("nan", "1.5", "-0.1"):
        add("8", "evaluate-graph", "--data", "noobs", "--threshold", value)
    add("8", "evaluate-graph", "--data", "noobs", "--limit", "0")
    add("8", "render", "--scene", "t.json", "--out", "c", "--center", "nan", "0")
    add("8", "render", "--scene", "t.json", "--out", "c", "--center", "0", "1e300")
    for value in ("100000", "8", "x"):
        add("8", "render", "--scene", "t.json", "--out", "c", "--resolution", value)
    for value in ("nan", "0", "-1e-3", "inf"):
        add("8", "train", "segmenter", "--data", "noobs", "--out", "w.safetensors", "--lr", value)
    add("8", "train", "dependency", "--data", "noobs", "--out", "w.safetensors", "--epochs", "0")
    add("8", "train", "dependency", "--data", "noobs", "--out", "w.safetensors",
        "--translate", "nan")  # fmt: skip
    add("8", "generate", "--num-scenes", "0", "--seed", "0", "--out", "g")
    add("8", "generate", "--num-scenes", "1", "--seed", "0", "--out", "g", "--workers", "0")
    # 9. datasets without observations
    add("9", "evaluate-perception", "--data", "noobs")
    add("9", "train", "segmenter", "--data", "noobs", "--out", "w.safetensors")
    add("9", "train", "classifier", "--data", "noobs", "--out", "w.safetensors")
    add("9", "train", "dependency", "--data", "noobs", "--out", "w.safetensors")
    add("9", "evaluate-graph", "--data", "noobs")
    # 10. hand-written initial scene
    add("10", "plan", "--target", "pair_t.json", "--initial", "pair_i.json", "--planner",
        "oracle", "--out", "p.json", refused=False)  # fmt: skip
    # 11. lower severity
    add("11", "plan", "--target", "floating.json", "--planner", "oracle", "--out", "p.json",
        refused=False)  # fmt: skip
    add("11", "plan", "--target", "overlap.json", "--planner", "oracle", "--out", "p.json",
        refused=False)  # fmt: skip
    add("11", "plan", "--target", "cap_mm", "--initial", "cap", "--out", "p.json")
    add("11", "render", "--scene", "far.json", "--out", "c")
    # other bad input (the readers', kept working)
    add("", "plan", "--target", "nope.json", "--out", "p.json")
    add("", "plan", "--target", "malformed.json", "--out", "p.json")
    add("", "render", "--scene", "blob.json", "--out", "c")
    add("", "plan", "--target", "adir", "--out", "p.json")
    add("", "run", "--target", "cap", "--out", "r.json")
    add("", "plan", "--target", "cap", "--out", "p.json")
    add("", "evaluate", "--planner", "nope", "--num-scenes", "1", "--seed", "0")
    add("", "train", "segmenter", "--data", "nope", "--out", "w.safetensors")
    add("", "evaluate-graph", "--data", "noobs", "--weights", "nope.safetensors")
    add("", "generate", "--num-scenes", "x", "--seed", "0", "--out", "g")
    add("", "generate", "--seed", "0", "--out", "g")
    add("", "nonsense")
    return c


def _prepare(folder: Path) -> None:
    """The inputs the cases name, made once."""
    from scl.core.capture import write_capture
    from scl.core.geometry import Pose
    from scl.core.scene import ObjectSpec, SceneSpec, write_scene
    from scl.data.generate import DatasetSettings, generate_dataset
    from scl.scenes.generator import GeneratorConfig, StructureGenerator
    from scl.sim.camera import default_rig
    from scl.sim.world import World

    def spec(oid, shape, xyz):
        return ObjectSpec(oid, shape, Pose.from_arrays(xyz, (0.0, 0.0, 0.0, 1.0)))

    with StructureGenerator(GeneratorConfig(objects=(4, 5), levels=(2, 2))) as gen:
        write_scene(gen.generate(11).scene, folder / "t.json")
    write_scene(SceneSpec(()), folder / "zero.json")
    write_scene(SceneSpec((spec(0, "cube", (0, 0, 0.015)), spec(1, "cube", (0.1, 0, 0.015)))),
                folder / "differ_t.json")  # fmt: skip
    write_scene(SceneSpec((spec(0, "cube", (0, 0.4, 0.015)), spec(1, "cylinder",
                (0.1, 0.4, 0.03)))), folder / "differ_i.json")  # fmt: skip
    write_scene(SceneSpec((spec(0, "cube", (0, 0, 0.015)), spec(1, "cube", (0, 0, 0.045))),
                ((1, 0),)), folder / "pair_t.json")  # fmt: skip
    write_scene(SceneSpec((spec(4, "cube", (0, 0.4, 0.015)), spec(7, "cube", (0.1, 0.4, 0.015)))),
                folder / "pair_i.json")  # fmt: skip
    write_scene(SceneSpec((spec(0, "cube", (0, 0, 0.015)), spec(1, "cube", (0, 0, 0.2))),
                ((1, 0),)), folder / "floating.json")  # fmt: skip
    write_scene(SceneSpec((spec(0, "cube", (0, 0, 0.015)), spec(1, "cube", (0.01, 0, 0.015)))),
                folder / "overlap.json")  # fmt: skip
    far = {"format": "scl.scene/1", "objects": [{"id": 0, "shape": "cube", "position":
           [1e300, 0, 0.015], "orientation": [0, 0, 0, 1]}]}  # fmt: skip
    (folder / "far.json").write_text(json.dumps(far))
    (folder / "malformed.json").write_text('{"format": "scl.scene/1", "objects": [')
    (folder / "blob.json").write_text(
        '{"format": "scl.scene/1", "objects": [{"id": 0, "shape": "blob"}]}'
    )
    with World() as world:
        world.spawn_scene(SceneSpec((spec(0, "cube", (0, 0, 0.015)),)))
        obs = world.observe(default_rig(resolution=128), rng=np.random.default_rng(0))
    write_capture(obs, folder / "cap")
    write_capture(obs, folder / "cap_missing")
    shutil.rmtree(folder / "cap_missing" / "camera_1")
    write_capture(obs, folder / "cap_zero")
    for depth in (folder / "cap_zero").glob("camera_*/depth.png"):
        from PIL import Image

        Image.fromarray(np.zeros((128, 128), dtype=np.uint16)).save(depth)
    write_capture(obs, folder / "cap_mm", depth_format="npy")
    for depth in (folder / "cap_mm").glob("camera_*/depth.npy"):
        np.save(depth, (np.load(depth) * 1000).astype(np.float32))
    generate_dataset(
        folder / "noobs",
        DatasetSettings(num_scenes=1, seed=0, objects=(3, 3), levels=(1, 1), observations=False),
        progress=False,
    )
    (folder / "afile.txt").write_text("keep me\n")
    (folder / "adir").mkdir()


def _listing(folder: Path) -> dict[str, int]:
    return {
        str(p.relative_to(folder)): p.stat().st_size if p.is_file() else -1
        for p in sorted(folder.rglob("*"))
    }


def _stderr_lines(text: str) -> list[str]:
    keep = []
    for line in text.replace("\r", "\n").splitlines():
        if not line.strip() or line.startswith("... ") or "pybullet build time" in line:
            continue
        if "scene/s]" in line or "s/scene]" in line or "it/s]" in line:
            continue
        keep.append(line)
    return keep


def run_case(case: Case, template: Path, scl: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp) / "w"
        shutil.copytree(template, work)
        before = _listing(work)
        t0 = time.perf_counter()
        process = subprocess.Popen(
            [scl, *case.args], cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        if case.interrupt_after_s is not None:
            time.sleep(case.interrupt_after_s)
            process.send_signal(signal.SIGINT)
        stdout, stderr = process.communicate(timeout=600)
        done = subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)
        after = _listing(work)
        kept = _interrupted_keeps(case, work) if case.interrupt_after_s is not None else None
    lines = _stderr_lines(done.stderr)
    errors = [line for line in lines if ": error: " in line]
    left = sorted(set(after) - set(before))
    changed = sorted(k for k in before if k in after and after[k] != before[k])
    traceback = "Traceback (most recent call last)" in done.stderr
    if case.interrupt_after_s is not None:  # what a resumable command saved is kept
        resumable = kept is not None
        ok = not traceback and done.returncode == 130 and len(lines) >= 1
        ok = ok and ("rerun the same command" in lines[-1]) == resumable
        ok = ok and (resumable or not left)
    elif case.refused:
        ok = not traceback and done.returncode != 0 and len(errors) == 1 and not left
        ok = ok and not changed
    else:
        ok = not traceback and done.returncode == 0
    return {
        "defect": case.defect,
        "command": "scl " + " ".join(case.args),
        "expected": "refused" if case.refused else "runs",
        "exit_code": done.returncode,
        "stderr": lines[-4:],
        "traceback": traceback,
        "left_behind": left[:10],
        "changed": changed[:10],
        "interrupted_after_s": case.interrupt_after_s,
        "kept_after_interrupt": kept,
        "ok": ok,
        "seconds": round(time.perf_counter() - t0, 1),
    }


def _interrupted_keeps(case: Case, work: Path) -> str | None:
    """What an interrupted resumable command kept (``None`` for the others)."""
    if case.args[0] == "evaluate" and "--out" in case.args:
        episodes = work / "ev" / "episodes.jsonl"
        count = len(episodes.read_text().splitlines()) if episodes.exists() else 0
        return f"{count} episode record(s)"
    if case.args[0] == "generate":
        manifest = json.loads((work / "g" / "manifest.json").read_text())
        scenes = len(list((work / "g" / "scenes").glob("*.json")))
        return f"manifest state {manifest['counts']['state']!r}, {scenes} scenes"
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/results/bad_input.json"))
    parser.add_argument("--scl", default=str(Path(sys.executable).with_name("scl")))
    args = parser.parse_args(argv)
    command = portable_command("benchmarks/bad_input_sweep.py", argv or sys.argv[1:])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        template = Path(tmp) / "inputs"
        template.mkdir()
        _prepare(template)
        for case in _cases():
            row = run_case(case, template, args.scl)
            rows.append(row)
            status = "ok " if row["ok"] else "BAD"
            print(f"{status} {row['exit_code']:>3} {row['command']}: {row['stderr'][-1:]}")
    summary = {
        "command": command,
        "commit": git_commit(),
        "cases": len(rows),
        "ok": sum(r["ok"] for r in rows),
        "tracebacks": sum(r["traceback"] for r in rows),
        "left_files": sum(  # refusals that created or changed a file (^C to a resumable command
            # keeps what it finished, by design: not counted)
            bool(r["left_behind"] or r["changed"])
            for r in rows
            if r["expected"] == "refused" and r["kept_after_interrupt"] is None
        ),
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=1) + "\n")
    print(f"{summary['ok']} of {summary['cases']} as expected, {summary['tracebacks']} tracebacks")
    return 0 if summary["ok"] == summary["cases"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
