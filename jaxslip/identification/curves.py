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
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
import optimistix as optx
from jaxtyping import ArrayLike

from jaxslip._fields import json_ready as _plain
from jaxslip._precision import float64_entry
from jaxslip.tires.traction import TRACTION_CURVES, AbstractTractionCurve

__all__ = [
    "fit_curve",
    "CurveFit",
    "IdentifiabilityWarning",
    "ParameterAtBoundWarning",
    "fittable_parameters",
    "LEAST_SQUARES_SOLVERS",
]


class IdentifiabilityWarning(UserWarning):
    """A fitted parameter is not identifiable from the data (ill-conditioned Fisher
    information, large relative standard error, or near-perfect correlation)."""


class ParameterAtBoundWarning(UserWarning):
    """A fitted parameter ended at one of its bounds: its standard error is not meaningful."""


LEAST_SQUARES_SOLVERS = {
    "levenberg_marquardt": optx.LevenbergMarquardt,
    "gauss_newton": optx.GaussNewton,
    "dogleg": optx.Dogleg,
}
"""optimistix least-squares solvers accepted by name in :func:`fit_curve`."""

TRACE_COUNTS: collections.Counter[str] = collections.Counter()
"""How often the compiled solve / evaluation have been traced (a test hook for recompilation)."""

_RESULT_NAMES = {int(item._value): name for name, item in optx.RESULTS._name_to_item.items()}

# Identifiability thresholds (see the module docstring).
_COND_LIMIT = 1e8
_REL_SE_LIMIT = 1.0
_CORR_LIMIT = 0.999
# A parameter within this fraction of its transform scale of a bound, that a Gauss-Newton
# step would carry beyond it, is pinned at the bound.
_PIN_RTOL = 1e-3
# A Gauss-Newton step below this fraction (or the solver's rtol, if larger) of a parameter's
# magnitude (or transform scale) counts as stationary.
_STALL_RTOL = 1e-9
# Squared loading of a parameter on the weak eigen-directions above which it is named.
_NULL_LOADING = 0.1

# Bound kinds (static in the compiled solve).
_LOG, _FREE, _LOWER, _UPPER, _BOTH = "log", "free", "lower", "upper", "both"


