"""The CLI's own output text: the resolved config's YAML and the versions it records.

The files themselves are written with :mod:`jaxslip.io.store` (atomic writes, zarr).
"""

from __future__ import annotations

import platform
from importlib import metadata
from typing import Any

import yaml

__all__ = ["dump_yaml", "versions"]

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


def versions() -> dict[str, str | None]:
    """Versions of Python and of jaxslip's main dependencies (``None`` if not installed)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out
