"""Run idempotent shards on local worker processes or on Ray, streaming results to the driver.

A job is a list of :class:`Shard` (a few dataset or episode indices; every index carries its
own seeds, so a shard gives the same result wherever and however often it runs) and a
:class:`ShardTask`: ``setup()`` once per worker (a generator, loaded models), ``run(state,
items)`` per shard, returning a small picklable result. The driver iterates
:meth:`ShardRunner.run` and gets one :class:`ShardOutcome` per shard as soon as it finishes,
in completion order; it writes that result to storage at once and keeps nothing per index.

Executors (:func:`open_runner`):

* ``local`` with one worker: in the driver's own process (no start-up cost);
* ``local`` with K > 1 workers: K spawned processes, each given one shard at a time over a
  pipe, so the driver always knows which shard a worker holds. A worker that dies (killed,
  out of memory, a segfault in a native library) is replaced and its shard run again;
* ``ray``: K Ray actors (one CPU each) on a local Ray instance started here, on the one the
  caller already started, or on an existing cluster (``address``). A dead actor is replaced
  and its shard run again, as locally.

A shard whose run raises or whose worker dies is retried up to ``max_attempts`` times in all,
then reported as failed (``ShardOutcome.error``); the others go on. Ray is imported only by the
``ray`` executor; without it installed, :func:`backend_problem` says how to install it.
"""

from __future__ import annotations

import importlib.util
import multiprocessing as mp
import os
import signal
import time
import traceback
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Any, Protocol

from scl.core.errors import SclError
from scl.core.parallel import worker_count

BACKENDS = ("local", "ray")
RAY_INSTALL = "pip install 'scl[ray]'"
FAULT_VARIABLE = "SCL_FAULT_KILL_SHARD"
"""Test hook: ``KEY:MARKER`` makes the worker process that starts shard ``KEY`` kill itself
(SIGKILL) unless the file ``MARKER`` exists, which it creates first: one kill per marker."""
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: Ray's shared-memory object store on a local instance: results are small (stats, rows)
_LOCAL_RAY_OBJECT_STORE_BYTES = 256 * 1024**2


class BackendError(SclError):
    """A backend that cannot start or run (one line)."""


@dataclass(frozen=True)
class Shard:
    """A unit of work: ``items`` (dataset or episode indices); ``key`` names it (its first
    index, so the same index gives the same key in every run and resume)."""

    key: int
    items: tuple[int, ...]


def make_shards(indices: Iterable[int], size: int = 1) -> list[Shard]:
    """``indices`` (sorted, without repeats) cut into shards of ``size`` consecutive entries."""
    if size < 1:
        raise ValueError(f"shard size must be >= 1, got {size}")
    ordered = sorted(set(indices))
    return [Shard(ordered[k], tuple(ordered[k : k + size])) for k in range(0, len(ordered), size)]


@dataclass(frozen=True)
class ShardOutcome:
    """What became of one shard: its ``result``, or ``error`` (one line) after ``attempts``."""

    shard: Shard
    result: Any
    error: str | None
    attempts: int
    detail: str | None = None
    """The last failure's traceback, where the executor has one."""

    @property
    def ok(self) -> bool:
        return self.error is None


class ShardTask(Protocol):
    """The work of one kind of job; must be picklable (it travels to every worker)."""

    def setup(self) -> Any:
        """Per-worker state, made once (a generator, loaded models)."""

    def run(self, state: Any, items: tuple[int, ...]) -> Any:
        """The (small, picklable) result of one shard; the same for the same items."""

    def close(self, state: Any) -> None:
        """Release what :meth:`setup` made."""


@dataclass(frozen=True)
class FaultHook:
    """Kills the worker process that starts shard ``key``, once (see :data:`FAULT_VARIABLE`)."""

    key: int
    marker: str

    @staticmethod
    def from_environment() -> FaultHook | None:
        value = os.environ.get(FAULT_VARIABLE)
        if not value:
            return None
        key, sep, marker = value.partition(":")
        if not (sep and key.strip().isdigit() and marker):
            raise BackendError(f"{FAULT_VARIABLE}={value!r}: expected KEY:MARKER_FILE")
        return FaultHook(int(key), marker)

    def fire(self, shard: Shard) -> None:
        if shard.key != self.key:
            return
        try:
            fd = os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return
        os.close(fd)
        os.kill(os.getpid(), signal.SIGKILL)