# --------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class CurveFit:
    """The result of :func:`fit_curve`.

    Attributes:
        curve: the fitted curve module (start curve with the fitted fields replaced).
        param_names: the fitted fields, in the order of the matrices below.
        values: fitted value per parameter.
        result: the optimistix result (``optx.RESULTS``); see :attr:`success`, :attr:`status`
            and :attr:`message`.
        num_steps: solver steps taken (summed over the re-solves after pinning at bounds).
        residuals: ``curve(slip) - mu`` at the optimum (unweighted), flattened.
        rmse: root mean square of :attr:`residuals` (unweighted).
        cost: ``0.5 * sum(w r**2)`` at the optimum; ``initial_cost`` at the start.
        num_samples: samples with a positive weight, ``n``; ``dof = n - p``.
        sigma2: the noise variance of unit weight: ``sigma**2`` if ``sigma`` was given (1 for a
            per-sample ``sigma``), else ``sum(w r**2) / dof`` (NaN if ``dof == 0``).
        jacobian: ``d (sqrt(w) r) / d theta`` at the optimum, shape ``(n_samples, p)``.
        fisher_information: ``J^T W J``, shape ``(p, p)``, in the parameters' own units.
        covariance: ``sigma2 (J^T W J)^-1``, shape ``(p, p)``; rows and columns of parameters in
            an exact null direction are ``inf`` (diagonal) / NaN.
        standard_errors: ``sqrt(diag(covariance))`` per parameter.
        correlation: correlation matrix, shape ``(p, p)``.
        condition_number: of the magnitude-scaled Fisher information ``D F D``.
        identifiable: per parameter, whether it passed the identifiability checks.
        identifiability_issues: one line per problem found (also issued as an
            :class:`IdentifiabilityWarning`).
        at_bound: per parameter, ``"lower"``, ``"upper"`` or ``None``.
        notes: other remarks (parameters at bounds, fitted values outside the curve's own
            validity checks, undetermined ``sigma2``).
        bounds: the bounds used, per parameter, ``(lo, hi)`` with ``None`` for no bound.
    """

    curve: AbstractTractionCurve
    param_names: tuple[str, ...]
    values: dict[str, float]
    result: optx.RESULTS
    num_steps: int
    residuals: np.ndarray
    rmse: float
    cost: float
    initial_cost: float
    num_samples: int
    dof: int
    sigma2: float
    jacobian: np.ndarray
    fisher_information: np.ndarray
    covariance: np.ndarray
    standard_errors: dict[str, float]
    correlation: np.ndarray
    condition_number: float
    identifiable: dict[str, bool]
    identifiability_issues: tuple[str, ...]
    at_bound: dict[str, str | None]
    notes: tuple[str, ...]
    bounds: dict[str, tuple[float | None, float | None]]

    @property
    def success(self) -> bool:
        """Whether the solver reported success."""
        return self.result_code == 0

    @property
    def result_code(self) -> int:
        return int(np.asarray(self.result._value))

    @property
    def status(self) -> str:
        """optimistix result name: ``"successful"``, ``"nonlinear_max_steps_reached"``, ..."""
        return _RESULT_NAMES[self.result_code]

    @property
    def message(self) -> str:
        """optimistix's message for the result (empty on success)."""
        return optx.RESULTS._index_to_message[self.result_code]

    @property
    def all_identifiable(self) -> bool:
        return all(self.identifiable.values())

    def correlation_of(self, a: str, b: str) -> float:
        """Correlation between two fitted parameters, by name."""
        i, j = self.param_names.index(a), self.param_names.index(b)
        return float(self.correlation[i, j])

    def summary(self) -> str:
        """A human-readable table of the fit."""
        lines = [
            f"{type(self.curve).__name__} fit: {self.status} in {self.num_steps} steps, "
            f"rmse {self.rmse:.4g}, n={self.num_samples}, dof={self.dof}, "
            f"cond(scaled Fisher)={self.condition_number:.3g}"
        ]
        width = max(len(n) for n in self.param_names)
        for n in self.param_names:
            flag = "" if self.identifiable[n] else "  NOT IDENTIFIABLE"
            if self.at_bound[n]:
                flag += f"  at {self.at_bound[n]} bound"
            lines.append(
                f"  {n:<{width}} = {self.values[n]: .6g} +- {self.standard_errors[n]:.3g}{flag}"
            )
        lines += [f"  issue: {s}" for s in self.identifiability_issues]
        lines += [f"  note: {s}" for s in self.notes]
        return "\n".join(lines)

    def to_dict(self, start: AbstractTractionCurve | None = None) -> dict[str, Any]:
        """The fit as plain JSON-ready values (floats, lists, ``None`` for NaN or inf):
        status, values, standard errors, relative standard errors, the correlation table,
        identifiability, bounds and the residual statistics; with ``start``, its values
        of the fitted parameters."""
        out = {
            "status": self.status,
            "message": self.message,
            "values": {p: _plain(v) for p, v in self.values.items()},
            "standard_errors": {p: _plain(v) for p, v in self.standard_errors.items()},
            "relative_standard_errors": {
                p: _relative(self.standard_errors[p], self.values[p]) for p in self.param_names
            },
            "correlation": _correlation_table(self.param_names, self.correlation),
            "condition_number": _plain(self.condition_number),
            "identifiable": dict(self.identifiable),
            "identifiability_warnings": list(self.identifiability_issues),
            "at_bound": dict(self.at_bound),
            "notes": list(self.notes),
        }
        if start is not None:
            out["start"] = {p: _plain(getattr(start, p)) for p in self.param_names}
        out |= {
            "bounds": {p: list(b) for p, b in self.bounds.items()},
            "num_samples": self.num_samples,
            "dof": self.dof,
            "sigma2": _plain(self.sigma2),
            "rmse": _plain(self.rmse),
        }
        return out


# --------------------------------------------------------------------------------------
# Parameter handling
# --------------------------------------------------------------------------------------


def fittable_parameters(curve: AbstractTractionCurve) -> list[str]:
    """The fields of ``curve`` that :func:`fit_curve` can fit: its non-static float array
    fields (all of them by default)."""
    out = []
    for f in dataclasses.fields(curve):
        if f.metadata.get("static", False):
            continue
        v = getattr(curve, f.name, None)
        if v is None or not hasattr(v, "dtype"):
            continue
        if jnp.issubdtype(v.dtype, jnp.floating):
            out.append(f.name)
    return out


