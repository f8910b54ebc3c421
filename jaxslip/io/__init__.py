"""Reading measured data and writing results: the measured-run format, CSV tables, limits.

* :mod:`jaxslip.io.tables`: CSV tables of named numeric columns, every problem located
  (:func:`load_csv`, :func:`read_table`, :class:`DataFileError`).
* :mod:`jaxslip.io.runs`: one measured run from its CSV file, as a
  :class:`~jaxslip.MeasuredRun` that :func:`jaxslip.diagnose` and
  :func:`jaxslip.fit_dynamics` take (:func:`read_run`).
* :mod:`jaxslip.io.limits`: the sizes a file may have before it is refused.

Results go to xarray with their methods: :meth:`jaxslip.Solution.to_xarray`,
:meth:`jaxslip.Diagnosis.to_xarray` (units as attributes); an xarray Dataset goes to zarr
with ``Dataset.to_zarr``.

It may import every layer of the library below the CLI (it reads runs for identification);
only :mod:`jaxslip.cli` imports it.
"""

from jaxslip.io import limits, runs, tables
from jaxslip.io.runs import RunColumns, RunFormatError, RunProblem, read_columns, read_run
from jaxslip.io.tables import CsvText, DataFileError, Table, load_csv, read_table

__all__ = [
    "CsvText",
    "DataFileError",
    "RunColumns",
    "RunFormatError",
    "RunProblem",
    "Table",
    "limits",
    "load_csv",
    "read_columns",
    "read_run",
    "read_table",
    "runs",
    "tables",
]
