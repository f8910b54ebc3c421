"""Parameter sweeps: many members solved in fixed-size compiled chunks, into a zarr store.

A sweep is a grid over named parameters (``mu_peak x kp``, say) and a *builder*, a pure
function ``build(params) -> (model, y0)`` of a dict of scalar parameters. Members are
solved ``chunk_size`` at a time in one compiled solve (vmapped in lockstep, or in groups of
``SolverConfig.group_size``); the last chunk is padded
(with copies of its last member) and masked, so every chunk has the same shapes and
nothing recompiles. Each chunk reduces its members to scalar *metrics* inside the
compiled function (``metrics(model, solution) -> dict``), so a chunk returns a few
numbers per member, not trajectories (those are kept only on request).

Results go to a labelled store: an xarray Dataset on zarr with a ``member`` dimension,
one coordinate per swept parameter, every member's diffrax status and the metrics.
Chunk ``i`` writes only its own zarr chunk (the store is chunked ``chunk_size`` along
``member``), then sets ``done[i]``: the data is always written before its done flag, so a
sweep killed at any point (even by SIGKILL) resumes by recomputing only chunks that are
not done, and ends with the same numbers as an uninterrupted run.

Chunks run through an executor (:mod:`jaxslip.simulation.executors`); the default
runs them one after another in this process, :class:`~jaxslip.simulation.executors.ProcessExecutor`
in local worker processes, :class:`~jaxslip.simulation.executors.DaskExecutor` as tasks of a
``dask.distributed`` cluster (local or remote), whose workers write their chunks into the
store themselves. A chunk whose task keeps failing there is marked failed (its members get
status ``-2``, its error message is kept in the store's ``error``) and the sweep goes on;
a resumed sweep tries it again.

Within one chunk, ``sweep(..., devices=N)`` spreads the members over ``N`` local devices
with :func:`jax.shard_map` around the vmapped solve: each device solves its own slice in
its own adaptive loop, so the slowest member holds up only its own device.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import socket
import time
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike

from jaxslip._batching import map_members
from jaxslip._precision import float64_mode, float64_solve_entry
from jaxslip.simulation.executors import (
    AbstractExecutor,
    AbstractShippedTask,
    ChunkFailed,
    InProcessExecutor,
    _positive_int,
)
from jaxslip.simulation.integrate import (
    _RESULT_NAMES,
    TRACE_COUNTS,
    SolverConfig,
    _save_times,
    _solve_one,
)

if TYPE_CHECKING:
    import xarray as xr

__all__ = [
    "Grid",
    "MemberList",
    "SweepResult",
    "sweep",
    "open_sweep",
]


@dataclasses.dataclass(frozen=True)
class Grid:
    """A product grid over named parameters, in the order given (the first varies slowest).

    Attributes:
        axes: parameter name -> 1-D array of values.
    """

    axes: Mapping[str, np.ndarray]

    @classmethod
    def from_dict(cls, axes: Mapping[str, ArrayLike]) -> Grid:
        out = {}
        for name, v in axes.items():
            a = np.asarray(v, dtype=np.float64)
            if a.ndim != 1 or a.size == 0:
                raise ValueError(f"sweep axis {name!r} must be a non-empty 1-D list of values")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"sweep axis {name!r} must be finite, got {a.tolist()}")
            out[name] = a
        if not out:
            raise ValueError("a sweep needs at least one axis")
        return cls(out)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.axes)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for v in self.axes.values())

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def members(self) -> dict[str, np.ndarray]:
        """Flat per-member parameter values, shape ``(size,)`` each (C order)."""
        mesh = np.meshgrid(*self.axes.values(), indexing="ij")
        return {n: m.ravel() for n, m in zip(self.names, mesh, strict=True)}


@dataclasses.dataclass(frozen=True)
class MemberList:
    """An explicit list of members (no product): parameter name -> per-member values, all
    of one length. Use it for zipped sweeps or subsets of a grid.
    """

    values: Mapping[str, np.ndarray]

    @classmethod
    def from_dict(cls, values: Mapping[str, ArrayLike]) -> MemberList:
        out = {k: np.asarray(v, dtype=np.float64) for k, v in values.items()}
        sizes = {v.shape for v in out.values()}
        if not out or len(sizes) != 1 or len(next(iter(sizes))) != 1:
            raise ValueError("MemberList needs 1-D value lists of one common length")
        for k, v in out.items():
            if not np.all(np.isfinite(v)):
                raise ValueError(f"member values of {k!r} must be finite")
        return cls(out)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.values)

    @property
    def shape(self) -> tuple[int, ...]:
        return (self.size,)

    @property
    def size(self) -> int:
        return int(next(iter(self.values.values())).size)

    @property
    def axes(self) -> Mapping[str, np.ndarray]:
        return self.values

    def members(self) -> dict[str, np.ndarray]:
        return dict(self.values)


@dataclasses.dataclass
class SweepResult:
    """A finished (or partly finished) sweep.

    Attributes:
        dataset: the store's contents, dims ``member`` (and ``time``, ``state`` if
            trajectories were kept) and ``chunk``; one coordinate per swept parameter.
        grid: the :class:`Grid`.
        store: the zarr path, if any.
        timings: wall times, s: ``first_chunk_s`` (includes compilation) and
            ``other_chunks_s``.
    """

    dataset: xr.Dataset
    grid: Grid
    store: Path | None = None
    timings: dict[str, float] = dataclasses.field(default_factory=dict)

    @property
    def ok(self) -> np.ndarray:
        return self.dataset["status"].values == 0

    @property
    def complete(self) -> bool:
        return bool(self.dataset["done"].values.all())

    @property
    def chunk_errors(self) -> dict[int, str]:
        """Chunks that failed (their task raised, or its workers kept dying) and are not
        done: chunk index -> error message."""
        if "error" not in self.dataset:
            return {}
        done = self.dataset["done"].values
        return {
            int(i): str(e)
            for i, e in enumerate(self.dataset["error"].values)
            if str(e) and not done[i]
        }

    def failures(self) -> list[dict[str, Any]]:
        """Failed members: index, parameters, result name and message (a diffrax result, or
        ``chunk_failed`` with the chunk's error for the members of a failed chunk)."""
        codes = self.dataset["status"].values
        errors = self.chunk_errors
        chunk = int(self.dataset.attrs.get("chunk_size", 1))
        out = []
        for i in np.nonzero((codes > 0) | (codes == _CHUNK_FAILED))[0]:
            code = int(codes[i])
            if code == _CHUNK_FAILED:
                result = "chunk_failed"
                message = errors.get(int(i) // chunk, "the member's chunk failed")
            else:
                result = _RESULT_NAMES[code]
                message = diffrax.RESULTS._index_to_message[code]
            out.append(
                {
                    "member": int(i),
                    "params": {n: float(self.dataset[n].values[i]) for n in self.grid.names},
                    "result": result,
                    "message": message,
                }
            )
        return out

    def to_grid(self, name: str) -> xr.DataArray:
        """A per-member variable reshaped onto the grid, dims named after the parameters."""
        import xarray as xr

        if not isinstance(self.grid, Grid):
            raise TypeError("to_grid needs a product Grid, not a MemberList")
        v = self.dataset[name].values
        da = xr.DataArray(
            v.reshape(self.grid.shape + v.shape[1:]),
            dims=self.grid.names + self.dataset[name].dims[1:],
            coords=dict(self.grid.axes),
            name=name,
            attrs=self.dataset[name].attrs,
        )
        return da


_NOT_RUN = -1  # status of a member whose chunk has not run yet
_CHUNK_FAILED = -2  # status of the members of a chunk whose task failed (see ``error``)


def _fingerprint(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _solver_identity(config: SolverConfig) -> dict[str, Any]:
    # Fields added later leave the fingerprint as it was before they existed while they
    # hold their defaults, so stores written then still resume.
    d = dataclasses.asdict(config)
    for name in ("group_size", "checkpoints"):
        if d[name] is None:
            del d[name]
    return d


def _chunk_body(build, metrics, params, valid, t0, t1, ts, config, keep):
    def one(p):
        model, y0 = build(p)
        sol = _solve_one(model, y0, t0, t1, ts, None, config, False)
        out = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in metrics(model, sol).items()}
        return out, sol.result._value, sol.num_steps, (sol.ys if keep else None)

    m, code, steps, ys = map_members(one, params, config.group_size)
    # Padding members are masked out: they never count as results. Nor do failed members'
    # metrics (a reduction of NaN states, e.g. a time-above-threshold, can come out finite).
    ok = valid & (code == diffrax.RESULTS.successful._value)
    m = {k: jnp.where(ok, v, jnp.nan) for k, v in m.items()}
    return m, jnp.where(valid, code, _NOT_RUN), jnp.where(valid, steps, 0), ys


@eqx.filter_jit
def _run_chunk(build, metrics, params, valid, t0, t1, ts, config, keep):
    TRACE_COUNTS["sweep_chunk"] += 1
    return _chunk_body(build, metrics, params, valid, t0, t1, ts, config, keep)


@eqx.filter_jit
def _run_chunk_sharded(build, metrics, params, valid, t0, t1, ts, config, keep, n_devices):
    """:func:`_run_chunk` with the chunk split over ``n_devices`` local devices by
    ``shard_map``: each device runs the vmapped solve of its own slice, in its own while
    loop (no collective inside), so an adaptive solve's slowest member holds up only its
    own device. A GSPMD-sharded ``jit(vmap(...))`` would instead all-reduce the loop
    condition every step, keeping all devices in lockstep with the slowest member."""
    TRACE_COUNTS["sweep_chunk"] += 1
    mesh = jax.sharding.Mesh(np.asarray(_local_devices(n_devices)), ("member",))
    dynamic, static = eqx.partition((build, metrics, t0, t1, ts), eqx.is_array)

    def local(dynamic, params, valid):
        b, m, a, z, s = eqx.combine(dynamic, static)
        return _chunk_body(b, m, params, valid, a, z, s, config, keep)

    P = jax.sharding.PartitionSpec
    # check_vma=False: diffrax's while loops start from carries that are the same on every
    # device (y0, the step size) and come out device-varying, which the varying-manual-
    # axes check rejects as a type error. Nothing here communicates across devices, so the
    # check has nothing to protect.
    sharded = jax.shard_map(
        local,
        mesh=mesh,
        in_specs=(P(), P("member"), P("member")),
        out_specs=P("member"),
        check_vma=False,
    )
    return sharded(dynamic, params, valid)


def _local_devices(n: int) -> list[Any]:
    devices = jax.local_devices()
    if len(devices) < n:
        platform = devices[0].platform if devices else "none"
        hint = (
            f"; on CPU, start Python with XLA_FLAGS=--xla_force_host_platform_device_count={n}"
            if platform == "cpu"
            else ""
        )
        raise ValueError(
            f"devices={n} but this process has {len(devices)} local {platform} "
            f"device{'s' * (len(devices) != 1)}{hint}"
        )
    return devices[:n]


def open_sweep(store: str | os.PathLike) -> xr.Dataset:
    """Open a sweep store (read-only, loaded into memory)."""
    import xarray as xr

    return xr.open_zarr(store, consolidated=False).load()


@float64_solve_entry
def sweep(
    build: Callable[[dict[str, jax.Array]], tuple[Any, jax.Array]],
    grid: Grid | MemberList | Mapping[str, ArrayLike],
    *,
    metrics: Callable[[Any, Any], dict[str, jax.Array]],
    t1: float,
    t0: float = 0.0,
    n_save: int = 201,
    ts: ArrayLike | None = None,
    config: SolverConfig | None = None,
    chunk_size: int = 64,
    store: str | os.PathLike | None = None,
    executor: AbstractExecutor | None = None,
    devices: int | None = None,
    keep_trajectories: bool = False,
    state_names: tuple[str, ...] | None = None,
    fingerprint: Any = None,
    progress: bool | Callable[[int, int], None] = True,
) -> SweepResult:
    """Solve every member of a grid, in chunks, optionally into a resumable zarr store.

    Arguments:
        build: ``params -> (model, y0)``, with ``params`` a dict of scalar JAX arrays (one
            per grid axis); traced under ``vmap``, so it must be a pure JAX function. Pass
            the same function object on every call, or the chunk function recompiles.
        grid: a :class:`Grid`, a :class:`MemberList`, or a dict ``name -> values`` (a grid).
        metrics: ``(model, solution) -> dict of scalars`` for one member (traced).
        t1, t0, n_save, ts, config: as :func:`jaxslip.simulate`.
        chunk_size: members per compiled solve.
        store: a zarr path. If it holds a sweep with the same fingerprint, only chunks not
            yet done are computed (resume); a different sweep there is an error.
        executor: how chunks run (default in-process; see :class:`ProcessExecutor`,
            :class:`DaskExecutor`).
        devices: spread each chunk over this many local devices (``jax.shard_map``; each
            device solves ``chunk_size / devices`` members in its own loop). ``None``: one
            device, no ``shard_map``. Must divide ``chunk_size``; the devices are those of
            the process that runs the chunk (an executor's workers). With more than one
            device the members are vmapped in smaller groups, so rounding differs from a
            one-device run (as with another ``chunk_size``): it is part of the fingerprint.
        keep_trajectories: also store every member's states (``(member, time, state)``).
        state_names: labels of the state axis, if trajectories are kept.
        fingerprint: anything JSON-serialisable identifying the experiment (e.g. the
            resolved config); with the grid, chunk size and solver it decides resumption.
        progress: ``True`` for a tqdm bar, or a callback ``(done, total)``.
    """
    config = SolverConfig() if config is None else config
    # Sweeps only solve forward: a plain while loop, without the checkpointing machinery of
    # reverse-mode adjoints, which costs ~1.7x per step here (at max_steps 16384).
    config = dataclasses.replace(config, adjoint="forward", checkpoints=None)
    grid = grid if isinstance(grid, Grid | MemberList) else Grid.from_dict(grid)
    if not (isinstance(chunk_size, int) and chunk_size >= 1):
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    if devices is not None:
        _positive_int("devices", devices)
        if chunk_size % devices:
            raise ValueError(
                f"chunk_size ({chunk_size}) must be a multiple of devices ({devices}): each "
                "device solves an equal slice of every chunk"
            )
        if executor is None or isinstance(executor, InProcessExecutor):
            _local_devices(devices)  # fail now, not in the first chunk
    n = grid.size
    n_chunks = -(-n // chunk_size)
    members = grid.members()
    t0a = jnp.asarray(t0, dtype=jnp.float64)
    t1a = jnp.asarray(t1, dtype=jnp.float64)
    save_ts = _save_times(t0a, t1a, ts, n_save)
    identity = {
        "grid": {k: v.tolist() for k, v in grid.axes.items()},
        "grid_kind": type(grid).__name__,
        "chunk_size": chunk_size,
        "solver": _solver_identity(config),
        "t": [float(t0), float(t1), np.asarray(save_ts).tolist()],
        "keep": keep_trajectories,
        "user": fingerprint,
    }
    if devices is not None and devices > 1:  # absent otherwise: older stores still resume
        identity["devices"] = devices
    fp = _fingerprint(identity)

    # Probe the metric names and state size once (abstractly: no solve is run).
    probe_params = {k: jnp.asarray(v[0]) for k, v in members.items()}

    def _probe(p):
        model, y0 = build(p)
        sol = _solve_one(model, y0, t0a, t1a, save_ts, None, config, False)
        return metrics(model, sol), y0

    shapes, y0_shape = eqx.filter_eval_shape(_probe, probe_params)
    metric_names = sorted(shapes)
    n_state = y0_shape.shape[0]

    store_path = Path(store) if store is not None else None
    ds = _open_or_create(
        store_path, fp, grid, members, metric_names, n, n_chunks, chunk_size,
        keep_trajectories, np.asarray(save_ts), n_state, state_names,
    )  # fmt: skip
    todo = [i for i in range(n_chunks) if not bool(ds["done"].values[i])]

    timings: dict[str, float] = {"first_chunk_s": 0.0, "other_chunks_s": 0.0}
    executor = InProcessExecutor() if executor is None else executor
    workers_write = executor.writes_store and store_path is not None
    solver = _ChunkSolver(
        build=build, metrics=metrics, chunk_size=chunk_size, t0=float(t0), t1=float(t1),
        save_ts=np.asarray(save_ts), config=config, keep=keep_trajectories,
        metric_names=tuple(metric_names), devices=devices or 1,
        store=str(store_path.resolve()) if workers_write else None,
    )  # fmt: skip
    job = _ChunkJob(solver=solver, members=members, n=n)

    bar = None
    if progress is True and todo:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_chunks, initial=n_chunks - len(todo), desc="sweep chunks", unit="chunk")
    done_count = n_chunks - len(todo)
    failed: dict[int, str] = {}
    for i, out in executor.map(job, todo):
        lo, hi = i * chunk_size, min((i + 1) * chunk_size, n)
        if isinstance(out, ChunkFailed):
            failed[i] = out.message
            _write_failure(ds, store_path, i, lo, hi, out.message)
            continue
        part, elapsed = out
        key = "first_chunk_s" if done_count == n_chunks - len(todo) else "other_chunks_s"
        timings[key] += elapsed
        if part is None:  # the worker wrote it (data, then done flag)
            ds["done"].values[i] = True
        else:
            _write_chunk(ds, store_path, i, lo, hi, part)
        done_count += 1
        if bar is not None:
            bar.update(1)
        elif callable(progress):
            progress(done_count, n_chunks)
    if bar is not None:
        bar.close()
    if store_path is not None:
        ds = open_sweep(store_path)
    if failed:
        first = min(failed)
        warnings.warn(
            f"{len(failed)} of {n_chunks} sweep chunks failed and were skipped (their members "
            f"have status {_CHUNK_FAILED}; SweepResult.chunk_errors has the messages; a "
            f"resumed sweep tries them again). Chunk {first}: {failed[first].splitlines()[0]}",
            RuntimeWarning,
            stacklevel=3,
        )
    return SweepResult(dataset=ds, grid=grid, store=store_path, timings=timings)


@dataclasses.dataclass(frozen=True)
class _Piece:
    """One chunk's inputs: index, member range ``[lo, hi)`` and the parameter values of its
    ``chunk_size`` slots (the last member repeated as padding)."""

    index: int
    lo: int
    hi: int
    params: dict[str, np.ndarray]


@dataclasses.dataclass(frozen=True)
class _ChunkSolver:
    """What every chunk of one sweep shares, ``solver(piece) -> (part | None, seconds)``.

    Picklable (``build`` and ``metrics`` must be too), so executors can run it in other
    processes. With ``store`` set, the chunk is written there (data, then done flag) and the
    part returned is ``None``; a chunk already done there is skipped, so running a piece
    twice (a rescheduled task) is harmless.
    """

    build: Callable
    metrics: Callable
    chunk_size: int
    t0: float
    t1: float
    save_ts: np.ndarray
    config: SolverConfig
    keep: bool
    metric_names: tuple[str, ...]
    devices: int = 1
    store: str | None = None

    def __call__(self, piece: _Piece) -> tuple[dict[str, np.ndarray] | None, float]:
        if self.store is not None:
            path = Path(self.store)
            if not (path / "zarr.json").exists():
                raise FileNotFoundError(
                    f"sweep store {path} is not visible on {socket.gethostname()}: executor "
                    "workers write into the store, so it must be on a file system they share"
                )
            if _chunk_done(path, piece.index):
                return None, 0.0
        part, elapsed = self.solve(piece)
        if self.store is None:
            return part, elapsed
        _write_region(Path(self.store), piece.index, piece.lo, piece.hi, part)
        return None, elapsed

    def solve(self, piece: _Piece) -> tuple[dict[str, np.ndarray], float]:
        lo, hi = piece.lo, piece.hi
        with float64_mode():
            params = {k: jnp.asarray(v) for k, v in piece.params.items()}
            valid = jnp.asarray(np.arange(lo, lo + self.chunk_size) < hi)
            args = (
                self.build, self.metrics, params, valid, jnp.asarray(self.t0),
                jnp.asarray(self.t1), jnp.asarray(self.save_ts), self.config, self.keep,
            )  # fmt: skip
            tic = time.perf_counter()
            if self.devices > 1:
                out = _run_chunk_sharded(*args, self.devices)
            else:
                out = _run_chunk(*args)
            m, code, steps, ys = jax.tree.map(np.asarray, out)
            elapsed = time.perf_counter() - tic
        k = hi - lo
        part = {name: m[name][:k] for name in self.metric_names}
        part["status"] = code[:k].astype(np.int16)
        part["num_steps"] = steps[:k].astype(np.int64)
        if self.keep:
            part["ys"] = ys[:k]
        return part, elapsed


@dataclasses.dataclass(frozen=True)
class _ChunkJob(AbstractShippedTask):
    """One sweep's chunk computation, ``job(i) -> (part | None, seconds)``: a picklable
    callable, so that executors can run it in other processes (``build`` and ``metrics``
    must then be picklable too, e.g. module-level functions). ``piece(i)`` is chunk
    ``i``'s own small input, for executors that ship ``solver`` once and pieces per task.
    """

    solver: _ChunkSolver
    members: dict[str, np.ndarray]
    n: int

    def piece(self, i: int) -> _Piece:
        size = self.solver.chunk_size
        lo, hi = i * size, min((i + 1) * size, self.n)
        idx = np.arange(lo, lo + size).clip(max=hi - 1)
        return _Piece(i, lo, hi, {k: v[idx] for k, v in self.members.items()})


def _template(grid, members, metric_names, n, n_chunks, keep, save_ts, n_state, state_names):
    import xarray as xr

    data = {name: ("member", np.full(n, np.nan)) for name in metric_names}
    data["status"] = ("member", np.full(n, _NOT_RUN, dtype=np.int16))
    data["num_steps"] = ("member", np.zeros(n, dtype=np.int64))
    data["done"] = ("chunk", np.zeros(n_chunks, dtype=bool))
    # Object dtype: error messages of any length (a fixed-width array would truncate them).
    data["error"] = ("chunk", np.full(n_chunks, "", dtype=object))
    coords: dict[str, Any] = {name: ("member", members[name]) for name in grid.names}
    coords["member"] = ("member", np.arange(n))  # an index: ds.sel(member=k)
    if keep:
        data["ys"] = (("member", "time", "state"), np.full((n, len(save_ts), n_state), np.nan))
        coords["time"] = ("time", save_ts)
        if state_names is not None:
            coords["state"] = ("state", list(state_names))
    ds = xr.Dataset(data, coords=coords)
    ds["status"].attrs["description"] = (
        "diffrax result code per member: 0 successful, -1 not run yet, -2 its chunk failed "
        "(message in error); names in attrs"
    )
    ds["status"].attrs["codes"] = json.dumps(
        {**_RESULT_NAMES, _NOT_RUN: "not_run", _CHUNK_FAILED: "chunk_failed"}
    )
    ds["error"].attrs["description"] = "per chunk: why it failed, if it did ('' otherwise)"
    return ds


def _open_or_create(path, fp, grid, members, metric_names, n, n_chunks, chunk_size, keep,
                    save_ts, n_state, state_names):  # fmt: skip
    import xarray as xr

    if path is not None and (path / "zarr.json").exists():
        existing = xr.open_zarr(path, consolidated=False)
        if existing.attrs.get("fingerprint") != fp:
            raise ValueError(
                f"{path} holds a different sweep (fingerprint "
                f"{existing.attrs.get('fingerprint')} != {fp}); choose another output "
                "directory or remove it"
            )
        if "error" not in existing:  # a store from before chunk failures were recorded
            import zarr

            # Through zarr, not xarray's append mode, which would drop the store's attrs.
            group = zarr.open_group(path, mode="r+")
            group.create_array(
                "error", shape=(n_chunks,), chunks=(1,), dtype=str, fill_value="",
                dimension_names=["chunk"],
            )  # fmt: skip
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message=".*Consolidated metadata.*")
                zarr.consolidate_metadata(path)
            existing = xr.open_zarr(path, consolidated=False)
        return existing.load()
    ds = _template(grid, members, metric_names, n, n_chunks, keep, save_ts, n_state, state_names)
    ds.attrs["fingerprint"] = fp
    ds.attrs["chunk_size"] = chunk_size
    ds.attrs["parameters"] = list(grid.names)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        enc = {name: {"chunks": (chunk_size,)} for name in [*metric_names, "status", "num_steps"]}
        enc["done"] = {"chunks": (1,)}
        enc["error"] = {"chunks": (1,)}
        if keep:
            enc["ys"] = {"chunks": (chunk_size, len(save_ts), n_state)}
        for name in [*grid.names, "member"]:
            enc[name] = {"chunks": (chunk_size,)}
        # Create under a temporary name and rename: a kill during creation leaves no
        # half-made store at ``path`` (only a temporary folder, removed by the next run).
        tmp = path.with_name(path.name + ".creating")
        if tmp.exists():
            shutil.rmtree(tmp)
        # Consolidated metadata: the chunks' writes change data only, never the arrays'
        # metadata, so it stays true while the sweep runs (and xarray opens it quietly).
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*Consolidated metadata.*")
            ds.to_zarr(tmp, mode="w", encoding=enc, consolidated=True)
        os.replace(tmp, path)
    return ds


def _write_chunk(ds, path, i, lo, hi, part):
    if path is not None:
        _write_region(path, i, lo, hi, part)
    for name, v in part.items():
        ds[name].values[lo:hi] = v
    ds["done"].values[i] = True
    ds["error"].values[i] = ""


def _write_region(path, i, lo, hi, part):
    """Chunk ``i``'s data into its own region of the store, then its done flag."""
    import xarray as xr

    dims = {name: ("member", "time", "state") if name == "ys" else ("member",) for name in part}
    region_ds = xr.Dataset({name: (dims[name], v) for name, v in part.items()})
    region_ds.to_zarr(path, region={"member": slice(lo, hi)}, consolidated=False)
    # The done flag goes last: a chunk is done only once its data is on disk. An error left
    # by an earlier failed try is cleared with it (done wins if a kill falls between them).
    done = xr.Dataset(
        {"done": ("chunk", np.ones(1, dtype=bool)), "error": ("chunk", np.array([""], object))}
    )
    done.to_zarr(path, region={"chunk": slice(i, i + 1)}, consolidated=False)


def _write_failure(ds, path, i, lo, hi, message):
    """Mark chunk ``i`` failed: its members' status, its error message (not its done flag,
    so a resumed sweep tries it again)."""
    import xarray as xr

    status = np.full(hi - lo, _CHUNK_FAILED, dtype=np.int16)
    if path is not None:
        xr.Dataset({"status": ("member", status)}).to_zarr(
            path, region={"member": slice(lo, hi)}, consolidated=False
        )
        error = xr.Dataset({"error": ("chunk", np.array([message], dtype=object))})
        error.to_zarr(path, region={"chunk": slice(i, i + 1)}, consolidated=False)
    ds["status"].values[lo:hi] = status
    ds["error"].values[i] = message


def _chunk_done(path: Path, i: int) -> bool:
    import zarr

    return bool(zarr.open_array(path / "done", mode="r")[i])