def _resolve_curve(curve, init) -> AbstractTractionCurve:
    if isinstance(curve, str):
        cls = TRACTION_CURVES[curve]  # UnknownNameError lists the registered names
        try:
            return cls(**dict(init or {}))
        except TypeError as e:
            raise TypeError(f"cannot build traction curve {curve!r} from init={init!r}: {e}") from e
    if not isinstance(curve, AbstractTractionCurve):
        raise TypeError(
            "curve must be a traction curve module or a registered name "
            f"({', '.join(TRACTION_CURVES.names())}), got {type(curve).__name__}"
        )
    if init:
        allowed = fittable_parameters(curve)
        for name in init:
            if name not in allowed:
                raise ValueError(
                    f"init: unknown parameter {name!r} of {type(curve).__name__}; allowed: "
                    + ", ".join(allowed)
                )
        names = list(init)
        curve = eqx.tree_at(
            lambda c: [getattr(c, n) for n in names],
            curve,
            [np.asarray(init[n], dtype=np.float64) for n in names],
        )
    return curve


def _resolve_params(curve, params) -> tuple[str, ...]:
    allowed = fittable_parameters(curve)
    cname = type(curve).__name__
    if params is None:
        names = tuple(allowed)
    else:
        if isinstance(params, str):
            params = [params]
        names = tuple(params)
        for n in names:
            if n not in allowed:
                raise ValueError(
                    f"unknown parameter {n!r} of {cname}; allowed: {', '.join(allowed)}"
                )
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"parameters listed more than once: {', '.join(dupes)}")
    if not names:
        raise ValueError(f"no parameters to fit; allowed: {', '.join(allowed)}")
    for n in names:
        shape = np.shape(getattr(curve, n))
        if shape != ():
            raise ValueError(
                f"{cname}.{n} has shape {shape}; only scalar parameters can be fitted "
                "(fit one curve at a time)"
            )
    return names


def _finite_or_none(name, which, v):
    if v is None:
        return None
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"bounds[{name!r}]: {which} bound must be a number or None") from None
    if np.isnan(v):
        raise ValueError(f"bounds[{name!r}]: {which} bound is NaN")
    if np.isinf(v):
        if (which == "lower" and v > 0) or (which == "upper" and v < 0):
            raise ValueError(f"bounds[{name!r}]: {which} bound is {v}")
        return None
    return v


def _relative(se: Any, value: Any) -> float | None:
    """``|se / value|`` of a scalar; ``None`` for an array, a zero value or no error."""
    if np.ndim(value) or np.ndim(se):
        return None
    se, value = float(se), float(value)
    if value == 0 or not math.isfinite(se):
        return None
    return abs(se / value)


def _correlation_table(names, corr) -> dict[str, dict[str, float | None]]:
    """``{a: {b: rho}}`` of a correlation matrix, ``None`` where it is not finite."""
    c = np.asarray(corr, dtype=np.float64)
    return {a: {b: _plain(float(c[i, j])) for j, b in enumerate(names)}
            for i, a in enumerate(names)}  # fmt: skip


def _resolve_bounds(names, bounds, start):
    bounds = dict(bounds or {})
    for n in bounds:
        if n not in names:
            raise ValueError(
                f"bounds given for {n!r}, which is not fitted; fitted: {', '.join(names)}"
            )
    out = {}
    for n in names:
        b = bounds.get(n, (None, None))
        if b is None:
            b = (None, None)
        try:
            lo, hi = b
        except (TypeError, ValueError):
            raise ValueError(f"bounds[{n!r}] must be a pair (lo, hi), got {b!r}") from None
        lo, hi = _finite_or_none(n, "lower", lo), _finite_or_none(n, "upper", hi)
        if lo is not None and hi is not None and not lo < hi:
            raise ValueError(f"bounds[{n!r}]: need lo < hi, got ({lo}, {hi})")
        x = np.asarray(start[n], dtype=np.float64)  # a scalar, or an array fitted per element
        if not np.all(np.isfinite(x)):
            raise ValueError(f"start value of {n!r} is not finite: {x.tolist()}")
        if (lo is not None and not np.all(x > lo)) or (hi is not None and not np.all(x < hi)):
            raise ValueError(
                f"start value {n}={x.tolist()} is outside its bounds ({lo}, {hi}); it must lie "
                "strictly inside them"
            )
        out[n] = (lo, hi)
    return out


def _softplus_inv(y):
    return y + np.log(-np.expm1(-y))


