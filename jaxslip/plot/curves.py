"""Figures of a :class:`~jaxslip.CurveFit`: fitted traction curves over their samples."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from jaxtyping import ArrayLike
from matplotlib.figure import Figure

from jaxslip._precision import float64_mode
from jaxslip.identification.curves import CurveFit
from jaxslip.plot._style import label
from jaxslip.tires.traction import AbstractTractionCurve

__all__ = ["fit"]


def fit(
    results: CurveFit | Sequence[CurveFit | None],
    slip: ArrayLike,
    mu: ArrayLike,
    *,
    labels: Sequence[str] | None = None,
    starts: Sequence[AbstractTractionCurve | None] | None = None,
    title: str | None = None,
) -> Figure:
    """The samples and the fitted curves (top: fits solid, their starts dashed, each peak a
    dot) and the residuals (bottom) against slip.

    Arguments:
        results: one fit or several (of a sweep; ``None`` for a member that failed).
        slip, mu: the samples they were fitted to (slip and friction coefficient, both 1,
            shape ``(n,)``).
        labels: a legend label per fit (default: none for one fit, ``fit 0``, ... else).
        starts: the start curve of each fit, drawn dashed (default: none).
        title: the figure's title (default: the curve's class and the fit's RMSE for one).
    """
    fits = [results] if isinstance(results, CurveFit) else list(results)
    slip = np.ravel(np.asarray(slip, np.float64))
    mu = np.ravel(np.asarray(mu, np.float64))
    lo, hi = float(min(0.0, slip.min())), float(max(slip.max(), 0.0))
    grid = np.linspace(lo, hi, 600)
    fig = Figure(figsize=(7.0, 6.0), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1.3))
    top.plot(slip, mu, "k.", ms=4, label="data")
    for k, f in enumerate(fits):
        if f is None:
            continue
        name = labels[k] + ": " if labels else (f"fit {k}: " if len(fits) > 1 else "")
        color = f"C{k % 10}"
        with float64_mode():
            curve, fitted = np.asarray(f.curve(grid)), np.asarray(f.curve(slip))
            start = starts[k] if starts else None
            if start is not None:
                top.plot(grid, np.asarray(start(grid)), color=color, lw=0.9, ls="--",
                         alpha=0.7, label=f"{name}start")  # fmt: skip
            ps, pm = (float(x) for x in f.curve.peak())
        top.plot(grid, curve, color=color, lw=1.6,
                 label=f"{name}fit, rmse {f.rmse:.3g} ({f.status})")  # fmt: skip
        if lo <= ps <= hi:
            top.plot([ps], [pm], "o", color=color, ms=6)
        bottom.plot(slip, fitted - mu, ".", color=color, ms=3)
    bottom.axhline(0.0, color="0.5", lw=0.8)
    top.set_ylabel(label("adhesion coefficient mu", "1"))
    top.grid(alpha=0.3)
    top.legend(fontsize=8, loc="best")
    bottom.set(xlabel=label("slip", "1"), ylabel=label("fit - data", "1"))
    bottom.grid(alpha=0.3)
    one = [f for f in fits if f is not None]
    if title is None and len(fits) == 1 and one:
        title = f"{type(one[0].curve).__name__}: RMSE {one[0].rmse:.3g}"
    if title:
        fig.suptitle(title, fontsize=10)
    return fig
