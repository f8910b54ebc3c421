"""Fitting traction curves to slip samples by (weighted) least squares.

:func:`fit_curve` fits chosen parameters of any traction curve
(:mod:`jaxslip.tires.traction`) to samples ``(slip, mu)`` or ``(slip, force, load)`` (then
``mu = force / load``), minimising

``0.5 * sum_i w_i (curve(slip_i) - mu_i)**2``

with optimistix (Levenberg-Marquardt by default, ``throw=False``) or an optax optimiser.

Bounds are imposed by a smooth bijection from an unconstrained variable ``z``:
``theta = lo + s softplus(z)`` (or ``hi - s softplus(z)``) for a one-sided bound and
``theta = lo + (hi - lo) sigmoid(z)`` for a two-sided one; unbounded parameters are scaled,
``theta = s z``, with ``s`` the start value's magnitude (or its distance to the bound), so that
``z`` is of order one whatever the parameter's units. A bounded parameter approaches its
bound only asymptotically, so when the data pull it onto a bound (it ends within ``1e-3``
of the transform scale of the bound and a Gauss-Newton step would carry it beyond), it is
pinned exactly at the bound and the other parameters are re-fitted (an active-set step);
such parameters are reported in ``CurveFit.at_bound`` and by a
:class:`ParameterAtBoundWarning`.

Uncertainty follows the Gauss-Newton (asymptotic) approximation, computed in the physical
parameter space at the optimum: with ``J`` the Jacobian of the weighted residuals
``sqrt(w_i) (curve(slip_i) - mu_i)`` with respect to the fitted parameters (``jax.jacfwd``),
the Fisher information is ``F = J^T J = J_0^T W J_0`` and the covariance
``sigma2 F^-1``. ``sigma2`` is the given noise variance (``sigma**2``), or else the residual
variance of unit weight ``sum_i w_i r_i**2 / (n - p)``. The covariance is only meaningful
when the fit converged, the parameters are interior to their bounds and the noise is
small enough for the linearisation to hold.

Identifiability: the Fisher information is scaled by the parameter magnitudes,
``F_s = D F D`` with ``D = diag(|theta|)`` (1 for a parameter at zero), so its condition
number does not depend on units. A parameter is flagged as not identifiable from the data
when it loads on a near-null direction of ``F_s`` (eigenvalue below ``lambda_max / 1e8``),
when its relative standard error exceeds 1, or when it correlates with another parameter
beyond ``|rho| > 0.999``; an :class:`IdentifiabilityWarning` names it and the reason.

The package imports the traction curves (:mod:`jaxslip.tires.traction`) and the fits'
shared pieces (:mod:`jaxslip.identification._least_squares`), nothing else of jaxslip.
Its private submodules: ``_result`` (:class:`CurveFit`), ``_fit`` (:func:`fit_curve`),
``_tables`` (a fit's dataset, metrics and summary, as the ``fit_curve`` kind writes them).
"""

from jaxslip.identification.curves._fit import (
    LEAST_SQUARES_SOLVERS,
    TRACE_COUNTS,
    fit_curve,
    fittable_parameters,
)
from jaxslip.identification.curves._result import (
    METRICS,
    CurveFit,
    IdentifiabilityWarning,
    ParameterAtBoundWarning,
)
from jaxslip.identification.curves._tables import fits_dataset, metric_table

__all__ = [
    "fit_curve",
    "CurveFit",
    "IdentifiabilityWarning",
    "ParameterAtBoundWarning",
    "fittable_parameters",
    "fits_dataset",
    "metric_table",
    "LEAST_SQUARES_SOLVERS",
    "METRICS",
    "TRACE_COUNTS",
]
