"""The experiment tables: figures from episode records, the Markdown, the plot, and the rows'
orchestration (with a stand-in for ``evaluate_planner`` that writes records, so that only the
table logic is under test here)."""

from __future__ import annotations

import json

import pytest

from scl.evaluation.experiments import (
    EXPERIMENTS,
    ExperimentRow,
    experiment_table,
    row_figures,
    run_experiment,
)


def episode(index: int, success: bool, completion: float, steps: float = 1.0, planning=None):
    return {
        "index": index,
        "objects": 10,
        "planned": 10,
        "planning_steps": planning if planning is not None else 10,
        "success": success,
        "completion": completion,
        "steps_per_object": steps,
        "position_error": [0.001] * 10,
        "orientation_error_sym": [0.002] * 10,
        "failure": None if success else "budget: out of time",
    }


def test_row_figures_count_steps_and_errors_over_successes_only():
    row = ExperimentRow("classical-random", "Classical random", "classical-random")
    eps = [episode(0, True, 1.0, 1.0, 15), episode(1, False, 0.5, 3.0, 20)]
    f = row_figures(row, eps).to_dict()
    assert f["successes"] == 1 and f["episodes"] == 2 and f["success_rate"] == 0.5
    lo, hi = f["success_wilson95"]
    assert 0.0 < lo < 0.5 < hi < 1.0
    assert f["completion_rate"] == pytest.approx(0.75)
    assert f["steps_per_object_success"]["mean"] == pytest.approx(1.0)
    assert f["planning_steps_per_object_success"]["mean"] == pytest.approx(1.5)
    assert f["failures"] == {"budget": 1}
    table = experiment_table("table1", [f])
    assert "1/2 = 50.0" in table and "1.50 ± 0.00" in table
    one = row_figures(row, eps[:1]).to_dict()  # one episode: no completion interval
    assert one["completion_normal95"] == [None, None]
    json.dumps(one, allow_nan=False)
    assert "n/a" in experiment_table("table1", [one])


def test_rows_of_like_settings_share_a_folder():
    names = {name: {r.name: r for r in rows} for name, rows in EXPERIMENTS.items()}
    scl = names["table1"]["scl"]
    for name in ("ablations", "objects", "levels"):
        same = names[name]["scl"]
        assert (same.planner, same.objects, same.levels, same.oracle, same.place_first) == (
            scl.planner, scl.objects, scl.levels, scl.oracle, scl.place_first,
        )  # fmt: skip


def test_run_experiment_writes_table_json_and_plot(tmp_path):
    calls = []

    def evaluate(planner, *, objects, levels, oracle, place_first, out, progress, **settings):
        calls.append((planner, tuple(levels), oracle, place_first))
        out.mkdir(parents=True, exist_ok=True)
        rows = [episode(i, i % 2 == 0, 1.0 if i % 2 == 0 else 0.8) for i in range(3)]
        rows.append(episode(7, False, 0.0))  # recorded by a longer earlier run: not counted
        (out / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        return {"episodes": [{"index": i} for i in range(settings["num_scenes"])]}

    settings = {"num_scenes": 3, "seed": 7, "split": "test"}
    result = run_experiment("levels", tmp_path, evaluate, settings, progress=False)
    assert [c[1] for c in calls] == [(k, k) for k in range(1, 6)]
    assert all(r["episodes"] == 3 and r["successes"] == 2 for r in result["rows"])
    assert (tmp_path / "levels.png").stat().st_size > 1000
    assert "5 levels" in (tmp_path / "levels.md").read_text()
    assert json.loads((tmp_path / "levels.json").read_text())["experiment"] == "levels"
    with pytest.raises(ValueError, match="unknown experiment"):
        run_experiment("table9", tmp_path, evaluate, settings)
