"""Executors: where the chunks of a sweep and the fan-outs of the fits run.

A sweep (:func:`jaxslip.simulation.sweeps.sweep`), the candidate fits of a diagnosis and
multi-start fits hand their independent tasks to an executor: :class:`InProcessExecutor`
(the default) runs them one after another in this process, :class:`ProcessExecutor` in
local worker processes, one per core, :class:`DaskExecutor` as tasks of a
``dask.distributed`` cluster (local or remote). A task whose heavy part is shared (the
compiled chunk solve, a fit problem) is shipped once per worker and kept there under its
digest, so each worker compiles once. Imports :mod:`jaxslip.simulation.integrate` only.
"""

from __future__ import annotations

import abc
import collections
import dataclasses
import hashlib
import os
import socket
import threading
import traceback
import uuid
from collections.abc import Callable, Iterable, Iterator
from typing import Any, ClassVar

from jaxslip._precision import float64_mode
from jaxslip.simulation.integrate import TRACE_COUNTS

__all__ = [
    "AbstractExecutor",
    "InProcessExecutor",
    "ProcessExecutor",
    "DaskExecutor",
    "ChunkFailed",
    "AbstractShippedTask",
]


class AbstractShippedTask(abc.ABC):
    """A task ``task(i) = task.solver(task.piece(i))`` whose heavy part, ``solver``, is
    the same for every ``i``: executors with remote workers ship ``solver`` once (pickled,
    under its digest) and only the small ``piece(i)`` per task. ``solver(piece)`` returns
    ``(part, seconds)``. Subclasses (a sweep's chunk job) set ``solver`` and define
    ``piece``."""

    solver: Callable[[Any], tuple[Any, float]]

    @abc.abstractmethod
    def piece(self, i: int) -> Any:
        """Task ``i``'s own small input."""

    def __call__(self, i: int) -> Any:
        return self.solver(self.piece(i))


@dataclasses.dataclass(frozen=True)
class ChunkFailed:
    """What an executor yields for a chunk that could not be computed (the sweep goes on).

    Attributes:
        message: the error, as ``"ExceptionType: text"``.
    """

    message: str


class AbstractExecutor(abc.ABC):
    """Runs chunk tasks. ``map`` yields ``(chunk_index, result)`` as tasks finish.

    ``result`` is the task's return value ``(part, seconds)``, or a :class:`ChunkFailed`
    for a chunk the executor gave up on (executors that do not catch errors let them
    propagate, which stops the sweep).
    """

    writes_store: ClassVar[bool] = False
    """If true, :func:`sweep` hands this executor tasks that write their chunk into the
    store themselves (data, then done flag) and return ``(None, seconds)``; else the
    calling process writes every result."""

    @abc.abstractmethod
    def map(self, task: Callable[[int], Any], chunks: Iterable[int]) -> Iterator[tuple[int, Any]]:
        """Run ``task(i)`` for every chunk index ``i``."""

    def map_shared(self, fn: Callable[[Any], Any], pieces: list[Any]) -> Iterator[tuple[int, Any]]:
        """Run ``fn(pieces[i])`` for every ``i``; yields ``(i, result)`` as tasks finish,
        ``result`` a :class:`ChunkFailed` for a task that raised (the others go on).

        ``fn`` is the heavy, shared part (a fit problem, a compiled function's static
        arguments): pickled once by the caller and kept by each worker process under its
        digest, so every task a worker runs calls the same object and its ``jit`` cache
        hits (a freshly unpickled ``fn`` per task would recompile per task). Used by the
        fan-outs other than sweeps: the candidate fits of a diagnosis and multi-start fits
        (:func:`jaxslip.identification.dynamics.fit_nested`)."""
        return self.map(_SharedTask(fn, list(pieces)), range(len(pieces)))


class InProcessExecutor(AbstractExecutor):
    """Runs chunks one after another in the calling process (the default)."""

    def map(self, task, chunks):
        for i in chunks:
            yield i, task(i)


class ProcessExecutor(AbstractExecutor):
    """Runs chunks in ``workers`` local processes (spawned), to use several CPU cores: the
    ``k``-th worker computes on the ``k``-th core the process may use (round robin).

    Each worker compiles the chunk solve once and then serves chunks; results come back to
    the calling process, which alone writes the store (so writes never collide). The
    sweep's ``build`` and ``metrics`` must be picklable: module-level functions.

    Used as a context manager, the worker processes (and their compiled functions) live
    across calls, e.g. the rounds of a diagnosis; otherwise each ``map`` starts and stops
    its own pool.
    """

    def __init__(self, workers: int = 2):
        if not (isinstance(workers, int) and workers >= 1):
            raise ValueError(f"workers must be a positive integer, got {workers!r}")
        self.workers = workers
        self._pool = None

    def __repr__(self) -> str:
        return f"ProcessExecutor(workers={self.workers})"

    def _new_pool(self):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        from jaxslip import _cpu

        ctx = multiprocessing.get_context("spawn")
        # Each worker on a core of its own (jaxslip._cpu: XLA's threads spread over the
        # cores wait on each other's time slices).
        return ProcessPoolExecutor(
            self.workers,
            mp_context=ctx,
            initializer=_cpu.pin_worker,
            initargs=(ctx.Value("i", 0), _cpu.every_core()),
        )

    def __enter__(self) -> ProcessExecutor:
        if self._pool is None:
            self._pool = self._new_pool()
        return self

    def __exit__(self, *exc) -> None:
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(cancel_futures=True)

    def map(self, task, chunks):
        from concurrent.futures import as_completed

        own = self._pool is None
        pool = self._new_pool() if own else self._pool
        futures = {}
        try:
            futures = {pool.submit(task, i): i for i in chunks}
            for f in as_completed(futures):
                yield futures[f], f.result()
        finally:
            if own:
                pool.shutdown(cancel_futures=True)
            else:
                for f in futures:
                    f.cancel()


