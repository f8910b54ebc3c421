"""Figures of library results, each a function returning a matplotlib ``Figure``.

Every axis names its quantity and unit. The functions use no pyplot state (save a figure
with ``fig.savefig(path)``; in a notebook it displays as the cell's value), so they work
under any backend and in threads. The CLI draws its figures with these and only saves them.

* :mod:`jaxslip.plot.diagnosis`: a :class:`~jaxslip.Diagnosis` (``fit``, ``residuals``,
  ``ranking``, ``conditions``).
* :mod:`jaxslip.plot.trajectories`: a :class:`~jaxslip.Solution` (``states``: every state
  and output against time, one line per member).
* :mod:`jaxslip.plot.wheel`: a single wheel's :class:`~jaxslip.Solution` (``fig4``: the
  four panels of Balakrishna & Ghosal's Fig. 4).
* :mod:`jaxslip.plot.robot`: closed-loop robot runs (``xy_time``, ``paths``,
  ``error_dynamics``: positions, paths and eq. (17)-(22) of Balakrishna & Ghosal).
* :mod:`jaxslip.plot.curves`: a :class:`~jaxslip.CurveFit` (``fit``: samples, the fitted
  curve and the residuals against slip).
* :mod:`jaxslip.plot.design`: a :class:`~jaxslip.design.DesignResult` (``torque``: the
  designed input beside the reference; ``predicted``: the candidates under it; ``history``).
* :mod:`jaxslip.plot.dynamics`: a :class:`~jaxslip.DynamicsFit` (``fit``: the data, the
  start and fitted runs, the residuals, the traction curves and the fitted values).
* :mod:`jaxslip.plot.tuning`: a :class:`~jaxslip.identification.tuning.TuneResult`
  (``loss``, ``gains``, ``grid``: the tuning over a grid search's loss surface, ``paths``).
* :mod:`jaxslip.plot.loader`: backhoe-loader rides (``pressures``, ``speed``: Fig. 5-7 of
  the loader paper, ``ride_pressures``, ``ride_speed``: the same from the rides' dataset;
  ``speed_sweep``; an optimisation's ``history`` and ``before_after``).
* :mod:`jaxslip.plot.sonar`: a :class:`~jaxslip.sensing.sonar.RateSweep` (``rates``:
  EERUF against conventional firing) and course runs (``course``: paths through poles;
  ``course_paths``: those of a courses dataset).
* :mod:`jaxslip.plot.tir`: a :class:`~jaxslip.identification.tire_fit.TirFitResult`
  (``fits``: curves fitted to the ``.tir`` Magic Formula per load; ``peaks`` against load).
* :mod:`jaxslip.plot.sweeps`: a :class:`~jaxslip.SweepResult` (``heatmap``: a metric over
  the grid, a log colour scale and the values in the cells as options).

It may import every layer of the library below the CLI (it draws their results); only
:mod:`jaxslip.cli` imports it.
"""

from jaxslip.plot import (
    curves,
    design,
    diagnosis,
    dynamics,
    loader,
    robot,
    sonar,
    sweeps,
    tir,
    trajectories,
    tuning,
    wheel,
)

__all__ = [
    "curves",
    "design",
    "diagnosis",
    "dynamics",
    "loader",
    "robot",
    "sonar",
    "sweeps",
    "tir",
    "trajectories",
    "tuning",
    "wheel",
]
