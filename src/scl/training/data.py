"""Training data for the perception networks: noisy, fused, labelled scene clouds.

Building a cache (:func:`build_cache`) reads every record of a dataset folder, adds the default
sensor noise (``DepthNoise.default()``, seeded per record and scene) to the stored clean renders,
runs the same fusion the pipeline uses (:func:`scl.perception.fusion.fuse_observation`) and keeps,
per cloud, the points, their simulator instance labels and the objects' classes and ground-truth
poses. The cache is one ``.npz`` (no pickle) that the trainers load into memory; building it is
the slow part (≈0.3 s per observation), training then never touches HDF5 or the renderer.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing as mp
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from scl.core.errors import DatasetError
from scl.core.observation import BACKGROUND_ID, Observation
from scl.core.parallel import worker_count
from scl.core.scene import SceneSpec
from scl.data.storage import require_observations
from scl.perception.fusion import FusedCloud, FusionConfig, fuse_observation

CACHE_FORMAT = "scl.perception-cache/1"
CACHE_VERSION = 2
"""2: colours stored. Older caches (no colours) still load for geometry-only training."""


def noisy_observation(obs: Observation, rng: np.random.Generator, noise=None) -> Observation:
    """A copy of ``obs`` with sensor noise applied to every frame (default: the project's
    ``DepthNoise.default()``); instance masks are kept."""
    from scl.sim.camera import DepthNoise

    model = noise or DepthNoise.default()
    frames = tuple(
        dataclasses.replace(
            f, depth_m=model.apply_depth(f.depth_m, rng, f.view.K), rgb=model.apply_rgb(f.rgb, rng)
        )
        for f in obs.frames
    )
    return Observation(frames)


def noise_rng(seed: int, index: int, which: str) -> np.random.Generator:
    """The noise stream of one observation (``which``: ``"target"`` or ``"initial"``)."""
    return np.random.default_rng([seed, index, 0 if which == "target" else 1])


def sensed_observation(
    obs: Observation, sensors: str, seed: int, index: int, which: str
) -> Observation:
    """A stored clean render of dataset index ``index`` as the ``sensors`` preset
    (:data:`scl.sim.sensors.SENSOR_PRESETS`) sees it: the preset's noise from the stream
    :func:`noise_rng` and, where the preset has one, its calibration error (the frames carry
    the cameras as calibrated, not as rendered; both observations of an index share the
    cameras). Instance masks are kept."""
    from scl.sim.sensors import Calibration, sensor_preset
    from scl.sim.world import calibrated

    preset = sensor_preset(sensors)
    calibration = Calibration(preset.calibration, int(seed) * 1_000_003 + int(index))
    return calibrated(
        noisy_observation(obs, noise_rng(seed, index, which), preset.noise), calibration
    )


@dataclass(frozen=True)
class LabelledCloud:
    """One fused scene cloud with ground truth.

    ``points_world`` (N, 3) float32 m; ``view_dirs_world`` (N, 3) float32; ``object_ids`` (N,)
    int32 (``BACKGROUND_ID`` for none); ``scene``: the scene it shows (ground-truth poses);
    ``colors`` (N, 3) uint8 (``None`` in caches written before colours were stored).
    """

    points_world: NDArray[np.float32]
    view_dirs_world: NDArray[np.float32]
    object_ids: NDArray[np.int32]
    scene: SceneSpec
    name: str
    colors: NDArray[np.uint8] | None = None

    def class_ids(self) -> NDArray[np.int32]:
        """Per-point catalog class (-1 for background)."""
        lut = {o.id: o.class_index for o in self.scene.objects}
        return np.array([lut.get(int(i), -1) for i in self.object_ids], dtype=np.int32)

    def centres_world(self) -> NDArray[np.float32]:
        """Per-point ground-truth object-frame origin (the point itself for background)."""
        out = self.points_world.copy()
        for o in self.scene.objects:
            out[self.object_ids == o.id] = o.pose.position_array
        return out


def labelled_clouds(
    data_dir: Path,
    index: int,
    seed: int,
    fusion: FusionConfig | None = None,
    sensors: str = "ideal",
) -> list[LabelledCloud]:
    """The noisy fused clouds (target, then initial when stored) of one dataset index, seen
    through the ``sensors`` preset (:data:`scl.sim.sensors.SENSOR_PRESETS`): its noise on the
    stored clean renders and, where it has one, its calibration error (the clouds are fused
    with the cameras as calibrated, not as rendered)."""
    from scl.data.storage import DatasetPaths, read_record

    rec = read_record(DatasetPaths(Path(data_dir)), index)
    out = []
    for which, scene, obs in rec.observed():
        noisy = sensed_observation(obs, sensors, seed, index, which)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            cloud: FusedCloud = fuse_observation(noisy, fusion)
        if cloud.object_ids is None:
            raise DatasetError(f"{data_dir}: record {index} has no instance masks")
        out.append(
            LabelledCloud(
                cloud.points_world.astype(np.float32),
                cloud.view_dirs_world.astype(np.float32),
                cloud.object_ids.astype(np.int32),
                scene,
                f"{index}/{which}",
                cloud.colors.astype(np.uint8),
            )
        )
    return out


def _cache_worker(args: tuple[str, int, int, str]) -> list[LabelledCloud]:
    data_dir, index, seed, sensors = args
    return labelled_clouds(Path(data_dir), index, seed, sensors=sensors)


def _num_scenes(data_dir: Path) -> int:
    scenes = sorted((Path(data_dir) / "scenes").glob("*.json"))
    if not scenes:
        raise DatasetError(f"{data_dir}: no scenes (not a dataset folder?)")
    require_observations(data_dir, "train on")
    return len(scenes)


def build_cache(
    data_dirs: Sequence[Path],
    out: Path,
    seed: int = 0,
    workers: int = 1,
    limit: int | None = None,
    progress: bool = True,
    sensors: str = "ideal",
) -> Path:
    """Fuse every record of ``data_dirs`` into one labelled cloud cache at ``out`` (``.npz``),
    seen through the ``sensors`` preset."""
    jobs = []
    for d in data_dirs:
        n = _num_scenes(Path(d))
        if limit is not None:
            n = min(n, limit)
        jobs += [(str(d), i, seed, sensors) for i in range(n)]
    workers = worker_count(workers, len(jobs))
    clouds: list[LabelledCloud] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), unit="scene", desc="cache")
    if workers <= 1:
        for job in jobs:
            clouds += _cache_worker(job)
            if bar is not None:
                bar.update(1)
    else:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        with mp.get_context("spawn").Pool(workers) as pool:
            for part in pool.imap(_cache_worker, jobs, chunksize=2):
                clouds += part
                if bar is not None:
                    bar.update(1)
    if bar is not None:
        bar.close()
    provenance = {"sources": [str(d) for d in data_dirs], "seed": seed, "sensors": sensors}
    save_clouds(clouds, out, provenance)
    return Path(out)


def save_clouds(clouds: Sequence[LabelledCloud], out: Path, provenance: dict) -> None:
    """Write clouds as one ``.npz``: concatenated points + offsets, object tables as arrays."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    counts = np.array([len(c.points_world) for c in clouds], dtype=np.int64)
    obj_counts = np.array([len(c.scene.objects) for c in clouds], dtype=np.int64)
    objects = [o for c in clouds for o in c.scene.objects]
    meta = {
        "format": CACHE_FORMAT,
        "version": CACHE_VERSION,
        "names": [c.name for c in clouds],
        **provenance,
    }
    tmp = out.with_name(out.name + ".tmp.npz")
    np.savez_compressed(
        tmp,
        points=np.concatenate([c.points_world for c in clouds]).astype(np.float32),
        view_dirs=np.concatenate([c.view_dirs_world for c in clouds]).astype(np.float16),
        colors=np.concatenate(
            [
                c.colors if c.colors is not None else np.zeros((len(c.points_world), 3), np.uint8)
                for c in clouds
            ]
        ).astype(np.uint8),
        object_ids=np.concatenate([c.object_ids for c in clouds]).astype(np.int32),
        offsets=np.concatenate([[0], np.cumsum(counts)]),
        obj_offsets=np.concatenate([[0], np.cumsum(obj_counts)]),
        obj_ids=np.array([o.id for o in objects], dtype=np.int32),
        obj_classes=np.array([o.class_index for o in objects], dtype=np.int32),
        obj_poses=np.array(
            [[*o.pose.position, *o.pose.orientation] for o in objects], dtype=np.float64
        ).reshape(-1, 7),
        meta=np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8),
    )
    tmp.replace(out)


