"""Measured data files: CSV tables of named numeric columns, every problem located.

A data file is a CSV table with a header row naming its columns; blank lines and lines
whose first cell starts with ``#`` (comments) are skipped anywhere, also before the
header. Every problem is reported as a :class:`DataFileError` that names the file and,
where it applies, the line, the data row (1-based, counting only data rows) and the
column: a missing or unreadable file, a missing column (with the columns there are), a
cell that is not a number, a NaN or infinite value, a time column that does not increase
strictly, too few data rows.

A data file is read within the limits of :mod:`jaxslip.io.limits`: only a regular file
(not ``/dev/zero`` or a FIFO) of at most ``JAXSLIP_MAX_DATA_MB``, with cells of at most
``JAXSLIP_MAX_CSV_CELL`` characters. A message shows the file's own text (its column names,
a bad cell) only when the file is a table of numbers (a header row and data rows with at
least one column of numbers): naming a file that is no data file (``/etc/passwd``) never
prints what it holds, only its name, line and column numbers.

:func:`load_csv` reads the text into a :class:`CsvText` (header, rows with their line
numbers, the file's sha256); :meth:`CsvText.numeric` turns the columns a caller needs into
a :class:`Table` of float64 arrays, checking each cell. Columns that are not asked for are
never parsed, so a table may carry text columns beside the numbers. :func:`read_table`
does both. This module imports NumPy only (no JAX).
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import hashlib
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxslip.io.limits import FileReadError, check_regular, limit, read_bounded

__all__ = [
    "CsvText",
    "DataFileError",
    "Table",
    "load_csv",
    "read_table",
    "sha256_of",
]


class DataFileError(ValueError):
    """A problem with a data file; the message names the file, line, data row and column.

    Attributes:
        path: the file.
        line: 1-based line in the file, where the problem is in one line.
        row: 1-based data row (header and comment lines not counted), where it applies.
        column: the column at fault, where one is.
        key: the config key at fault (``"file"``, or the key that names ``column``), or its
            path below the data section (``("inputs", "torques", 1)``) where it is nested.
    """

    def __init__(
        self,
        message: str,
        *,
        path: Path,
        line: int | None = None,
        row: int | None = None,
        column: str | None = None,
        key: str | tuple[str | int, ...] = "file",
    ):
        super().__init__(message)
        self.path, self.line, self.row, self.column, self.key = path, line, row, column, key


def sha256_of(data: bytes) -> str:
    """Hex sha256 digest of a file's bytes."""
    return hashlib.sha256(data).hexdigest()


@dataclasses.dataclass(frozen=True)
class Table:
    """Numeric columns of a data file.

    Attributes:
        path: the file read.
        sha256: hex digest of its bytes.
        header: every column name of the file, in order.
        columns: the columns asked for, name -> float64 array of shape ``(n_rows,)``.
        lines: 1-based file line of each data row, shape ``(n_rows,)``.
    """

    path: Path
    sha256: str
    header: tuple[str, ...]
    columns: dict[str, np.ndarray]
    lines: np.ndarray

    @property
    def n_rows(self) -> int:
        return int(self.lines.shape[0])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def check_positive(
        self, column: str, quantity: str, unit: str = "", key: str | tuple[str | int, ...] = "file"
    ) -> None:
        """A located :class:`DataFileError` at the first cell of ``column`` that is not > 0
        (``"...: {quantity} must be > 0{unit}, got ..."``)."""
        bad = self.columns[column] <= 0
        if bad.any():
            i = int(np.argmax(bad))
            line = int(self.lines[i])
            raise DataFileError(
                f"{self.path}:{line} (data row {i + 1}), column {column!r}: {quantity} must be "
                f"> 0{unit}, got {self.columns[column][i]:g}",
                path=self.path,
                line=line,
                row=i + 1,
                column=column,
                key=key,
            )


