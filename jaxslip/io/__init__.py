"""Reading measured data and writing results: the measured-run format, CSV tables, limits.

* :mod:`jaxslip.io.tables`: CSV tables of named numeric columns, every problem located
  (:func:`load_csv`, :func:`read_table`, :class:`DataFileError`).
* :mod:`jaxslip.io.runs`: one measured run from its CSV file, as a
  :class:`~jaxslip.MeasuredRun` that :func:`jaxslip.diagnose` and
  :func:`jaxslip.fit_dynamics` take (:func:`read_run`).
* :mod:`jaxslip.io.limits`: the sizes a file may have before it is refused.
* :mod:`jaxslip.io.store`: results on disk that a crash cannot half-write
  (:func:`atomic_write_json`, :func:`write_zarr`, ...) and a run's output folder read
  back (:func:`open_results`).

Results go to xarray with their methods: :meth:`jaxslip.Solution.to_xarray`,
:meth:`jaxslip.Diagnosis.to_xarray` (units as attributes), and to zarr with
:func:`write_zarr`; a sweep's store opens with :func:`jaxslip.simulation.sweeps.open_sweep`.

It may import every layer of the library below the CLI (it reads runs for identification);
only :mod:`jaxslip.cli` imports it.
"""

from jaxslip.io import limits, runs, store, tables
from jaxslip.io.runs import RunColumns, RunFormatError, RunProblem, read_columns, read_run
from jaxslip.io.store import ResultsError, RunOutputs, open_results, write_zarr
from jaxslip.io.tables import CsvText, DataFileError, Table, load_csv, read_table

__all__ = [
    "CsvText",
    "DataFileError",
    "RunColumns",
    "RunFormatError",
    "RunProblem",
    "ResultsError",
    "RunOutputs",
    "Table",
    "limits",
    "load_csv",
    "read_columns",
    "read_run",
    "open_results",
    "read_table",
    "runs",
    "store",
    "tables",
    "write_zarr",
]
