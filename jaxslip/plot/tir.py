"""Figures of a :class:`~jaxslip.identification.tire_fit.TirFitResult`: jaxslip's curves
fitted to the ``.tir`` files' Magic Formula at several loads, and the fitted peaks against
load."""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np
from matplotlib.figure import Figure

from jaxslip._precision import float64_mode
from jaxslip.identification.tire_fit import TirFitResult

__all__ = ["fits", "peaks"]


def _colors(curves: Sequence[str]) -> dict[str, str]:
    return {c: f"C{k % 10}" for k, c in enumerate(curves)}


def fits(result: TirFitResult, files: Sequence[str] | None = None) -> Figure:
    """The ``.tir`` Magic Formula samples and the fitted curves: one row of panels per
    file, one panel per load, each curve's peak marked; one legend for the figure, and in
    each panel the curves' rmse (in units of 1e-3 of mu) in the colours of the curves.

    Arguments:
        result: of :func:`jaxslip.identification.tire_fit.fit_tir`.
        files: labels of the files to draw (default: all).
    """
    files = list(result.files if files is None else files)
    ncols = max(len(result.cases_of(f)) for f in files)
    fig = Figure(figsize=(4.6 * ncols, 3.6 * len(files)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(files), ncols, sharey=True, squeeze=False))
    colors = _colors(result.curves)
    for i, label in enumerate(files):
        cases = result.cases_of(label)
        for j in range(ncols):
            ax = axes[i, j]
            if j >= len(cases):
                ax.set_visible(False)
                continue
            case = cases[j]
            s_dense = np.linspace(0.0, float(case.slip[-1]), 401)
            ax.plot(case.slip, case.mu, "k.", ms=4, label="MF 5.2 (.tir)")
            ax.plot(case.mf_peak_slip, case.mf_peak_mu, "kx", ms=9)
            for c in result.curves:
                f = case.fits[c]
                with float64_mode():
                    mu_dense = np.asarray(f.fit.curve(jnp.asarray(s_dense)))
                ax.plot(s_dense, mu_dense, color=colors[c], lw=1.3, label=c)
                ax.plot(f.peak_slip, f.peak_mu, "o", color=colors[c], ms=3)
            for k, c in enumerate(result.curves):  # the rmse of each curve, in its colour
                ax.text(0.97, 0.05 + 0.075 * (len(result.curves) - 1 - k),
                        f"{1e3 * case.fits[c].rmse:.0f}", color=colors[c], fontsize=8,
                        ha="right", transform=ax.transAxes)  # fmt: skip
            ax.text(0.97, 0.05 + 0.075 * len(result.curves), "rmse x1e3", fontsize=7,
                    ha="right", transform=ax.transAxes, color="0.3")  # fmt: skip
            ax.set_title(f"{case.pressure_label}, Fz = {case.load_N:.0f} N ({case.load_label})",
                         fontsize=9)  # fmt: skip
            ax.set_xlabel("braking slip s = -kappa (1)")
            ax.grid(alpha=0.3)
        axes[i, 0].set_ylabel("mu = -Fx0 / Fz (1)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=len(labels), fontsize=10)
    return fig


def peaks(result: TirFitResult) -> Figure:
    """Fitted peaks (mu and slip at the peak) against load, one column per file, beside
    the reference Magic Formula peak."""
    files = result.files
    fig = Figure(figsize=(max(4.0 * len(files), 5.0), 7.0), layout="constrained")
    axes = fig.subplots(2, len(files), sharey="row", squeeze=False)
    colors = _colors(result.curves)
    for j, label in enumerate(files):
        cases = result.cases_of(label)
        fz = [c.load_N / 1e3 for c in cases]
        for k, key in enumerate(("mu", "slip")):
            ax = axes[k, j]
            ax.plot(fz, [getattr(c, f"mf_peak_{key}") for c in cases], "k-o", lw=2,
                    label="MF 5.2 (.tir)")  # fmt: skip
            for name in result.curves:
                ax.plot(fz, [getattr(c.fits[name], f"peak_{key}") for c in cases], "--s",
                        ms=4, color=colors[name], label=name)  # fmt: skip
            ax.grid(alpha=0.3)
            if k == 0:
                ax.set_title(cases[0].pressure_label if cases else label)
            else:
                ax.set_xlabel("load Fz (kN)")
    axes[0, 0].set_ylabel("peak mu (1)")
    axes[1, 0].set_ylabel("slip at peak (1)")
    axes[0, -1].legend(fontsize=7)
    return fig
