"""Figures of a :class:`~jaxslip.SweepResult`: a metric over the grid."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

from jaxslip.plot._style import label
from jaxslip.simulation.sweeps import Grid, SweepResult

__all__ = ["heatmap"]


def heatmap(
    result: SweepResult,
    metric: str,
    *,
    units: Mapping[str, str] | None = None,
    log: bool = False,
    annotate: bool | None = None,
    title: str | None = None,
) -> Figure:
    """A metric over a sweep's grid: a heat map over two axes (the first on x), a line
    over one. Failed or unfinished members are blank (NaN) and, on a heat map, marked
    with a red cross.

    Arguments:
        result: a finished (or partly finished) sweep over a :class:`~jaxslip.Grid`.
        metric: the metric's name (a variable of ``result.dataset``).
        units: quantity -> unit, for the axes and the metric (default: each variable's
            ``units`` attribute, else none).
        log: a logarithmic colour scale (the metric's positive values).
        annotate: each cell's value written in it (default: for grids of 64 cells or
            fewer).
        title: the axes' title.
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
    b = np.asarray(result.grid.axes[names[1]])
    a = np.asarray(a)
    norm = None
    if log:
        from matplotlib.colors import LogNorm

        pos = z[np.isfinite(z) & (z > 0)]
        norm = (
            LogNorm(vmin=pos.min(), vmax=max(pos.max(), pos.min() * 1.0001)) if pos.size else None
        )
        z = np.where(np.isfinite(z) & (z > 0), z, np.nan)
    mesh = ax.pcolormesh(a, b, z.T, shading="nearest", norm=norm, cmap="viridis")
    cbar = label(metric, unit(metric)) + (" (log scale)" if log else "")
    fig.colorbar(mesh, ax=ax, label=cbar)
    if annotate or (annotate is None and z.size <= 64):
        from matplotlib import patheffects

        outline = [patheffects.withStroke(linewidth=1.5, foreground="k")]
        for i, j in np.ndindex(z.shape):
            if np.isfinite(z[i, j]):
                ax.text(a[i], b[j], f"{z[i, j]:.3g}", ha="center", va="center", fontsize=7,
                        color="w", path_effects=outline)  # fmt: skip
    ia, ib = np.nonzero(~ok.reshape(shape))
    if ia.size:
        ax.plot(a[ia], b[ib], "x", color="red", ms=7, mew=1.8, label=f"failed ({ia.size})")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel(label(names[0], unit(names[0])))
    ax.set_ylabel(label(names[1], unit(names[1])))
    if title:
        ax.set_title(title)
    return fig