def _positive_int(name: str, v: Any, minimum: int = 1) -> int:
    if not (isinstance(v, int) and not isinstance(v, bool) and v >= minimum):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {v!r}")
    return v


class DaskExecutor(AbstractExecutor):
    """Runs chunks as tasks of a ``dask.distributed`` cluster (``pip install jaxslip[dask]``).

    Workers write their chunk into the sweep's zarr store themselves (one chunk is one
    region of the store, so writes never collide; the data goes before the done flag), so
    with a remote cluster the store must be on a file system the workers share.

    The chunk solve is compiled once per worker process, not once per task: every task
    carries the sweep's static part (builder, metrics, solver) pickled once by the client,
    with a digest of it; a worker unpickles it on first sight and keeps it under that
    digest, so later tasks call the same ``build`` object and hit the compiled function
    (a fresh unpickled closure per task would recompile every chunk).

    A task is idempotent: it skips a chunk already marked done, else recomputes and
    rewrites the whole region. So a worker that dies mid-chunk is survived: Dask
    reschedules its task elsewhere (up to ``distributed.scheduler.allowed-failures``
    deaths, default 3). A task that raises is retried ``retries`` times; a chunk that
    still fails (or outlives its allowed worker deaths) is marked failed, with its error
    message, and the sweep goes on.

    Arguments:
        address: ``"local"``: start a ``distributed.LocalCluster``; a scheduler address
            such as ``"tcp://10.0.0.5:8786"``: connect to that cluster; ``None``: the
            current default ``distributed.Client`` if there is one, else ``"local"``.
        n_workers: worker processes of a local cluster.
        threads_per_worker: threads per local worker (1: one chunk at a time per
            process; XLA parallelises within a chunk on its own).
        processes: local workers are processes (true) or threads of this process (false:
            quick to start, shares this process's compiled functions; for tests).
        retries: how often a task that raised is tried again before its chunk is marked
            failed.

    Used as a context manager, the cluster (and its workers' compiled solves) lives across
    sweeps; otherwise each :func:`sweep` call starts and closes its own. ``task_log``
    records, per chunk computed: chunk index, worker process id, seconds in the solve,
    and the worker's chunk-function trace count so far.
    """

    writes_store: ClassVar[bool] = True

    def __init__(
        self,
        address: str | None = None,
        *,
        n_workers: int = 2,
        threads_per_worker: int = 1,
        processes: bool = True,
        retries: int = 1,
    ):
        if address is not None and not (
            isinstance(address, str) and (address == "local" or "://" in address)
        ):
            raise ValueError(
                "address must be None, 'local' or a scheduler address such as "
                f"'tcp://host:8786', got {address!r}"
            )
        self.address = address
        self.n_workers = _positive_int("n_workers", n_workers)
        self.threads_per_worker = _positive_int("threads_per_worker", threads_per_worker)
        if not isinstance(processes, bool):
            raise ValueError(f"processes must be true or false, got {processes!r}")
        self.processes = processes
        self.retries = _positive_int("retries", retries, minimum=0)
        self.task_log: list[dict[str, Any]] = []
        self._client = None
        self._cluster = None
        self._owns_client = False

    def __repr__(self) -> str:
        return (
            f"DaskExecutor(address={self.address!r}, n_workers={self.n_workers}, "
            f"threads_per_worker={self.threads_per_worker}, processes={self.processes})"
        )

    @property
    def client(self):
        """The ``distributed.Client`` (started on first use)."""
        if self._client is None:
            self._start()
        return self._client

    def _start(self) -> None:
        try:
            import distributed
        except ImportError as e:
            raise ImportError(
                'DaskExecutor needs dask.distributed: pip install "jaxslip[dask]"'
            ) from e
        address = self.address
        if address is None:
            try:
                self._client = distributed.default_client()
                return
            except ValueError:  # no client yet
                address = "local"
        if address == "local":
            self._cluster = distributed.LocalCluster(
                n_workers=self.n_workers,
                threads_per_worker=self.threads_per_worker,
                processes=self.processes,
                dashboard_address=None,
            )
            self._client = distributed.Client(self._cluster)
        else:
            self._client = distributed.Client(address)
        self._owns_client = True

    def close(self) -> None:
        """Close the client and the local cluster this executor started (if any)."""
        client, cluster, owns = self._client, self._cluster, self._owns_client
        self._client = self._cluster = None
        self._owns_client = False
        if owns and client is not None:
            client.close()
        if cluster is not None:
            cluster.close()

    def __enter__(self) -> DaskExecutor:
        self.client  # noqa: B018 - start now, so the cluster outlives the sweeps inside
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def map(self, task, chunks):
        import distributed

        started_here = self._client is None
        client = self.client
        futures: dict[Any, int] = {}
        try:
            tag = uuid.uuid4().hex[:8]
            if isinstance(task, AbstractShippedTask):
                payload = _pickle(task.solver)
                key = hashlib.sha256(payload).hexdigest()[:24]
                for i in chunks:
                    f = client.submit(
                        _dask_chunk, key, payload, task.piece(i),
                        key=f"jaxslip-chunk-{i}-{tag}", pure=False, retries=self.retries,
                    )  # fmt: skip
                    futures[f] = i
            else:  # any other picklable ``task(i)``
                for i in chunks:
                    f = client.submit(
                        task, i, key=f"jaxslip-task-{i}-{tag}", pure=False, retries=self.retries
                    )
                    futures[f] = i
            for f in distributed.as_completed(list(futures)):
                i = futures.pop(f)
                try:
                    out = f.result()
                except Exception as e:  # noqa: BLE001 - the chunk is marked failed instead
                    yield i, ChunkFailed(_error_text(e))
                    continue
                if isinstance(task, AbstractShippedTask):
                    part, elapsed, info = out
                    self.task_log.append({"chunk": i, "seconds": elapsed, **info})
                    out = (part, elapsed)
                yield i, out
        finally:
            if futures:  # the sweep stopped early: do not leave its tasks running
                client.cancel(list(futures))
            if started_here:
                self.close()


