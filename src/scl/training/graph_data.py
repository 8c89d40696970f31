r"""Graph data for the dependency model: node features of target scenes + ground-truth labels.

Each target scene becomes a :class:`SceneGraph`: one node per object (ground truth) or per
detected object (perception), holding the object's **centroid** (for the positional encoding)
and its **256-d embedding**, plus the ground-truth dependency pairs. The 511-d node feature
:math:`n_i = [\,b(c_i) \,\|\, w_i\,]` is assembled at batch time (:func:`collate_graphs`), so
scene translations can be applied as augmentation.

Where node features come from is a :class:`NodeFeatureSource`:

* :class:`GroundTruthFeatures` — centroid from the ground-truth pose: the centroid of the known
  mesh's surface (the mean of uniform surface samples, computed exactly as the area-weighted
  mean of triangle centroids) transformed to the pose, as in the paper; embedding from a
  PointNet++ classifier applied to the object's ground-truth-segmented points of the (noisy,
  fused) renders.
* :class:`PerceivedFeatures` — the whole perception pipeline (:func:`scl.perception.perceive`)
  on the noisy renders: centroid of the *predicted* class's mesh surface at the *estimated*
  pose, embedding from the classifier on the *predicted* segment. Detections are matched to
  ground-truth objects by point IoU ≥ 0.5 for the labels; unmatched detections are kept as
  nodes with no true edges (false detections), missed objects stay in ``gt_ids`` (their edges
  count as missed by the model).

Both read the same dataset folders (``scl generate`` with observations) and use the same
sensor-noise streams as the perception trainers (:func:`scl.training.data.noise_rng`).
Features are computed once per folder and source and cached as ``.npz`` (no pickle) in
``DIR/cache/``.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
import sys
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from functools import cache
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor
from torch_geometric.data import Batch, Data

from scl.core.errors import DatasetError
from scl.core.parallel import worker_count
from scl.data.storage import require_observations
from scl.models.dependency import all_ordered_pairs, complete_graph_edges
from scl.models.io import portable_path
from scl.models.posenc import PositionalEncoder
from scl.planning.features import mesh_surface_centroid, object_centroid

__all__ = [
    "GRAPH_CACHE_FORMAT",
    "GroundTruthFeatures",
    "NodeFeatureSource",
    "PerceivedFeatures",
    "SceneGraph",
    "build_graph_cache",
    "collate_graphs",
    "dataset_indices",
    "load_graph_cache",
    "load_graphs",
    "mesh_surface_centroid",
]

GRAPH_CACHE_FORMAT = "scl.graph-cache/1"
EMBEDDING_DIM = 256


@dataclass(frozen=True)
class SceneGraph:
    """Node features (before positional encoding) and labels of one target scene.

    Attributes:
        name: ``"<folder>/<index>"``.
        centroids: ``(N, 3)`` float32 node centroids (m, world frame).
        embeddings: ``(N, 256)`` float32 object embeddings.
        classes: ``(N,)`` class of every node (predicted for perceived features).
        node_ids: ``(N,)`` ground-truth object id of every node, ``-1`` for a false detection.
        gt_ids: ``(M,)`` every ground-truth object id of the scene.
        gt_edges: ``(E, 2)`` ground-truth pairs ``(a, b)``, *a rests on b* (object ids).
        num_levels: The scene's generated number of levels (``meta.num_levels``).
    """

    name: str
    centroids: NDArray[np.float32]
    embeddings: NDArray[np.float32]
    classes: NDArray[np.int64]
    node_ids: NDArray[np.int64]
    gt_ids: NDArray[np.int64]
    gt_edges: NDArray[np.int64]
    num_levels: int

    @property
    def num_nodes(self) -> int:
        return int(self.centroids.shape[0])

    @property
    def missed(self) -> int:
        """Ground-truth objects with no node."""
        return len(set(self.gt_ids.tolist()) - set(self.node_ids.tolist()))

    @property
    def false_nodes(self) -> int:
        return int(np.sum(self.node_ids < 0))

    def adjacency(self) -> NDArray[np.bool_]:
        """``(N, N)`` ground truth among the nodes: ``A[u, v]`` ⇔ node u rests on node v."""
        index = {int(i): k for k, i in enumerate(self.node_ids) if i >= 0}
        A = np.zeros((self.num_nodes, self.num_nodes), dtype=bool)
        for a, b in self.gt_edges:
            if int(a) in index and int(b) in index:
                A[index[int(a)], index[int(b)]] = True
        return A


class NodeFeatureSource(Protocol):
    """Turns one dataset index into a :class:`SceneGraph` (must be picklable: it travels to
    worker processes; load models lazily)."""

    def scene_graph(self, data_dir: Path, index: int) -> SceneGraph: ...

    def describe(self) -> dict[str, Any]:
        """JSON description (kind, weights, seeds) stored with caches and trained models."""
        ...


def _centroid(class_index: int, T_world_object: NDArray[np.float64]) -> NDArray[np.float64]:
    return object_centroid(class_index, T_world_object)


@cache
def _load(path: str):
    from scl.models.io import load_model

    return load_model(path, "cpu")


@cache
def perception_code_digest() -> str:
    """A digest of the source of :mod:`scl.perception` (its ``.py`` files, sorted by name)."""
    import scl.perception

    digest = hashlib.sha256()
    for path in sorted(Path(scl.perception.__file__).parent.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _weights_digest(path: str | None) -> str | None:
    if path is None:
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def _gt_parts(scene) -> tuple[NDArray[np.int64], NDArray[np.int64], int]:
    ids = np.array(scene.ids, dtype=np.int64)
    edges = np.array(scene.dependencies, dtype=np.int64).reshape(-1, 2)
    return ids, edges, int(scene.meta.get("num_levels", 0))


def _noisy_target(data_dir: Path, index: int, noise_seed: int | None):
    from scl.data.storage import DatasetPaths, read_record
    from scl.training.data import noise_rng, noisy_observation

    rec = read_record(DatasetPaths(Path(data_dir)), index)
    obs = rec.target_observation
    if obs is None:
        raise DatasetError(f"{data_dir}: record {index} has no target observation")
    if noise_seed is not None:
        obs = noisy_observation(obs, noise_rng(noise_seed, index, "target"))
    return rec.target, obs


@dataclass(frozen=True)
class GroundTruthFeatures:
    """Ground-truth-derived node features (see the module docstring).

    Attributes:
        classifier: PointNet++ classifier weights for the embedding.
        classifier_label: How to describe those weights (e.g. ``"development stand-in"``).
        noise_seed: Sensor-noise stream applied to the stored clean renders (``None``: clean).
        num_points: Points per object fed to the classifier.
        seed: Seeds the point sampling.
    """

    classifier: str
    classifier_label: str = "shipped"
    noise_seed: int | None = 0
    num_points: int = 512
    seed: int = 0

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "ground-truth",
            **asdict(self),
            "classifier": portable_path(self.classifier),
            "classifier_sha256": _weights_digest(self.classifier),
        }

    def scene_graph(self, data_dir: Path, index: int) -> SceneGraph:
        from scl.perception.fusion import fuse_observation
        from scl.perception.pipeline import classify_segments

        scene, obs = _noisy_target(data_dir, index, self.noise_seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            cloud = fuse_observation(obs)
        if cloud.object_ids is None:
            raise DatasetError(f"{data_dir}: record {index} has no instance masks")
        clouds, have = [], []
        for k, o in enumerate(scene.objects):
            pts = cloud.points_world[cloud.object_ids == o.id]
            if len(pts):
                clouds.append(pts)
                have.append(k)
        emb = np.zeros((len(scene.objects), EMBEDDING_DIM), dtype=np.float32)
        if clouds:
            _, e = classify_segments(_load(self.classifier), clouds, self.num_points, self.seed)
            emb[have] = e
        cent = np.array(
            [_centroid(o.class_index, o.pose.as_matrix()) for o in scene.objects], np.float32
        ).reshape(-1, 3)
        ids, edges, levels = _gt_parts(scene)
        return SceneGraph(
            name=f"{Path(data_dir).name}/{index}",
            centroids=cent,
            embeddings=emb,
            classes=np.array([o.class_index for o in scene.objects], dtype=np.int64),
            node_ids=ids.copy(),
            gt_ids=ids,
            gt_edges=edges,
            num_levels=levels,
        )


@dataclass(frozen=True)
class PerceivedFeatures:
    """Node features from the perception pipeline (see the module docstring).

    Attributes:
        classifier: Classifier weights (embedding, class).
        segmenter: Segmenter weights; ``None`` only with ``oracle="masks"``.
        oracle: ``"none"`` (real perception) or ``"masks"`` (simulator instance masks replace
            the segmenter; an ablation).
        weights_label: How to describe the weights (``"shipped"``, ``"development stand-in"``).
        noise_seed: Sensor-noise stream.
        seed: Seeds perception's sampling.
        sensors: ``None``: the project's default depth noise on the stored renders (the
            training data's); a preset of :data:`scl.sim.sensors.SENSOR_PRESETS` (noise and
            calibration error, as ``scl evaluate-perception`` sees the renders).
        inventory: the target interpreted against the blocks perceived in its initial scene
            (:func:`scl.perception.layout.read_against_inventory`), as the method plans from
            it.
    """

    classifier: str
    segmenter: str | None = None
    oracle: str = "none"
    weights_label: str = "shipped"
    noise_seed: int | None = 0
    seed: int = 0
    sensors: str | None = None
    inventory: bool = False

    def describe(self) -> dict[str, Any]:
        fields = asdict(self)
        for name in ("sensors", "inventory"):  # the caches written before them keep their keys
            if not fields[name]:
                del fields[name]
        return {
            "kind": "perceived",
            **fields,
            "classifier": portable_path(self.classifier),
            "segmenter": portable_path(self.segmenter),
            "classifier_sha256": _weights_digest(self.classifier),
            "segmenter_sha256": _weights_digest(self.segmenter),
        }

    def _observations(self, data_dir: Path, index: int):
        """The scenes and observations to perceive, ``{"target": (scene, observation)}``, and
        ``"initial"`` with the inventory."""
        if self.sensors is None:
            if self.inventory:
                raise ValueError("the inventory needs a sensor preset (sensors=...)")
            return {"target": _noisy_target(data_dir, index, self.noise_seed)}
        from scl.data.storage import DatasetPaths, read_record
        from scl.training.data import sensed_observation

        rec = read_record(DatasetPaths(Path(data_dir)), index)
        wanted = ("target", "initial") if self.inventory else ("target",)
        noise = self.noise_seed or 0
        seen = {
            which: (scene, sensed_observation(obs, self.sensors, noise, index, which))
            for which, scene, obs in rec.observed()
            if which in wanted
        }
        if set(seen) != set(wanted):
            raise DatasetError(f"{data_dir}: record {index} lacks the {' and '.join(wanted)} views")
        return seen

    def scene_graph(self, data_dir: Path, index: int) -> SceneGraph:
        from scl.perception.metrics import match_instances
        from scl.perception.pipeline import PerceptionConfig, PerceptionModels, perceive_detailed

        if self.oracle not in ("none", "masks"):
            raise ValueError(f"oracle must be 'none' or 'masks', got {self.oracle!r}")
        if self.oracle == "none" and self.segmenter is None:
            raise ValueError("perceived features need a segmenter (or oracle='masks')")
        observations = self._observations(data_dir, index)
        scene = observations["target"][0]
        models = PerceptionModels(
            _load(self.segmenter) if self.segmenter else None, _load(self.classifier)
        )
        config = PerceptionConfig(seed=self.seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            perceived = {
                which: perceive_detailed(obs, models, config, oracle=self.oracle, scene=seen)
                for which, (seen, obs) in observations.items()
            }
        res = perceived["target"]
        if self.inventory:
            from scl.perception.layout import read_against_inventory

            res, _ = read_against_inventory(res, perceived["initial"], models, config)
        node_ids = np.full(len(res.objects), -1, dtype=np.int64)
        if res.cloud.object_ids is not None and res.objects:
            match = match_instances(res.cloud.object_ids, res.segments)
            for gid, det in zip(match.gt_ids, match.matched_pred, strict=True):
                if det >= 0:
                    node_ids[det] = int(gid)
        cent = np.array(
            [_centroid(d.class_index, d.T_world_object) for d in res.objects], np.float32
        ).reshape(-1, 3)
        emb = np.array([d.embedding for d in res.objects], np.float32).reshape(-1, EMBEDDING_DIM)
        ids, edges, levels = _gt_parts(scene)
        return SceneGraph(
            name=f"{Path(data_dir).name}/{index}",
            centroids=cent,
            embeddings=emb,
            classes=np.array([d.class_index for d in res.objects], dtype=np.int64),
            node_ids=node_ids,
            gt_ids=ids,
            gt_edges=edges,
            num_levels=levels,
        )


def dataset_indices(data_dir: Path, limit: int | None = None) -> list[int]:
    """Indices of the complete scenes of a dataset folder (sorted)."""
    scenes = Path(data_dir) / "scenes"
    if not scenes.is_dir():
        raise DatasetError(f"{data_dir}: not a dataset folder (no scenes/)")
    indices = sorted(int(p.stem) for p in scenes.glob("*.json") if p.stem.isdigit())
    if not indices:
        raise DatasetError(f"{data_dir}: no scenes")
    return indices[:limit] if limit is not None else indices


def _worker(args: tuple[NodeFeatureSource, str, int]) -> SceneGraph:
    source, data_dir, index = args
    torch.set_num_threads(1)
    return source.scene_graph(Path(data_dir), index)


def _save(graphs: Sequence[SceneGraph], path: Path, meta: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    n = np.array([g.num_nodes for g in graphs], dtype=np.int64)
    m = np.array([len(g.gt_ids) for g in graphs], dtype=np.int64)
    e = np.array([len(g.gt_edges) for g in graphs], dtype=np.int64)

    def cat(arrays, dtype, width=None):
        arrays = list(arrays)
        if not arrays:
            return np.zeros((0,) if width is None else (0, width), dtype)
        return np.concatenate(arrays).astype(dtype)

    meta = {**meta, "format": GRAPH_CACHE_FORMAT, "names": [g.name for g in graphs]}
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(
        tmp,
        node_offsets=np.concatenate([[0], np.cumsum(n)]),
        gt_offsets=np.concatenate([[0], np.cumsum(m)]),
        edge_offsets=np.concatenate([[0], np.cumsum(e)]),
        centroids=cat((g.centroids for g in graphs), np.float32, 3),
        embeddings=cat((g.embeddings for g in graphs), np.float32, EMBEDDING_DIM),
        classes=cat((g.classes for g in graphs), np.int64),
        node_ids=cat((g.node_ids for g in graphs), np.int64),
        gt_ids=cat((g.gt_ids for g in graphs), np.int64),
        gt_edges=cat((g.gt_edges for g in graphs), np.int64, 2),
        num_levels=np.array([g.num_levels for g in graphs], dtype=np.int64),
        meta=np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8),
    )
    tmp.replace(path)


def load_graph_cache(path: Path) -> tuple[list[SceneGraph], dict[str, Any]]:
    """Read a cache written by :func:`build_graph_cache`: ``(graphs, meta)``."""
    try:
        with np.load(path, allow_pickle=False) as f:
            d = {k: f[k] for k in f.files}
    except (OSError, ValueError, KeyError) as exc:
        raise DatasetError(f"{path}: unreadable graph cache ({exc})") from None
    meta = json.loads(d["meta"].tobytes().decode("utf-8"))
    if meta.get("format") != GRAPH_CACHE_FORMAT:
        raise DatasetError(f"{path}: not a {GRAPH_CACHE_FORMAT} cache")
    no, go, eo = d["node_offsets"], d["gt_offsets"], d["edge_offsets"]
    graphs = []
    for k, name in enumerate(meta["names"]):
        a, b = no[k], no[k + 1]
        graphs.append(
            SceneGraph(
                name=name,
                centroids=d["centroids"][a:b],
                embeddings=d["embeddings"][a:b],
                classes=d["classes"][a:b],
                node_ids=d["node_ids"][a:b],
                gt_ids=d["gt_ids"][go[k] : go[k + 1]],
                gt_edges=d["gt_edges"][eo[k] : eo[k + 1]],
                num_levels=int(d["num_levels"][k]),
            )
        )
    return graphs, meta


def cache_file(data_dir: Path, source: NodeFeatureSource, indices: Sequence[int]) -> Path:
    """Where the graph cache of ``indices`` of ``data_dir`` for ``source`` lives. Perceived
    features depend on the perception code as well as on its weights, so their key holds a
    digest of the code (:func:`perception_code_digest`): a cache computed before the code
    changed is not reused."""
    described = source.describe()
    if described["kind"] == "perceived":
        described = {**described, "perception_code": perception_code_digest()}
    key = json.dumps({"source": described, "indices": list(indices)}, sort_keys=True)
    digest = hashlib.sha256(key.encode()).hexdigest()[:12]
    kind = source.describe()["kind"]
    return Path(data_dir) / "cache" / f"graphs-{kind}-{len(indices)}-{digest}.npz"


def build_graph_cache(
    data_dir: Path,
    source: NodeFeatureSource,
    workers: int = 1,
    limit: int | None = None,
    progress: bool = True,
) -> Path:
    """Compute the :class:`SceneGraph` of the (first ``limit``) complete indices of ``data_dir``,
    or reuse the cache of exactly those indices and that source."""
    require_observations(data_dir, "compute node features from")
    indices = dataset_indices(Path(data_dir), limit)
    path = cache_file(Path(data_dir), source, indices)
    if path.exists():
        return path
    jobs = [(source, str(data_dir), i) for i in indices]
    workers = worker_count(workers, len(jobs))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), unit="scene", desc=f"features {Path(data_dir).name}",
                   file=sys.stderr)  # fmt: skip
    graphs: list[SceneGraph] = []
    if workers <= 1:
        for job in jobs:
            graphs.append(_worker(job))
            if bar is not None:
                bar.update(1)
    else:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        with mp.get_context("spawn").Pool(workers) as pool:
            for g in pool.imap(_worker, jobs, chunksize=4):
                graphs.append(g)
                if bar is not None:
                    bar.update(1)
    if bar is not None:
        bar.close()
    meta = {"data": str(data_dir), "source": source.describe(), "indices": indices}
    _save(graphs, path, meta)
    return path


def load_graphs(
    data_dir: Path,
    source: NodeFeatureSource,
    workers: int = 1,
    limit: int | None = None,
    progress: bool = True,
) -> list[SceneGraph]:
    """The scene graphs of a dataset folder (building the cache on first use)."""
    path = build_graph_cache(Path(data_dir), source, workers, limit, progress)
    return load_graph_cache(path)[0]


@cache
def _local_edges(n: int) -> tuple[Tensor, Tensor]:
    """``(edge_index, pair_index)`` of one n-node graph (shared read-only by every batch)."""
    local = torch.zeros(n, dtype=torch.long)
    return complete_graph_edges(local, self_loops=True), all_ordered_pairs(local)


def collate_graphs(
    graphs: Sequence[SceneGraph],
    encoder: PositionalEncoder,
    shifts: NDArray[np.float64] | None = None,
) -> Batch:
    r"""A PyG batch of scene graphs with 511-d node features and per-pair labels.

    Per graph ``Data`` holds ``x`` (``[b(c + shift) \| w]``), ``edge_index`` (the complete
    directed graph with self loops, message passing), ``pair_index`` (every ordered pair
    ``i != j``, row-major, for the decoder) and ``pair_label`` (ground truth of each pair).
    PyG offsets ``edge_index`` and ``pair_index`` by the number of nodes of the preceding graphs
    when batching, so no pair ever spans two scenes.

    Args:
        graphs: Scenes to batch.
        encoder: The positional encoder.
        shifts: ``(B, 3)`` translation added to each scene's centroids (augmentation).
    """
    data = []
    for k, g in enumerate(graphs):
        n = g.num_nodes
        c = torch.from_numpy(np.asarray(g.centroids, dtype=np.float64))
        if shifts is not None:
            c = c + torch.from_numpy(np.asarray(shifts[k], dtype=np.float64))
        x = torch.cat(
            [encoder(c).float(), torch.from_numpy(np.asarray(g.embeddings, np.float32))], dim=1
        )
        edge_index, pair_index = _local_edges(n)
        adj = torch.from_numpy(g.adjacency())
        data.append(
            Data(
                x=x,
                edge_index=edge_index,
                pair_index=pair_index,
                pair_label=adj[pair_index[0], pair_index[1]].float(),
                num_nodes=n,
            )
        )
    return Batch.from_data_list(data)


def batch_logits(model, batch: Batch) -> Tensor:
    """Decoder logits of every ``batch.pair_index`` pair (explicit, offset edge indices)."""
    z = model.encode(batch.x, batch.batch, batch.edge_index)
    return model.decode(z, batch.pair_index)
