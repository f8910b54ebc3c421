"""Limits on what jaxslip reads (data files, configs) and plans (sweeps), so that a careless
or hostile input is refused at once, with one located message, instead of exhausting memory
or time.

Every limit has a default and an environment variable that overrides it (a positive
number; the sizes in MB may be fractional):

=============================  ==========  ==============================================
variable                       default     what it bounds
=============================  ==========  ==============================================
``JAXSLIP_MAX_CONFIG_MB``      1           size of a config file (YAML; PyYAML reads about
                                           100 kB/s, so 1 MB takes about 10 s)
``JAXSLIP_MAX_DATA_MB``        32          size of a data file (CSV, ``.tir``; a CSV file
                                           takes about 20 times its size in memory)
``JAXSLIP_MAX_CSV_CELL``       131072      characters in one CSV cell
``JAXSLIP_MAX_YAML_DEPTH``     64          nesting of a config's mappings and lists
``JAXSLIP_MAX_YAML_ALIASES``   1000        aliases (``*name``) in a config
``JAXSLIP_MAX_YAML_NODES``     250000      values in a config once its aliases are
                                           expanded (a "billion laughs" bomb is refused)
``JAXSLIP_MAX_MEMBERS``        20000       members of a sweep (grid points x zip rows),
                                           checked before any member is built
``JAXSLIP_MAX_MEMORY_MB``      4096        estimated memory of a run's members: members x
                                           (32 KiB to validate one + saves x stored
                                           values per save x 8 bytes), checked before any
                                           member is built
=============================  ==========  ==============================================

Files are checked with ``os.stat`` before they are opened: only regular files are read
(not ``/dev/zero``, a FIFO or a socket), and never more than the limit, even if the file
grows while it is read.
"""

from __future__ import annotations

import dataclasses
import os
import stat
from pathlib import Path

__all__ = [
    "LIMITS",
    "FileReadError",
    "Limit",
    "limit",
    "limits_help",
    "read_bounded",
]


@dataclasses.dataclass(frozen=True)
class Limit:
    """One limit: its environment variable, default, unit and what it bounds."""

    env: str
    default: float
    unit: str
    what: str
    scale: int = 1  # value in the unit -> value in the quantity it bounds (MB -> bytes)

    def number(self) -> float:
        """The limit in force in its unit: the environment variable if it is set to a
        positive finite number, else the default."""
        text = os.environ.get(self.env)
        if text is not None and text.strip():
            try:
                x = float(text)
            except ValueError:
                return self.default
            if x > 0 and x != float("inf"):
                return x
        return self.default

    def value(self) -> int:
        """The limit in force, in bytes for the sizes (at least 1)."""
        return max(1, int(self.number() * self.scale))

    def shown(self) -> str:
        """The limit in force, in its unit, for messages: ``1 MB``."""
        v = self.number()
        text = f"{v:g}" if self.scale != 1 else f"{int(v)}"
        return f"{text} {self.unit}".strip()

    def hint(self) -> str:
        """``"set JAXSLIP_MAX_CONFIG_MB to raise the limit"``."""
        return f"set {self.env} to raise the limit"


_MB = 1024 * 1024

LIMITS: dict[str, Limit] = {
    "config_bytes": Limit("JAXSLIP_MAX_CONFIG_MB", 1, "MB", "size of a config file", _MB),
    "data_bytes": Limit("JAXSLIP_MAX_DATA_MB", 32, "MB", "size of a data file (CSV, .tir)", _MB),
    "csv_cell": Limit("JAXSLIP_MAX_CSV_CELL", 131072, "characters", "one CSV cell"),
    "yaml_depth": Limit("JAXSLIP_MAX_YAML_DEPTH", 64, "levels", "nesting of a config"),
    "yaml_aliases": Limit("JAXSLIP_MAX_YAML_ALIASES", 1000, "aliases", "aliases in a config"),
    "yaml_nodes": Limit(
        "JAXSLIP_MAX_YAML_NODES", 250_000, "values", "values of a config, aliases expanded"
    ),
    "members": Limit("JAXSLIP_MAX_MEMBERS", 20_000, "members", "members of a sweep"),
    "memory_bytes": Limit(
        "JAXSLIP_MAX_MEMORY_MB", 4096, "MB", "estimated memory of a run's members", _MB
    ),
}
"""The limits by name (see the module docstring)."""

MEMBER_OVERHEAD_BYTES = 32 * 1024
"""Memory to validate and hold one sweep member (measured: about 28 KiB for the robot)."""


def limit(name: str) -> Limit:
    """The limit called ``name`` (a key of :data:`LIMITS`)."""
    return LIMITS[name]


def limits_help() -> str:
    """The ``limits:`` paragraph of the command's help."""
    lines = ["limits (refused with exit status 2; raise one with its environment variable):"]
    for lim in LIMITS.values():
        lines.append(f"  {lim.env:<26} {lim.shown():<18} {lim.what}")
    lines.append(
        "  (the memory estimate is members x (32 KiB + saves x stored values x 8 bytes);\n"
        "   only regular files are read: not /dev/zero, a FIFO or a socket)"
    )
    return "\n".join(lines) + "\n"


class FileReadError(ValueError):
    """A file that cannot be read within the limits; the message names the file (and
    never shows its contents)."""

    def __init__(self, message: str, path: Path):
        super().__init__(message)
        self.path = path


def _kind_of(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def _size(n: int) -> str:
    return f"{n / _MB:.1f} MB" if n >= 100_000 else f"{n} bytes"


def check_regular(path: Path, limit_name: str) -> os.stat_result:
    """``os.stat`` of ``path``; :class:`FileReadError` unless it is a regular file within
    the size limit. ``FileNotFoundError`` and other ``OSError`` pass through."""
    st = os.stat(path)
    if not stat.S_ISREG(st.st_mode):
        raise FileReadError(f"{path} is {_kind_of(st.st_mode)}, not a regular file", path)
    lim = LIMITS[limit_name]
    if st.st_size > lim.value():
        raise FileReadError(
            f"{path} is {_size(st.st_size)}; the {lim.what} is limited to {lim.shown()} "
            f"({lim.hint()})",
            path,
        )
    return st


def read_bounded(path: str | Path, limit_name: str) -> bytes:
    """The bytes of a regular file of at most the limit ``limit_name`` (a size in
    :data:`LIMITS`).

    Raises:
        FileReadError: not a regular file (a directory, a device, a FIFO, a socket), or
            larger than the limit (also if it grows while it is read).
        OSError: missing, unreadable (``FileNotFoundError``, ``PermissionError``, ...).
    """
    path = Path(path)
    check_regular(path, limit_name)  # before opening: opening a device may do something
    lim = LIMITS[limit_name]
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    fd = os.open(path, flags)
    with os.fdopen(fd, "rb") as f:
        st = os.fstat(f.fileno())  # the file opened is the one checked (no swap since)
        if not stat.S_ISREG(st.st_mode):
            raise FileReadError(f"{path} is {_kind_of(st.st_mode)}, not a regular file", path)
        data = f.read(lim.value() + 1)
    if len(data) > lim.value():
        raise FileReadError(
            f"{path} grew past {lim.shown()} while it was read; the {lim.what} is limited "
            f"to {lim.shown()} ({lim.hint()})",
            path,
        )
    return data