@dataclass(frozen=True)
class BackendSpec:
    """Where and how a job runs (``--backend``, ``--workers``, ``--address``)."""

    kind: str = "local"
    workers: int = 1
    address: str | None = None
    max_attempts: int = 3
    fault: FaultHook | None = None


def ray_available() -> bool:
    """Whether Ray can be imported (without importing it)."""
    return importlib.util.find_spec("ray") is not None


def backend_problem(kind: str, address: str | None) -> str | None:
    """What is wrong with ``--backend kind --address address`` before any work, or ``None``."""
    if kind not in BACKENDS:
        return f"--backend must be one of {', '.join(BACKENDS)}: {kind!r}"
    if address is not None and kind != "ray":
        return "--address needs --backend ray"
    if kind == "ray" and not ray_available():
        return f"--backend ray: Ray is not installed; install it with {RAY_INSTALL}"
    return None


def add_backend_arguments(parser) -> None:
    """``--backend`` and ``--address`` on a command that takes ``--workers``."""
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="local worker processes (default) or Ray (pip install 'scl[ray]')",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="with --backend ray: an existing cluster (e.g. auto, or HOST:6379 of "
        "`ray start --head`); default: a local Ray instance with --workers CPUs",
    )


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text.splitlines()[0]}" if text else type(exc).__name__


@contextmanager
def _single_threaded_children():
    """Children started inside inherit one BLAS/OpenMP thread each: the workers already use
    every core, and thread pools in each would only fight over them (set before the children
    import numpy, i.e. in the environment they inherit)."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARIABLES}
    os.environ.update(dict.fromkeys(_THREAD_VARIABLES, "1"))
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


class ShardRunner:
    """A started executor: ``run(shards)`` yields outcomes; ``close()`` stops the workers."""

    workers: int
    startup_s: float
    """Seconds from the call to :func:`open_runner` until every worker had finished setup."""

    def run(self, shards: Sequence[Shard]) -> Iterator[ShardOutcome]:
        raise NotImplementedError

    def close(self, graceful: bool = True) -> None:
        raise NotImplementedError

    def __enter__(self) -> ShardRunner:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(graceful=exc_type is None)


def open_runner(
    spec: BackendSpec, task: ShardTask, tasks: int, *, quiet: bool = False
) -> ShardRunner:
    """Start the executor of ``spec`` for ``task`` (``tasks``: how many shards will come, to cap
    the workers); see the module docstring."""
    problem = backend_problem(spec.kind, spec.address)
    if problem is not None:
        raise BackendError(problem)
    if spec.workers < 1:
        raise BackendError(f"--workers must be >= 1, got {spec.workers}")
    if spec.kind == "ray":
        workers = max(1, min(spec.workers, tasks))
        if spec.address is None:  # a local instance: no more actors than CPUs here
            workers = worker_count(workers, tasks, quiet=quiet)
        return _RayRunner(task, spec, workers)
    workers = worker_count(spec.workers, tasks, quiet=quiet)
    if workers == 1:
        return _InlineRunner(task, spec)
    return _ProcessRunner(task, spec, workers)


# -- in the driver's process ----------------------------------------------------------------
class _InlineRunner(ShardRunner):
    def __init__(self, task: ShardTask, spec: BackendSpec) -> None:
        t0 = time.perf_counter()
        self.task, self.spec, self.workers = task, spec, 1
        self.state = task.setup()
        self.startup_s = time.perf_counter() - t0
        self._closed = False

    def run(self, shards: Sequence[Shard]) -> Iterator[ShardOutcome]:
        for shard in shards:
            attempts = 0
            while True:
                attempts += 1
                try:
                    result = self.task.run(self.state, shard.items)
                except Exception as exc:
                    if attempts < self.spec.max_attempts:
                        continue
                    yield ShardOutcome(
                        shard, None, _one_line(exc), attempts, traceback.format_exc(limit=8)
                    )
                    break
                yield ShardOutcome(shard, result, None, attempts)
                break

    def close(self, graceful: bool = True) -> None:
        if not self._closed:
            self._closed = True
            self.task.close(self.state)


# -- local worker processes -----------------------------------------------------------------
def _process_main(conn, task: ShardTask, fault: FaultHook | None) -> None:
    """A worker process: set up once, then run the shards the driver sends until ``None``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # ^C is the driver's to handle
    try:
        state = task.setup()
    except BaseException as exc:
        conn.send(("setup-failed", None, _one_line(exc)))
        return
    conn.send(("ready", None, os.getpid()))
    try:
        while True:
            shard = conn.recv()
            if shard is None:
                break
            if fault is not None:
                fault.fire(shard)
            try:
                conn.send(("done", shard.key, task.run(state, shard.items)))
            except Exception as exc:
                conn.send(("error", shard.key, (_one_line(exc), traceback.format_exc(limit=8))))
    except (EOFError, OSError, KeyboardInterrupt):
        pass
    finally:
        task.close(state)