@dataclasses.dataclass(frozen=True)
class CsvText:
    """A CSV file split into its header and data rows (nothing parsed as numbers yet).

    Attributes:
        path: the file.
        sha256: hex digest of its bytes.
        header: column names (stripped), from the first row that is not a comment.
        header_line: its 1-based line.
        rows: ``(line, cells)`` of every data row, in file order.
    """

    path: Path
    sha256: str
    header: tuple[str, ...]
    header_line: int
    rows: tuple[tuple[int, tuple[str, ...]], ...]

    def error(self, message: str, **where: Any) -> DataFileError:
        return DataFileError(message, path=self.path, **where)

    @functools.cached_property
    def looks_like_data(self) -> bool:
        """Whether the file is a table of numbers: at least one data row, and a column
        whose every cell is a number. Only then may a message show the file's text."""
        if not self.rows:
            return False
        for j in range(len(self.header)):
            for _, cells in self.rows:
                try:
                    float(cells[j])
                except (IndexError, ValueError):
                    break
            else:
                return True
        return False

    def not_data_error(self, key: str | tuple[str | int, ...] = "file") -> DataFileError:
        """The error for a file that is no table of numbers (it shows none of its text)."""
        rows = len(self.rows)
        why = (
            "it has no data rows below its first line"
            if not rows
            else f"none of the columns of its {rows} data row{'s' * (rows != 1)} holds numbers only"
        )
        return self.error(
            f"{self.path} is not a data file: expected a CSV table with a header row (here "
            f"line {self.header_line}) naming its columns and rows of numbers below, but "
            f"{why}",
            line=self.header_line,
            key=key,
        )

    def columns_text(self) -> str:
        """``"columns are: a, b"`` (for a message), or a hint if the file is no data file."""
        if not self.looks_like_data:
            return "the file is not a CSV table of numbers"
        return f"columns are: {', '.join(self.header)}"

    def index_of(self, column: str, key: str | tuple[str | int, ...] = "file") -> int:
        """Position of ``column`` in the header; a located error if absent or repeated."""
        hits = [j for j, h in enumerate(self.header) if h == column]
        if not hits:
            if not self.looks_like_data:
                raise self.not_data_error(key)
            raise self.error(
                f"{self.path}: no column {column!r}; {self.columns_text()}",
                line=self.header_line,
                column=column,
                key=key,
            )
        if len(hits) > 1:
            cells = ", ".join(str(j + 1) for j in hits)
            raise self.error(
                f"{self.path}:{self.header_line}: column {column!r} appears {len(hits)} times "
                f"in the header (cells {cells}); name each column once",
                line=self.header_line,
                column=column,
                key=key,
            )
        return hits[0]

    def numeric(
        self,
        columns: Sequence[str] | None = None,
        *,
        time_column: str | None = None,
        min_rows: int = 2,
        keys: Mapping[str, str | tuple[str | int, ...]] | None = None,
    ) -> Table:
        """The ``columns`` (default: all) as float64 arrays, every cell checked.

        Arguments:
            columns: column names to read, in the order problems are looked for.
            time_column: a column (read too) whose values must increase strictly.
            min_rows: the fewest data rows accepted.
            keys: column name -> config key that names it (for :attr:`DataFileError.key`).

        Raises:
            DataFileError: at the first problem, row by row, in the order of ``columns``
                (for a file that is no table of numbers, :meth:`not_data_error`).
        """
        try:
            return self._numeric(columns, time_column=time_column, min_rows=min_rows, keys=keys)
        except DataFileError:
            if not self.looks_like_data:
                raise self.not_data_error() from None
            raise

    def _numeric(
        self,
        columns: Sequence[str] | None,
        *,
        time_column: str | None,
        min_rows: int,
        keys: Mapping[str, str | tuple[str | int, ...]] | None,
    ) -> Table:
        keys = dict(keys or {})
        names = list(self.header if columns is None else columns)
        if time_column is not None and time_column not in names:
            names.insert(0, time_column)
        names = list(dict.fromkeys(names))  # once each, first mention first
        index = {c: self.index_of(c, keys.get(c, "file")) for c in names}
        width = len(self.header)
        values = np.empty((len(self.rows), len(names)))
        prev_t: float | None = None
        for row_no, (line, cells) in enumerate(self.rows, 1):
            extra = [c for c in cells[width:] if c.strip()]
            if extra:
                raise self.error(
                    f"{self.path}:{line} (data row {row_no}): {len(cells)} cells, but the "
                    f"header names {width} columns",
                    line=line,
                    row=row_no,
                )
            for k, col in enumerate(names):
                where = f"{self.path}:{line} (data row {row_no}), column {col!r}"
                loc = {"line": line, "row": row_no, "column": col}
                j = index[col]
                if j >= len(cells):
                    raise self.error(
                        f"{where}: not a number: '' (the row has {len(cells)} cells; the "
                        f"column is cell {j + 1})",
                        **loc,
                    )
                cell = cells[j].strip()
                try:
                    x = float(cell)
                except ValueError:
                    shown = repr(cell) if len(cell) <= 40 else repr(cell[:37]) + "..."
                    raise self.error(f"{where}: not a number: {shown}", **loc) from None
                if not math.isfinite(x):
                    raise self.error(f"{where}: must be finite, got {cell}", **loc)
                if col == time_column:
                    if prev_t is not None and not x > prev_t:
                        raise self.error(
                            f"{where}: times must increase strictly, got {x:g} after {prev_t:g}",
                            **loc,
                        )
                    prev_t = x
                values[row_no - 1, k] = x
        if len(self.rows) < min_rows:
            raise self.error(
                f"{self.path}: needs at least {min_rows} data rows, got {len(self.rows)}"
            )
        return Table(
            path=self.path,
            sha256=self.sha256,
            header=self.header,
            columns={c: values[:, k].copy() for k, c in enumerate(names)},
            lines=np.asarray([line for line, _ in self.rows], dtype=np.int64),
        )


