import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from scl.core.errors import DatasetError
from scl.data.generate import DatasetSettings, generate_dataset
from scl.data.storage import DatasetPaths, read_record

ARGS = ["--num-scenes", "6", "--seed", "5", "--resolution", "48", "--objects", "8-9", "--quiet"]


def scl(*args, **kw):
    return subprocess.run(
        [sys.executable, "-m", "scl.cli", *args], capture_output=True, text=True, **kw
    )


def contents(root: Path) -> dict[str, str]:
    paths = DatasetPaths(root)
    out = {}
    for i in range(6):
        rec = read_record(paths, i)
        frame = rec.target_observation.frames[0]
        out[f"{i}"] = (
            paths.scene(i).read_text(),
            paths.initial(i).read_text(),
            frame.rgb.tobytes(),
        )
    return out


@pytest.mark.slow
def test_killed_run_resumes_to_the_same_dataset(tmp_path):
    reference = tmp_path / "ref"
    assert scl("generate", *ARGS, "--out", str(reference)).returncode == 0
    resumed = tmp_path / "resumed"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "scl.cli",
            "generate",
            *ARGS,
            "--workers",
            "2",
            "--out",
            str(resumed),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.time() + 120
    while time.time() < deadline and len(list((resumed / "scenes").glob("*.json"))) < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done_before = len(list((resumed / "scenes").glob("*.json")))
    assert 2 <= done_before < 6
    result = scl("generate", *ARGS, "--workers", "2", "--out", str(resumed))
    assert result.returncode == 0, result.stderr
    assert f"{done_before} already complete" in result.stdout
    assert contents(resumed) == contents(reference)
    manifest = json.loads((resumed / "manifest.json").read_text())
    assert manifest["counts"]["scenes"] == 6 and manifest["counts"]["state"] == "complete"
    ref_manifest = json.loads((reference / "manifest.json").read_text())
    assert manifest["counts"]["attempts"] == ref_manifest["counts"]["attempts"]
    assert not list(resumed.glob("*/*.tmp"))


def test_manifest_settings_mismatch_is_refused_and_nothing_is_lost(tmp_path):
    settings = DatasetSettings(num_scenes=1, seed=1, resolution=32, initial=False)
    generate_dataset(tmp_path, settings, progress=False)
    before = (tmp_path / "scenes" / "000000.json").read_text()
    with pytest.raises(DatasetError, match="different settings"):
        generate_dataset(
            tmp_path, DatasetSettings(num_scenes=1, seed=2, resolution=32), progress=False
        )
    assert (tmp_path / "scenes" / "000000.json").read_text() == before


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--num-scenes", "0", "--seed", "1"], "--num-scenes"),
        (["--num-scenes", "2", "--seed", "1", "--objects", "9-8"], "--objects"),
        (["--num-scenes", "2", "--seed", "1", "--levels", "0-2"], "--levels"),
        (["--num-scenes", "2", "--seed", "1", "--workers", "0"], "--workers"),
        (["--num-scenes", "2", "--seed", "x"], "--seed"),
        (["--num-scenes", "2", "--seed", "1", "--objects", "2-2", "--levels", "3-3"], "levels"),
    ],
)
def test_bad_input_gets_a_one_line_error(tmp_path, args, message):
    result = scl("generate", *args, "--out", str(tmp_path / "d"))
    assert result.returncode != 0
    lines = [ln for ln in result.stderr.splitlines() if ln and "pybullet build time" not in ln]
    assert len(lines) == 1 and message in lines[0], result.stderr


def test_unwritable_out_is_a_one_line_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    result = scl("generate", "--num-scenes", "1", "--seed", "1", "--out", str(blocker / "sub"))
    assert result.returncode == 2  # an option refused before any work (like argparse's)
    assert f"{blocker} is a file, not a folder" in result.stderr


