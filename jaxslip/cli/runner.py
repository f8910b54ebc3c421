"""Running a config: validate, solve, write data, then plots.

Order of work in :func:`run_config`, so that nothing is lost when a later stage fails:

1. read and validate the config (every member), build and stack the models;
2. check the output folder and lock it (:func:`lock_out_dir`); check what an earlier run
   left there (:func:`check_out_dir`); write ``config.resolved.yaml``;
3. solve; write ``trajectories.zarr`` and ``summary.json`` (atomically);
4. draw the plots; a plotting failure is caught, reported on stderr and in
   ``summary.json`` (``plots_error``), and rewrites nothing else.

**The output folder.** While a run writes into ``DIR`` it holds an exclusive lock on
``DIR/.jaxslip.lock`` (``fcntl.flock``, released and removed when the run ends, also when
it is killed: the kernel drops the lock); a second run into ``DIR`` is refused (exit
status 2) before it writes anything. A folder holding an earlier run's results
(``config.resolved.yaml``, ``summary.json``, ``trajectories.zarr``, ``sweep.zarr``) is
used only for the *same* config (the same :meth:`~jaxslip.cli.experiments.base.Experiment.identity`:
every key but the name, description, executor and plot options), which is run again, or
resumed where the kind can (the robot's ``sweep.zarr``); ``--resume`` says that this is
what is meant. Another config's results are refused, unless ``--force``, which first
removes every output an earlier run wrote there (plots included). A file where the run
writes a folder of the same name, or the reverse (``summary.json/``), is always refused.

**Faults while running.** An output that cannot be written (a folder made read-only
during the run, a full disk) ends the run with one line naming the path and exit status 1
(:class:`~jaxslip.cli.errors.RunError`); whatever was written before stays.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import json
import os
import shutil
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import IO, Any, TypeVar

from jaxslip.cli.config import PLOT_FORMATS, Plan
from jaxslip.cli.errors import CliError, RunError, UsageError
from jaxslip.cli.fields import config_differences
from jaxslip.cli.output import dump_yaml, versions
from jaxslip.cli.plan import validate_config
from jaxslip.cli.yaml_loader import load_yaml
from jaxslip.io.limits import read_bounded
from jaxslip.io.store import (
    RESOLVED,
    SUMMARY,
    TRAJECTORIES,
    atomic_path,
    atomic_write_json,
    atomic_write_text,
    write_zarr,
)

__all__ = [
    "Reporter",
    "check_out_dir",
    "load_plan",
    "lock_out_dir",
    "prepare_out_dir",
    "run_config",
    "LOCK",
]

LOCK = ".jaxslip.lock"

T = TypeVar("T")


class Reporter:
    """Progress on stderr: stage messages with wall times, progress over loops, and a line
    while a long stage is silent.

    On a terminal, loops draw a tqdm bar; elsewhere (a log file, CI) they print a line
    every :attr:`log_every` seconds with the count, the elapsed time and the time left
    estimated from the rate so far. A stage that prints nothing for :attr:`heartbeat`
    seconds says that it is still running, with its elapsed time, on a terminal or not.

    Arguments:
        quiet: print nothing (errors are still reported by the caller).
        stream: where to write (default ``sys.stderr``).
        verbose: a line for every item of a loop and a still-running line every 5 s.
    """

    def __init__(
        self,
        quiet: bool = False,
        stream: IO[str] | None = None,
        debug: bool = False,
        verbose: bool = False,
    ):
        self.quiet = quiet
        self.stream = stream
        self.debug = debug or bool(os.environ.get("JAXSLIP_DEBUG"))
        self.verbose = verbose and not quiet
        self.log_every = 0.0 if self.verbose else 5.0  # s
        self.heartbeat = 5.0 if self.verbose else 30.0  # s
        self.times: dict[str, float] = {}
        self.current: str | None = None  # the stage running now
        self.failed: str | None = None  # the stage an exception left
        self._last = time.perf_counter()  # when the last line was printed
        self._lock = threading.Lock()

    @property
    def interactive(self) -> bool:
        """Whether to draw progress bars: not quiet, and writing to a terminal."""
        stream = self.stream or sys.stderr
        return not self.quiet and hasattr(stream, "isatty") and stream.isatty()

    def info(self, message: str) -> None:
        if not self.quiet:
            with self._lock:
                print(f"jaxslip: {message}", file=self.stream or sys.stderr, flush=True)
                self._last = time.perf_counter()

    @contextlib.contextmanager
    def stage(self, name: str, message: str) -> Iterator[None]:
        """Announce a stage, time it (into :attr:`times`, s) and report its duration."""
        self.info(f"{message} ...")
        start = time.perf_counter()
        outer, self.current = self.current, name
        done = threading.Event()
        beat = None
        if not self.quiet and outer is None:  # one heartbeat, for the outermost stage

            def still_running() -> None:
                while not done.wait(min(1.0, self.heartbeat / 4)):
                    now = time.perf_counter()
                    if now - self._last >= self.heartbeat:
                        self.info(f"  {self.current or name}: still running, {now - start:.0f} s")

            beat = threading.Thread(target=still_running, daemon=True)
            beat.start()
        try:
            yield
        except BaseException:
            self.failed = self.failed or name  # the innermost stage that failed
            raise
        finally:
            done.set()
            if beat is not None:
                beat.join()
            self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - start
            self.current = outer
        self.info(f"  {name} done in {self.times[name]:.2f} s")

    def progress(self, items: Iterable[T], desc: str) -> Iterable[T]:
        """``items``, with a tqdm bar on a terminal, else a line every :attr:`log_every`
        seconds (count, elapsed, estimated time left); nothing when quiet."""
        items = list(items)
        if self.quiet or len(items) < 2:
            return items
        if self.interactive:
            from tqdm import tqdm

            return tqdm(items, desc=f"jaxslip: {desc}", file=self.stream or sys.stderr, leave=False)
        return self._logged(items, desc)

    def _logged(self, items: list[T], desc: str) -> Iterator[T]:
        n, start = len(items), time.perf_counter()
        last = start
        for k, item in enumerate(items):
            yield item
            now = time.perf_counter()
            if now - last >= self.log_every or k + 1 == n:
                left = (now - start) / (k + 1) * (n - k - 1)
                more = f", about {left:.0f} s left" if k + 1 < n else ""
                self.info(f"  {desc}: {k + 1}/{n} done, {now - start:.1f} s{more}")
                last = now


def load_plan(
    path: str | Path,
    reporter: Reporter | None = None,
    data: str | Path | None = None,
    executor: str | None = None,
    overrides: dict[str, Any] | None = None,
) -> tuple[Plan, Any]:
    """Read and validate a config file and prepare its run (nothing is solved).

    Arguments:
        path: the config file.
        reporter: progress messages (default: quiet).
        data: a data file replacing the config's ``data.file`` (``--data``; relative to the
            current folder).
        executor: ``--executor SPEC``, replacing the ``executor`` section.
        overrides: top-level keys set from the command line (``--max-time`` sets
            ``max_time``); validated as if the config had them.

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
        if overrides and isinstance(raw, dict):
            raw = {**raw, **overrides}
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


