"""Figures of library results, each a function returning a matplotlib ``Figure``.

Every axis names its quantity and unit. The functions use no pyplot state (save a figure
with ``fig.savefig(path)``; in a notebook it displays as the cell's value), so they work
under any backend and in threads. The CLI draws its figures with these and only saves them.

* :mod:`jaxslip.plot.diagnosis`: a :class:`~jaxslip.Diagnosis` (``fit``, ``residuals``,
  ``ranking``, ``conditions``).
* :mod:`jaxslip.plot.trajectories`: a :class:`~jaxslip.Solution` (``states``: every state
  and output against time, one line per member).
* :mod:`jaxslip.plot.curves`: a :class:`~jaxslip.CurveFit` (``fit``: samples, the fitted
  curve and the residuals against slip).
* :mod:`jaxslip.plot.sweeps`: a :class:`~jaxslip.SweepResult` (``heatmap``: a metric over
  the grid).

It may import every layer of the library below the CLI (it draws their results); only
:mod:`jaxslip.cli` imports it.
"""

from jaxslip.plot import curves, diagnosis, sweeps, trajectories

__all__ = ["curves", "diagnosis", "sweeps", "trajectories"]
