"""Gradient-based tuning of controller gains, robust over adhesion (mu_peak) scenarios.

:func:`tune_gains` minimises a tracking loss of a closed loop (:class:`~jaxslip.ClosedLoop`)
over chosen gains (dotted paths, ``"controller.kp"``) with any optax optimiser, by
gradients of the diffrax solves.

**Loss of one run** (:class:`TrackingLoss`), on the saved samples ``t_i``::

    L = w_mse mean_i e_i^2  +  w_max (mean_i r_i^p)^(1/p)  +  w_effort mean_i |tau_i|^2

``e`` is the tracking error (m, distance to the reference point), ``r`` the radial error
(m) on a :class:`~jaxslip.Circle` reference and the tracking error otherwise; the power mean
with ``p`` (default 8) is a smooth surrogate of ``max_i r_i`` (it lies between the RMS and
the maximum and tends to the maximum as ``p`` grows). ``tau`` are the three wheel torques,
N m.

**Scenarios and risk.** The loss is evaluated on ``M`` scenario members, each the model with
some leaves replaced (``{"plant.curve.mu_peak": [0.1, 0.2, 0.3]}``; a distribution is
turned into ``M`` members by :func:`scenario_points`), solved in one vmapped batch. The
members' losses are combined by ``risk="mean"`` or ``risk="cvar"`` (the mean of the worst
``cvar_alpha`` fraction, with the fractional member weighted: the conditional value at risk),
or ``risk="max"``. The selection weights of CVaR are held fixed when differentiating (the
usual subgradient).

**Positivity.** Gains are optimised in log space, ``g = g_0 exp(z)``: positive by
construction. ``per_axis=True`` (or a list of paths) turns a scalar start gain into a
per-axis ``(3,)`` one (``x``, ``y``, ``psi``).

**Failed solves.** A member whose solve fails (e.g. ``max_steps_reached``) is masked: its
loss and gradient are dropped (replaced by zero *after* differentiation, so a NaN in its
adjoint cannot leak) and the risk measure is taken over the remaining members. If the
gradient is non-finite anyway, or every member failed, the step is skipped (gains kept,
optimiser state unchanged) and the iteration is marked in the history; after
``max_failed_steps`` consecutive skips tuning stops with status ``"failed"``.

**Gradient accuracy.** A gradient through an adaptive solve is the derivative of the
discretised solution. The default solve (:data:`DEFAULT_CONFIG`: jaxslip's Rodas5, rtol
1e-8, atol 1e-10, forward mode: one tangent per tuned gain element, carried through the
solve) gives gradients that agree with a tight central finite difference within 1% for the
piecewise and the smooth curves (``tests/test_tuning.py``,
``tests/test_gradient_accuracy.py``); at rtol 1e-6 the error of the piecewise curve's
gradient can reach several percent. Forward mode is the default because a tuning run frees
a handful of gains: for the robot on a circle with two gains it compiled in 20 s against
36 s for reverse mode, ran an evaluation 1.6x faster, and was the more accurate of the two
(at kp 0.5, kv 5: d L / d log kp within 4e-4 of the tight difference, reverse mode through
``RecursiveCheckpointAdjoint`` 1.8 % off). For tens of gains (per-axis gains of several
laws) a reverse-mode adjoint (``recursive_checkpoint``, ``direct``) costs less per
evaluation: pass ``config=SolverConfig(..., adjoint="recursive_checkpoint")``.

**Where it is.** The public names are all here; the code is in private submodules, each
importing only those before it: ``_loss`` (:class:`TrackingLoss`, :func:`scenario_points`,
:func:`risk_weights`), ``_problem`` (:class:`TuningProblem`, :func:`make_problem`),
``_optimize`` (optimisers, schedules, :func:`tune_gains`, :class:`TuneResult`) and ``_runs``
(:func:`evaluate_runs`; :func:`compare_runs` and :func:`run_table`, the start and the tuned
gains on every member; :func:`grid_losses` and :func:`grid_search`, a grid search over the
same gains and loss). Part of :mod:`jaxslip.identification`: imports the simulation,
control, vehicles and tires layers, never sensing or the CLI.
"""

from jaxslip.identification.tuning._loss import RISKS, TrackingLoss, risk_weights, scenario_points
from jaxslip.identification.tuning._optimize import (
    SCHEDULES,
    TRACE_COUNTS,
    TuneResult,
    learning_rates,
    make_optimizer,
    tune_gains,
)
from jaxslip.identification.tuning._problem import DEFAULT_CONFIG, TuningProblem, make_problem
from jaxslip.identification.tuning._runs import (
    RUN_METRICS,
    GridSearch,
    compare_runs,
    evaluate_runs,
    grid_losses,
    grid_search,
    run_table,
)

__all__ = [
    "DEFAULT_CONFIG",
    "RISKS",
    "RUN_METRICS",
    "SCHEDULES",
    "TRACE_COUNTS",
    "GridSearch",
    "TrackingLoss",
    "TuneResult",
    "TuningProblem",
    "compare_runs",
    "evaluate_runs",
    "grid_losses",
    "grid_search",
    "learning_rates",
    "make_optimizer",
    "make_problem",
    "risk_weights",
    "run_table",
    "scenario_points",
    "tune_gains",
]
