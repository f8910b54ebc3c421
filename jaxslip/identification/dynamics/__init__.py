"""Fitting model parameters through the dynamics (system identification).

:func:`fit_dynamics` fits chosen parameters of any vehicle model (traction-curve
parameters, loads, inertias, ...) to measured time series of a run by weighted
least squares through the ODE solve:

``0.5 * sum_c sum_i ((h_c(t_i; theta) - d_c,i) / sigma_c)**2  [+ continuity terms]``

where ``h_c`` is a channel of the simulated run: a state (``model.state_names``) or a
derived signal (a key of ``model.outputs``, evaluated along the solution with
``model.evaluate_outputs``), and ``d_c`` its measurement. Any subset of channels may be
given.

Parameters are named by dotted paths into the model pytree (``"curve.mu_peak"``,
``"inertia"``, ``"plant.curve.lambda_peak"``, ``"plant.wheel_loads"``; integer parts index
tuples, ``"torques.0.peak"``) and placed with ``eqx.tree_at``. Array-valued parameters
(e.g. the three wheel loads) are fitted element-wise.

Transforms: a parameter whose start is positive and that has no bounds is fitted in
``log`` (``theta = theta_0 exp(z)``), so it stays positive; bounds given by the user use the
transforms of :mod:`jaxslip.identification.curves` (softplus for one side, sigmoid for two);
anything else is scaled, ``theta = |theta_0| z``.

Several runs of one vehicle are fitted together by passing lists (one model per run, the
same vehicle under each run's inputs; one ``ts``, ``data`` per run): the parameters are
shared, the runs are solved in one vmapped solve (shorter runs padded and masked; give
``Sampled`` inputs one length with :meth:`jaxslip.Sampled.padded`), and their residuals
stacked. :func:`fit_nested` fits several *nested sub-models* of one model in one vmapped,
once-compiled Levenberg-Marquardt program: each frees a subset of the listed parameters
and holds the rest at given values (the candidate models of
:func:`jaxslip.identification.diagnosis.diagnose`).

Methods:

* ``"single"`` shooting: one solve from ``y0`` over the whole run.
* ``"multiple"`` shooting: the run is cut into ``n_segments`` segments of (nearly) equal
  numbers of samples, each integrated from its own initial state. The initial states of
  segments ``1..S-1`` are extra unknowns (started from the start-parameter simulation,
  with the measured states overwritten by the data), and continuity residuals
  ``continuity_weight * (y_j(t_end) - s_{j+1}) / scale`` (``scale`` per state: the RMS of
  that state along the start simulation, at least 1e-6) tie the segments together. This
  keeps long or unstable runs from diverging at a poor start; at the optimum the defects
  are small (reported as :attr:`DynamicsFit.continuity_defect`).
  The segments are solved in one vmapped solve.

Solver: parameter gradients are only as accurate as the solve, so the default is
``SolverConfig(solver="Rodas4", rtol=1e-8, atol=1e-10, adjoint="forward")`` (jaxslip's
L-stable Rosenbrock solver, no Newton iterations). The config's adjoint picks how
optimistix's Levenberg-Marquardt builds the Jacobian:

* ``adjoint="forward"`` (default): forward mode (``options={"jac": "fwd"}``), one tangent
  per unknown, carried through the solve together with the states. Identification has few
  unknowns and many residuals, so this is the cheap mode. The residual function carries a
  dense JVP rule (the Jacobian is built once per step and the linearisation is a matrix
  product; see :func:`_dense_jvp`).
* any other adjoint (diffrax's ``RecursiveCheckpointAdjoint``, ``"recursive_checkpoint"``,
  is a ``custom_vjp`` without forward mode): reverse mode (``"jac": "bwd"``), one backward
  pass per *residual* per step, so it costs of order ``n_residuals / n_unknowns`` times
  more (the tests measure it on a 21-sample run; use it only when there are more unknowns
  than residuals).

Uncertainty: Gauss-Newton covariance ``sigma2 (J^T J)^-1`` of the normalised residuals,
with respect to the physical parameters (and, for multiple shooting, the segment states,
whose block is marginalised out), computed as for the curve fits
(``jaxslip.identification._least_squares``). ``sigma2`` is 1 when every channel's noise
``sigma`` is given, else the residual variance of unit weight (channels without a ``sigma``
are normalised by the RMS of their data).

The package imports the layers below identification (simulation, vehicles) and the fits'
shared pieces (``jaxslip.identification._least_squares``), no other identification
module. Its private submodules, bottom up: ``_paths`` (parameter paths and transforms),
``_result`` (:class:`DynamicsFit`), ``_problem`` (the residuals through the solve),
``_solver`` (Levenberg-Marquardt), ``_prepare`` (arguments to problem, optimum to result),
``_fit`` (the entry points) and ``_tables`` (fits as data: runs, a dataset, key figures).
The private names other modules use (``_get``, ``_parts``, ``_place``, ``_unflatten``,
``_NestedGroup``) are exposed here with the public ones.
"""

from jaxslip.identification.dynamics._fit import (
    MultiStartFit,
    fit_dynamics,
    fit_multistart,
    fit_nested,
)
from jaxslip.identification.dynamics._paths import _get as _get
from jaxslip.identification.dynamics._paths import _parts as _parts
from jaxslip.identification.dynamics._paths import _place as _place
from jaxslip.identification.dynamics._paths import _unflatten as _unflatten
from jaxslip.identification.dynamics._paths import param_problems
from jaxslip.identification.dynamics._problem import DEFAULT_CONFIG
from jaxslip.identification.dynamics._result import METRICS, DynamicsFit
from jaxslip.identification.dynamics._solver import TRACE_COUNTS
from jaxslip.identification.dynamics._solver import _NestedGroup as _NestedGroup
from jaxslip.identification.dynamics._tables import (
    fits_dataset,
    fitted_runs,
    input_variable,
    metric_table,
)

__all__ = [
    "fit_dynamics",
    "fitted_runs",
    "fits_dataset",
    "input_variable",
    "metric_table",
    "param_problems",
    "fit_nested",
    "fit_multistart",
    "DynamicsFit",
    "MultiStartFit",
    "DEFAULT_CONFIG",
    "METRICS",
    "TRACE_COUNTS",
]
