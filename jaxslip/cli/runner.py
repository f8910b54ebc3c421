"""Running a config: validate, solve, write data, then plots.

Order of work in :func:`run_config`, so that nothing is lost when a later stage fails:

1. read and validate the config (every member), build and stack the models;
2. check the output folder, write ``config.resolved.yaml``;
3. solve; write ``trajectories.zarr`` and ``summary.json`` (atomically);
4. draw the plots; a plotting failure is caught, reported on stderr and in
   ``summary.json`` (``plots_error``), and rewrites nothing else.
"""

from __future__ import annotations

import contextlib
import datetime
import os
import sys
import tempfile
import time
import traceback
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any, TypeVar

from .config import Plan, validate_config
from .errors import UsageError
from .output import (
    atomic_path,
    atomic_write_json,
    atomic_write_text,
    dump_yaml,
    versions,
    write_zarr,
)
from .yaml_loader import load_yaml

__all__ = [
    "Reporter",
    "load_plan",
    "prepare_out_dir",
    "run_config",
    "RESOLVED",
    "SUMMARY",
    "TRAJECTORIES",
]

RESOLVED = "config.resolved.yaml"
SUMMARY = "summary.json"
TRAJECTORIES = "trajectories.zarr"

T = TypeVar("T")


class Reporter:
    """Progress on stderr: stage messages with wall times, and tqdm bars over loops.

    Arguments:
        quiet: print nothing (errors are still reported by the caller).
        stream: where to write (default ``sys.stderr``).
    """

    def __init__(self, quiet: bool = False, stream: IO[str] | None = None):
        self.quiet = quiet
        self.stream = stream
        self.times: dict[str, float] = {}

    @property
    def interactive(self) -> bool:
        """Whether to draw progress bars: not quiet, and writing to a terminal."""
        stream = self.stream or sys.stderr
        return not self.quiet and hasattr(stream, "isatty") and stream.isatty()

    def info(self, message: str) -> None:
        if not self.quiet:
            print(f"jaxslip: {message}", file=self.stream or sys.stderr, flush=True)

    @contextlib.contextmanager
    def stage(self, name: str, message: str) -> Iterator[None]:
        """Announce a stage, time it (into :attr:`times`, s) and report its duration."""
        self.info(f"{message} ...")
        start = time.perf_counter()
        try:
            yield
        finally:
            self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - start
        self.info(f"  {name} done in {self.times[name]:.2f} s")

    def progress(self, items: Iterable[T], desc: str) -> Iterable[T]:
        """A tqdm bar over ``items`` (on a terminal only, never when quiet)."""
        from tqdm import tqdm

        items = list(items)
        if not self.interactive or len(items) < 2:
            return items
        return tqdm(items, desc=f"jaxslip: {desc}", file=self.stream or sys.stderr, leave=False)


def load_plan(
    path: str | Path,
    reporter: Reporter | None = None,
    data: str | Path | None = None,
    executor: str | None = None,
) -> tuple[Plan, Any]:
    """Read and validate a config file and prepare its run (nothing is solved).

    Arguments:
        path: the config file.
        reporter: progress messages (default: quiet).
        data: a data file replacing the config's ``data.file`` (``--data``; relative to the
            current folder).

    Returns:
        ``(plan, prepared)``: the validated :class:`~jaxslip.cli.config.Plan` and what the
        experiment kind's ``prepare`` built.

    Raises:
        UsageError: missing or unreadable file.
        ConfigError: every problem in the config.
    """
    reporter = reporter or Reporter(quiet=True)
    path = Path(path)
    if data is not None and not Path(data).is_file():
        why = "is not a file" if Path(data).exists() else "file not found"
        raise UsageError(f"--data {data}: {why}")
    with reporter.stage("validate", f"validating {path}"):
        raw, lines = load_yaml(path)
        if executor is not None:
            raw = _with_executor(raw, executor, path)
        plan = validate_config(
            raw,
            source=path,
            lines=lines,
            progress=lambda items: reporter.progress(items, "validating members"),
            data_override=data,
        )
        prepared = plan.experiment.prepare(plan)
    n = len(plan.members)
    reporter.info(f"config OK: experiment {plan.config.experiment}, {n} member{'s' * (n != 1)}")
    return plan, prepared


