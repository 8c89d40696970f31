"""On-disk layout of a dataset folder and the per-scene record.

```
DIR/manifest.json          settings, versions, counts (scl.dataset/1)
DIR/scenes/<index>.json    target scene, CONTRACT.md §3, with dependencies and meta.levels
DIR/initial/<index>.json   its initial layout (ids permuted; meta.target_ids = correspondence)
DIR/records/<index>.h5     observations + ground truth (HDF5, chunked, gzip, Fletcher-32)
```
``<index>`` is zero-padded to 6 digits. Every file is written to ``*.tmp`` and renamed, and the
scene JSON is written last, so an index is complete exactly when its JSON exists and its record
verifies; anything else is redone on resume. No pickle anywhere.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from scl.core.errors import DatasetError, SceneFormatError
from scl.core.observation import CameraFrame, CameraView, Observation
from scl.core.outputs import write_text_atomic
from scl.core.scene import SceneSpec, read_scene, scene_from_dict, scene_to_json

DATASET_FORMAT = "scl.dataset/1"
RECORD_FORMAT = "scl.record/1"
INDEX_DIGITS = 6


def require_observations(root: str | Path, purpose: str) -> None:
    """Refuse, in one line, a dataset generated with ``--no-observations`` for ``purpose``
    (something that needs its camera images). Datasets without a readable manifest are left
    to the readers' own errors."""
    manifest = Path(root) / "manifest.json"
    try:
        settings = json.loads(manifest.read_text(encoding="utf-8"))["settings"]
    except (OSError, ValueError, KeyError, TypeError):
        return
    if settings.get("observations") is False:
        raise DatasetError(
            f"{root}: generated with --no-observations, so it holds no camera images to "
            f"{purpose}; generate it again without that flag"
        )


def index_name(index: int) -> str:
    return f"{index:0{INDEX_DIGITS}d}"


@dataclass(frozen=True)
class DatasetPaths:
    """The files of a dataset folder."""

    root: Path

    @property
    def manifest(self) -> Path:
        return self.root / "manifest.json"

    def scene(self, index: int) -> Path:
        return self.root / "scenes" / f"{index_name(index)}.json"

    def initial(self, index: int) -> Path:
        return self.root / "initial" / f"{index_name(index)}.json"

    def record(self, index: int) -> Path:
        return self.root / "records" / f"{index_name(index)}.h5"

    def make_dirs(self) -> None:
        for sub in ("scenes", "initial", "records"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)


@dataclass(frozen=True)
class SceneRecord:
    """Everything stored for one dataset index."""

    index: int
    target: SceneSpec
    initial: SceneSpec | None
    target_observation: Observation | None
    initial_observation: Observation | None
    stats: dict[str, Any]

    def observed(self) -> list[tuple[str, SceneSpec, Observation]]:
        """``(which, scene, observation)`` of the target, then the initial scene, for each one
        stored with its renders (``which``: ``"target"`` or ``"initial"``)."""
        pairs = (
            ("target", self.target, self.target_observation),
            ("initial", self.initial, self.initial_observation),
        )
        return [(w, s, o) for w, s, o in pairs if s is not None and o is not None]


_COMPRESSION = {"compression": "gzip", "compression_opts": 4, "shuffle": True, "fletcher32": True}


def _write_observation(group: h5py.Group, obs: Observation) -> None:
    for frame in obs.frames:
        g = group.create_group(frame.view.name)
        g.attrs["width"] = frame.view.width
        g.attrs["height"] = frame.view.height
        g.create_dataset("K", data=frame.view.K)
        g.create_dataset("T_world_camera", data=frame.view.T_world_camera)
        h, w = frame.depth_m.shape
        chunks2 = (min(h, 128), min(w, 128))
        g.create_dataset("rgb", data=frame.rgb, chunks=(*chunks2, 3), **_COMPRESSION)
        g.create_dataset("depth_m", data=frame.depth_m, chunks=chunks2, **_COMPRESSION)
        if frame.instance_ids is not None:
            ids = frame.instance_ids.astype(np.int16)
            g.create_dataset("instance_ids", data=ids, chunks=chunks2, **_COMPRESSION)


