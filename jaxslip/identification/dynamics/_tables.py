"""Dynamics fits as data: the start and fitted runs on the data's times, an xarray
Dataset of the fits with units, and one row of key figures per fit (what the
``fit_dynamics`` kind writes)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from jaxslip._precision import float64_mode
from jaxslip.identification.dynamics._problem import DEFAULT_CONFIG
from jaxslip.identification.dynamics._result import METRICS, DynamicsFit
from jaxslip.simulation.integrate import SolverConfig, simulate_batch, stack_models
from jaxslip.vehicles.base import AbstractVehicleModel


def fitted_runs(
    start: AbstractVehicleModel,
    fit: DynamicsFit | None,
    ts: Any,
    y0: Any,
    *,
    config: SolverConfig | None = None,
) -> dict[str, Any]:
    """The start model's and the fitted model's trajectories on the data's times, states
    and outputs, for a figure or a table of a fit against its data.

    Arguments:
        start: the model the fit started from (its start values).
        fit: of :func:`fit_dynamics` on one run (``None``: a fit that raised; only the
            start is solved).
        ts: the run's sample times, s, shape ``(n,)``.
        y0: the initial state, shape ``(num_states,)``.
        config: the solve (default :data:`DEFAULT_CONFIG`).

    Returns:
        ``{"start": {name: (n,) array}, "fit": {name: (n,) array} or None, "ok": bool}``:
        every state and output by name in the model's units; ``ok`` is whether every solve
        succeeded.
    """
    ts = np.asarray(ts, dtype=np.float64)
    models = [start] + ([fit.model] if fit is not None else [])
    stacked = stack_models(models)
    sol = simulate_batch(stacked, np.stack([np.asarray(y0)] * len(models)), t0=float(ts[0]),
                         t1=float(ts[-1]), ts=ts, config=config or DEFAULT_CONFIG)  # fmt: skip
    with float64_mode():
        tg = jnp.asarray(ts)
        outs = eqx.filter_vmap(lambda m, y: m.evaluate_outputs(tg, y))(stacked, sol.ys)
    ys = np.asarray(sol.ys)
    out: dict[str, Any] = {"start": None, "fit": None,
                           "ok": bool(np.all(np.asarray(sol.result_codes()) == 0))}  # fmt: skip
    for i, which in enumerate(("start", "fit")[: len(models)]):
        run = {name: ys[i, :, j] for j, name in enumerate(start.state_names)}
        run.update({k: np.asarray(v)[i] for k, v in outs.items()})
        out[which] = run
    return out


def input_variable(target: str) -> str:
    """The dataset variable of an input signal in :func:`fits_dataset`: ``torques.0`` ->
    ``input_torques_0``."""
    return "input_" + target.replace(".", "_")


def fits_dataset(
    starts: Sequence[AbstractVehicleModel],
    fits: Sequence[DynamicsFit | None],
    ts: Any,
    data: Mapping[str, Any],
    y0s: Sequence[Any],
    *,
    inputs: Mapping[str, Any] | None = None,
    input_columns: Mapping[str, str] | None = None,
    runs: Sequence[Mapping[str, Any]] | None = None,
    config: SolverConfig | None = None,
) -> Any:
    """Fits of one run (one per start, e.g. a sweep over start values) as an xarray
    Dataset, with units as attributes.

    Arguments:
        starts: each fit's start model (one structure: the same vehicle and states).
        fits: of :func:`fit_dynamics`, one per start (``None``: a fit that raised).
        ts: the run's sample times, s, shape ``(n,)``.
        data: ``{channel: (n,) array}``, the measured channels.
        y0s: each fit's initial state, shape ``(num_states,)``.
        inputs: ``{target: (n,) array}``: the input signals' samples (``torques.0``, N m).
        input_columns: ``{target: column}``: the data column each input was read from,
            named in its variable's ``long_name``.
        runs: :func:`fitted_runs` of each fit, if computed already (else solved here).
        config: the solve of the trajectories (default :data:`DEFAULT_CONFIG`).

    Returns:
        Dims ``(member, time)``: ``data_CHANNEL`` (time only), ``start_NAME`` and ``NAME``
        (the start model's and the fitted model's trajectories, every state and output),
        ``input_TARGET``, a ``status`` per member (0: the fit succeeded), and per fitted
        scalar parameter ``value_PATH`` and ``standard_error_PATH`` (member; the path's
        dots as underscores, the path in the ``path`` attribute).
    """
    import xarray as xr

    ts = np.asarray(ts, dtype=np.float64)
    n, nt = len(starts), ts.shape[0]
    if runs is None:
        runs = [
            fitted_runs(s, f, ts, y, config=config)
            for s, f, y in zip(starts, fits, y0s, strict=True)
        ]
    units = starts[0].trajectory_units()
    data_vars: dict[str, Any] = {}
    for c, v in data.items():
        data_vars[f"data_{c}"] = (("time",), np.asarray(v), {"units": units.get(c, "")})
    for target, values in (inputs or {}).items():
        column = (input_columns or {}).get(target)
        attrs = {"long_name": f"input {target}" + (f" (data column {column})" if column else "")}
        data_vars[input_variable(target)] = (("time",), np.asarray(values), attrs)
    for which in ("start", "fit"):
        for name in units:
            arr = np.full((n, nt), np.nan)
            for k, r in enumerate(runs):
                if r[which] is not None:
                    arr[k] = r[which][name]
            key = name if which == "fit" else f"start_{name}"
            data_vars[key] = (("member", "time"), arr, {"units": units[name]})
    data_vars["status"] = (
        ("member",),
        np.asarray([0 if f is not None and f.success else 1 for f in fits], np.int16),
        {"long_name": "0 = the fit succeeded"},
    )
    for f in fits:
        for p in [] if f is None else f.param_names:
            key = p.replace(".", "_")
            if np.ndim(f.values[p]) or f"value_{key}" in data_vars:
                continue
            vals = [np.nan if g is None else float(g.values[p]) for g in fits]
            ses = [np.nan if g is None else float(g.standard_errors[p]) for g in fits]
            attrs = {"long_name": f"fitted {p}", "path": p}
            data_vars[f"value_{key}"] = (("member",), np.asarray(vals), attrs)
            attrs = {"long_name": f"standard error of {p} (Gauss-Newton)", "path": p}
            data_vars[f"standard_error_{key}"] = (("member",), np.asarray(ses), attrs)
    coords = {"member": ("member", np.arange(n)), "time": ("time", ts, {"units": "s"})}
    return xr.Dataset(data_vars, coords=coords)


def metric_table(
    fits: Sequence[DynamicsFit | None], channels: Sequence[str]
) -> tuple[list[dict[str, float | None]], dict[str, str]]:
    """The key figures of several fits of one run (the members of a sweep), one row per fit.

    Arguments:
        fits: the fits, ``None`` for one that raised.
        channels: the data channels fitted, in the order of their ``rmse_CHANNEL``
            figures.

    Returns:
        ``(rows, definitions)``: per fit :meth:`DynamicsFit.metrics` (a fit that raised:
        every name defined so far, ``None``); the definitions are :data:`METRICS`,
        ``rmse_CHANNEL`` per channel and ``PATH``, ``PATH_se`` per fitted scalar parameter.
    """
    defs = dict(METRICS)
    for c in channels:
        defs[f"rmse_{c}"] = f"rms of fitted run - data for channel {c} (channel units)"
    rows: list[dict[str, float | None]] = []
    for fit in fits:
        if fit is None:
            rows.append(dict.fromkeys(defs))
            continue
        rows.append(dict(fit.metrics(channels)))
        for p in fit.param_names:
            if np.ndim(fit.values[p]) == 0:
                defs[p] = f"fitted {p}"
                defs[f"{p}_se"] = f"standard error of {p} (Gauss-Newton)"
    return rows, defs