def prepare_out_dir(path: str | Path) -> Path:
    """Create the output folder if needed and check that files can be written in it.

    Raises:
        UsageError: if it is not a folder, cannot be created or is not writable.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsageError(f"--out {path}: exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"--out {path}: cannot create the directory ({e.strerror or e})") from None
    try:
        with tempfile.TemporaryFile(dir=path):
            pass
        os.listdir(path)
    except OSError as e:
        raise UsageError(
            f"--out {path}: the directory is not writable ({e.strerror or e})"
        ) from None
    return path


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def _backend() -> dict[str, Any]:
    import jax

    return {"backend": jax.default_backend(), "devices": [str(d) for d in jax.devices()]}


def parse_executor(spec: str) -> dict[str, Any]:
    """The ``executor`` section of ``--executor SPEC``: ``in_process``, ``processes[:N]``,
    ``dask`` (a local cluster), ``dask:local[:N]`` or ``dask:ADDRESS`` (a scheduler, e.g.
    ``dask:tcp://10.0.0.5:8786``); ``N`` is the number of worker processes."""
    kind, _, rest = spec.partition(":")
    if kind not in ("in_process", "processes", "dask"):
        raise UsageError(
            f"--executor {spec}: the kind must be in_process, processes or dask (e.g. "
            "processes:4, dask:local:2, dask:tcp://host:8786)"
        )
    out: dict[str, Any] = {"kind": kind}
    workers = None
    if kind == "processes" and rest:
        workers = rest
    elif kind == "dask" and rest:
        if rest.startswith("local"):
            out["address"] = "local"
            workers = rest.partition(":")[2] or None
        else:
            out["address"] = rest
    elif rest:
        raise UsageError(f"--executor {spec}: in_process takes no options")
    if workers is not None:
        if not workers.isdigit() or int(workers) < 1:
            raise UsageError(f"--executor {spec}: the number of workers must be an integer >= 1")
        out["workers"] = int(workers)
    return out


def _with_executor(raw: Any, spec: str, path: Path) -> Any:
    from .experiments import EXPERIMENTS

    kind = raw.get("experiment") if isinstance(raw, dict) else None
    if kind in EXPERIMENTS and "executor" not in EXPERIMENTS[kind].Config.model_fields:
        raise UsageError(
            f"--executor: experiment {kind} ({path}) does not fan out through an executor "
            "(the robot kind's sweeps do)"
        )
    return {**raw, "executor": parse_executor(spec)}


def run_config(
    config_path: str | Path,
    out_dir: str | Path,
    reporter: Reporter | None = None,
    data: str | Path | None = None,
    executor: str | None = None,
) -> int:
    """Run a config file and write its outputs into ``out_dir``.

    ``data`` (``--data``) replaces the config's data file; the resolved config records the
    file actually read (absolute path and sha256). ``executor`` (``--executor SPEC``, see
    :func:`parse_executor`) replaces the config's ``executor`` section.

    Returns:
        The exit status: 0 when every member solved and every plot was drawn, 1 when some
        member failed (status ``partial`` or ``failed``; outputs are still written) or a
        plot failed (``plots_error``).

    Raises:
        UsageError, ConfigError: before anything is solved or written (exit status 2).
    """
    reporter = reporter or Reporter()
    started = _now()
    t_start = time.perf_counter()
    plan, prepared = load_plan(config_path, reporter, data, executor)
    out = prepare_out_dir(out_dir)
    # A kind may look at the folder before anything is written there (e.g. to resume a
    # sweep store, or to refuse one that a different config made): `open_out_dir`.
    open_out_dir = getattr(plan.experiment, "open_out_dir", None)
    if open_out_dir is not None:
        open_out_dir(plan, prepared, out)
    cfg = plan.config
    plot_names = list(cfg.output.plots or [])
    plot_files = [f"{name}.png" for name in plot_names]
    for f in plot_files:  # never leave a previous run's plot beside this run's data
        (out / f).unlink(missing_ok=True)

    with reporter.stage("write_config", f"writing {out / RESOLVED}"):
        header = (
            f"Resolved config written by jaxslip from {Path(config_path).resolve()} on {started}.\n"
            "Every default is filled in; `jaxslip run` accepts this file as it is."
        )
        if data is not None:
            header += f"\nThe data file was given on the command line: --data {data}."
        atomic_write_text(out / RESOLVED, dump_yaml(plan.resolved(), header))

    result = plan.experiment.run(plan, prepared, reporter)
    n_failed = sum(not m.ok for m in result.members)
    n = len(result.members)
    status = "success" if n_failed == 0 else ("failed" if n_failed == n else "partial")

    dataset = result.dataset
    dataset.attrs.update(status=status, created=started, config_yaml=dump_yaml(plan.resolved()))
    with reporter.stage("write_data", f"writing {out / TRAJECTORIES}"):
        write_zarr(dataset, out / TRAJECTORIES)

    member_extra = result.extra.get("member_extra", [{}] * n)
    summary: dict[str, Any] = {
        "name": cfg.name,
        "description": cfg.description,
        "experiment": cfg.experiment,
        "status": status,
        "n_members": n,
        "n_failed": n_failed,
        "config_file": str(Path(config_path).resolve()),
        "out_dir": str(out.resolve()),
        "started": started,
        "finished": None,
        "versions": versions(),
        "platform": _backend(),
        "time": {
            "t0_s": cfg.time.t0,
            "t1_s": cfg.time.t1,
            "n_save": cfg.time.n_save,
            "dt_s": cfg.time.dt,
        },
        "solver": cfg.solver.model_dump(),
        "sweep": {
            plan.coord_names[p]: {
                "path": p,
                "values": [m.values[p] for m in plan.members],
            }
            for p in plan.sweep_paths
        },
        "members": [
            {
                "member": k,
                "label": plan.label(member),
                "parameters": {plan.coord_names[p]: v for p, v in member.values.items()},
                "ok": st.ok,
                "status": st.result,
                "message": st.message,
                **st.stats,
                "metrics": result.metrics[k],
                **member_extra[k],
            }
            for k, (member, st) in enumerate(zip(plan.members, result.members, strict=True))
        ],
        "failures": [
            {"member": k, "status": st.result, "message": st.message}
            for k, st in enumerate(result.members)
            if not st.ok
        ],
        "metric_definitions": result.metric_definitions,
        **{k: v for k, v in result.extra.items() if k != "member_extra"},
        "files": {"resolved_config": RESOLVED, "trajectories": TRAJECTORIES, "plots": []},
        "plots_requested": plot_files,
        "plots_error": None,
        "wall_time_s": {},
    }

    def write_summary() -> None:
        summary["wall_time_s"] = {
            **{k: round(v, 4) for k, v in reporter.times.items()},
            "total": round(time.perf_counter() - t_start, 4),
        }
        summary["finished"] = _now()
        atomic_write_json(out / SUMMARY, summary)

    write_summary()  # the data is safe before any plot is drawn

    if plot_names:
        with reporter.stage("plots", f"drawing {', '.join(plot_files)}"):
            for name, fname in zip(plot_names, plot_files, strict=True):
                try:
                    with atomic_path(out / fname) as tmp:
                        plan.experiment.plot(name, plan, result, tmp, cfg.output.dpi)
                except Exception as e:  # a plot must never lose the data
                    error = f"{name}: {type(e).__name__}: {e}"
                    summary["plots_error"] = (
                        error
                        if summary["plots_error"] is None
                        else f"{summary['plots_error']}; {error}"
                    )
                    print(
                        f"jaxslip: error: plot {error} (data and summary are written)",
                        file=sys.stderr,
                    )
                    if os.environ.get("JAXSLIP_DEBUG"):
                        traceback.print_exc()
                else:
                    summary["files"]["plots"].append(fname)
        write_summary()

    for k, st in enumerate(result.members):  # failures are errors: shown even when quiet
        if not st.ok:
            label = plan.label(plan.members[k])
            print(f"jaxslip: error: member {k} ({label}) failed: {st.result}", file=sys.stderr)
    reporter.info(
        f"{status}: {n - n_failed}/{n} members solved; outputs in {out} "
        f"(total {summary['wall_time_s']['total']:.1f} s)"
    )
    if status != "success":
        print(f"jaxslip: {n_failed} of {n} member solves failed (status {status})", file=sys.stderr)
    return 0 if status == "success" and summary["plots_error"] is None else 1