def _element_transform(x, b_lo, b_hi, log=False):
    """``(kind, lo, hi, scale, z0)`` of one scalar start ``x`` inside ``(b_lo, b_hi)``.

    ``log``: an unbounded positive start is fitted in log (``theta = x exp(z)``), so it
    stays positive (used by :mod:`jaxslip.identification.dynamics`)."""
    if b_lo is None and b_hi is None:
        if log and x > 0:
            return _LOG, 0.0, 0.0, x, 0.0
        s = abs(x) if x != 0 else 1.0
        return _FREE, 0.0, 0.0, s, x / s
    if b_hi is None:
        return _LOWER, b_lo, 0.0, x - b_lo, float(_softplus_inv(1.0))
    if b_lo is None:
        return _UPPER, 0.0, b_hi, b_hi - x, float(_softplus_inv(1.0))
    s = b_hi - b_lo
    p = (x - b_lo) / s
    return _BOTH, b_lo, b_hi, s, float(np.log(p) - np.log1p(-p))


def _transform_spec(names, bounds, start, log=()):
    """Per scalar element (a parameter's elements in C order): kind (static), lo, hi,
    scale, and the start in z; parameters in ``log`` use the log transform when unbounded
    and positive (see :func:`_element_transform`)."""
    rows = [
        _element_transform(float(x), *bounds[n], log=n in log)
        for n in names
        for x in np.ravel(start[n])
    ]
    kinds, lo, hi, scale, z0 = zip(*rows, strict=True) if rows else ((),) * 5
    f = functools.partial(np.asarray, dtype=np.float64)
    return tuple(kinds), f(lo), f(hi), f(scale), f(z0)


def _theta_of(z, kinds, lo, hi, scale):
    """Physical parameters from unconstrained ``z``, per transform kind (``_LOG`` is used by
    :mod:`jaxslip.identification.dynamics` for positive parameters without bounds)."""
    out = []
    for i, k in enumerate(kinds):
        if k == _LOG:
            out.append(scale[i] * jnp.exp(z[i]))
        elif k == _FREE:
            out.append(scale[i] * z[i])
        elif k == _LOWER:
            out.append(lo[i] + scale[i] * jax.nn.softplus(z[i]))
        elif k == _UPPER:
            out.append(hi[i] - scale[i] * jax.nn.softplus(z[i]))
        else:
            out.append(lo[i] + (hi[i] - lo[i]) * jax.nn.sigmoid(z[i]))
    return jnp.stack(out)


def _place(curve, names, theta):
    return eqx.tree_at(lambda c: [getattr(c, n) for n in names], curve, list(theta))


# --------------------------------------------------------------------------------------
# Data handling
# --------------------------------------------------------------------------------------


def _first_bad(mask: np.ndarray):
    idx = np.argwhere(mask)[0]
    return int(idx[0]) if mask.ndim == 1 else tuple(int(i) for i in idx)