def _is_skipped(cells: list[str]) -> bool:
    return not cells or not any(c.strip() for c in cells) or cells[0].lstrip().startswith("#")


@functools.lru_cache(maxsize=32)
def _load_cached(path: Path, mtime_ns: int, size: int) -> CsvText:
    # Keyed on the file's modification time and size: a sweep validates the data section
    # once per member, and this reads the file once.
    try:
        data = read_bounded(path, "data_bytes")
    except FileNotFoundError:
        raise DataFileError(f"file not found: {path}", path=path) from None
    except FileReadError as e:
        raise DataFileError(str(e), path=path) from None
    except OSError as e:
        raise DataFileError(f"cannot read {path}: {e.strerror or e}", path=path) from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise DataFileError(f"{path}:{line}: not UTF-8 text", path=path, line=line) from None
    rows = _csv_rows(path, text)
    if not rows:
        raise DataFileError(
            f"{path} is empty (expected a header row naming the columns)", path=path
        )
    (header_line, header), data_rows = rows[0], rows[1:]
    names = tuple(h.strip() for h in header)
    empty = [j + 1 for j, h in enumerate(names) if not h]
    if empty:
        raise DataFileError(
            f"{path}:{header_line}: the header row has an empty column name (cell "
            f"{empty[0]}); name every column",
            path=path,
            line=header_line,
        )
    return CsvText(path, sha256_of(data), names, header_line, tuple(data_rows))


def _csv_rows(path: Path, text: str) -> list[tuple[int, tuple[str, ...]]]:
    """``(line, cells)`` of every row that is no comment or blank line; a located
    :class:`DataFileError` for a cell over ``JAXSLIP_MAX_CSV_CELL`` or a malformed line."""
    max_cell = limit("csv_cell").value()
    old = csv.field_size_limit(max_cell)
    reader = csv.reader(text.splitlines())
    rows = []
    try:
        for i, cells in enumerate(reader, 1):
            if not _is_skipped(cells):
                rows.append((i, tuple(cells)))
    except csv.Error as e:
        line = reader.line_num
        if "field larger than field limit" in str(e):
            why = f"a cell longer than {max_cell} characters ({limit('csv_cell').hint()})"
        else:
            why = f"not a CSV line ({e})"
        raise DataFileError(f"{path}:{line}: {why}", path=path, line=line) from None
    finally:
        csv.field_size_limit(old)
    return rows


def load_csv(path: str | Path) -> CsvText:
    """Read a CSV file's header and data rows (see the module docstring).

    Raises:
        DataFileError: missing or unreadable file, not UTF-8, no header row, an empty
            column name.
    """
    path = Path(path)
    try:
        if path.is_dir():
            raise DataFileError(f"cannot read {path}: it is a directory", path=path)
        st = check_regular(path, "data_bytes")
    except FileNotFoundError:
        raise DataFileError(f"file not found: {path}", path=path) from None
    except FileReadError as e:
        raise DataFileError(str(e), path=path) from None
    except OSError as e:
        raise DataFileError(f"cannot read {path}: {e.strerror or e}", path=path) from None
    return _load_cached(path, st.st_mtime_ns, st.st_size)


def read_table(
    path: str | Path,
    columns: Sequence[str] | None = None,
    *,
    time_column: str | None = None,
    min_rows: int = 2,
    keys: Mapping[str, str | tuple[str | int, ...]] | None = None,
) -> Table:
    """Read numeric columns of a CSV file: :func:`load_csv` then :meth:`CsvText.numeric`."""
    return load_csv(path).numeric(columns, time_column=time_column, min_rows=min_rows, keys=keys)
