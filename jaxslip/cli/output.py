"""Writing run outputs: atomic files, the zarr dataset, the resolved config, versions.

Every file is written to a temporary name in its destination folder and moved into
place with ``os.replace``, so a reader (or a crash) never sees a half-written file: it
sees the previous version or the new one.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import shutil
import tempfile
import warnings
from collections.abc import Iterator, Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import yaml

__all__ = [
    "atomic_path",
    "atomic_write_json",
    "atomic_write_text",
    "dump_yaml",
    "to_jsonable",
    "versions",
    "write_zarr",
]

_PACKAGES = (
    "jaxslip",
    "jax",
    "jaxlib",
    "diffrax",
    "equinox",
    "numpy",
    "pydantic",
    "xarray",
    "zarr",
)


SUMMARY = "summary.json"
"""The run's summary file in its output folder."""


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success move it onto ``path``.

    The temporary name keeps ``path``'s suffix. On an exception the temporary file is
    removed and ``path`` is left as it was.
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
    """Write ``obj`` as indented JSON (strict: no NaN) to ``path`` atomically."""
    text = json.dumps(to_jsonable(obj), indent=2, allow_nan=False) + "\n"
    atomic_write_text(path, text)


def append_jsonl(path: str | Path, record: Any) -> None:
    """Append ``record`` as one strict JSON line (NaN -> null) and sync it to disk, so a
    run that stops keeps every line written before."""
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(to_jsonable(record), allow_nan=False) + "\n")
        f.flush()
        os.fsync(f.fileno())


class _Dumper(yaml.SafeDumper):
    """Block-style mappings; lists of scalars inline (``[0.1, 0.3, 0.8]``)."""


def _represent_list(dumper: yaml.SafeDumper, data: list[Any]) -> yaml.Node:
    flat = all(isinstance(x, int | float | str | bool) or x is None for x in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flat)


_Dumper.add_representer(list, _represent_list)


def dump_yaml(data: Any, header: str = "") -> str:
    """YAML text of plain data, keys in their order, short lists inline.

    Floats are written with a dot or an exponent that :class:`ConfigLoader` reads back as
    floats.
    """
    body = yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=100)
    lines = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    return lines + body


def write_zarr(dataset: Any, path: str | Path) -> None:
    """Write an xarray Dataset to a zarr store at ``path``, replacing any old one whole.

    The store is written beside ``path`` under a temporary name, then swapped in.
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


def versions() -> dict[str, str | None]:
    """Versions of Python and of jaxslip's main dependencies (``None`` if not installed)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out