@contextlib.contextmanager
def lock_out_dir(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``out`` (``out/.jaxslip.lock``) while the block runs.

    Raises:
        UsageError: another process holds it (``DIR is in use by another jaxslip run
            (pid N)``), or the lock file cannot be made.
    """
    path = out / LOCK
    fd = None
    for _ in range(20):  # retried only if a finishing run removed the file meanwhile
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        except OSError as e:
            raise UsageError(
                f"--out {out}: cannot create the lock file {path} ({e.strerror or e})"
            ) from None
        try:
            import fcntl

            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                pid = os.read(fd, 32).decode("ascii", "replace").strip() or "unknown"
            except OSError:
                pid = "unknown"
            os.close(fd)
            raise UsageError(
                f"{out} is in use by another jaxslip run (pid {pid}); wait for it to end, or "
                "use another --out directory"
            ) from None
        except (ImportError, OSError) as e:  # no locking here (e.g. some network folders)
            if isinstance(e, OSError) and e.errno not in (errno.ENOLCK, errno.EOPNOTSUPP):
                os.close(fd)
                raise UsageError(f"--out {out}: cannot lock {path} ({e.strerror or e})") from None
            break
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            break
        os.close(fd)  # locked a file that a finishing run had just removed: again
        fd = None
    if fd is None:
        raise UsageError(f"--out {out}: cannot lock {path} (it keeps being replaced)")
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(path)  # while still locked: a waiting run then retries a fresh file
        os.close(fd)


def _plain_names(value: Any) -> list[str]:
    """File names (no folders, not hidden) in an old summary's entries."""
    out: list[str] = []
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, str):
            if v and v == Path(v).name and not v.startswith(".") and v not in (".", ".."):
                out.append(v)
        elif isinstance(v, Mapping):
            stack.extend(v.values())
        elif isinstance(v, list):
            stack.extend(v)
    return out