def _as_data(name, x, shape=None, *, allow_scalar=False):
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a real numeric array") from None
    if shape is not None and a.shape != shape and not (allow_scalar and a.ndim == 0):
        what = "a scalar or " if allow_scalar else ""
        raise ValueError(f"{name} must be {what}of the shape of slip {shape}, got {a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        where = "" if a.ndim == 0 else f" at index {_first_bad(bad)}"
        raise ValueError(f"{name} contains a non-finite value ({a[bad].flat[0]}){where}")
    return a


def _samples(slip, mu, force, load, weights, sigma):
    s = _as_data("slip", slip)
    if s.size == 0:
        raise ValueError("slip is empty")
    if mu is not None and (force is not None or load is not None):
        raise ValueError("give either mu or (force, load), not both")
    if mu is None:
        if force is None or load is None:
            raise ValueError("give mu, or both force and load")
        f = _as_data("force", force, s.shape)
        n = _as_data("load", load, s.shape, allow_scalar=True)
        if np.any(n <= 0):
            if n.ndim == 0:
                raise ValueError(f"load must be > 0, got {float(n)}")
            i = _first_bad(n <= 0)
            raise ValueError(f"load must be > 0; load[{i}] = {n[i]}")
        m = f / n
    else:
        m = _as_data("mu", mu, s.shape)
    if weights is None:
        w = np.ones(s.shape)
    else:
        w = _as_data("weights", weights, s.shape)
        if np.any(w < 0):
            i = _first_bad(w < 0)
            raise ValueError(f"weights must be >= 0; weights[{i}] = {w[i]}")
    if sigma is None:
        sigma2 = None
    else:
        sg = _as_data("sigma", sigma, s.shape, allow_scalar=True)
        if np.any(sg <= 0):
            raise ValueError("sigma must be > 0")
        if sg.ndim == 0:
            sigma2 = float(sg) ** 2
        else:
            if weights is not None:
                raise ValueError(
                    "give per-sample noise either as weights or as an array sigma, not both"
                )
            w = 1.0 / sg**2
            sigma2 = 1.0
    return s.ravel(), m.ravel(), w.ravel(), sigma2


# --------------------------------------------------------------------------------------
# Solver
# --------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=64)
def _optax_optimiser(name: str, learning_rate: float):
    # Cached so that the same (name, learning_rate) is the same object, and the compiled
    # solve (keyed on it) is reused.
    return getattr(optax, name)(learning_rate)


def _make_solver(solver, rtol, atol, learning_rate):
    """The optimistix solver, and whether it is an optax minimiser (default tolerances differ)."""
    if isinstance(solver, optx.AbstractLeastSquaresSolver | optx.AbstractMinimiser):
        return solver, False

    def tols(is_optax):
        r = 1e-8 if rtol is None else rtol
        a = 1e-10 if atol is None else atol
        return {"rtol": r, "atol": a}

    if isinstance(solver, optax.GradientTransformation):
        try:
            return optx.OptaxMinimiser(solver, **tols(True)), True
        except ValueError as e:  # optimistix cannot convert some optax closures (schedules)
            raise ValueError(
                f"optimistix.OptaxMinimiser cannot wrap this optax optimiser ({e}); "
                "try a constant learning rate"
            ) from e
    if isinstance(solver, str):
        if solver in LEAST_SQUARES_SOLVERS:
            return LEAST_SQUARES_SOLVERS[solver](**tols(False)), False
        if not solver.startswith("_") and callable(getattr(optax, solver, None)):
            try:
                opt = _optax_optimiser(solver, float(learning_rate))
            except TypeError:
                opt = None
            if isinstance(opt, optax.GradientTransformation):
                return optx.OptaxMinimiser(opt, **tols(True)), True
    raise ValueError(
        f"unknown solver {solver!r}; allowed: {', '.join(LEAST_SQUARES_SOLVERS)}, an optax "
        "optimiser name taking a learning rate (e.g. 'adam', 'sgd'), or an optimistix "
        "solver / optax GradientTransformation instance"
    )


def _weighted_residuals(curve, names, theta, slip, mu, sqrt_w):
    return sqrt_w * (_place(curve, names, theta)(slip) - mu)


@eqx.filter_jit
def _solve(curve, names, kinds, lo, hi, scale, z0, slip, mu, sqrt_w, solver, max_steps):
    """Minimise over the unconstrained ``z``; returns the physical optimum."""
    TRACE_COUNTS["solve"] += 1

    def wres_z(z, args):
        theta = _theta_of(z, kinds, lo, hi, scale)
        return _weighted_residuals(curve, names, theta, slip, mu, sqrt_w)

    sol = optx.least_squares(wres_z, solver, z0, max_steps=max_steps, throw=False)
    theta = _theta_of(sol.value, kinds, lo, hi, scale)
    return theta, sol.result, sol.stats["num_steps"]


@eqx.filter_jit
def _evaluate(curve, names, theta, slip, mu, sqrt_w):
    """Weighted residuals, raw residuals and the Jacobian in the physical parameters."""
    TRACE_COUNTS["evaluate"] += 1
    fn = functools.partial(_weighted_residuals, curve, names, slip=slip, mu=mu, sqrt_w=sqrt_w)
    r_w = fn(theta)
    jac = jax.jacfwd(fn)(theta)
    resid = _place(curve, names, theta)(slip) - mu
    return r_w, resid, jac


def _gauss_newton_step(r_w, jac):
    return -np.linalg.lstsq(jac, r_w, rcond=None)[0]


def _pulled_onto_bounds(names, theta, step, bounds, scale):
    """Parameters that sit at a bound and that a Gauss-Newton step would push beyond it.

    The smooth transforms approach a bound only asymptotically (the solver then spends its
    step budget creeping towards it), so such parameters are detected here and pinned
    exactly at the bound, and the others re-fitted (an active-set step).
    """
    out = {}
    for i, n in enumerate(names):
        lo, hi = bounds[n]
        near = _PIN_RTOL * scale[i]
        if lo is not None and (
            theta[i] <= lo or (theta[i] - lo <= near and theta[i] + step[i] < lo)
        ):
            out[n] = ("lower", lo)
        elif hi is not None and (
            theta[i] >= hi or (hi - theta[i] <= near and theta[i] + step[i] > hi)
        ):
            out[n] = ("upper", hi)
    return out


# --------------------------------------------------------------------------------------
# Uncertainty and identifiability
# --------------------------------------------------------------------------------------


def _uncertainty(names, theta, jac, sigma2):
    p = len(names)
    d = np.where(np.abs(theta) > 1e-12, np.abs(theta), 1.0)
    js = jac * d[None, :]
    # fit_curve ensures at least p samples, so there are p singular values.
    _, sv, vt = np.linalg.svd(js, full_matrices=False)
    eig = sv**2  # eigenvalues of the scaled Fisher information, descending
    lam_max = eig[0]
    if not np.isfinite(lam_max) or lam_max <= 0:
        cond = np.inf
    else:
        cond = np.inf if eig[-1] <= 0 else float(lam_max / eig[-1])
    # Numerically singular directions: treated as exact null directions.
    null = eig <= lam_max * 1e-28 if lam_max > 0 else np.ones(p, bool)
    inv = np.where(null, 0.0, 1.0 / np.where(null, 1.0, eig))
    cov_s = (vt.T * inv) @ vt
    cov = sigma2 * cov_s * np.outer(d, d)
    in_null = (vt[null] ** 2).sum(axis=0) > 1e-8 if null.any() else np.zeros(p, bool)
    cov[in_null, :] = np.nan
    cov[:, in_null] = np.nan
    cov[in_null, in_null] = np.inf
    se = np.sqrt(np.diag(cov))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    np.fill_diagonal(corr, np.where(np.isfinite(se) & (se > 0), 1.0, np.nan))
    # Parameters loading on weak directions of the scaled Fisher information.
    weak = eig < lam_max / _COND_LIMIT if lam_max > 0 else np.ones(p, bool)
    loading = (vt[weak] ** 2).sum(axis=0) if weak.any() else np.zeros(p)
    return cov, se, corr, cond, loading, weak.any()


def _identifiability(names, theta, se, corr, cond, loading, ill):
    p = len(names)
    ok = np.ones(p, bool)
    issues = []
    if ill:
        flagged = [i for i in range(p) if loading[i] > _NULL_LOADING] or [int(np.argmax(loading))]
        for i in flagged:
            ok[i] = False
        issues.append(
            f"the scaled Fisher information is ill-conditioned (cond = {cond:.3g} > "
            f"{_COND_LIMIT:.0e}); its weak direction(s) involve (squared loading) "
            + ", ".join(f"{names[i]} ({loading[i]:.2f})" for i in flagged)
        )
    for i in range(p):
        # (Skipped for parameters already named above, whose standard error may be inf.)
        if ok[i] and abs(theta[i]) > 1e-12 and se[i] / abs(theta[i]) > _REL_SE_LIMIT:
            ok[i] = False
            issues.append(
                f"{names[i]}: relative standard error {se[i] / abs(theta[i]):.3g} > "
                f"{_REL_SE_LIMIT:g}"
            )
    for i in range(p):
        for j in range(i + 1, p):
            if abs(corr[i, j]) > _CORR_LIMIT:
                ok[i] = ok[j] = False
                issues.append(
                    f"{names[i]} and {names[j]} are correlated, rho = {corr[i, j]:.6f} "
                    f"(|rho| > {_CORR_LIMIT})"
                )
    return ok, issues


# --------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------


@float64_entry
def fit_curve(
    curve: AbstractTractionCurve | str,
    slip: ArrayLike,
    mu: ArrayLike | None = None,
    *,
    force: ArrayLike | None = None,
    load: ArrayLike | None = None,
    params: Sequence[str] | None = None,
    init: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float | None, float | None]] | None = None,
    weights: ArrayLike | None = None,
    sigma: ArrayLike | None = None,
    solver: Any = "levenberg_marquardt",
    max_steps: int | None = None,
    rtol: float | None = None,
    atol: float | None = None,
    learning_rate: float = 0.05,
    warn: bool = True,
) -> CurveFit:
    """Fit a traction curve's parameters to slip samples by weighted least squares.

    Arguments:
        curve: the start: a traction curve module (its field values are the initial guess),
            or a registered name (:data:`jaxslip.tires.traction.TRACTION_CURVES`) built with
            ``init``.
        slip: sample slips, dimensionless, any shape.
        mu: adhesion coefficients at ``slip``, same shape. Or give ``force`` (N, same shape)
            and ``load`` (N, > 0, same shape or a scalar): then ``mu = force / load``.
        params: names of the fields to fit (default: every float field of the curve,
            :func:`fittable_parameters`); the others stay at their values.
        init: start values by name: the constructor arguments when ``curve`` is a name, else
            overrides of the module's values.
        bounds: ``{name: (lo, hi)}``, either may be ``None`` (or infinite); open bounds,
            enforced by a smooth bijection, so the start must lie strictly inside.
        weights: per-sample weights ``w_i >= 0`` (relative inverse variances), default 1.
        sigma: known noise standard deviation of ``mu``: a scalar (of unit weight), or per
            sample (then ``weights`` must be omitted; ``w_i = 1 / sigma_i**2``). If omitted the
            noise variance is estimated from the residuals with ``n - p`` degrees of freedom.
            (For force noise ``sigma_F`` the noise of ``mu`` is ``sigma_F / load``.)
        solver: ``"levenberg_marquardt"`` (default), ``"gauss_newton"``, ``"dogleg"``, the name
            of an optax optimiser taking a learning rate (``"adam"``, ``"sgd"``, ...; it
            minimises the same cost), or an optimistix solver / optax ``GradientTransformation``
            instance.
        max_steps: solver step budget per solve; default 256 (optimistix solvers) or 20000
            (optax). A parameter pulled onto a bound is pinned there and the others re-solved
            (see the module docstring), so a fit may take several solves.
        rtol, atol: optimistix's Cauchy termination tolerances on the unconstrained variables
            (of order one) and the cost; default ``1e-8`` / ``1e-10``. A solve that exhausts
            ``max_steps`` at a stationary point (optimistix's trust region rejecting steps at
            rounding level) is reported as successful, with a note. Ignored for a solver
            instance, which carries its own.
        learning_rate: for an optax optimiser given by name.
        warn: issue :class:`IdentifiabilityWarning` / :class:`ParameterAtBoundWarning` (the
            findings are recorded in the result either way).

    Returns:
        A :class:`CurveFit`. The solve does not raise on failure: check ``fit.success`` and
        ``fit.message``.
    """
    curve = _resolve_curve(curve, init)
    names = _resolve_params(curve, params)
    start = {n: float(np.asarray(getattr(curve, n))) for n in names}
    bounds_used = _resolve_bounds(names, bounds, start)
    slip_a, mu_a, w, sigma2_given = _samples(slip, mu, force, load, weights, sigma)
    p = len(names)
    n_eff = int(np.count_nonzero(w > 0))
    if n_eff < p:
        raise ValueError(
            f"{n_eff} samples with positive weight cannot determine {p} parameters "
            f"({', '.join(names)})"
        )
    optx_solver, is_optax = _make_solver(solver, rtol, atol, learning_rate)
    if max_steps is None:
        max_steps = 20000 if is_optax else 256
    if not (isinstance(max_steps, int) and max_steps > 0):
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")

    data = (jnp.asarray(slip_a), jnp.asarray(mu_a), jnp.asarray(np.sqrt(w)))
    theta_start = np.array([start[n] for n in names])
    r_w0 = np.asarray(_evaluate(curve, names, theta_start, *data)[0])
    cost0 = float(0.5 * np.sum(r_w0**2))

    # Solve; then pin any parameter that the data pull onto a bound and re-fit the others.
    pinned: dict[str, tuple[str, float]] = {}
    values = dict(start)
    total_steps = 0
    result = optx.RESULTS.successful
    solver_result = None
    stall_rtol = max(float(getattr(optx_solver, "rtol", _STALL_RTOL)), _STALL_RTOL)
    for _ in range(p + 1):
        free = tuple(n for n in names if n not in pinned)
        if not free:  # every parameter at a bound: nothing left to solve
            result = optx.RESULTS.successful
            break
        solver_result = None
        # Fresh float64 arrays (never Python floats, which filter_jit would treat as static
        # and recompile for).
        base = _place(curve, names, [np.asarray(values[n], np.float64) for n in names])
        kinds, lo, hi, scale, z0 = _transform_spec(free, bounds_used, values)
        theta_free, result, steps = _solve(
            base, free, kinds, lo, hi, scale, z0, *data, optx_solver, max_steps
        )
        total_steps += int(steps)
        values.update({n: float(v) for n, v in zip(free, np.asarray(theta_free), strict=True)})
        theta_free = np.asarray(theta_free)
        r_w, _, jac = (np.asarray(x) for x in _evaluate(base, free, theta_free, *data))
        step = _gauss_newton_step(r_w, jac)
        new = _pulled_onto_bounds(free, theta_free, step, bounds_used, scale)
        stalled = (
            result == optx.RESULTS.nonlinear_max_steps_reached
            and not new
            and np.all(np.abs(step) <= stall_rtol * np.maximum(np.abs(theta_free), scale))
        )
        if stalled:
            # optimistix's trust region can reject steps forever once the cost is flat to
            # rounding (it tests convergence on accepted steps only); the iterate is then
            # stationary: the full Gauss-Newton step is negligible.
            solver_result = result
            result = optx.RESULTS.successful
        if not new:
            break
        pinned.update(new)
        values.update({n: v for n, (_, v) in new.items()})

    theta = np.array([values[n] for n in names], dtype=np.float64)
    r_w, resid, jac = (np.asarray(x) for x in _evaluate(curve, names, theta, *data))
    notes = []
    if solver_result is not None and result == optx.RESULTS.successful:
        notes.append(
            "the solver stalled at rounding level (optimistix: "
            f"{_RESULT_NAMES[int(np.asarray(solver_result._value))]}) at a stationary point "
            "(negligible Gauss-Newton step); accepted as converged"
        )

    dof = n_eff - p
    if sigma2_given is not None:
        sigma2 = sigma2_given
    elif dof > 0:
        sigma2 = float(np.sum(r_w**2) / dof)
    else:
        sigma2 = np.nan
        notes.append("no residual degrees of freedom (n == p): sigma2 and the covariance are NaN")

    cov, se, corr, cond, loading, ill = _uncertainty(names, theta, jac, sigma2)
    ok, issues = _identifiability(names, theta, se, corr, cond, loading, ill)

    at_bound: dict[str, str | None] = {n: pinned[n][0] if n in pinned else None for n in names}
    bound_params = [n for n in names if at_bound[n]]
    bound_note = None
    if bound_params:
        bound_note = (
            "at a bound (the data pull beyond it; their standard errors and correlations are "
            "not meaningful): "
            + ", ".join(f"{n} = {theta[names.index(n)]:.6g} ({at_bound[n]})" for n in bound_params)
        )
        notes.append(bound_note)

    fitted = eqx.tree_at(
        lambda c: [getattr(c, n) for n in names], curve, [np.asarray(t, np.float64) for t in theta]
    )
    try:  # re-run the curve's own validity checks on the fitted values
        type(fitted)(
            **{f.name: getattr(fitted, f.name) for f in dataclasses.fields(fitted) if f.init}
        )
    except (ValueError, TypeError) as e:
        notes.append(f"the fitted values fail {type(fitted).__name__}'s checks ({e}); use bounds")

    fit = CurveFit(
        curve=fitted,
        param_names=names,
        values={n: float(theta[i]) for i, n in enumerate(names)},
        result=result,
        num_steps=total_steps,
        residuals=resid,
        rmse=float(np.sqrt(np.mean(resid[w > 0] ** 2))),
        cost=float(0.5 * np.sum(r_w**2)),
        initial_cost=cost0,
        num_samples=n_eff,
        dof=dof,
        sigma2=float(sigma2),
        jacobian=jac,
        fisher_information=jac.T @ jac,
        covariance=cov,
        standard_errors={n: float(se[i]) for i, n in enumerate(names)},
        correlation=corr,
        condition_number=float(cond),
        identifiable={n: bool(ok[i]) for i, n in enumerate(names)},
        identifiability_issues=tuple(issues),
        at_bound=at_bound,
        notes=tuple(notes),
        bounds=bounds_used,
    )
    if warn and issues:
        bad = [n for n in names if not fit.identifiable[n]]
        warnings.warn(
            f"{type(curve).__name__}: parameter(s) {', '.join(bad)} not identifiable from the "
            "data: " + "; ".join(issues),
            IdentifiabilityWarning,
            stacklevel=3,  # the caller of the float64_entry wrapper
        )
    if warn and bound_params:
        warnings.warn(
            f"{type(curve).__name__}: parameter(s) {bound_note}",
            ParameterAtBoundWarning,
            stacklevel=3,  # the caller of the float64_entry wrapper
        )
    return fit
