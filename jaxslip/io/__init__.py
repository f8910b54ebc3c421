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

Names are imported on first use (the list is ``__init__.pyi``), so the command line can
read :mod:`jaxslip.io.limits` without loading JAX.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