class _SharedTask:
    """``task(i) = fn(pieces[i])``, errors returned as :class:`ChunkFailed`. Pickled, it
    carries ``fn`` as cloudpickle bytes with their digest; unpickled in a worker, ``fn`` is
    taken from the worker's cache when that digest was seen before (see
    :meth:`AbstractExecutor.map_shared`)."""

    def __init__(self, fn: Callable[[Any], Any], pieces: list[Any]):
        self.fn = fn
        self.pieces = pieces
        self._payload: tuple[str, bytes] | None = None

    def __getstate__(self) -> dict[str, Any]:
        if self._payload is None:  # once per map, however many tasks are shipped
            payload = _pickle(self.fn)
            self._payload = (hashlib.sha256(payload).hexdigest()[:24], payload)
        return {"payload": self._payload, "pieces": self.pieces}

    def __setstate__(self, state: dict[str, Any]) -> None:
        key, payload = state["payload"]
        self.fn = _worker_cached(key, payload)
        self.pieces = state["pieces"]
        self._payload = state["payload"]

    def __call__(self, i: int) -> Any:
        try:
            return self.fn(self.pieces[i])
        except Exception as e:  # noqa: BLE001 - reported per task; the other tasks go on
            return ChunkFailed(_error_text(e))


def _worker_cached(key: str, payload: bytes) -> Any:
    """The object pickled in ``payload``, unpickled once per process and kept under ``key``
    (the most recent ``_WORKER_CACHE_SIZE``)."""
    import pickle

    with _WORKER_LOCK:
        obj = _WORKER_SOLVERS.get(key)
        if obj is None:
            with float64_mode():  # jax arrays in the payload come back as float64
                obj = _WORKER_SOLVERS[key] = pickle.loads(payload)
            while len(_WORKER_SOLVERS) > _WORKER_CACHE_SIZE:
                _WORKER_SOLVERS.popitem(last=False)
        else:
            _WORKER_SOLVERS.move_to_end(key)
    return obj


def _pickle(obj: Any) -> bytes:
    import cloudpickle  # a dependency of distributed

    return cloudpickle.dumps(obj)


def _error_text(e: BaseException) -> str:
    text = "".join(traceback.format_exception_only(type(e), e)).strip()
    # XLA runtime errors carry a whole host traceback; keep its head and its cause.
    return text if len(text) <= 4000 else text[:1000] + "\n[...]\n" + text[-2900:]


_WORKER_SOLVERS: collections.OrderedDict[str, Any] = collections.OrderedDict()
_WORKER_LOCK = threading.Lock()
_WORKER_CACHE_SIZE = 8  # sweeps whose compiled chunk solves a worker keeps reachable


def _dask_chunk(key: str, payload: bytes, piece: Any):
    """A Dask task: ``solver(piece)`` for the shared solver pickled in ``payload``."""
    solver = _worker_cached(key, payload)
    part, elapsed = solver(piece)
    info = {"pid": os.getpid(), "host": socket.gethostname(),
            "traces": TRACE_COUNTS["sweep_chunk"]}  # fmt: skip
    return part, elapsed, info
