"""The shard executors (scl.distributed.backends) on a cheap task: retries, a killed worker,
failures reported, bad backends refused before any work."""

from __future__ import annotations

from collections import Counter

import pytest

from distributed.shard_tasks import SquareTask
from scl.distributed import backends
from scl.distributed.backends import (
    BackendError,
    BackendSpec,
    FaultHook,
    Shard,
    make_shards,
    open_runner,
)


def test_shards_are_consecutive_runs_keyed_by_their_first_index():
    assert make_shards([5, 1, 2, 3, 2], 2) == [Shard(1, (1, 2)), Shard(3, (3, 5))]
    assert make_shards([], 3) == []
    with pytest.raises(ValueError):
        make_shards([1], 0)


def _run(spec: BackendSpec, task: SquareTask, count: int, size: int = 1):
    shards = make_shards(range(count), size)
    with open_runner(spec, task, len(shards), quiet=True) as runner:
        return runner.workers, list(runner.run(shards))


def test_in_process_runner_retries_then_reports_a_failing_shard():
    workers, outcomes = _run(BackendSpec("local", 1), SquareTask(bad=(2,)), 4)
    assert workers == 1
    by_key = {o.shard.key: o for o in outcomes}
    assert sorted(by_key) == [0, 1, 2, 3]
    assert by_key[2].error == "ValueError: item 2 is bad" and by_key[2].attempts == 3
    assert [by_key[k].result[0][:2] for k in (0, 1, 3)] == [(0, 0), (1, 1), (3, 9)]


def test_a_killed_worker_is_replaced_and_its_shard_runs_again(tmp_path):
    hook = FaultHook(2, str(tmp_path / "killed"))  # the shard (2, 3)
    spec = BackendSpec("local", 2, fault=hook)
    workers, outcomes = _run(spec, SquareTask(out=str(tmp_path)), 8, size=2)
    assert workers == 2 and (tmp_path / "killed").exists()  # the hook fired
    assert all(o.ok for o in outcomes)
    # every item exactly once in the results: no duplicates, no gaps
    items = [r[0] for o in outcomes for r in o.result]
    assert sorted(items) == list(range(8))
    assert {o.shard.key: o.attempts for o in outcomes}[2] == 2  # shard (2, 3) ran twice
    # the killed attempt died before running: each item ran exactly once
    runs = Counter(int(x) for x in (tmp_path / "runs.txt").read_text().split())
    assert runs == Counter(range(8))


def test_worker_processes_report_failures_and_finish_the_rest():
    workers, outcomes = _run(BackendSpec("local", 2, max_attempts=2), SquareTask(bad=(1,)), 5)
    assert workers == 2
    failed = [o for o in outcomes if not o.ok]
    assert [(o.shard.key, o.attempts, o.error) for o in failed] == [
        (1, 2, "ValueError: item 1 is bad")
    ]
    assert "Traceback" in failed[0].detail
    assert sorted(o.shard.key for o in outcomes if o.ok) == [0, 2, 3, 4]


def test_bad_backends_are_refused_before_work(monkeypatch):
    assert backends.backend_problem("local", None) is None
    assert "needs --backend ray" in backends.backend_problem("local", "auto")
    assert "must be one of" in backends.backend_problem("spark", None)
    monkeypatch.setattr(backends, "ray_available", lambda: False)
    problem = backends.backend_problem("ray", None)
    assert problem == "--backend ray: Ray is not installed; install it with pip install 'scl[ray]'"
    with pytest.raises(BackendError, match="Ray is not installed"):
        open_runner(BackendSpec("ray", 2), SquareTask(), 2)


@pytest.mark.parametrize("command", ["generate", "evaluate"])
def test_backend_ray_without_ray_is_a_one_line_usage_error(command, monkeypatch, tmp_path, capsys):
    from scl.cli import main

    monkeypatch.setattr(backends, "ray_available", lambda: False)
    out = tmp_path / "out"
    args = {
        "generate": ["generate", "--num-scenes", "2", "--seed", "0", "--out", str(out)],
        "evaluate": ["evaluate", "--planner", "oracle", "--num-scenes", "2", "--seed", "0",
                     "--out", str(out)],
    }[command]  # fmt: skip
    assert main([*args, "--workers", "2", "--backend", "ray"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "install it with pip install 'scl[ray]'" in err
    assert not out.exists()  # refused before any work
    assert main([*args, "--address", "auto"]) == 2
    assert "--address needs --backend ray" in capsys.readouterr().err


def test_the_fault_hook_variable_is_checked(monkeypatch):
    monkeypatch.setenv(backends.FAULT_VARIABLE, "3:/tmp/marker")
    assert FaultHook.from_environment() == FaultHook(3, "/tmp/marker")
    monkeypatch.setenv(backends.FAULT_VARIABLE, "three")
    with pytest.raises(BackendError, match="expected KEY:MARKER_FILE"):
        FaultHook.from_environment()
    monkeypatch.delenv(backends.FAULT_VARIABLE)
    assert FaultHook.from_environment() is None
