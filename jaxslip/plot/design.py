"""Figures of a :class:`~jaxslip.design.DesignResult`: the designed torque beside the
reference run, each candidate's predicted channels under it, and the optimisation."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

from jaxslip.design import DesignResult, InputLimits, chirp_input
from jaxslip.plot._style import label

__all__ = ["history", "predicted", "torque"]


def torque(result: DesignResult, limits: InputLimits, *, title: str | None = None) -> Figure:
    """The designed inputs (knots marked) beside the reference chirps (as the design
    compared them: scaled into the state limits), with the amplitude limits: one panel per
    input (the robot's three wheels; the wheel's torque and its normal load change)."""
    m = limits.n_inputs
    fig = Figure(figsize=(9.0, 3.6 if m == 1 else 2.4 * m), layout="constrained")
    axes = np.atleast_1d(fig.subplots(m, 1, sharex=True, squeeze=False)[:, 0])
    ref = chirp_input(limits) if result.reference_knots is None else result.reference_knots
    ref = np.asarray(ref).reshape(m, limits.n_knots)
    knots = np.asarray(result.knots).reshape(m, limits.n_knots)
    names = [n for n in result.input_columns(limits) if n != "t"]
    for i, ax in enumerate(axes):
        ax.plot(result.knot_times, ref[i], color="0.6", lw=1.0, label="reference chirp")
        ax.plot(result.knot_times, knots[i], "o-", color="C0", ms=3, lw=1.6, label="designed")
        for s in (-1, 1):
            ax.axhline(s * limits.torque_maxes()[i], color="C3", ls=":", lw=0.8)
        ax.set_ylabel(label(*_quantity(names[i])))
    axes[0].set_title(title or f"designed input ({result.criterion})")
    axes[-1].set_xlabel(label("time t", "s"))
    axes[0].legend(fontsize=8)
    return fig


def _quantity(column: str) -> tuple[str, str]:
    if column == "load_change":
        return "normal load change", "N"
    if column.startswith("tau"):
        return f"wheel {column[3:]} torque", "N m"
    return "axle torque", "N m"


def predicted(
    result: DesignResult,
    sigma: Mapping[str, float],
    *,
    units: Mapping[str, str] | None = None,
    title: str | None = None,
) -> Figure:
    """Per measured channel, each candidate's prediction under the designed run, and below
    it their differences from the first candidate in units of the noise."""
    units = {"v": "m/s", "thetadot": "rad/s", **dict(units or {})}
    chans = list(sigma)
    fig = Figure(figsize=(10.0, 2.6 * 2 * len(chans)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(2 * len(chans), 1, sharex=True, squeeze=False))[:, 0]
    names = list(result.predicted)
    first = result.predicted[names[0]]
    for i, c in enumerate(chans):
        ax, ax_d = axes[2 * i], axes[2 * i + 1]
        for k, n in enumerate(names):
            p = result.predicted[n]
            ax.plot(p["t"], p[c], color=f"C{k % 10}", lw=1.2, label=n)
            if k:
                ax_d.plot(p["t"], (p[c] - first[c]) / sigma[c], color=f"C{k % 10}", lw=1.0,
                          label=f"{n} - {names[0]}")  # fmt: skip
        ax.set_ylabel(label(c, units.get(c)))
        ax_d.set_ylabel(f"difference in {c} (noise sd)")
        ax_d.axhline(0.0, color="0.5", lw=0.6)
        ax.legend(fontsize=7)
        ax_d.legend(fontsize=7)
    axes[-1].set_xlabel(label("time t", "s"))
    if title:
        fig.suptitle(title)
    return fig


def history(result: DesignResult, *, title: str | None = None) -> Figure:
    """The best criterion over the starts at each step, beside the reference run's."""
    fig = Figure(figsize=(6.5, 4.0), layout="constrained")
    ax = fig.subplots()
    ax.plot(np.arange(len(result.history)), result.history, "o-", ms=3, label="design (best start)")
    if np.isfinite(result.reference_value):
        ax.axhline(result.reference_value, color="k", ls="--", label="reference chirp")
    what = {"discriminate": "log smallest refit chi-square", "d_optimal": "log det Fisher",
            "e_optimal": "log smallest Fisher eigenvalue"}[result.criterion]  # fmt: skip
    ax.set(xlabel="Adam step", ylabel=f"{what} (1)", title=title or "optimisation")
    ax.legend(fontsize=8)
    return fig