def _read_observation(group: h5py.Group) -> Observation:
    frames = []
    for name in sorted(group, key=lambda n: (len(n), n)):
        g = group[name]
        view = CameraView(
            name=name,
            width=int(g.attrs["width"]),
            height=int(g.attrs["height"]),
            K=np.asarray(g["K"], dtype=np.float64),
            T_world_camera=np.asarray(g["T_world_camera"], dtype=np.float64),
        )
        ids = np.asarray(g["instance_ids"], dtype=np.int32) if "instance_ids" in g else None
        frames.append(
            CameraFrame(
                view,
                np.asarray(g["rgb"], dtype=np.uint8),
                np.asarray(g["depth_m"], dtype=np.float32),
                ids,
            )
        )
    return Observation(tuple(frames))


def _sha256(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def write_record(paths: DatasetPaths, record: SceneRecord) -> None:
    """Write one index atomically: record file, initial JSON, then the target JSON last."""
    target_json = scene_to_json(record.target)
    initial_json = scene_to_json(record.initial) if record.initial is not None else ""
    rec_path = paths.record(record.index)
    tmp = rec_path.with_name(rec_path.name + ".tmp")
    with h5py.File(tmp, "w") as f:
        f.attrs["format"] = RECORD_FORMAT
        f.attrs["index"] = record.index
        f.attrs["target_json"] = target_json
        f.attrs["target_sha256"] = _sha256(target_json)
        f.attrs["initial_json"] = initial_json
        f.attrs["stats_json"] = json.dumps(record.stats, sort_keys=True)
        ids = record.target.ids
        gt = f.create_group("ground_truth")
        gt.create_dataset("object_ids", data=np.asarray(ids, dtype=np.int32))
        classes = [o.class_index for o in record.target.objects]
        gt.create_dataset("class_ids", data=np.asarray(classes, dtype=np.int32))
        poses = [[*o.pose.position, *o.pose.orientation] for o in record.target.objects]
        gt.create_dataset("poses", data=np.asarray(poses, dtype=np.float64).reshape(-1, 7))
        gt.create_dataset("adjacency", data=record.target.adjacency().astype(np.uint8))
        if record.target_observation is not None:
            _write_observation(f.create_group("target"), record.target_observation)
        if record.initial_observation is not None:
            _write_observation(f.create_group("initial"), record.initial_observation)
        f.attrs["complete"] = True
    tmp.replace(rec_path)
    if record.initial is not None:
        write_text_atomic(paths.initial(record.index), initial_json)
    write_text_atomic(paths.scene(record.index), target_json)


def read_record(paths: DatasetPaths, index: int, observations: bool = True) -> SceneRecord:
    """Read and verify one index; raises ``DatasetError`` naming the file when anything is off
    (missing, truncated, checksum mismatch, scene file edited or corrupt)."""
    rec_path = paths.record(index)
    scene_path = paths.scene(index)
    if not scene_path.exists():
        raise DatasetError(f"{scene_path}: missing (index {index} incomplete)")
    try:
        target = read_scene(scene_path)
    except SceneFormatError as exc:
        raise DatasetError(str(exc)) from None
    try:
        with h5py.File(rec_path, "r") as f:
            if f.attrs.get("format") != RECORD_FORMAT or not f.attrs.get("complete"):
                raise DatasetError(f"{rec_path}: not a complete {RECORD_FORMAT} record")
            if f.attrs["target_sha256"] != _sha256(scene_path.read_text(encoding="utf-8")):
                raise DatasetError(f"{scene_path}: does not match its record {rec_path.name}")
            initial_json = str(f.attrs["initial_json"])
            initial = (
                scene_from_dict(json.loads(initial_json), str(paths.initial(index)))
                if initial_json
                else None
            )
            stats = json.loads(str(f.attrs["stats_json"]))
            t_obs = i_obs = None
            if observations:
                t_obs = _read_observation(f["target"]) if "target" in f else None
                i_obs = _read_observation(f["initial"]) if "initial" in f else None
    except DatasetError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DatasetError(f"{rec_path}: unreadable or corrupt record ({first})") from None
    return SceneRecord(index, target, initial, t_obs, i_obs, stats)


def is_complete(paths: DatasetPaths, index: int) -> bool:
    """Whether an index is fully and validly written (cheap check: no observation decoding)."""
    try:
        read_record(paths, index, observations=False)
    except DatasetError:
        return False
    return True
