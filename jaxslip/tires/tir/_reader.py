"""The ``.tir`` reader: :func:`read_tir`, :func:`parse_tir` and :class:`TirFile`, and the
files shipped with jaxslip (see :mod:`jaxslip.tires.tir`)."""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Iterator, Mapping
from importlib import resources
from typing import Any

import numpy as np

BUILTIN_TIR_FILES: tuple[str, ...] = (
    "335_65R22_5_G275MSA_40psi",
    "335_65R22_5_G275MSA_60psi",
    "335_65R22_5_G275MSA_70psi",
    "335_65R22_5_G275MSA_95psi",
)
"""The ``.tir`` files shipped in ``jaxslip/data/tir`` (see its ``PROVENANCE.md``)."""

TirValue = float | int | str


class TirFormatError(ValueError):
    """A ``.tir`` file that cannot be read or lacks a coefficient; names file, line or key."""


# --------------------------------------------------------------------------------------
# Reader
# --------------------------------------------------------------------------------------

_SECTION_RE = re.compile(r"^\[\s*([A-Za-z_][A-Za-z0-9_]*)\s*\]$")
_KEY_RE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(.*)$")
_INT_RE = re.compile(r"^[+-]?\d+$")
_FLOAT_RE = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eEdD][+-]?\d+)?$")
_BARE_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")

_RANGE_KEYS: dict[str, tuple[str, str]] = {
    "kappa": ("KPUMIN", "KPUMAX"),
    "alpha": ("ALPMIN", "ALPMAX"),
    "gamma": ("CAMMIN", "CAMMAX"),
    "fz": ("FZMIN", "FZMAX"),
}


@dataclasses.dataclass(frozen=True)
class TirFile:
    """The contents of a ``.tir`` file.

    Attributes:
        path: the file read, or ``None`` for text parsed with :func:`parse_tir`'s
            ``source=None``.
        sections: ``{SECTION: {KEY: value}}`` in file order; values are ``float`` or
            ``int`` (numbers written without a decimal point or exponent) or ``str``
            (quoted or bare words, quotes removed).
        tables: ``{SECTION: array}`` for sections of numeric rows (``[SHAPE]``,
            ``[DEFLECTION_LOAD_CURVE]``, ``[BOTTOMING_CURVE]``, ...), shape ``(rows, cols)``.
        table_columns: ``{SECTION: names}`` from a table's ``{pen fz}`` header line, if any.
        comments: ``{KEY: text}`` of the trailing ``$`` comments.
        header: the ``!`` comment lines before the first section, without the ``!``.

    Look-ups by key search all sections (a key that appears in several sections resolves
    to its first occurrence): ``tir["FNOMIN"]``, ``"PCX1" in tir``, ``tir.get("PDX3", 0.0)``.
    Units are in :attr:`units` (``[UNITS]``, e.g. ``{"LENGTH": "meter", ...}``); the valid
    ranges in :attr:`ranges`.
    """

    path: str | None
    sections: Mapping[str, Mapping[str, TirValue]]
    tables: Mapping[str, np.ndarray]
    table_columns: Mapping[str, tuple[str, ...]]
    comments: Mapping[str, str]
    header: tuple[str, ...] = ()

    def _flat(self) -> dict[str, TirValue]:
        flat: dict[str, TirValue] = {}
        for values in self.sections.values():
            for k, v in values.items():
                flat.setdefault(k, v)
        return flat

    def __getitem__(self, key: str) -> TirValue:
        for values in self.sections.values():
            if key in values:
                return values[key]
        raise KeyError(f"{self._where()}: no key {key!r}")

    def __contains__(self, key: object) -> bool:
        return any(key in values for values in self.sections.values())

    def __iter__(self) -> Iterator[str]:
        return iter(self._flat())

    def get(self, key: str, default: Any = None) -> Any:
        """The value of ``key`` (first occurrence), or ``default``."""
        return self[key] if key in self else default

    def keys(self) -> list[str]:
        """All distinct keys, in file order."""
        return list(self._flat())

    @property
    def n_keys(self) -> int:
        """Number of ``KEY = value`` entries over all sections."""
        return sum(len(v) for v in self.sections.values())

    def section_of(self, key: str) -> str:
        """The name of the (first) section that holds ``key``."""
        for name, values in self.sections.items():
            if key in values:
                return name
        raise KeyError(f"{self._where()}: no key {key!r}")

    def number(self, key: str) -> float:
        """The numeric value of ``key``; :class:`TirFormatError` naming it if missing or text."""
        if key not in self:
            raise TirFormatError(f"{self._where()}: missing required key {key}")
        v = self[key]
        if isinstance(v, str):
            raise TirFormatError(f"{self._where()}: key {key} must be a number, got {v!r}")
        return float(v)

    @property
    def units(self) -> dict[str, str]:
        """The ``[UNITS]`` section, values lower-cased (e.g. ``{"FORCE": "newton"}``)."""
        return {k: str(v).lower() for k, v in self.sections.get("UNITS", {}).items()}

    @property
    def ranges(self) -> dict[str, tuple[float, float]]:
        """Valid input ranges present in the file: ``{"kappa": (KPUMIN, KPUMAX), ...}``.

        ``kappa`` dimensionless, ``alpha`` and ``gamma`` in the file's angle unit, ``fz`` in
        its force unit.
        """
        out = {}
        for name, (lo, hi) in _RANGE_KEYS.items():
            if lo in self and hi in self:
                out[name] = (self.number(lo), self.number(hi))
        return out

    @property
    def file_format(self) -> str | None:
        """``PROPERTY_FILE_FORMAT`` of ``[MODEL]`` (e.g. ``'MF_05'``, ``'PAC2002'``)."""
        v = self.get("PROPERTY_FILE_FORMAT")
        return None if v is None else str(v)

    def _where(self) -> str:
        return self.path if self.path is not None else "<tir text>"


