"""Figures of a :class:`~jaxslip.Solution`: the states and outputs against time."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from jaxslip.plot._style import label
from jaxslip.simulation.integrate import Solution
from jaxslip.vehicles.base import AbstractVehicleModel

__all__ = ["states"]


def states(
    solution: Solution,
    model: AbstractVehicleModel | None = None,
    *,
    names: Sequence[str] | None = None,
    member_labels: Sequence[str] | None = None,
) -> Figure:
    """Each state (and, given the model, each output) against time, one panel per
    quantity and one line per member of a batch.

    Arguments:
        solution: from :func:`jaxslip.simulate` or :func:`jaxslip.simulate_batch` (one
            batch axis at most).
        model: the model solved, for units and outputs (see :meth:`Solution.to_xarray`).
        names: the quantities to draw (default: every state, then every output).
        member_labels: a legend label per member (default ``member 0``, ...).
    """
    ds = solution.to_xarray(model)
    if ds["status"].ndim > 1:
        raise ValueError("states draws a solution with at most one batch axis")
    skip = {"status", "num_steps"}
    names = [n for n in ds.data_vars if n not in skip] if names is None else list(names)
    unknown = [n for n in names if n not in ds.data_vars or n in skip]
    if unknown:
        allowed = ", ".join(n for n in ds.data_vars if n not in skip)
        raise ValueError(f"no quantity {unknown} in the solution; allowed: {allowed}")
    cols = min(len(names), 3)
    rows = -(-len(names) // cols)
    fig = Figure(figsize=(3.6 * cols, 2.5 * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    t = ds["time"].values
    for ax, name in zip(axes, names, strict=False):
        v = ds[name].values.reshape(-1, t.size)
        for k, row in enumerate(v):
            lab = member_labels[k] if member_labels else f"member {k}" if len(v) > 1 else None
            ax.plot(t, row, lw=1.0, label=lab)
        ax.set_ylabel(label(name, ds[name].attrs.get("units")), fontsize=8)
        ax.set_xlabel(label("t", "s"), fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes[len(names) :]:
        ax.set_axis_off()
    if ds["status"].size > 1 or member_labels:
        axes[0].legend(fontsize=7)
    return fig
