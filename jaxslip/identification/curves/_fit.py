"""The traction-curve fit itself: :func:`fit_curve` and its parameter, data and solver
handling (see :mod:`jaxslip.identification.curves` for the method)."""

from __future__ import annotations

import collections
import dataclasses
import functools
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

from jaxslip._precision import float64_entry
from jaxslip.identification._least_squares import (
    _identifiability,
    _resolve_bounds,
    _theta_of,
    _transform_spec,
    _uncertainty,
)
from jaxslip.identification.curves._result import (
    _RESULT_NAMES,
    CurveFit,
    IdentifiabilityWarning,
    ParameterAtBoundWarning,
)
from jaxslip.tires.traction import TRACTION_CURVES, AbstractTractionCurve

LEAST_SQUARES_SOLVERS = {
    "levenberg_marquardt": optx.LevenbergMarquardt,
    "gauss_newton": optx.GaussNewton,
    "dogleg": optx.Dogleg,
}
"""optimistix least-squares solvers accepted by name in :func:`fit_curve`."""

TRACE_COUNTS: collections.Counter[str] = collections.Counter()
"""How often the compiled solve / evaluation have been traced (a test hook for recompilation)."""

# A parameter within this fraction of its transform scale of a bound, that a Gauss-Newton
# step would carry beyond it, is pinned at the bound.
_PIN_RTOL = 1e-3
# A Gauss-Newton step below this fraction (or the solver's rtol, if larger) of a parameter's
# magnitude (or transform scale) counts as stationary.
_STALL_RTOL = 1e-9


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
            (see :mod:`jaxslip.identification.curves`), so a fit may take several solves.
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