class _Worker:
    """The driver's handle on one worker process."""

    def __init__(self, ctx, task: ShardTask, fault: FaultHook | None) -> None:
        parent, child = ctx.Pipe()
        with _single_threaded_children():
            self.process = ctx.Process(target=_process_main, args=(child, task, fault))
            self.process.daemon = True
            self.process.start()
        child.close()
        self.conn = parent
        self.state = "starting"
        self.shard: Shard | None = None

    def receive(self):
        """The next message, or ``None`` when the process is gone."""
        try:
            if self.conn.poll():
                return self.conn.recv()
        except (EOFError, OSError):
            return None
        return None

    def death(self) -> str:
        self.process.join(timeout=5)
        code = self.process.exitcode
        if code is not None and code < 0:
            how = f"killed by {signal.Signals(-code).name}"
        else:
            how = f"exited with code {code}"
        return f"worker process {self.process.pid} {how}"

    def ask_to_stop(self) -> None:
        if self.process.is_alive():
            with suppress(BrokenPipeError, OSError):
                self.conn.send(None)

    def stop(self, graceful: bool) -> None:
        if graceful:
            self.ask_to_stop()
            self.process.join(timeout=10)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=5)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


class _ProcessRunner(ShardRunner):
    def __init__(self, task: ShardTask, spec: BackendSpec, workers: int) -> None:
        t0 = time.perf_counter()
        self.task, self.spec, self.workers = task, spec, workers
        self.ctx = mp.get_context("spawn")
        self.pool: list[_Worker] = []
        try:
            self.pool = [_Worker(self.ctx, task, spec.fault) for _ in range(workers)]
            for worker in self.pool:
                self._await_ready(worker)
        except BaseException:
            self.close(graceful=False)
            raise
        self.startup_s = time.perf_counter() - t0

    def _await_ready(self, worker: _Worker) -> None:
        wait([worker.conn, worker.process.sentinel])
        message = worker.receive()
        if message is None:
            raise BackendError(f"{worker.death()} while setting up")
        kind, _, payload = message
        if kind != "ready":
            raise BackendError(f"a worker could not set up: {payload}")
        worker.state = "idle"

    def run(self, shards: Sequence[Shard]) -> Iterator[ShardOutcome]:
        pending = deque(shards)
        attempts: dict[int, int] = {}
        while pending or any(w.state != "idle" for w in self.pool):
            for worker in self.pool:
                if worker.state == "idle" and pending:
                    shard = pending.popleft()
                    attempts[shard.key] = attempts.get(shard.key, 0) + 1
                    worker.shard, worker.state = shard, "busy"
                    with suppress(BrokenPipeError, OSError):  # if it died: seen below
                        worker.conn.send(shard)
            waiting = [w for w in self.pool if w.state != "idle"]
            handles = {}
            for w in waiting:
                handles[w.conn] = w
                handles[w.process.sentinel] = w
            for ready in wait(list(handles)):
                worker = handles[ready]
                if worker.state == "idle" or worker not in self.pool:
                    continue  # both of its handles fired: handled already (or replaced)
                message = worker.receive()
                if message is None and worker.process.is_alive():
                    continue
                if worker.state == "starting":  # a replacement
                    if message is None or message[0] != "ready":
                        why = worker.death() if message is None else message[2]
                        raise BackendError(f"a replacement worker could not set up: {why}")
                    worker.state = "idle"
                    continue
                shard = worker.shard
                assert shard is not None
                if message is None:  # the worker died holding the shard
                    error, detail = worker.death(), None
                    self._replace(worker)
                elif message[0] == "done":
                    worker.state, worker.shard = "idle", None
                    yield ShardOutcome(shard, message[2], None, attempts[shard.key])
                    continue
                else:
                    worker.state, worker.shard = "idle", None
                    error, detail = message[2]
                if attempts[shard.key] < self.spec.max_attempts:
                    pending.appendleft(shard)
                else:
                    yield ShardOutcome(shard, None, error, attempts[shard.key], detail)

    def _replace(self, dead: _Worker) -> None:
        dead.stop(graceful=False)
        index = self.pool.index(dead)
        self.pool[index] = _Worker(self.ctx, self.task, self.spec.fault)

    def close(self, graceful: bool = True) -> None:
        if graceful:  # all at once: each takes a moment to wind down
            for worker in self.pool:
                worker.ask_to_stop()
        for worker in self.pool:
            worker.stop(graceful)
        self.pool = []