@dataclass(frozen=True)
class CloudCache:
    """A loaded cache: flat arrays, per-cloud and per-object offsets (:func:`save_clouds`)."""

    points: NDArray[np.float32]
    view_dirs: NDArray[np.float16]
    object_ids: NDArray[np.int32]
    offsets: NDArray[np.int64]
    obj_offsets: NDArray[np.int64]
    obj_ids: NDArray[np.int32]
    obj_classes: NDArray[np.int32]
    obj_poses: NDArray[np.float64]
    meta: dict
    colors: NDArray[np.uint8] | None = None

    def __len__(self) -> int:
        return len(self.offsets) - 1

    @staticmethod
    def load(path: Path) -> CloudCache:
        path = Path(path)
        if not path.exists():
            raise DatasetError(f"{path}: no such cache file")
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode("utf-8"))
            if meta.get("format") != CACHE_FORMAT:
                raise DatasetError(f"{path}: not a {CACHE_FORMAT} file")
            return CloudCache(
                z["points"],
                z["view_dirs"],
                z["object_ids"],
                z["offsets"],
                z["obj_offsets"],
                z["obj_ids"],
                z["obj_classes"],
                z["obj_poses"],
                meta,
                z["colors"] if "colors" in z.files else None,
            )

    def colors_of(self, k: int) -> NDArray[np.uint8]:
        """Colours of cloud ``k`` (raises when the cache holds none)."""
        if self.colors is None:
            raise DatasetError("this cache holds no colours; rebuild it")
        a, b = self.offsets[k], self.offsets[k + 1]
        return self.colors[a:b]

    def cloud(self, k: int) -> tuple[NDArray[np.float32], NDArray[np.int32]]:
        """Points and instance labels of cloud ``k``."""
        a, b = self.offsets[k], self.offsets[k + 1]
        return self.points[a:b], self.object_ids[a:b]

    def objects(self, k: int) -> tuple[NDArray[np.int32], NDArray[np.int32], NDArray]:
        """Object ids, classes and poses (x, y, z, qx, qy, qz, qw) of cloud ``k``."""
        a, b = self.obj_offsets[k], self.obj_offsets[k + 1]
        return self.obj_ids[a:b], self.obj_classes[a:b], self.obj_poses[a:b]

    def point_targets(self, k: int) -> tuple[NDArray, NDArray[np.int64], NDArray]:
        """Cloud ``k``'s points, per-point class target (8 = background) and centre (m)."""
        pts, ids = self.cloud(k)
        oid, ocls, opose = self.objects(k)
        lut_cls = {int(i): int(c) for i, c in zip(oid, ocls, strict=True)}
        lut_pos = {int(i): opose[j, :3] for j, i in enumerate(oid)}
        uniq, inv = np.unique(ids, return_inverse=True)
        cls_u = np.array([lut_cls.get(int(u), 8) if u != BACKGROUND_ID else 8 for u in uniq])
        centres = pts.astype(np.float64).copy()
        for j, u in enumerate(uniq):
            if int(u) in lut_pos:
                centres[inv == j] = lut_pos[int(u)]
        return pts, cls_u[inv].astype(np.int64), centres
