"""The ``data:`` section of a config: a CSV data file read during validation.

:class:`DataFile`, the base of an experiment kind's ``data:`` section: it resolves
``file`` relative to the config's folder (or takes ``jaxslip run --data PATH``), checks an
optional recorded ``sha256``, reads the table during validation (so ``jaxslip validate``
catches a bad file) and writes the absolute path and sha256 of the file actually read
into the resolved config. The reading itself, and its located errors, are the library's
(:mod:`jaxslip.io.tables`); a :class:`~jaxslip.io.DataFileError` becomes a validation
error at the config key at fault.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

from pydantic import PrivateAttr, ValidationInfo, model_serializer, model_validator

from jaxslip.cli.fields import StrictModel, Text, _fail_at
from jaxslip.io.tables import CsvText, DataFileError, Table, load_csv

__all__ = ["DATA_OVERRIDE", "DataFile"]

DATA_OVERRIDE = "data_override"
"""Key of the validation context holding the ``--data`` path (absolute), if given."""


class DataFile(StrictModel):
    """Base of an experiment kind's ``data:`` section: a CSV data file and its columns.

    Subclasses add the keys naming their columns and implement :meth:`read`. The table is
    read during validation, so ``jaxslip validate`` reports a bad file, each problem at the
    config key at fault (``data.file``, or the key naming a missing column).

    Attributes:
        file: the CSV file, relative to the config's folder (or absolute); replaced by
            ``jaxslip run --data PATH`` (relative to the current folder). The resolved
            config records the absolute path of the file read.
        sha256: hex sha256 of the file; if given, the file must match it (the resolved
            config records it, so re-running that config checks that the data are the
            same). Not checked against a ``--data`` file.
    """

    min_rows: ClassVar[int] = 2

    file: Text(optional=True) = None
    sha256: Text(optional=True) = None
    _table: Table | None = PrivateAttr(None)
    _from_override: bool = PrivateAttr(False)

    def read(self, text: CsvText) -> Table:
        """The table this section needs from the file's text (subclasses override)."""
        return text.numeric(min_rows=self.min_rows)

    @property
    def table(self) -> Table:
        """The numeric table read from the file."""
        assert self._table is not None, "the data section was not validated"
        return self._table

    @property
    def path(self) -> Path:
        """Absolute path of the file read."""
        return self.table.path

    @model_validator(mode="after")
    def _read_file(self, info: ValidationInfo) -> DataFile:
        context = info.context or {}
        override = context.get(DATA_OVERRIDE)
        if override is not None:
            path = Path(override)
        elif self.file is None:
            raise _fail_at(
                "data",
                [
                    (
                        ("file",),
                        "missing: name the data file (relative to the config's folder), "
                        "or give `--data PATH`",
                        None,
                    )
                ],
            )
        else:
            base = Path(context.get("base_dir", "."))
            path = Path(self.file)
            path = (path if path.is_absolute() else base / path).resolve()
        suffix = " (the file given by --data)" if override is not None else ""
        try:
            text = load_csv(path)
            if self.sha256 is not None and override is None and text.sha256 != self.sha256:
                raise _fail_at(
                    "data",
                    [
                        (
                            ("sha256",),
                            f"{path} has sha256 {text.sha256}, not the {self.sha256} this "
                            "config records: the file changed since (remove sha256 to "
                            "accept it)",
                            self.sha256,
                        )
                    ],
                )
            try:
                table = self.read(text)
            except DataFileError:
                if not text.looks_like_data:  # its text is not shown: see the module doc
                    raise text.not_data_error() from None
                raise
        except DataFileError as e:
            loc = e.key if isinstance(e.key, tuple) else (e.key,)
            raise _fail_at("data", [(loc, f"{e}{suffix}", None)]) from None
        self._table = table
        self._from_override = override is not None
        return self

    @model_serializer(mode="wrap")
    def _record_file(self, handler: Any) -> dict[str, Any]:
        out = handler(self)
        if self._table is not None:  # the file actually read, so the run can be traced
            out["file"] = str(self._table.path)
            out["sha256"] = self._table.sha256
        return out

    def describe(self) -> dict[str, Any]:
        """For ``summary.json``: the file read, its sha256, rows and columns."""
        t = self.table
        return {
            "file": str(t.path),
            "sha256": t.sha256,
            "from_command_line": self._from_override,
            "n_rows": t.n_rows,
            "columns": list(t.columns),
        }
