"""Figures of the backhoe loader's rides: dynamic wheel pressures and speed against time
(the loader paper's Fig. 5-7), lift-off and speed loss against speed, and a parametric
optimisation's history and its rides before and after.

The ride figures take a :class:`~jaxslip.identification.loader_opt.RideBatch` (one row per
ride in ``batch.index``), the save times and the rides' outputs (``p1..p4`` the normalised
dynamic pressures ``N / N_static``, ``forward_speed`` m/s: the loader's outputs along each
ride, e.g. from :meth:`jaxslip.Solution.to_xarray`), shape ``(rides, n)`` each;
:func:`ride_pressures` and :func:`ride_speed` draw the same from the rides' dataset
(:meth:`~jaxslip.identification.loader_opt.RideBatch.to_xarray`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from jaxtyping import ArrayLike
from matplotlib.figure import Figure

from jaxslip.identification.loader_opt import LoaderOptResult, RideBatch
from jaxslip.plot._style import label

if TYPE_CHECKING:
    import xarray as xr

__all__ = [
    "before_after",
    "history",
    "pressures",
    "ride_pressures",
    "ride_speed",
    "speed",
    "speed_sweep",
]


def pressures(
    batch: RideBatch,
    ts: ArrayLike,
    outputs: Mapping[str, ArrayLike],
    keys: Sequence[str],
    *,
    realisation: int,
    title: str | None = None,
) -> Figure:
    """The normalised dynamic pressures ``keys`` (``["p2", "p4"]``: the rear wheels,
    Fig. 5) against time, one panel each, for the rides on road ``realisation``: thick
    black with a bucket load, thin blue without. Zero (red) is lift-off."""
    t = np.asarray(ts)
    fig = Figure(figsize=(10, 6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(keys), 1, sharex=True))
    for ax, key in zip(axes, keys, strict=True):
        for i in batch.members(realisation=realisation):
            r = batch.index[i]
            heavy = r["payload_kg"] > 0
            ax.plot(t, np.asarray(outputs[key])[i], lw=1.8 if heavy else 0.8,
                    color="k" if heavy else "C0",
                    label=f"{r['speed_kmh']:g} km/h, bucket {r['payload_kg']:g} kg")  # fmt: skip
        _pressure_axes(ax, key)
    return _finish(fig, axes, title)


def speed(
    batch: RideBatch,
    ts: ArrayLike,
    forward_speed: ArrayLike,
    smooth_mean_speed: Sequence[float],
    *,
    realisation: int,
    title: str | None = None,
) -> Figure:
    """Forward speed over the mean speed of the same ride on the smooth road (Fig. 7).

    Arguments:
        forward_speed: m/s, shape ``(rides, n)``.
        smooth_mean_speed: per ride of the batch, its mean speed, m/s (read for the
            smooth-road twins, ``realisation == -1``).
    """
    t = np.asarray(ts)
    fig = Figure(figsize=(10, 4), layout="constrained")
    ax = fig.subplots()
    for i in batch.members(realisation=realisation):
        r = batch.index[i]
        twin = batch.members(speed_kmh=r["speed_kmh"], payload_kg=r["payload_kg"], realisation=-1)
        heavy = r["payload_kg"] > 0
        ax.plot(t, np.asarray(forward_speed)[i] / smooth_mean_speed[twin[0]],
                lw=1.8 if heavy else 0.8, color="k" if heavy else "C0",
                label=f"bucket {r['payload_kg']:g} kg")  # fmt: skip
    ax.set(xlabel=label("time", "s"), ylabel=label("v / v_smooth", "1"),
           title=title or "speed over smooth-road speed")  # fmt: skip
    ax.legend(fontsize=8)
    return fig


def ride_pressures(
    ds: xr.Dataset,
    batch: RideBatch,
    keys: Sequence[str],
    *,
    realisation: int,
    title: str | None = None,
) -> Figure:
    """:func:`pressures` of the rides' dataset (``RideBatch.to_xarray`` with the outputs of
    :func:`~jaxslip.identification.loader_opt.ride_metrics`: ``time``, s, and the
    normalised pressures ``keys``, dims ``(ride, time)``); ``["p2", "p4"]`` is Fig. 5 (the
    rear wheels), ``["p1", "p3"]`` Fig. 6 (the front wheels)."""
    outputs = {k: ds[k].values for k in keys}
    return pressures(batch, ds["time"].values, outputs, keys, realisation=realisation,
                     title=title)  # fmt: skip


def ride_speed(
    ds: xr.Dataset,
    batch: RideBatch,
    rows: Sequence[Mapping[str, Any]],
    *,
    realisation: int,
    title: str | None = None,
) -> Figure:
    """:func:`speed` (Fig. 7) of the rides' dataset (its ``time``, s, and
    ``forward_speed``, m/s, dims ``(ride, time)``), each ride over its smooth-road twin's
    mean speed (``mean_speed_kmh`` of the :func:`~jaxslip.identification.loader_opt.ride_metrics`
    ``rows``, km/h)."""
    means = [r["mean_speed_kmh"] / 3.6 for r in rows]
    return speed(batch, ds["time"].values, ds["forward_speed"].values, means,
                 realisation=realisation, title=title)  # fmt: skip


def speed_sweep(
    table: Sequence[Mapping[str, Any]],
    quantity: str,
    *,
    paper_liftoff_kmh: float | None = 24.0,
    title: str | None = None,
) -> Figure:
    """Lift-off (``quantity="liftoff"``: the time fraction with a rear or a front wheel off
    the ground) or speed loss (``"speed_loss"``, %, against the smooth road) against the
    target speed, one line per bucket load.

    Arguments:
        table: one row per (speed, load): ``speed_kmh``, ``payload_kg`` and
            ``liftoff_rear``, ``liftoff_front``, ``speed_loss_pct``.
        paper_liftoff_kmh: the lift-off speed the loader paper reports, marked.
    """
    if quantity not in ("liftoff", "speed_loss"):
        raise ValueError(f"quantity must be 'liftoff' or 'speed_loss', got {quantity!r}")
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.subplots()
    for p in sorted({r["payload_kg"] for r in table}):
        rr = [r for r in table if r["payload_kg"] == p]
        v = [r["speed_kmh"] for r in rr]
        ls = "-" if p > 0 else "--"
        if quantity == "liftoff":
            ax.plot(v, [r["liftoff_rear"] for r in rr], "o" + ls, color="C3",
                    label=f"rear, {p:g} kg")  # fmt: skip
            ax.plot(v, [r["liftoff_front"] for r in rr], "s" + ls, color="C0",
                    label=f"front, {p:g} kg")  # fmt: skip
        else:
            ax.plot(v, [r["speed_loss_pct"] for r in rr], "o" + ls, color="k", label=f"{p:g} kg")
    if quantity == "liftoff":
        if paper_liftoff_kmh is not None:
            ax.axvline(paper_liftoff_kmh, color="0.5", lw=0.8,
                       label=f"paper: {paper_liftoff_kmh:g} km/h")  # fmt: skip
        ax.set(ylabel=label("time fraction with a wheel off the ground", "1"))
    else:
        ax.set(ylabel=label("speed loss against the smooth road", "%"))
    ax.set(xlabel=label("target speed", "km/h"), title=title)
    ax.legend(fontsize=8)
    return fig


def history(
    result: LoaderOptResult, bounds: Mapping[str, tuple[float, float]], *, title: str | None = None
) -> Figure:
    """The objective at each evaluation, and each parameter scaled to its box
    ``(p - lower) / (upper - lower)``."""
    fig = Figure(figsize=(10, 4), layout="constrained")
    a, b = fig.subplots(1, 2)
    a.plot(result.history["loss"], "o-k")
    a.set(xlabel="evaluation", ylabel="objective (1)", title="objective")
    for n, v in result.history["params"].items():
        lo, hi = bounds[n]
        b.plot((np.asarray(v) - lo) / (hi - lo), "o-", label=n)
    b.set(xlabel="evaluation", ylabel=label("(p - lower) / (upper - lower)", "1"),
          title="parameters")  # fmt: skip
    b.legend(fontsize=8)
    fig.suptitle(title or f"status {result.status}, objective {result.initial_loss:.4g} -> "
                 f"{result.loss:.4g}")  # fmt: skip
    return fig


def before_after(
    ts: ArrayLike,
    before: Mapping[str, ArrayLike],
    after: Mapping[str, ArrayLike],
    keys: Sequence[str] = ("p2", "p1"),
    *,
    title: str | None = None,
) -> Figure:
    """One ride's normalised dynamic pressures ``keys`` before and after an optimisation,
    ``(n,)`` each, one panel per key."""
    t = np.asarray(ts)
    fig = Figure(figsize=(10, 6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(keys), 1, sharex=True))
    for ax, key in zip(axes, keys, strict=True):
        ax.plot(t, np.asarray(before[key]), lw=0.8, label="before")
        ax.plot(t, np.asarray(after[key]), lw=1.4, label="after")
        _pressure_axes(ax, key)
    return _finish(fig, axes, title)


def _pressure_axes(ax, key: str) -> None:
    """A pressure panel's lift-off line (zero, red), label and legend."""
    ax.axhline(0.0, color="r", lw=0.6)
    ax.set_ylabel(label(f"{key} = N / N_static", "1"))
    ax.legend(fontsize=8)


def _finish(fig: Figure, axes, title: str | None) -> Figure:
    axes[-1].set_xlabel(label("time", "s"))
    if title:
        fig.suptitle(title)
    return fig