def _old_summary(out: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(read_bounded(out / SUMMARY, "data_bytes"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _output_names(plan: Plan, *, every_kind: bool) -> dict[str, bool]:
    """The names this run writes in its folder (``every_kind``: that a run of any kind
    writes) -> whether it is a folder."""
    from jaxslip.cli.experiments import EXPERIMENTS

    names = {RESOLVED: False, SUMMARY: False, TRAJECTORIES: True}
    kinds = [e for _, e in EXPERIMENTS.items()] if every_kind else [type(plan.experiment)]
    for exp in kinds:
        if every_kind:
            names.update({f"{p}.{x}": False for p in exp.plots for x in PLOT_FORMATS})
        names.update({f: f.endswith(".zarr") for f in exp.output_files})
    names.update({plot_file(plan, p): False for p in plan.config.output.plots or []})
    return names


def plot_file(plan: Plan, name: str) -> str:
    """The file a plot is drawn into: ``NAME.png`` (or ``.svg``, ``.pdf``: output.format)."""
    return f"{name}.{plan.config.output.format}"


def check_out_dir(
    plan: Plan, out: Path, *, force: bool = False, resume: bool = False, reporter: Reporter
) -> None:
    """Check what an earlier run left in ``out`` before anything is written there (see
    the module docstring): refuse another config's results unless ``force`` (then remove
    them), keep the same config's (it is run again, or resumed).

    Raises:
        UsageError: a name the run writes is taken by something of the other type (a
            folder ``summary.json``), or ``out`` holds another config's (or an unknown
            config's) results and ``force`` is not given.
    """
    for name, is_dir in _output_names(plan, every_kind=False).items():
        p = out / name
        if p.is_symlink() or not p.exists() or p.is_dir() == is_dir:
            continue
        have, want = ("a folder", "a file") if p.is_dir() else ("a file", "a folder")
        raise UsageError(
            f"--out {out}: {p} is {have}, where the run writes {want} of that name; move it "
            "away or use another --out directory"
        )
    names = _output_names(plan, every_kind=True)
    earlier = [n for n in names if n in (RESOLVED, SUMMARY) or names[n]]
    earlier = [n for n in earlier if (out / n).exists()]
    old_summary = _old_summary(out) if (out / SUMMARY).is_file() else None
    if not earlier:
        if resume:
            reporter.info(f"--resume: {out} holds no earlier run; starting afresh")
        return
    old_plots = _old_plots(old_summary)
    if force:
        removed = []
        for name in dict.fromkeys([*names, *old_plots]):
            p = out / name
            if p.is_symlink() or p.is_file():
                p.unlink()
            elif p.is_dir() and names.get(name):
                shutil.rmtree(p)
            else:
                continue
            removed.append(name)
        reporter.info(f"--force: removed the earlier outputs in {out}: {', '.join(removed)}")
        return
    diff = None
    why = f"{RESOLVED} is missing there"
    if (out / RESOLVED).is_file():
        from jaxslip.cli.yaml_loader import load_yaml

        try:
            old = load_yaml(out / RESOLVED)[0]
        except CliError:
            old, why = None, f"{RESOLVED} there cannot be read"
        if isinstance(old, Mapping):
            diff = config_differences(plan.experiment.identity(plan.resolved()), _identity_of(old))
        elif old is not None:
            why = f"{RESOLVED} there is not a config"
    hint = "use another --out directory, or --force to replace the outputs there"
    if resume:
        hint = f"--resume continues a run of the same config only; {hint}"
    if diff is None:
        raise UsageError(
            f"--out {out} holds the outputs of an earlier run ({', '.join(earlier)}) of an "
            f"unknown config ({why}); {hint}"
        )
    if diff:
        shown = ", ".join(diff[:6]) + (f" (+{len(diff) - 6} more)" if len(diff) > 6 else "")
        raise UsageError(
            f"--out {out}: {RESOLVED} there belongs to a different config (differs in: "
            f"{shown}); {hint}"
        )
    # The same config: its earlier plots that this run does not draw would be stale.
    drawn = {plot_file(plan, p) for p in plan.config.output.plots or []}
    for name in old_plots:
        if name not in drawn and (out / name).is_file():
            (out / name).unlink()


def _old_plots(summary: Mapping[str, Any] | None) -> list[str]:
    """The plot files (``NAME.png``, ``.svg``, ``.pdf``, in ``out``) an earlier run's
    summary names."""
    if not isinstance(summary, Mapping):
        return []
    files = summary.get("files")
    names = _plain_names(files.get("plots") if isinstance(files, Mapping) else None)
    names += _plain_names(summary.get("plots_requested"))
    return [n for n in dict.fromkeys(names) if n.rpartition(".")[2] in PLOT_FORMATS]


def _identity_of(old: Mapping[str, Any]) -> Any:
    from jaxslip.cli.experiments import EXPERIMENTS
    from jaxslip.cli.experiments.base import default_identity

    kind = old.get("experiment")
    if isinstance(kind, str) and kind in EXPERIMENTS:
        return EXPERIMENTS[kind]().identity(old)
    return default_identity(old)  # no kind: it differs anyway


def _os_error_text(e: OSError) -> str:
    name = e.filename2 if e.filename2 is not None else e.filename
    what = e.strerror or str(e)
    return f"{name}: {what}" if name is not None else what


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
    from jaxslip.cli.experiments import EXPERIMENTS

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
    *,
    force: bool = False,
    resume: bool = False,
    overrides: dict[str, Any] | None = None,
) -> int:
    """Run a config file and write its outputs into ``out_dir``.

    ``data`` (``--data``) replaces the config's data file; the resolved config records the
    file actually read (absolute path and sha256). ``executor`` (``--executor SPEC``, see
    :func:`parse_executor`) replaces the config's ``executor`` section. ``force`` and
    ``resume`` (``--force``, ``--resume``) say what to do with an earlier run's outputs
    in ``out_dir`` (see :func:`check_out_dir`). ``overrides``: top-level config keys set
    from the command line (see :func:`load_plan`).

    Returns:
        The exit status: 0 when every member solved and every plot was drawn, 1 when some
        member failed (status ``partial`` or ``failed``; outputs are still written) or a
        plot failed (``plots_error``).

    Raises:
        UsageError, ConfigError: before anything is solved or written (exit status 2).
        RunError: an output could not be written (exit status 1); what was written before
            stays.
    """
    reporter = reporter or Reporter()
    if force and resume:
        raise UsageError("--force and --resume exclude each other")
    started = _now()
    t_start = time.perf_counter()
    plan, prepared = load_plan(config_path, reporter, data, executor, overrides)
    ex = getattr(plan.config, "executor", None)
    if ex is not None and ex.kind != "in_process":
        from jaxslip._cpu import release

        release()  # worker processes inherit the affinity mask: give them every core
    out = prepare_out_dir(out_dir)
    with lock_out_dir(out):
        try:
            check_out_dir(plan, out, force=force, resume=resume, reporter=reporter)
            return _run_locked(plan, prepared, out, config_path, data, reporter, started, t_start)
        except OSError as e:
            failed = reporter.failed or reporter.current
            stage = f" (stage {failed})" if failed else ""
            raise RunError(
                f"{_os_error_text(e)}{stage}; the run stopped, the outputs written before are "
                f"kept in {out}"
            ) from e


def _run_locked(
    plan: Plan,
    prepared: Any,
    out: Path,
    config_path: str | Path,
    data: str | Path | None,
    reporter: Reporter,
    started: str,
    t_start: float,
) -> int:
    # A kind may look at the folder before anything is written there (e.g. to resume a
    # sweep store, or to refuse one that a different config made): `open_out_dir`.
    open_out_dir = getattr(plan.experiment, "open_out_dir", None)
    if open_out_dir is not None:
        open_out_dir(plan, prepared, out)
    cfg = plan.config
    plot_names = list(cfg.output.plots or [])
    plot_files = [plot_file(plan, name) for name in plot_names]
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

    for key in ("description", "time", "solver", "sweep"):  # a kind without them: no empty key
        if summary[key] in (None, {}, ""):
            del summary[key]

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
                    if reporter.debug:
                        traceback.print_exc()
                else:
                    summary["files"]["plots"].append(fname)
        write_summary()

    for k, st in enumerate(result.members):  # failures are errors: shown even when quiet
        if not st.ok:
            label = plan.label(plan.members[k])
            print(f"jaxslip: error: member {k} ({label}) failed: {st.result}", file=sys.stderr)
    failed_plots = [f for f in plot_files if f not in summary["files"]["plots"]]
    # The last line says how the run ended: success only if every solve and plot did.
    outcome = status if not failed_plots else f"plots failed (solves: {status})"
    reporter.info(
        f"{outcome}: {n - n_failed}/{n} members solved; outputs in {out} "
        f"(total {summary['wall_time_s']['total']:.1f} s)"
    )
    if status != "success":
        print(f"jaxslip: {n_failed} of {n} member solves failed (status {status})", file=sys.stderr)
    if failed_plots:
        print(
            f"jaxslip: error: {len(failed_plots)} of {len(plot_files)} plots failed "
            f"({', '.join(failed_plots)}); the data and summary.json are written in {out}",
            file=sys.stderr,
        )
    return 0 if status == "success" and summary["plots_error"] is None else 1
