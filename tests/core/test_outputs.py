"""Outputs checked before work (scl.core.outputs): the probe finds what cannot be written and
leaves nothing; atomic writes leave no temporary file, even when they fail."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from scl.core.outputs import Output, OutputError, check_outputs, output_problem, write_text_atomic


def test_writable_paths_pass_and_nothing_is_created(tmp_path):
    assert output_problem(tmp_path / "a" / "b" / "plan.json", Output()) is None
    assert output_problem(tmp_path / "new-folder", Output("folder")) is None
    assert output_problem(tmp_path, Output("folder")) is None  # reused (resumed)
    assert not list(tmp_path.iterdir())


def test_what_cannot_be_written_is_named(tmp_path):
    (tmp_path / "file").write_text("x")
    (tmp_path / "dir").mkdir()
    cases = [
        (tmp_path / "dir", Output(), "is a folder; give a file path"),
        (tmp_path / "file", Output("folder"), "exists and is not a folder"),
        (tmp_path / "file" / "x.json", Output(), "is a file, not a folder"),
        (tmp_path / "file" / "sub", Output("folder"), "is a file, not a folder"),
        (tmp_path / "w.pt", Output("file", ".safetensors"), "must end in .safetensors"),
        (tmp_path / "summary.json", Output("folder"), "names a folder to create"),
    ]
    for path, spec, needle in cases:
        problem = output_problem(path, spec)
        assert problem is not None and needle in problem and "\n" not in problem, (path, problem)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir", "file"]


@pytest.mark.skipif(not Path("/proc/self").exists(), reason="needs Linux's /proc")
def test_a_pseudo_file_system_is_refused():
    problem = output_problem(Path("/proc/scl-test/out.json"), Output())
    assert problem is not None and "cannot write in /proc" in problem


def test_check_outputs_names_the_option(tmp_path):
    args = argparse.Namespace(out=str(tmp_path), outputs={"out": Output()})
    with pytest.raises(OutputError, match=r"^--out .*: is a folder"):
        check_outputs(args)
    check_outputs(argparse.Namespace(out=None, outputs={"out": Output()}))  # optional, not given


def test_a_failed_atomic_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "plan.json"
    write_text_atomic(target, "old")

    def no_space(self, other):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "replace", no_space)
    with pytest.raises(OSError, match="No space"):
        write_text_atomic(target, "new")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.json"]
