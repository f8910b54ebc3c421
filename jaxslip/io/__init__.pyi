"""The names of :mod:`jaxslip.io`, each imported on first use (see ``__init__.py``)."""

from . import limits, runs, store, tables
from .runs import RunColumns, RunFormatError, RunProblem, read_columns, read_run
from .store import ResultsError, RunOutputs, open_results, write_zarr
from .tables import CsvText, DataFileError, Table, load_csv, read_table

__all__ = [
    "CsvText",
    "DataFileError",
    "limits",
    "load_csv",
    "open_results",
    "read_columns",
    "read_run",
    "read_table",
    "ResultsError",
    "RunColumns",
    "RunFormatError",
    "RunOutputs",
    "RunProblem",
    "runs",
    "store",
    "Table",
    "tables",
    "write_zarr",
]
