"""What the least-squares fits of :mod:`jaxslip.identification.curves` and
:mod:`jaxslip.identification.dynamics` share: the smooth bijections from unconstrained
unknowns to bounded parameters, the Gauss-Newton covariance with its identifiability
checks, and JSON-ready statistics. A private module below both; it imports nothing of
jaxslip but its private helpers."""

from __future__ import annotations

import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxslip._fields import json_ready as _plain

# Identifiability thresholds (see :mod:`jaxslip.identification.curves`).
_COND_LIMIT = 1e8
_REL_SE_LIMIT = 1.0
_CORR_LIMIT = 0.999
# Squared loading of a parameter on the weak eigen-directions above which it is named.
_NULL_LOADING = 0.1

# Bound kinds (static in the compiled solve).
_LOG, _FREE, _LOWER, _UPPER, _BOTH = "log", "free", "lower", "upper", "both"


# --------------------------------------------------------------------------------------
# Bounds and transforms
# --------------------------------------------------------------------------------------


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
