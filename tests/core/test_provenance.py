"""What result files record about where they came from."""

from __future__ import annotations

from scl.core.provenance import portable_command


def test_a_recorded_command_names_paths_relative_to_the_checkout(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    inside = tmp_path / "docs" / "results"
    command = portable_command("benchmarks/x.py", ["--out", str(inside), "--data", "/elsewhere"])
    assert command == "benchmarks/x.py --out docs/results --data /elsewhere"
