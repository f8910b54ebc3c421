"""Results on disk that a crash cannot half-write, and a run's outputs read back.

Every file is written to a temporary name in its destination folder and moved into place
with ``os.replace``, so a reader (or a crash) never sees a half-written file: it sees the
previous version or the new one. A zarr store is written whole under a temporary name
and swapped in the same way.

:func:`open_results` reads back what ``jaxslip run`` (or a script using these writers)
left in an output folder: the summary, the resolved config and every zarr store, with
their units as attributes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "RESOLVED",
    "SUMMARY",
    "TRAJECTORIES",
    "RunOutputs",
    "ResultsError",
    "append_jsonl",
    "atomic_path",
    "atomic_write_json",
    "atomic_write_text",
    "open_results",
    "to_jsonable",
    "write_zarr",
]

SUMMARY = "summary.json"
"""A run's summary file in its output folder."""
RESOLVED = "config.resolved.yaml"
"""The resolved config (every default filled in) in a run's output folder."""
TRAJECTORIES = "trajectories.zarr"
"""The zarr store of a run's results (one dataset, ``member`` first)."""


class ResultsError(ValueError):
    """An output folder that holds no readable run, with the path and what is wrong."""


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success move it onto ``path``.

    The temporary name keeps ``path``'s suffix (so a writer that picks its format from
    the suffix picks the right one). On an exception the temporary file is removed and
    ``path`` is left as it was.
    """
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(
            dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{path.suffix}"
        )
    except OSError as e:  # name the file meant, not the temporary one
        raise type(e)(e.errno, e.strerror, str(path)) from None
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes it private; use the usual mode
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (temporary file + ``os.replace``)."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())


def to_jsonable(obj: Any) -> Any:
    """Plain JSON data: NumPy scalars and arrays to Python, NaN and inf to ``None``."""
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def atomic_write_json(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON (strict: NaN -> null) to ``path`` atomically."""
    text = json.dumps(to_jsonable(obj), indent=2, allow_nan=False) + "\n"
    atomic_write_text(path, text)


def append_jsonl(path: str | Path, record: Any) -> None:
    """Append ``record`` as one strict JSON line (NaN -> null) and sync it to disk, so a
    run that stops keeps every line written before."""
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(to_jsonable(record), allow_nan=False) + "\n")
        f.flush()
        os.fsync(f.fileno())


def write_zarr(dataset: Any, path: str | Path) -> None:
    """Write an xarray Dataset to a zarr store at ``path``, replacing any old one whole.

    The store is written beside ``path`` under a temporary name, with consolidated
    metadata, then swapped in: a reader sees the old store or the new one.
    """
    path = Path(path)
    try:
        tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"))
    except OSError as e:  # name the store meant, not the temporary one
        raise type(e)(e.errno, e.strerror, str(path)) from None
    os.chmod(tmp, 0o777 & ~_umask())
    old = None
    try:
        with warnings.catch_warnings():
            # zarr-python notes that consolidated metadata and fixed-width strings are not
            # (yet) in the zarr v3 spec; both read back fine with xarray.
            warnings.filterwarnings("ignore", message=".*Consolidated metadata.*")
            warnings.filterwarnings("ignore", message=".*Zarr V3 specification.*")
            dataset.to_zarr(tmp, mode="w", consolidated=True)
        if path.exists():
            old = path.with_name(f".{path.name}.old-{os.getpid()}")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(path, old)
        os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and old.exists() and not path.exists():
            os.replace(old, path)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _open_zarr(path: Path) -> Any:
    import xarray as xr

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*Consolidated metadata.*")
        warnings.filterwarnings("ignore", message=".*consolidated.*", category=RuntimeWarning)
        return xr.open_zarr(path, consolidated=None)


@dataclasses.dataclass(frozen=True)
class RunOutputs:
    """What one run left in its output folder, read back.

    Attributes:
        path: the output folder.
        summary: ``summary.json`` as a mapping (status, members and their metrics and
            messages, solver, versions, wall times, files).
        config: ``config.resolved.yaml`` as plain data (every default filled in), or
            ``None`` where the folder has none.
        datasets: store name (``trajectories``, ``sweep``, ...) -> the xarray Dataset of
            ``NAME.zarr``, opened lazily (``.load()`` reads it into memory); variables
            keep their ``units`` attributes, the ``member`` dimension comes first.
    """

    path: Path
    summary: dict[str, Any]
    config: dict[str, Any] | None
    datasets: dict[str, Any]

    @property
    def status(self) -> str:
        """``success``, ``partial`` or ``failed`` (as the run reported it)."""
        return str(self.summary.get("status"))

    @property
    def dataset(self) -> Any:
        """The run's main dataset (``trajectories.zarr``)."""
        if "trajectories" not in self.datasets:
            raise ResultsError(f"{self.path}: no {TRAJECTORIES} there")
        return self.datasets["trajectories"]

    @property
    def members(self) -> list[dict[str, Any]]:
        """Per sweep member: label, parameters, ok, status, message and metrics."""
        return list(self.summary.get("members", []))

    @property
    def failures(self) -> list[dict[str, Any]]:
        """The members that failed, each with its index, status and message."""
        return [m for m in self.members if not m.get("ok", True)]

    def metrics(self) -> Any:
        """The members' metrics as a table (a pandas DataFrame, one row per member, the
        sweep parameters as columns beside the metrics)."""
        import pandas as pd

        rows = [
            {"member": m.get("member"), **m.get("parameters", {}), **(m.get("metrics") or {})}
            for m in self.members
        ]
        return pd.DataFrame(rows).set_index("member") if rows else pd.DataFrame()


def open_results(path: str | os.PathLike) -> RunOutputs:
    """Read back the outputs of one run from its output folder (``jaxslip run ... --out
    DIR``, ``jaxslip diagnose``, ``jaxslip design``).

    Arguments:
        path: the output folder.

    Returns:
        The :class:`RunOutputs`: summary, resolved config and every ``*.zarr`` store in
        the folder (opened lazily, units as attributes).

    Raises:
        ResultsError: the folder does not exist, or holds no readable ``summary.json``
            (a run that was killed before its first summary leaves none; the message
            says which files are there).
    """
    import yaml

    out = Path(path)
    if not out.is_dir():
        raise ResultsError(f"{out}: no such output folder")
    summary_path = out / SUMMARY
    if not summary_path.is_file():
        there = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
        listing = ", ".join(there) if there else "nothing"
        raise ResultsError(
            f"{out}: no {SUMMARY} (the run did not finish its first stage); the folder holds "
            f"{listing}"
        )
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ResultsError(f"{summary_path}: not a readable summary ({e})") from None
    if not isinstance(summary, dict):
        raise ResultsError(f"{summary_path}: not a summary (a JSON object expected)")
    config = None
    if (out / RESOLVED).is_file():
        try:
            config = yaml.safe_load((out / RESOLVED).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
            raise ResultsError(f"{out / RESOLVED}: not a readable config ({e})") from None
    datasets = {}
    for store in sorted(out.glob("*.zarr")):
        if store.is_dir() and not store.name.startswith("."):
            try:
                datasets[store.stem] = _open_zarr(store)
            except Exception as e:  # a store being rewritten or damaged: say which
                raise ResultsError(f"{store}: not a readable zarr store ({e})") from None
    return RunOutputs(path=out, summary=summary, config=config, datasets=datasets)
