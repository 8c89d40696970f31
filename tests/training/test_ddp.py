"""``scl train dependency`` under ``torchrun`` (DistributedDataParallel, gloo on CPU)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from scl.distributed.ddp import DistributedContext
from scl.models.io import load_metadata, load_model
from scl.training.dependency import train_dependency

JOB = Path(__file__).with_name("ddp_job.py")


def test_a_rank_takes_a_contiguous_part_of_each_batch():
    parts = [DistributedContext(r, 2).part(5).tolist() for r in range(2)]
    assert parts == [[0, 1, 2], [3, 4]]
    assert DistributedContext(1, 2).part(1).tolist() == []  # a short last batch
    assert DistributedContext().part(3).tolist() == [0, 1, 2] and DistributedContext().is_main


@pytest.mark.slow  # two torchrun processes importing torch: 30-50 s on a shared 2-core machine
def test_two_processes_follow_one_process_with_the_doubled_batch(tmp_path):
    sys.path.insert(0, str(JOB.parent))
    import ddp_job

    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join(sys.path)}
    run = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
         str(JOB), str(tmp_path / "ddp"), "4"],
        capture_output=True, text=True, env=env, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    ranks = [json.loads((tmp_path / "ddp" / f"curve-rank{r}.json").read_text()) for r in (0, 1)]
    assert [r["world_size"] for r in ranks] == [2, 2]
    assert ranks[0]["curve"] == ranks[1]["curve"]  # every rank logs the whole batch's loss
    ddp = [r["loss"] for r in ranks[0]["curve"]]

    torch.manual_seed(0)
    single = train_dependency(
        ddp_job.scenes(), None, tmp_path / "one" / "dep.safetensors", ddp_job.config(8)
    )
    one = [r["loss"] for r in single.history]
    assert len(ddp) == len(one) == 3
    # The same batches, augmentation and initialisation; only the sums' order differs
    # (two partial sums and an all-reduce instead of one mean), a few float32 ulps per step.
    np.testing.assert_allclose(ddp, one, rtol=1e-4)
    assert one[-1] < one[0]  # and it is learning
    # Rank 0 wrote the weights, close to the single process's on the whole: AdamW's normalised
    # steps turn ulp-sized differences of near-zero gradients into differences of a few steps
    # (lr 3e-3) in a few weights (48 of 32,704 seen, up to 0.014), so the mean is compared.
    out = tmp_path / "ddp" / "dep.safetensors"
    assert load_metadata(out)["extra"]["epochs_run"] == 3
    a = load_model(out).state_dict()
    b = load_model(tmp_path / "one" / "dep.safetensors").state_dict()
    for key, value in a.items():
        assert float((value - b[key]).abs().mean()) < 1e-3, key


def test_the_other_trainers_refuse_to_run_under_torchrun(tmp_path, monkeypatch, capsys):
    from scl.cli import main

    monkeypatch.setenv("WORLD_SIZE", "2")
    data = tmp_path / "data"
    (data / "scenes").mkdir(parents=True)
    out = tmp_path / "c.safetensors"
    rc = main(["train", "classifier", "--data", str(data), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1 and "only scl train dependency is distributed" in err
    assert err.count("\n") == 1


@pytest.mark.parametrize("world", [2])
def test_part_sizes_cover_every_scene_once(world):
    for count in range(0, 9):
        parts = [DistributedContext(r, world).part(count) for r in range(world)]
        assert sorted(np.concatenate(parts).tolist()) == list(range(count))