def _strip_comment(line: str) -> str:
    """``line`` up to its first ``$`` or ``!`` outside quotes."""
    quote = None
    for i, ch in enumerate(line):
        if quote is not None:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch in "$!":
            return line[:i]
    return line


def _parse_value(text: str) -> TirValue | None:
    """A value: quoted string, int, float (``e`` or Fortran ``d`` exponent) or bare word."""
    t = text.strip()
    if len(t) >= 2 and t[0] == t[-1] and t[0] in "'\"":
        return t[1:-1]
    if _INT_RE.match(t):
        return int(t)
    if _FLOAT_RE.match(t):
        return float(t.replace("d", "e").replace("D", "e"))
    if _BARE_RE.match(t):
        return t
    return None


def _parse_row(text: str) -> list[float] | None:
    try:
        return [float(x.replace("d", "e").replace("D", "e")) for x in text.split()]
    except ValueError:
        return None


def parse_tir(text: str, source: str | None = None) -> TirFile:
    """Parse the text of a ``.tir`` file (see :func:`read_tir`); ``source`` names it in errors."""
    where = source if source is not None else "<tir text>"
    sections: dict[str, dict[str, TirValue]] = {}
    rows: dict[str, list[list[float]]] = {}
    columns: dict[str, tuple[str, ...]] = {}
    comments: dict[str, str] = {}
    header: list[str] = []
    current: str | None = None

    def fail(lineno: int, raw: str, why: str) -> TirFormatError:
        return TirFormatError(f"{where}:{lineno}: {why}: {raw.strip()!r}")

    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line[0] in "!$":
            if current is None and line[0] == "!":
                header.append(line[1:].rstrip())
            continue
        m = _SECTION_RE.match(line)
        if m:
            current = m.group(1).upper()
            if current in sections:
                raise fail(lineno, raw, f"section [{current}] appears twice")
            sections[current] = {}
            continue
        if line.startswith("["):
            raise fail(lineno, raw, "malformed section header")
        if current is None:
            raise fail(lineno, raw, "content before the first [SECTION]")
        if line.startswith("{"):
            if not line.endswith("}"):
                raise fail(lineno, raw, "malformed table header")
            if current in rows:
                raise fail(lineno, raw, f"table header after rows in [{current}]")
            columns[current] = tuple(line[1:-1].split())
            continue
        body = _strip_comment(line).strip()
        m = _KEY_RE.match(body)
        if m:
            key = m.group(1).upper()
            value = _parse_value(m.group(2))
            if value is None:
                raise fail(lineno, raw, f"malformed value of {key}")
            if key in sections[current]:
                raise fail(lineno, raw, f"key {key} appears twice in [{current}]")
            sections[current][key] = value
            comment = line[len(body) :].strip()
            if comment[:1] in ("$", "!"):
                comments.setdefault(key, comment[1:].strip())
            continue
        row = _parse_row(body)
        if not row:
            raise fail(lineno, raw, "malformed line (expected KEY = value or a table row)")
        width = len(columns.get(current, ())) or (len(rows[current][0]) if current in rows else 0)
        if width and len(row) != width:
            raise fail(lineno, raw, f"table row of [{current}] has {len(row)} values, not {width}")
        rows.setdefault(current, []).append(row)

    if not sections:
        raise TirFormatError(f"{where}: no [SECTION] found; not a .tir file")
    tables = {name: np.asarray(r, dtype=np.float64) for name, r in rows.items()}
    for name in columns:
        tables.setdefault(name, np.zeros((0, len(columns[name]))))
    return TirFile(
        path=source,
        sections={k: dict(v) for k, v in sections.items()},
        tables=tables,
        table_columns=columns,
        comments=comments,
        header=tuple(header),
    )


def read_tir(path: str | os.PathLike[str]) -> TirFile:
    """Read a ``.tir`` file (MF-Tyre 5.x / PAC2002 property file).

    Accepts ``[SECTION]`` headers, ``KEY = value`` lines with a trailing ``$comment``,
    quoted (``'...'``) and bare strings, integer and float values (``e`` or ``d``
    exponent), ``!`` and ``$`` comment lines, numeric tables with an optional ``{col ...}``
    header, and any line ending (CRLF included). Raises :class:`TirFormatError` (a
    ``ValueError``) naming file and line for a malformed line, a key repeated within a
    section, or content outside a section.
    """
    p = os.fspath(path)
    with open(p, encoding="latin-1", newline="") as f:  # latin-1: any byte decodes
        text = f.read()
    return parse_tir(text, source=p)


def builtin_tir(name: str) -> str:
    """Path of a shipped ``.tir`` file, by stem (see :data:`BUILTIN_TIR_FILES`)."""
    stem = name[:-4] if name.endswith(".tir") else name
    if stem not in BUILTIN_TIR_FILES:
        allowed = ", ".join(BUILTIN_TIR_FILES)
        raise ValueError(f"unknown built-in .tir file {name!r}; allowed: {allowed}")
    return str(resources.files("jaxslip") / "data" / "tir" / f"{stem}.tir")
