"""The resumable evaluation folder (scl.evaluation.records)."""

from __future__ import annotations

import json

import pytest

from scl.evaluation.records import EpisodeRecords, EvaluationFolderError

SETTINGS = {"planner": "oracle", "num_scenes": 2, "seed": 0}


def test_records_survive_and_a_cut_line_is_run_again(tmp_path):
    records = EpisodeRecords(tmp_path / "ev", SETTINGS)
    records.append({"index": 0, "success": True})
    with (tmp_path / "ev" / "episodes.jsonl").open("a") as f:
        f.write('{"index": 1, "succ')  # killed half-way through a line
    again = EpisodeRecords(tmp_path / "ev", {**SETTINGS, "num_scenes": 5})  # may grow
    assert again.done() == {0: {"index": 0, "success": True}}
    lines = (tmp_path / "ev" / "episodes.jsonl").read_text().splitlines()
    assert [json.loads(line)["index"] for line in lines] == [0]


def test_other_settings_are_refused(tmp_path):
    EpisodeRecords(tmp_path / "ev", SETTINGS)
    with pytest.raises(EvaluationFolderError, match=r"other settings \(planner, seed\)"):
        EpisodeRecords(tmp_path / "ev", {**SETTINGS, "planner": "scl", "seed": 3})
    (tmp_path / "ev" / "settings.json").write_text("{not json")
    with pytest.raises(EvaluationFolderError, match=r"settings\.json: unreadable"):
        EpisodeRecords(tmp_path / "ev", SETTINGS)


def test_a_summary_with_nan_is_refused_not_written_as_invalid_json(tmp_path):
    records = EpisodeRecords(tmp_path / "ev", SETTINGS)
    with pytest.raises(ValueError):
        records.write_summary({"success_rate": float("nan")})
    assert not (tmp_path / "ev" / "summary.json").exists()


def test_an_index_is_recorded_once_and_rows_come_in_index_order(tmp_path):
    records = EpisodeRecords(tmp_path / "ev", SETTINGS)
    assert records.append({"index": 1, "success": True})
    assert not records.append({"index": 1, "success": False})  # a retried shard's row
    assert records.append({"index": 0, "success": False})
    assert records.indices() == {0, 1}
    assert [r["index"] for r in records.rows(2)] == [0, 1]
    assert records.rows(2)[1]["success"] is True
    assert len((tmp_path / "ev" / "episodes.jsonl").read_text().splitlines()) == 2
    with pytest.raises(EvaluationFolderError, match=r"1 episode\(s\) not recorded \(first: 2\)"):
        records.rows(3)