def test_family_is_a_setting_of_the_dataset(tmp_path):
    out = tmp_path / "d"
    small = ["--num-scenes", "1", "--seed", "3", "--objects", "4-6", "--levels", "2-2", "--quiet"]
    fast = ["--no-observations", "--no-initial", "--out", str(out)]
    result = scl("generate", *small, "--family", "compact", *fast)
    assert result.returncode == 0, result.stderr
    scene = json.loads((out / "scenes" / "000000.json").read_text())
    assert scene["meta"]["family"] == "compact" and scene["meta"]["num_levels"] == 2
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["settings"]["family"] == "compact"
    refused = scl("generate", *small, *fast)  # the default family is algorithm1
    assert refused.returncode != 0 and "different settings (family)" in refused.stderr
    bad = scl("generate", *small, "--family", "igloo", *fast)
    assert bad.returncode == 2 and "--family" in bad.stderr


def test_datasets_from_before_families_resume_as_algorithm1(tmp_path):
    settings = DatasetSettings(num_scenes=1, seed=1, resolution=32, observations=False)
    generate_dataset(tmp_path, settings, progress=False)
    manifest_path = tmp_path / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    del manifest["settings"]["family"]
    manifest_path.write_text(json.dumps(manifest))
    summary = generate_dataset(tmp_path, settings, progress=False)
    assert summary.skipped_complete == 1
    with pytest.raises(DatasetError, match="family"):
        generate_dataset(tmp_path, replace(settings, family="mixed"), progress=False)


def test_a_worker_killed_mid_run_leaves_every_scene_exactly_once(tmp_path):
    """``scl generate --workers 2`` with the worker that starts scene 3 killed (SIGKILL): the
    run completes, its shard runs again, and the dataset is the one a single process makes."""
    small = ["--num-scenes", "5", "--seed", "5", "--resolution", "32", "--objects", "3-4",
             "--levels", "2-2", "--quiet"]  # fmt: skip
    reference = generate_dataset(
        tmp_path / "ref",
        DatasetSettings(num_scenes=5, seed=5, objects=(3, 4), levels=(2, 2), resolution=32),
        progress=False,
    )
    env = {**os.environ, "SCL_FAULT_KILL_SHARD": f"3:{tmp_path / 'killed'}"}
    result = scl("generate", *small, "--workers", "2", "--out", str(tmp_path / "run"), env=env)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "killed").exists()  # the hook fired: a worker died holding scene 3
    assert "5 generated, 0 already complete" in result.stdout  # each scene counted once
    paths, ref = DatasetPaths(tmp_path / "run"), DatasetPaths(tmp_path / "ref")
    assert sorted(p.name for p in (tmp_path / "run" / "scenes").iterdir()) == sorted(
        p.name for p in (tmp_path / "ref" / "scenes").iterdir()
    )  # no gaps, nothing extra
    for i in range(reference.generated):
        assert paths.scene(i).read_text() == ref.scene(i).read_text()
        assert paths.initial(i).read_text() == ref.initial(i).read_text()
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["counts"]["state"] == "complete" and manifest["counts"]["scenes"] == 5
    assert not list((tmp_path / "run").glob("*/*.tmp"))


def test_a_resumed_run_cuts_only_the_unfinished_indices_into_shards(tmp_path, monkeypatch):
    from scl.distributed import backends

    settings = DatasetSettings(
        num_scenes=2, seed=3, objects=(3, 4), levels=(2, 2), observations=False, initial=False
    )
    first = generate_dataset(tmp_path, settings, progress=False)
    assert (first.generated, first.skipped_complete) == (2, 0)
    cut = []
    real = backends.make_shards

    def recording(indices, size=1):
        cut.append(list(indices))
        return real(cut[-1], size)

    monkeypatch.setattr(backends, "make_shards", recording)
    again = generate_dataset(tmp_path, replace(settings, num_scenes=4), progress=False)
    assert cut == [[2, 3]]  # finished indices 0 and 1 are not run again
    assert (again.generated, again.skipped_complete) == (2, 2)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["counts"]["scenes"] == 4 and manifest["counts"]["state"] == "complete"
