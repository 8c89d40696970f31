"""``scl evaluate-perception`` on a one-scene dataset (oracle classes: no weights needed)."""

from __future__ import annotations

import json

from scl.cli import main


def test_evaluate_perception_reports_every_figure(tmp_path, capsys):
    data = tmp_path / "data"
    assert (
        main(
            [
                "generate",
                "--num-scenes",
                "1",
                "--seed",
                "5",
                "--out",
                str(data),
                "--resolution",
                "160",
                "--split",
                "test",
                "--quiet",
            ]
        )
        == 0
    )
    capsys.readouterr()  # the generate summary line
    out = tmp_path / "eval.json"
    rc = main(
        [
            "evaluate-perception",
            "--data",
            str(data),
            "--oracle",
            "classes",
            "--json",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s == json.loads(out.read_text())
    assert s["observations"] == 2 and s["oracle"] == "classes"
    assert s["sensors"] == "realistic"  # the default: stereo noise and calibration error
    assert s["instance_recovery_iou50"] == 1.0 and s["classification_accuracy"] == 1.0
    assert s["position_error_m"]["p95"] < 0.005
    assert s["orientation_error_sym"]["p95"] < 0.05
    kinds = s["by_observation"]
    assert set(kinds) == {"target", "initial"}
    assert sum(k["objects_seen"] for k in kinds.values()) == s["objects_seen"]
    corr = s["correspondence"]
    assert 0.0 <= corr["accuracy"] <= 1.0
    wrong = corr["target_objects"] - round(corr["accuracy"] * corr["target_objects"])
    assert len(corr["failures"]) == wrong
    assert {"fusion", "pose", "total"} <= set(s["seconds_per_observation"])


def test_evaluate_perception_rejects_a_non_dataset(tmp_path, capsys):
    rc = main(["evaluate-perception", "--data", str(tmp_path), "--oracle", "full"])
    assert rc == 1 and "no scenes" in capsys.readouterr().err
