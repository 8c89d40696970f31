"""Saving and loading model weights: safetensors + a JSON sidecar.

``save_model(model, "run/dep.safetensors", metrics=...)`` writes

* ``run/dep.safetensors``: the state dict (tensors only; loading it runs no code, unlike
  pickle-based ``torch.load``), and
* ``run/dep.json``: ``{"format": "scl-model", "format_version": 1, "model_class": ...,
  "config": {...}, "metrics": {...}, "num_parameters": ..., "extra": {...}}``.

``load_model(path)`` rebuilds the module from the sidecar's class name (looked up in a fixed
registry of this package's models, never imported by name) and config dataclass, then loads the
weights strictly.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from importlib import resources
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file
from torch import nn

from scl.models.dependency import DependencyModel, DependencyModelConfig
from scl.models.mlp_baseline import MLPSelectionBaseline, MLPSelectionBaselineConfig
from scl.models.pointnet2 import (
    PointNet2Classifier,
    PointNet2ClassifierConfig,
    PointNet2Segmenter,
    PointNet2SegmenterConfig,
)
from scl.models.posenc import PositionalEncoder, PositionalEncoderConfig

__all__ = [
    "MODEL_REGISTRY",
    "config_from_dict",
    "config_to_dict",
    "load_metadata",
    "load_model",
    "save_model",
    "sidecar_path",
]

FORMAT = "scl-model"
FORMAT_VERSION = 1

#: Model class name -> (module class, config dataclass). Only these can be loaded.
MODEL_REGISTRY: dict[str, tuple[type[nn.Module], type]] = {
    "DependencyModel": (DependencyModel, DependencyModelConfig),
    "MLPSelectionBaseline": (MLPSelectionBaseline, MLPSelectionBaselineConfig),
    "PointNet2Classifier": (PointNet2Classifier, PointNet2ClassifierConfig),
    "PointNet2Segmenter": (PointNet2Segmenter, PointNet2SegmenterConfig),
    "PositionalEncoder": (PositionalEncoder, PositionalEncoderConfig),
}


def shipped_weights_dir() -> Path:
    """The folder of the weights shipped in the package (``scl/weights/``)."""
    return Path(str(resources.files("scl") / "weights"))


def portable_path(path: str | Path | None) -> str | None:
    """How to record a weights path in results and sidecars without this machine's layout:
    ``scl/weights/<name>`` for the weights shipped in the package, a path relative to the
    working directory for files below it, the path as given otherwise."""
    if path is None:
        return None
    p = Path(path).resolve()
    shipped = shipped_weights_dir().resolve()
    for base, prefix in ((shipped, Path("scl/weights")), (Path.cwd().resolve(), Path())):
        if p.is_relative_to(base):
            return str(prefix / p.relative_to(base))
    return str(path)


def sidecar_path(path: str | Path) -> Path:
    """The JSON sidecar next to a weights file (``x.safetensors`` -> ``x.json``)."""
    return Path(path).with_suffix(".json")


def config_to_dict(config: Any) -> dict[str, Any]:
    """A config dataclass as a JSON-ready dict (tuples become lists)."""
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        raise TypeError(f"expected a config dataclass instance, got {type(config).__name__}")
    return dataclasses.asdict(config)


def _to_tuples(value: Any) -> Any:
    if isinstance(value, list):
        return tuple(_to_tuples(v) for v in value)
    return value


def _is_tuple_type(tp: Any) -> bool:
    origin = typing.get_origin(tp)
    if origin is tuple or tp is tuple:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_is_tuple_type(a) for a in typing.get_args(tp))
    return False


def config_from_dict(config_cls: type, data: dict[str, Any]) -> Any:
    """Rebuild a config dataclass from :func:`config_to_dict` output.

    Unknown keys raise ``ValueError``; missing keys take the dataclass defaults; lists are
    turned back into tuples for tuple-typed fields.
    """
    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    unknown = set(data) - set(fields)
    if unknown:
        raise ValueError(f"unknown {config_cls.__name__} fields: {sorted(unknown)}")
    hints = typing.get_type_hints(config_cls)
    kwargs = {}
    for name, value in data.items():
        if isinstance(value, list) and _is_tuple_type(hints.get(name)):
            value = _to_tuples(value)
        kwargs[name] = value
    return config_cls(**kwargs)


def _json_safe(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, torch.Tensor):
        return _json_safe(value.tolist()) if value.numel() != 1 else _json_safe(value.item())
    if hasattr(value, "item") and callable(value.item):  # numpy scalars
        return _json_safe(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)  # keep the file strict JSON
    if value is None or isinstance(value, bool | int | float | str):
        return value
    raise TypeError(f"cannot store {type(value).__name__} in the model sidecar")


def _model_name(model: nn.Module) -> str:
    for name, (cls, _) in MODEL_REGISTRY.items():
        if type(model) is cls:
            return name
    raise TypeError(f"{type(model).__name__} is not a registered scl model")


def save_model(
    model: nn.Module,
    path: str | Path,
    metrics: dict[str, Any] | None = None,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write ``model``'s weights (safetensors) and its config + metrics (JSON sidecar).

    Args:
        model: A registered model (see :data:`MODEL_REGISTRY`) with a ``config`` attribute.
        path: Weights file, conventionally ``*.safetensors``; the sidecar goes beside it.
        metrics: JSON-serialisable numbers (tensors / numpy scalars are converted).
        extra: Any further JSON-serialisable provenance (dataset, seed, git commit ...).

    Returns:
        The weights path.
    """
    name = _model_name(model)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    save_file(tensors, str(path), metadata={"format": FORMAT, "model_class": name})
    sidecar = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "model_class": name,
        "config": config_to_dict(model.config),
        "metrics": _json_safe(metrics or {}),
        "num_parameters": sum(p.numel() for p in model.parameters()),
        "extra": _json_safe(extra or {}),
    }
    sidecar_path(path).write_text(json.dumps(sidecar, indent=2, sort_keys=True) + "\n")
    return path


def load_metadata(path: str | Path) -> dict[str, Any]:
    """The parsed JSON sidecar of a weights file."""
    meta = json.loads(sidecar_path(path).read_text())
    if meta.get("format") != FORMAT:
        raise ValueError(f"{sidecar_path(path)} is not an scl model sidecar")
    if int(meta.get("format_version", 0)) > FORMAT_VERSION:
        raise ValueError(f"sidecar format {meta['format_version']} is newer than this code")
    return meta


def load_model(path: str | Path, device: str | torch.device = "cpu") -> nn.Module:
    """Rebuild a model from its sidecar config and load its safetensors weights.

    Args:
        path: The weights file written by :func:`save_model`.
        device: Where to put the model.

    Returns:
        The model in evaluation mode.
    """
    meta = load_metadata(path)
    name = meta["model_class"]
    if name not in MODEL_REGISTRY:
        raise ValueError(f"unknown model class {name!r} in {sidecar_path(path)}")
    model_cls, config_cls = MODEL_REGISTRY[name]
    model = model_cls(config_from_dict(config_cls, meta["config"]))
    state = load_file(str(path), device="cpu")
    model.load_state_dict(state, strict=True)
    return model.to(device).eval()
