"""Figures of the closed-loop omni robot: positions against time, paths in the plane, and
the error dynamics of eq. (17)-(22) of Balakrishna & Ghosal.

Each takes an ``xarray.Dataset`` of runs with dims ``(member, time)`` (``(time,)`` for one
run): :meth:`jaxslip.Solution.to_xarray` of a :class:`~jaxslip.ClosedLoop` (the states
``X``, ``Y`` and the outputs ``x_ref``, ``y_ref``, ``tracking_error``, ``radial_error``),
merged for :func:`error_dynamics` with
:func:`jaxslip.control.analysis.error_dynamics_dataset`. A member whose ``status`` is not
0 is labelled as failed.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from jaxslip.plot._style import label

__all__ = ["error_dynamics", "paths", "xy_time"]

MAX_LEGEND = 12
"""Members named in a legend, at most (more: colours only)."""


def xy_time(
    ds: Any, *, member_labels: Sequence[str] | None = None, title: str | None = None
) -> Figure:
    """``x(t)`` and ``y(t)`` beside the reference (dashed), and the tracking error (the
    radial error for a circle), one colour per member."""
    ds, labels, colors = _members(ds, member_labels)
    t = ds["time"].values
    n = ds.sizes["member"]
    fig = Figure(figsize=(9.0, 8.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for ax, var, ref, name in ((axes[0], "X", "x_ref", "x"), (axes[1], "Y", "y_ref", "y")):
        refs = ds[ref].values
        shared = _same_rows(refs)
        for k in range(n):
            ax.plot(t, ds[var].values[k], color=colors[k], lw=1.6,
                    label=labels[k] if n <= MAX_LEGEND else None)  # fmt: skip
            if not shared:
                ax.plot(t, refs[k], color=colors[k], lw=1.0, ls="--")
        if shared:
            ax.plot(t, refs[0], color="k", lw=1.2, ls="--", label="reference", zorder=3)
        _min_span(ax, np.concatenate([ds[var].values.ravel(), refs.ravel()]), 1e-3)
        ax.set_ylabel(label(name, "m"))
        ax.grid(alpha=0.3)
    axes[0].set_title(r"(a) $x(t)$: robot (solid), reference (dashed)")
    axes[1].set_title(r"(b) $y(t)$: robot (solid), reference (dashed)")
    radial = "radial_error" in ds
    err = ds["radial_error" if radial else "tracking_error"].values
    what = "radial error |R_d - |(x, y) - c||" if radial else "tracking error"
    for k in range(n):
        axes[2].plot(t, err[k], color=colors[k], lw=1.4)
    axes[2].set(xlabel=label("time t", "s"), ylabel=label(what, "m"), title=f"(c) {what}")
    axes[2].grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title)
    return fig


def paths(
    ds: Any, *, member_labels: Sequence[str] | None = None, title: str | None = None
) -> Figure:
    """The paths ``(x, y)`` of the members beside the reference path (dashed); each path's
    start is a dot, its end a square, and thin grey lines join the robot to its reference
    point at ten equally spaced times (the tracking error, also along the path). The axes
    are to scale unless the paths are nearly straight (one extent under 5 % of the other),
    where equal scales would leave the figure empty: then the title says so."""
    ds, labels, colors = _members(ds, member_labels)
    n = ds.sizes["member"]
    fig = Figure(figsize=(8.0, 7.5), layout="constrained")
    ax = fig.subplots()
    xr_, yr_ = ds["x_ref"].values, ds["y_ref"].values
    shared = _same_rows(xr_) and _same_rows(yr_)
    if shared:
        ax.plot(xr_[0], yr_[0], color="k", ls="--", lw=1.2, label="reference", zorder=3)
    for k in range(n):
        x, y = ds["X"].values[k], ds["Y"].values[k]
        ax.plot(x, y, color=colors[k], lw=1.6, label=labels[k] if n <= MAX_LEGEND else None)
        if not shared:
            ax.plot(xr_[k], yr_[k], color=colors[k], ls="--", lw=0.9)
        fin = np.isfinite(x) & np.isfinite(y)
        for i in np.linspace(0, len(x) - 1, 10).round().astype(int)[1:]:
            if fin[i]:
                ax.plot([x[i], xr_[k][i]], [y[i], yr_[k][i]], color="0.55", lw=0.7, zorder=1)
        if fin.any():
            i0, i1 = np.argmax(fin), len(fin) - 1 - np.argmax(fin[::-1])
            ax.plot([x[i0]], [y[i0]], "o", color=colors[k], ms=5)
            ax.plot([x[i1]], [y[i1]], "s", color=colors[k], ms=5)
    xs = np.concatenate([ds["X"].values.ravel(), xr_.ravel()])
    ys = np.concatenate([ds["Y"].values.ravel(), yr_.ravel()])
    dx, dy = np.nanmax(xs) - np.nanmin(xs), np.nanmax(ys) - np.nanmin(ys)
    to_scale = min(dx, dy) >= 0.05 * max(dx, dy)
    what = "paths: start (dot), end (square), grey: to the reference at 10 times"
    ax.set(xlabel=label("x", "m"), ylabel=label("y", "m"),
           title=what if to_scale else what + " (axes not to scale)")  # fmt: skip
    if to_scale:
        ax.set_aspect("equal", adjustable="datalim")
    elif dy < 1e-3 * max(dx, 1e-12):  # a straight path along x: show a band around it
        mid = 0.5 * (np.nanmax(ys) + np.nanmin(ys))
        ax.set_ylim(mid - 0.05 * dx, mid + 0.05 * dx)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title)
    return fig


def error_dynamics(
    ds: Any,
    *,
    member_labels: Sequence[str] | None = None,
    title: str | None = None,
    max_rows: int = 8,
) -> Figure:
    """Per member (the first ``max_rows``): ``||[A]^-1 D||`` against ``||Y||`` over time
    (eq. (21); where ``||Y||`` is above the bound the Lyapunov function decreases), and the
    traction margin ``1 - |F_req| / (mu_peak N_i)`` of each wheel (eq. (22))."""
    ds, labels, _ = _members(ds, member_labels)
    t = ds["time"].values
    n = ds.sizes["member"]
    rows = min(n, max_rows)
    codes = ds["status"].values
    fig = Figure(figsize=(12.0, 2.6 * rows + 1.0), layout="constrained")
    axes = np.atleast_2d(fig.subplots(rows, 2, sharex=True, squeeze=False))
    for k in range(rows):
        ax_a, ax_b = axes[k]
        ax_a.set_title(f"{labels[k]}: Lyapunov bound (eq. (21))")
        if codes[k] != 0:
            for ax in (ax_a, ax_b):
                ax.text(0.5, 0.5, "solve failed: no trajectory", ha="center", va="center",
                        transform=ax.transAxes, color="C3")  # fmt: skip
                ax.set_yticks([])
            continue
        bound = ds["lyapunov_bound"].values[k]
        ynorm = ds["error_norm"].values[k]
        ax_a.semilogy(t, np.maximum(ynorm, 1e-12), color="C0", lw=1.6, label=r"$\|Y\|$")
        ax_a.semilogy(t, np.maximum(bound, 1e-12), color="C3", lw=1.3, ls="--",
                      label=r"$\|A^{-1}D\|$")  # fmt: skip
        ax_a.fill_between(
            t, 1e-12, np.maximum(ynorm, 1e-12), where=ynorm > bound, color="C0", alpha=0.12,
            label=r"$\|Y\| > \|A^{-1}D\|$: $V$ decreasing",
        )  # fmt: skip
        fin = np.concatenate([ynorm[np.isfinite(ynorm)], bound[np.isfinite(bound)]])
        fin = fin[fin > 0]
        if fin.size:
            ax_a.set_ylim(max(fin.min() * 0.5, fin.max() * 1e-6), fin.max() * 2.0)
        ax_a.set_ylabel(label("norm", "mixed: m, rad, m/s, rad/s"), fontsize=8)
        ax_a.grid(alpha=0.3, which="both")
        m = np.stack([ds[f"traction_margin{i}"].values[k] for i in (1, 2, 3)])
        for i in range(3):
            ax_b.plot(t, m[i], lw=1.3, label=f"wheel {i + 1}")
        ax_b.axhline(0.0, color="k", lw=0.8)
        lo = np.nanmin(m, axis=0) if np.isfinite(m).any() else np.zeros_like(t)
        ax_b.fill_between(t, lo, 0.0, where=lo < 0, color="C3", alpha=0.2, label="margin < 0")
        ax_b.set(ylabel=r"$1 - |F_{req}| / \mu_{peak} N$ (1)",
                 title="traction margin for zero disturbance (eq. (22))")  # fmt: skip
        ax_b.grid(alpha=0.3)
        if k == 0:
            ax_a.legend(fontsize=7, loc="best")
            ax_b.legend(fontsize=7, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel(label("time t", "s"))
    more = f" (first {rows} of {n} members)" if n > rows else ""
    fig.suptitle(f"{title or 'error dynamics'}{more}")
    return fig


def _members(ds: Any, member_labels: Sequence[str] | None):
    """``ds`` with a member axis, a label per member (a failed one says so), colours."""
    if "member" not in ds.dims:
        ds = ds.expand_dims("member")
    n = ds.sizes["member"]
    if member_labels is not None and len(member_labels) != n:
        raise ValueError(f"member_labels has {len(member_labels)} labels for {n} members")
    labels = list(member_labels) if member_labels is not None else [f"member {k}"
                                                                    for k in range(n)]  # fmt: skip
    if "status" in ds:
        attrs = ds["status"].attrs
        meanings = dict(
            zip(attrs.get("flag_values", []), attrs.get("flag_meanings", "").split(), strict=False)
        )
        codes = np.atleast_1d(ds["status"].values)
        labels = [
            lab if codes[k] == 0 else f"{lab} (failed: {meanings.get(int(codes[k]), 'error')})"
            for k, lab in enumerate(labels)
        ]
    if n <= 10:
        colors = [f"C{k}" for k in range(n)]
    else:
        import matplotlib

        cmap = matplotlib.colormaps["viridis"]
        colors = [cmap(k / max(n - 1, 1)) for k in range(n)]
    return ds, labels, colors


def _same_rows(a: np.ndarray) -> bool:
    return bool(np.allclose(a, a[:1], equal_nan=True))


def _min_span(ax, values: np.ndarray, span: float) -> None:
    """Widen the y limits to at least ``span`` (round-off must not fill the axes)."""
    v = values[np.isfinite(values)]
    if v.size and v.max() - v.min() < span:
        mid = 0.5 * (v.max() + v.min())
        ax.set_ylim(mid - span / 2, mid + span / 2)
