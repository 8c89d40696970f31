"""safetensors + JSON sidecar round trips."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from scl.models.dependency import DependencyModel, DependencyModelConfig
from scl.models.io import (
    config_from_dict,
    config_to_dict,
    load_metadata,
    load_model,
    save_model,
    sidecar_path,
)
from scl.models.mlp_baseline import MLPSelectionBaseline, MLPSelectionBaselineConfig
from scl.models.pointnet2 import (
    PointNet2Classifier,
    PointNet2ClassifierConfig,
    PointNet2Segmenter,
    PointNet2SegmenterConfig,
)
from scl.models.posenc import PositionalEncoder, PositionalEncoderConfig


def test_dependency_round_trip(tmp_path):
    torch.manual_seed(0)
    model = DependencyModel(DependencyModelConfig(heads=2, residual=True)).eval()
    path = save_model(
        model,
        tmp_path / "runs" / "dep.safetensors",
        metrics={"val_f1": np.float32(0.5), "loss": torch.tensor(0.25), "curve": [1, 2]},
        extra={"seed": 3},
    )
    meta = json.loads(sidecar_path(path).read_text())
    assert meta["model_class"] == "DependencyModel"
    assert meta["config"]["heads"] == 2 and meta["config"]["residual"] is True
    assert meta["metrics"] == {"val_f1": 0.5, "loss": 0.25, "curve": [1, 2]}
    assert meta["num_parameters"] == sum(p.numel() for p in model.parameters())
    assert load_metadata(path)["extra"] == {"seed": 3}
    loaded = load_model(path)
    assert isinstance(loaded, DependencyModel) and not loaded.training
    x = torch.randn(2 + 3, 511)
    batch = torch.tensor([0, 0, 1, 1, 1])
    with torch.no_grad():
        assert torch.equal(model(x, batch)[1], loaded(x, batch)[1])
    assert set(load_file(str(path))) == set(model.state_dict())


def test_pointnet_round_trips_restore_tuples(tmp_path):
    torch.manual_seed(0)
    cls = PointNet2Classifier(PointNet2ClassifierConfig.light()).eval()
    seg = PointNet2Segmenter(PointNet2SegmenterConfig.light(in_channels=3)).eval()
    pos = torch.randn(64, 3) * 0.3
    batch = torch.arange(2).repeat_interleave(32)
    save_model(cls, tmp_path / "cls.safetensors")
    save_model(seg, tmp_path / "seg.safetensors")
    cls2 = load_model(tmp_path / "cls.safetensors")
    seg2 = load_model(tmp_path / "seg.safetensors")
    assert cls2.config == cls.config and isinstance(cls2.config.sa1_channels, tuple)
    x = torch.rand(64, 3)
    with torch.no_grad():
        assert torch.equal(cls.embed(pos, batch), cls2.embed(pos, batch))
        for a, b in zip(seg(pos, x, batch), seg2(pos, x, batch), strict=True):
            assert torch.equal(a, b)


def test_other_models_round_trip(tmp_path):
    mlp = MLPSelectionBaseline(MLPSelectionBaselineConfig(hidden_channels=(16,))).eval()
    save_model(mlp, tmp_path / "mlp.safetensors")
    mlp2 = load_model(tmp_path / "mlp.safetensors")
    cur = torch.randn(1, 10, 511)
    mask = torch.ones(1, 10, dtype=torch.bool)
    assert torch.equal(mlp(cur, cur, mask), mlp2(cur, cur, mask))
    enc = PositionalEncoder(PositionalEncoderConfig(max_deg=3, offset=(0.1, 0.2, 0.3)))
    save_model(enc, tmp_path / "enc.safetensors")
    enc2 = load_model(tmp_path / "enc.safetensors")
    assert enc2.config == enc.config and enc2.out_dim == 3 + 2 * 21 * 4


def test_rejects_unknown_class_and_fields(tmp_path):
    model = MLPSelectionBaseline(MLPSelectionBaselineConfig(hidden_channels=(8,)))
    path = save_model(model, tmp_path / "m.safetensors")
    meta = json.loads(sidecar_path(path).read_text())
    meta["model_class"] = "os.system"
    sidecar_path(path).write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="unknown model class"):
        load_model(path)
    with pytest.raises(ValueError, match="unknown"):
        config_from_dict(DependencyModelConfig, {"heads": 2, "evil": 1})
    with pytest.raises(TypeError):
        save_model(torch.nn.Linear(2, 2), tmp_path / "lin.safetensors")
    cfg = PointNet2ClassifierConfig.light()
    assert config_from_dict(PointNet2ClassifierConfig, config_to_dict(cfg)) == cfg


def test_portable_path_hides_this_machines_layout(tmp_path, monkeypatch):
    from pathlib import Path

    import scl.models.io as io_module
    from scl.models.io import portable_path

    shipped = Path(io_module.__file__).resolve().parents[1] / "weights" / "classifier.safetensors"
    assert portable_path(shipped) == "scl/weights/classifier.safetensors"
    monkeypatch.chdir(tmp_path)
    assert portable_path(tmp_path / "runs" / "m.safetensors") == "runs/m.safetensors"
    assert portable_path("/elsewhere/m.safetensors") == "/elsewhere/m.safetensors"
    assert portable_path(None) is None
