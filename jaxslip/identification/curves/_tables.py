"""Curve fits as data: one row of key figures per fit and an xarray Dataset of the fits
with their samples (what the ``fit_curve`` kind writes)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from jaxtyping import ArrayLike

from jaxslip.identification.curves._result import METRICS, CurveFit


def metric_table(
    fits: Sequence[CurveFit | None],
) -> tuple[list[dict[str, float | None]], dict[str, str]]:
    """The key figures of several fits (the members of a sweep), one row per fit.

    Arguments:
        fits: the fits, ``None`` for one that raised.

    Returns:
        ``(rows, definitions)``: per fit :meth:`CurveFit.metrics` (a fit that raised: every
        name defined so far, ``None``); the definitions are :data:`METRICS` and, per
        fitted parameter ``NAME``, ``NAME`` and ``NAME_se``.
    """
    defs = dict(METRICS)
    rows: list[dict[str, float | None]] = []
    for fit in fits:
        if fit is None:
            rows.append(dict.fromkeys(defs))
            continue
        rows.append(dict(fit.metrics()))
        for p in fit.param_names:
            defs[p] = f"fitted {p}"
            defs[f"{p}_se"] = f"standard error of {p} (Gauss-Newton)"
    return rows, defs


def fits_dataset(
    fits: Sequence[CurveFit | None],
    slip: ArrayLike,
    mu: ArrayLike | None = None,
    *,
    force: ArrayLike | None = None,
    load: ArrayLike | None = None,
    params: Sequence[str] | None = None,
) -> Any:
    """Fits of one set of samples (one per start or setting, e.g. a sweep) as an xarray
    Dataset, with units as attributes.

    Arguments:
        fits: of :func:`~jaxslip.identification.curves.fit_curve`, ``None`` for one that
            raised.
        slip: the samples' slips, dimensionless, shape ``(n,)`` (or any shape, flattened
            as the fit flattens it).
        mu: their adhesion coefficients, dimensionless, the shape of ``slip``; or give
            ``force`` (N, the shape of ``slip``) and ``load`` (N, that shape or a scalar):
            ``mu = force / load``.
        params: the parameters of the ``param`` axis, in order (default: every fitted one,
            in the order the fits name them).

    Returns:
        Dims ``(member, sample, param)``: ``slip``, ``mu`` (and ``force``, ``load``) per
        sample, ``mu_fit`` (the fitted curve at the samples) and ``residual``
        (``mu_fit - mu``) per member and sample, ``value`` and ``standard_error`` per member
        and parameter (NaN where a member did not fit it), and a ``status`` per member (0:
        the fit succeeded).
    """
    import xarray as xr

    slip_a = np.ravel(np.asarray(slip, np.float64))
    if mu is None:
        if force is None or load is None:
            raise ValueError("give mu, or both force and load")
        force_a = np.ravel(np.asarray(force, np.float64))
        load_a = np.ravel(np.broadcast_to(np.asarray(load, np.float64), np.shape(force)))
        mu_a = force_a / load_a
    else:
        mu_a = np.ravel(np.asarray(mu, np.float64))
    if params is None:
        params = [p for f in fits if f is not None for p in f.param_names]
    params = list(dict.fromkeys(params))
    n, ns = len(fits), mu_a.shape[0]
    mu_fit = np.full((n, ns), np.nan)
    value = np.full((n, len(params)), np.nan)
    se = np.full((n, len(params)), np.nan)
    for k, fit in enumerate(fits):
        if fit is None:
            continue
        mu_fit[k] = mu_a + fit.residuals
        for p in fit.param_names:
            j = params.index(p)
            value[k, j], se[k, j] = fit.values[p], fit.standard_errors[p]
    status = [0 if f is not None and f.success else 1 for f in fits]
    data_vars: dict[str, Any] = {
        "slip": (("sample",), slip_a, {"units": "1"}),
        "mu": (("sample",), mu_a, {"units": "1", "long_name": "measured mu"}),
        "mu_fit": (("member", "sample"), mu_fit, {"units": "1"}),
        "residual": (("member", "sample"), mu_fit - mu_a[None], {"units": "1"}),
        "value": (("member", "param"), value, {"long_name": "fitted value (NaN: not fitted)"}),
        "standard_error": (("member", "param"), se, {}),
        "status": (
            ("member",),
            np.asarray(status, np.int16),
            {"long_name": "0 = the fit succeeded"},
        ),
    }
    if mu is None:
        data_vars["force"] = (("sample",), force_a, {"units": "N"})
        data_vars["load"] = (("sample",), load_a, {"units": "N"})
    coords = {
        "member": ("member", np.arange(n)),
        "sample": ("sample", np.arange(ns)),
        "param": ("param", np.asarray(params)),
    }
    return xr.Dataset(data_vars, coords=coords)
