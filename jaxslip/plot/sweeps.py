"""Figures of a :class:`~jaxslip.SweepResult`: a metric over the grid."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

from jaxslip.plot._style import label
from jaxslip.simulation.sweeps import Grid, SweepResult

__all__ = ["heatmap"]


def heatmap(result: SweepResult, metric: str, *, units: Mapping[str, str] | None = None) -> Figure:
    """A metric over a sweep's grid: a heat map over two axes (the first on x), a line
    over one. Failed or unfinished members are blank (NaN).

    Arguments:
        result: a finished (or partly finished) sweep over a :class:`~jaxslip.Grid`.
        metric: the metric's name (a variable of ``result.dataset``).
        units: quantity -> unit, for the axes and the metric (default: each variable's
            ``units`` attribute, else none).
    """
    if not isinstance(result.grid, Grid):
        raise ValueError("heatmap draws a sweep over a Grid (a MemberList has no grid shape)")
    ds = result.dataset
    if metric not in ds:
        skip = {"status", "done", "error"}
        allowed = ", ".join(n for n in ds.data_vars if ds[n].dims == ("member",) and n not in skip)
        raise ValueError(f"no metric {metric!r} in the sweep; allowed: {allowed}")
    names, shape = result.grid.names, result.grid.shape
    if len(names) > 2:
        raise ValueError(f"heatmap draws a sweep over one or two axes, got {len(names)}")
    units = dict(units or {})

    def unit(n):
        return units.get(n, ds[n].attrs.get("units") if n in ds.variables else None)

    ok = ds["status"].values == 0
    z = np.where(ok, ds[metric].values.astype(np.float64), np.nan).reshape(shape)
    fig = Figure(figsize=(5.2, 4.0), layout="constrained")
    ax = fig.subplots()
    a = result.grid.axes[names[0]]
    if len(names) == 1:
        ax.plot(a, z, "o-", ms=3)
        ax.set_xlabel(label(names[0], unit(names[0])))
        ax.set_ylabel(label(metric, unit(metric)))
        return fig
    b = result.grid.axes[names[1]]
    mesh = ax.pcolormesh(a, b, z.T, shading="nearest")
    fig.colorbar(mesh, ax=ax, label=label(metric, unit(metric)))
    ax.set_xlabel(label(names[0], unit(names[0])))
    ax.set_ylabel(label(names[1], unit(names[1])))
    return fig