# -- Ray -------------------------------------------------------------------------------------
def _import_ray():
    try:
        import ray
    except ImportError:
        raise BackendError(
            f"--backend ray: Ray is not installed; install it with {RAY_INSTALL}"
        ) from None
    return ray


class _RayWorker:
    """The body of one Ray actor: the task's state, made once, and its shards."""

    def __init__(self, task: ShardTask, fault: FaultHook | None) -> None:
        os.environ.update(dict.fromkeys(_THREAD_VARIABLES, "1"))
        self.task, self.fault = task, fault
        self.state = task.setup()

    def ready(self) -> int:
        return os.getpid()

    def run(self, shard: Shard) -> Any:
        if self.fault is not None:
            self.fault.fire(shard)
        return self.task.run(self.state, shard.items)


class _RayRunner(ShardRunner):
    def __init__(self, task: ShardTask, spec: BackendSpec, workers: int) -> None:
        t0 = time.perf_counter()
        ray = self.ray = _import_ray()
        self.task, self.spec, self.workers = task, spec, workers
        self.owns_instance = False
        if not ray.is_initialized():
            options: dict[str, Any] = {
                "include_dashboard": False,
                "configure_logging": False,
                "log_to_driver": False,
            }
            if spec.address is None:
                options.update(num_cpus=workers, object_store_memory=_LOCAL_RAY_OBJECT_STORE_BYTES)
            try:
                with _single_threaded_children():  # a local instance's workers inherit it
                    ray.init(address=spec.address, **options)
            except Exception as exc:
                where = spec.address or "a local instance"
                raise BackendError(f"--backend ray: cannot start Ray on {where}: {exc}") from None
            self.owns_instance = True
        # More actors than the cluster's CPUs would wait for a CPU forever.
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = workers = max(1, min(workers, cpus))
        self.actor_class = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(_RayWorker)
        self.actors: list = []
        try:
            self.actors = [self._new_actor() for _ in range(workers)]
            ray.get([a.ready.remote() for a in self.actors])
        except ray.exceptions.RayError as exc:
            self.close(graceful=False)
            raise BackendError(f"a Ray worker could not set up: {_ray_message(exc)}") from None
        except BaseException:
            self.close(graceful=False)
            raise
        self.startup_s = time.perf_counter() - t0

    def _new_actor(self):
        return self.actor_class.remote(self.task, self.spec.fault)

    def run(self, shards: Sequence[Shard]) -> Iterator[ShardOutcome]:
        ray = self.ray
        pending = deque(shards)
        attempts: dict[int, int] = {}
        idle = list(self.actors)
        inflight: dict[Any, tuple[Any, Shard]] = {}
        while pending or inflight:
            while pending and idle:
                actor, shard = idle.pop(), pending.popleft()
                attempts[shard.key] = attempts.get(shard.key, 0) + 1
                inflight[actor.run.remote(shard)] = (actor, shard)
            (ref,), _ = ray.wait(list(inflight), num_returns=1)
            actor, shard = inflight.pop(ref)
            try:
                result = ray.get(ref)
            except ray.exceptions.RayActorError as exc:  # the worker died holding the shard
                error = f"Ray worker died: {_ray_message(exc)}"
                ray.kill(actor)
                replacement = self._new_actor()
                self.actors[self.actors.index(actor)] = replacement
                idle.append(replacement)
            except ray.exceptions.RayError as exc:
                error = _ray_message(exc)
                idle.append(actor)
            else:
                idle.append(actor)
                yield ShardOutcome(shard, result, None, attempts[shard.key])
                continue
            if attempts[shard.key] < self.spec.max_attempts:
                pending.appendleft(shard)
            else:
                yield ShardOutcome(shard, None, error, attempts[shard.key])

    def close(self, graceful: bool = True) -> None:
        for actor in self.actors:
            with suppress(Exception):  # already gone
                self.ray.kill(actor)
        self.actors = []
        if self.owns_instance and self.ray.is_initialized():
            self.ray.shutdown()
            self.owns_instance = False


def _ray_message(exc: BaseException) -> str:
    cause = getattr(exc, "cause", None)
    if isinstance(cause, BaseException):
        return _one_line(cause)
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
