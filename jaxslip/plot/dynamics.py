"""Figures of a :class:`~jaxslip.DynamicsFit`: the fitted run against its data."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike
from matplotlib.figure import Figure

from jaxslip._precision import float64_mode
from jaxslip.identification.dynamics import DynamicsFit, fitted_runs
from jaxslip.plot._style import label
from jaxslip.simulation.integrate import SolverConfig
from jaxslip.vehicles.base import AbstractVehicleModel

__all__ = ["fit"]


def fit(
    fits: DynamicsFit | Sequence[DynamicsFit | None],
    start: AbstractVehicleModel | Sequence[AbstractVehicleModel],
    ts: ArrayLike,
    data: Mapping[str, ArrayLike],
    *,
    y0: ArrayLike | None = None,
    config: SolverConfig | None = None,
    labels: Sequence[str] | None = None,
    errors: Sequence[str] | None = None,
    title: str | None = None,
    runs: Sequence[Mapping[str, Any]] | None = None,
) -> Figure:
    """Per channel the data (dots), the start model's run (dashed), the fitted run (solid)
    and the residuals; last row the start and fitted traction curves, the slips the fitted
    run visits drawn thick, and each fit's values with their standard errors.

    Arguments:
        fits: of :func:`jaxslip.fit_dynamics` on one run; several (one per start, e.g. a
            sweep over starts or settings, ``None`` for a fit that raised) share the figure.
        start: the model each fit started from (one for all, or one per fit).
        ts: the run's sample times, s, shape ``(n,)``.
        data: ``{channel: (n,) array}`` as given to the fit (channel units).
        y0: the initial state (default: the fit's, run 0's).
        config: the solve of the two trajectories (default: the fit's default).
        labels: a legend label per fit (default none for one fit, ``fit 0``, ... else).
        errors: per fit, the message of a fit that raised (drawn in the text).
        title: the figure's title.
        runs: the trajectories of :func:`jaxslip.identification.dynamics.fitted_runs`, one
            per fit, when already computed (else each is solved here).
    """
    fits = [fits] if isinstance(fits, DynamicsFit) or fits is None else list(fits)
    starts = [start] * len(fits) if isinstance(start, AbstractVehicleModel) else list(start)
    if len(starts) != len(fits):
        raise ValueError(f"start has {len(starts)} models for {len(fits)} fits")
    if labels is None:
        labels = [""] if len(fits) == 1 else [f"fit {k}" for k in range(len(fits))]
    ts = np.asarray(ts, dtype=np.float64)
    chans = list(data)
    if runs is None:
        runs = []
        for f, s in zip(fits, starts, strict=True):
            init = y0 if y0 is not None else (np.asarray(f.y0).reshape(-1, len(s.state_names))[0]
                                              if f is not None else None)  # fmt: skip
            if init is None:
                raise ValueError("y0 is needed to draw a fit that raised (no fit.y0)")
            runs.append(fitted_runs(s, f, ts, init, config=config))
    units = dict(zip(starts[0].state_names, starts[0].state_units, strict=True))
    units |= starts[0].output_units()
    prefix = [f"{lab}: " if lab else "" for lab in labels]

    rows = len(chans) + 1
    fig = Figure(figsize=(12.0, 3.0 * rows), layout="constrained")
    axes = fig.subplots(rows, 2, squeeze=False)
    for i, c in enumerate(chans):
        ax, ax_r = axes[i]
        d = np.asarray(data[c], dtype=np.float64)
        ax.plot(ts, d, ".", color="0.3", ms=2.5, label="data")
        for k, run in enumerate(runs):
            color = f"C{k % 10}"
            ax.plot(ts, run["start"][c], color=color, ls="--", lw=1.0, label=f"{prefix[k]}start")
            if run["fit"] is not None:
                ax.plot(ts, run["fit"][c], color=color, lw=1.6, label=f"{prefix[k]}fit")
                ax_r.plot(ts, run["fit"][c] - d, ".", color=color, ms=2.5)
        ax.set_ylabel(label(c, units.get(c)))
        ax_r.axhline(0.0, color="0.5", lw=0.8)
        ax_r.set_ylabel(label(f"fit - data, {c}", units.get(c)))
        for a in (ax, ax_r):
            a.grid(alpha=0.3)
        if i == 0:
            ax.legend(fontsize=7, loc="best")
            ax.set_title(title or "data, start (dashed), fit (solid)", fontsize=10)
            ax_r.set_title("residuals of the fitted run", fontsize=10)
    for a in axes[-2]:
        a.set_xlabel(label("time t", "s"))

    ax_c, ax_text = axes[-1]
    slips = [n for n in runs[0]["start"] if n == "slip" or (n[:4] == "slip" and n[4:].isdigit())]
    visited = np.concatenate(
        [np.ravel(r[w][s]) for r in runs for w in ("start", "fit") if r[w] is not None
         for s in slips] or [np.zeros(0)]
    )  # fmt: skip
    finite = visited[np.isfinite(visited)]
    hi = max(0.3, float(finite.max()) * 1.3) if finite.size else 1.0
    lo = min(0.0, float(finite.min()) * 1.3) if finite.size else 0.0
    grid = np.linspace(max(lo, -1.0), min(hi, 1.0), 400)
    lines = []
    for k, (f, s, run) in enumerate(zip(fits, starts, runs, strict=True)):
        color = f"C{k % 10}"
        mu0 = _curve_at(getattr(s, "curve", None), grid)
        if mu0 is not None:
            ax_c.plot(grid, mu0, color=color, ls="--", lw=1.0)
        mu = None if f is None else _curve_at(getattr(f.model, "curve", None), grid)
        if mu is not None:
            ax_c.plot(grid, mu, color=color, lw=1.6)
            for name in slips:
                lam = run["fit"][name]
                ax_c.plot(lam, _curve_at(f.model.curve, lam), color=color, lw=3.5, alpha=0.5)
        if f is not None:
            vals = ", ".join(
                f"{p} = {f.values[p]:.4g} +- {f.standard_errors[p]:.2g}"
                for p in f.param_names
                if np.ndim(f.values[p]) == 0
            )
            note = "" if mu is not None else " (the fitted curve rejects these values: not drawn)"
            lines.append(f"{prefix[k]}{f.status}; {vals}{note}")
        else:
            err = errors[k] if errors is not None else "the fit raised"
            lines.append(f"{prefix[k]}error: {err}")
    ax_c.set(xlabel=r"slip $\lambda$ (1)", ylabel=r"$\mu$ (1)",
             title="traction curve: start (dashed), fit (solid), visited (thick)")  # fmt: skip
    ax_c.grid(alpha=0.3)
    ax_text.axis("off")
    ax_text.text(0.0, 1.0, "\n".join(lines), va="top", ha="left", fontsize=8, wrap=True,
                 transform=ax_text.transAxes)  # fmt: skip
    return fig


def _curve_at(curve: Any, x: np.ndarray) -> np.ndarray | None:
    """The traction curve at slips ``x``; ``None`` without a curve (a robot draws none
    here) or where the curve refuses its values (``lambda_peak >= 1`` after a bad fit)."""
    if curve is None or not callable(curve):
        return None
    try:
        with float64_mode():
            return np.asarray(curve(jnp.asarray(x)))
    except ValueError:
        return None
