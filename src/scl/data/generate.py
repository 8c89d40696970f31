"""Parallel, resumable dataset generation (``scl generate``).

The driver owns the manifest and the progress bar; the indices to make are cut into shards and
run by :mod:`scl.distributed.backends` (``--backend local``: worker processes on this machine;
``ray``: Ray actors, here or on a cluster). Each worker owns one generator of the dataset's
family (:class:`GenerationTask`) and writes its indices itself, atomically; the driver gets back
each index's small statistics and keeps only running totals. A killed worker's shard is run
again; a killed run is resumed by running the same command again: complete indices are verified
and skipped, partial files are discarded and redone, and because every index has its own seed
the result is the same as an uninterrupted run, whatever the backend and the worker count.
"""

from __future__ import annotations

import json
import sys
import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

import scl
from scl.core.errors import DatasetError
from scl.core.outputs import write_text_atomic
from scl.data.seeds import scene_seed
from scl.data.storage import DATASET_FORMAT, DatasetPaths, SceneRecord, is_complete, write_record
from scl.scenes.compact import FAMILIES, SceneGenerator, check_family, make_generator
from scl.scenes.initial import LayoutConfig, generate_initial_layout
from scl.sim.sensors import COLOR_MODES, Appearance


@dataclass(frozen=True)
class DatasetSettings:
    """Everything that determines a dataset's content (stored in its manifest).

    A resumed run must use the same settings; ``num_scenes`` may grow (indices are independent).
    """

    num_scenes: int
    seed: int
    split: str = "train"
    objects: tuple[int, int] = (8, 10)
    levels: tuple[int, int] = (3, 3)
    observations: bool = True
    initial: bool = True
    resolution: int = 512
    colors: str = "random"
    """Block colours of the renders (:class:`scl.sim.sensors.Appearance`): ``random`` per
    block (a block keeps its colour in its initial layout), ``single`` or ``class``."""
    family: str = "algorithm1"
    """Structure generator family (:data:`scl.scenes.compact.FAMILIES`): ``algorithm1``, the
    ``compact`` family (touching blocks: rows, walls, pyramids, …) or ``mixed`` (half and half,
    by a seeded draw per scene)."""

    def content_key(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("num_scenes")
        d["objects"] = list(self.objects)
        d["levels"] = list(self.levels)
        return d


def _validate(settings: DatasetSettings, workers: int) -> None:
    if settings.num_scenes < 1:
        raise DatasetError(f"--num-scenes must be >= 1, got {settings.num_scenes}")
    if workers < 1:
        raise DatasetError(f"--workers must be >= 1, got {workers}")
    if settings.resolution < 16:
        raise DatasetError(f"--resolution must be >= 16, got {settings.resolution}")
    if settings.colors not in COLOR_MODES:
        raise DatasetError(f"--colors must be one of {', '.join(COLOR_MODES)}: {settings.colors!r}")
    if settings.family not in FAMILIES:
        raise DatasetError(f"--family must be one of {', '.join(FAMILIES)}: {settings.family!r}")
    try:
        check_family(settings.family, settings.objects, settings.levels)
    except ValueError as exc:
        raise DatasetError(str(exc)) from None


def _prepare_folder(out: Path, settings: DatasetSettings) -> DatasetPaths:
    paths = DatasetPaths(out)
    try:
        paths.make_dirs()
        probe = out / ".write-test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as exc:
        raise DatasetError(f"{out}: cannot write there ({exc.strerror or exc})") from None
    if paths.manifest.exists():
        try:
            manifest = json.loads(paths.manifest.read_text(encoding="utf-8"))
            stored = manifest["settings"]
        except (OSError, ValueError, KeyError, TypeError):
            raise DatasetError(
                f"{paths.manifest}: unreadable manifest; use another --out"
            ) from None
        if manifest.get("format") != DATASET_FORMAT:
            raise DatasetError(f"{paths.manifest}: not a {DATASET_FORMAT} dataset")
        want = settings.content_key()
        have = {k: v for k, v in stored.items() if k != "num_scenes"}
        have.setdefault("family", "algorithm1")  # datasets made before families existed
        if have != want:
            diff = sorted(k for k in want if have.get(k) != want[k])
            raise DatasetError(
                f"{out}: holds a dataset with different settings ({', '.join(diff)}); "
                "use another --out or the same settings"
            )
    for tmp in out.glob("*/*.tmp"):
        tmp.unlink()
    return paths


# -- worker side ----------------------------------------------------------------------------
@dataclass(frozen=True)
class GenerationTask:
    """The shards of a dataset (:mod:`scl.distributed.backends`): each worker keeps one
    generator of the dataset's family (:func:`scl.scenes.compact.make_generator`; one PyBullet
    client) for its lifetime and writes its indices itself, atomically; the driver gets back
    only each index's small statistics."""

    settings: DatasetSettings
    out: str

    def setup(self) -> tuple[SceneGenerator, DatasetPaths]:
        s = self.settings
        return make_generator(s.family, s.objects, s.levels), DatasetPaths(Path(self.out))

    def run(
        self, state: tuple[SceneGenerator, DatasetPaths], items: tuple[int, ...]
    ) -> list[tuple[int, dict[str, Any]]]:
        generator, paths = state
        done = []
        for index in items:
            cpu0 = time.process_time()
            record = produce_record(generator, self.settings, index)
            write_record(paths, record)
            done.append((index, {**record.stats, "cpu_s": time.process_time() - cpu0}))
        return done

    def close(self, state: tuple[SceneGenerator, DatasetPaths]) -> None:
        state[0].close()


def produce_record(generator: SceneGenerator, settings: DatasetSettings, index: int) -> SceneRecord:
    """Generate index ``index`` of a dataset: structure, layout and observations."""
    from scl.sim.camera import default_rig

    t0 = time.perf_counter()
    seed = scene_seed(settings.seed, settings.split, index, "structure")
    result = generator.generate(seed)
    target = result.scene
    t_gen = time.perf_counter()
    world = generator.world
    world.set_appearance(Appearance(settings.colors, seed))
    target_obs = initial_obs = initial = None
    if settings.observations:
        world.reset()
        world.spawn_scene(target)
        views = default_rig(resolution=settings.resolution)
        target_obs = world.observe(views)
    t_render = time.perf_counter()
    if settings.initial:
        layout_seed = scene_seed(settings.seed, settings.split, index, "layout")
        initial = generate_initial_layout(target, layout_seed, LayoutConfig(), world=world)
        if settings.observations:
            world.reset()
            world.spawn_scene(initial)
            center = tuple(initial.meta["staging_center_xy"])
            views = default_rig(center, resolution=settings.resolution)
            initial_obs = world.observe(views)
    world.set_appearance(None)
    t_end = time.perf_counter()
    stats = {
        "attempts": result.attempts,
        "rejections": result.rejections,
        "seconds": {
            "structure": t_gen - t0,
            "render_target": t_render - t_gen,
            "initial": t_end - t_render,
            "total": t_end - t0,
        },
    }
    return SceneRecord(index, target, initial, target_obs, initial_obs, stats)


# -- parent side ----------------------------------------------------------------------------
@dataclass(frozen=True)
class GenerationSummary:
    """What a ``generate_dataset`` call did."""

    out: Path
    requested: int
    skipped_complete: int
    generated: int
    attempts: int
    rejections: dict[str, int]
    wall_s: float
    workers: int
    startup_s: float = 0.0
    """Of ``wall_s``: starting the workers and their generators (Ray: the instance too)."""
    backend: str = "local"
    cpu_s: float = 0.0
    """CPU seconds the workers spent on the generated scenes (making and writing them)."""

    @property
    def scenes_per_s(self) -> float:
        return self.generated / self.wall_s if self.wall_s > 0 else 0.0


def _write_manifest(paths: DatasetPaths, settings: DatasetSettings, counts: dict[str, Any]) -> None:
    doc = {
        "format": DATASET_FORMAT,
        "scl_version": scl.__version__,
        "settings": {**settings.content_key(), "num_scenes": settings.num_scenes},
        "seed_streams": "SeedSequence(seed, spawn_key=(split, index, purpose))",
        "counts": counts,
    }
    write_text_atomic(paths.manifest, json.dumps(doc, indent=1, sort_keys=True) + "\n")


def generate_dataset(
    out: Path,
    settings: DatasetSettings,
    workers: int = 1,
    progress: bool = True,
    indices: Iterable[int] | None = None,
    *,
    backend: str = "local",
    address: str | None = None,
    shard_size: int = 1,
    max_attempts: int = 3,
) -> GenerationSummary:
    """Generate (or resume) a dataset in ``out``; see the module docstring. The indices are cut
    into shards of ``shard_size`` and run on ``backend`` (:mod:`scl.distributed.backends`:
    ``local`` processes or ``ray``, on a local instance or the cluster at ``address``; workers
    must see ``out``, i.e. a shared file system on a cluster). A shard that fails or whose
    worker dies is run again, up to ``max_attempts`` times; one that still fails stops nothing
    else, and the run ends with a :class:`DatasetError` naming it (rerun to retry)."""
    from scl.distributed.backends import (
        BackendSpec,
        FaultHook,
        backend_problem,
        make_shards,
        open_runner,
    )

    _validate(settings, workers)
    problem = backend_problem(backend, address)
    if problem is not None:
        raise DatasetError(problem)
    out = Path(out)
    paths = _prepare_folder(out, settings)
    wanted = sorted(set(range(settings.num_scenes) if indices is None else indices))
    shards = make_shards([i for i in wanted if not is_complete(paths, i)], shard_size)
    todo = sum(len(s.items) for s in shards)
    skipped = len(wanted) - todo
    spec = BackendSpec(backend, workers, address, max_attempts, FaultHook.from_environment())
    _write_manifest(paths, settings, {"complete": skipped, "state": "running"})
    rejections: Counter[str] = Counter()
    attempts = 0
    cpu_s = 0.0
    failed: list[tuple[int, str]] = []
    bar = None
    done = 0
    start = time.perf_counter()
    startup_s = 0.0
    used = 1
    try:
        if shards:
            if progress and backend == "ray":
                print("generate: starting the Ray workers", file=sys.stderr, flush=True)
            runner = open_runner(spec, GenerationTask(settings, str(out)), len(shards),
                                 quiet=not progress)  # fmt: skip
            with runner:
                used, startup_s = runner.workers, runner.startup_s
                if progress:
                    from tqdm import tqdm

                    bar = tqdm(total=len(wanted), initial=skipped, unit="scene", desc="generate")
                for outcome in runner.run(shards):
                    if not outcome.ok:
                        failed += [(i, str(outcome.error)) for i in outcome.shard.items]
                        continue
                    for _, stats in outcome.result:
                        done += 1
                        attempts += stats["attempts"]
                        cpu_s += stats["cpu_s"]
                        rejections.update(stats["rejections"])
                    if bar is not None:
                        bar.update(len(outcome.result))
    except BaseException as exc:  # the manifest must not say "running" after a crash or ^C
        state = "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed"
        counts = {"complete": _complete(paths, settings.num_scenes), "state": state}
        if state == "failed":
            counts["error"] = f"{type(exc).__name__}: {exc}".splitlines()[0]
        _write_manifest(paths, settings, counts)
        raise
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - start
    complete = _complete(paths, settings.num_scenes)
    counts = _dataset_counts(paths, settings.num_scenes)
    counts.update(
        complete=complete, state="complete" if complete == settings.num_scenes else "partial"
    )
    if failed:
        counts.update(state="failed", error=failed[0][1], failed_indices=[i for i, _ in failed])
    _write_manifest(paths, settings, counts)
    if failed:
        first, error = failed[0]
        raise DatasetError(
            f"{len(failed)} scene(s) failed after {max_attempts} attempt(s) (first: index "
            f"{first}: {error}); the others are saved: rerun the same command to retry them"
        )
    return GenerationSummary(
        out,
        len(wanted),
        skipped,
        done,
        attempts,
        dict(rejections),
        wall,
        used,
        startup_s,
        backend,
        cpu_s,
    )


def _complete(paths: DatasetPaths, num_scenes: int) -> int:
    return sum(1 for i in range(num_scenes) if paths.scene(i).exists())


def _dataset_counts(paths: DatasetPaths, num_scenes: int) -> dict[str, Any]:
    """Totals over every complete index, read back from the records (survives resumes)."""
    import h5py

    attempts = 0
    rejections: Counter[str] = Counter()
    objects: list[int] = []
    for i in range(num_scenes):
        rec = paths.record(i)
        if not (rec.exists() and paths.scene(i).exists()):
            continue
        with h5py.File(rec, "r") as f:
            stats = json.loads(str(f.attrs["stats_json"]))
            objects.append(int(f["ground_truth/object_ids"].shape[0]))
        attempts += stats["attempts"]
        rejections.update(stats["rejections"])
    return {
        "scenes": len(objects),
        "objects_total": int(np.sum(objects)) if objects else 0,
        "attempts": attempts,
        "rejected_attempts": int(sum(rejections.values())),
        "rejections": dict(rejections),
    }
