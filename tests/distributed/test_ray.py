"""The same seeds give the same scenes and episode records on local processes and on Ray, with a
worker killed mid-run on either (a local Ray instance with 2 CPUs, started here)."""

from __future__ import annotations

import hashlib
import json

import pytest

from scl.data.generate import DatasetSettings, generate_dataset
from scl.data.storage import DatasetPaths, read_record
from scl.distributed.backends import FAULT_VARIABLE
from scl.evaluation.episodes import without_wall_clock
from scl.run import evaluate_planner

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'scl[ray]')")

pytestmark = pytest.mark.slow  # Ray's start-up and worker processes: ~1 min on 2 shared cores


@pytest.fixture(scope="module")
def local_ray():
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        configure_logging=False,
        log_to_driver=False,
        object_store_memory=100 * 1024**2,
    )
    yield
    ray.shutdown()


def scene_hashes(root, count: int) -> list[str]:
    """One hash per index over its scene files and target renders."""
    paths = DatasetPaths(root)
    out = []
    for i in range(count):
        h = hashlib.sha256(paths.scene(i).read_bytes() + paths.initial(i).read_bytes())
        for frame in read_record(paths, i).target_observation.frames:
            h.update(frame.rgb.tobytes() + frame.depth_m.tobytes())
        out.append(h.hexdigest())
    return out


def test_generate_on_ray_equals_local_with_a_worker_killed(local_ray, tmp_path, monkeypatch):
    settings = DatasetSettings(num_scenes=4, seed=5, objects=(3, 4), levels=(2, 2), resolution=32)
    local = generate_dataset(tmp_path / "local", settings, workers=1, progress=False)
    monkeypatch.setenv(FAULT_VARIABLE, f"2:{tmp_path / 'killed'}")
    on_ray = generate_dataset(tmp_path / "ray", settings, workers=2, progress=False, backend="ray")
    assert (tmp_path / "killed").exists()  # a Ray worker died holding scene 2
    assert on_ray.workers == 2 and on_ray.backend == "ray"
    assert local.generated == on_ray.generated == 4  # every scene once: no duplicates
    assert scene_hashes(tmp_path / "ray", 4) == scene_hashes(tmp_path / "local", 4)
    manifest = json.loads((tmp_path / "ray" / "manifest.json").read_text())
    assert manifest["counts"]["state"] == "complete" and manifest["counts"]["scenes"] == 4


def test_evaluate_records_are_the_same_on_every_backend(local_ray, tmp_path, monkeypatch):
    def evaluate(name, num_scenes, **kw):
        return evaluate_planner(
            "oracle", num_scenes, (3, 4), (2, 2), 0, progress=False, out=tmp_path / name, **kw
        )

    def rows(name):
        lines = (tmp_path / name / "episodes.jsonl").read_text().splitlines()
        return [json.loads(line) for line in lines]

    # local processes, a worker killed holding episode 1, then resumed with one more episode
    monkeypatch.setenv(FAULT_VARIABLE, f"1:{tmp_path / 'killed-local'}")
    evaluate("local", 2, workers=2)
    assert (tmp_path / "killed-local").exists()
    first = (tmp_path / "local" / "episodes.jsonl").read_text()
    local = evaluate("local", 3, workers=2)
    assert (tmp_path / "local" / "episodes.jsonl").read_text().startswith(first)  # skipped
    # Ray, a worker killed holding episode 0
    monkeypatch.setenv(FAULT_VARIABLE, f"0:{tmp_path / 'killed-ray'}")
    on_ray = evaluate("ray", 3, workers=2, backend="ray")
    assert (tmp_path / "killed-ray").exists()
    # and in the driver's own process, one episode after another
    evaluate("inline", 3, workers=1)
    names = ("inline", "local", "ray")
    for name in names:  # every episode exactly once
        assert sorted(r["index"] for r in rows(name)) == [0, 1, 2]
    by_index = {name: {r["index"]: without_wall_clock(r) for r in rows(name)} for name in names}
    assert by_index["local"] == by_index["ray"] == by_index["inline"]
    for key in ("success_rate", "completion_rate", "position_error", "orientation_error_sym"):
        assert local[key] == on_ray[key]
    assert [e["index"] for e in on_ray["episodes"]] == [0, 1, 2]  # summary in index order
