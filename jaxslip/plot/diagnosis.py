"""Figures of a :class:`~jaxslip.Diagnosis`: the fits, the residuals, the ranking of the
candidates and the conditions the misfit goes with.

Each function takes the diagnosis and the runs it was given and returns a matplotlib
:class:`~matplotlib.figure.Figure` (no pyplot state: save it with ``fig.savefig``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from jaxslip.identification.diagnosis import (
    BIC_EVIDENCE,
    CONDITION_UNITS,
    Diagnosis,
    MeasuredRun,
    channel_units,
    conditions_along,
)
from jaxslip.plot._style import label

__all__ = ["conditions", "fit", "ranking", "residuals"]


def fit(d: Diagnosis, runs: Sequence[MeasuredRun]) -> Figure:
    """Per run (rows) and channel (columns): measured, the calibrated baseline and the final
    (augmented) model, against time."""
    chans = list(runs[0].data)
    units = channel_units(runs[0].model)
    fig = Figure(figsize=(3.4 * len(chans), 2.5 * len(runs)), layout="constrained")
    axes = fig.subplots(len(runs), len(chans), squeeze=False)
    for i, run in enumerate(runs):
        ts = np.asarray(run.ts)
        for j, c in enumerate(chans):
            ax = axes[i, j]
            ax.plot(ts, np.asarray(run.data[c]), ".", ms=2, color="0.4", label="measured")
            ax.plot(ts, d.baseline_models[run.name]["measured"][c], lw=1.2, label="baseline")
            ax.plot(ts, d.final_models[run.name]["measured"][c], lw=1.2, ls="--", label="final")
            ax.set_title(f"{run.name} ({run.role})", fontsize=8)
            ax.set_ylabel(label(c, units.get(c)), fontsize=8)
            ax.tick_params(labelsize=7)
            if i == len(runs) - 1:
                ax.set_xlabel(label("t", "s"), fontsize=8)
    axes[0, 0].legend(fontsize=7)
    return fig


def _normalised(d: Diagnosis, run: MeasuredRun, which: str) -> dict[str, np.ndarray]:
    tr = (d.baseline_models if which == "before" else d.final_models)[run.name]["measured"]
    return {
        c: (np.asarray(tr[c]) - np.asarray(x))
        / np.broadcast_to(np.asarray(run.sigma[c], np.float64), np.shape(x))
        for c, x in run.data.items()
    }


def residuals(d: Diagnosis, runs: Sequence[MeasuredRun]) -> Figure:
    """Residuals in units of the noise, before (left) and after (right) per run; the time
    windows above the noise floor shaded, the +-3 sigma band grey."""
    fig = Figure(figsize=(10, 2.5 * len(runs)), layout="constrained")
    axes = fig.subplots(len(runs), 2, squeeze=False)
    for i, run in enumerate(runs):
        ts = np.asarray(run.ts)
        for j, which in enumerate(("before", "after")):
            ax = axes[i, j]
            for c, r in _normalised(d, run, which).items():
                ax.plot(ts, r, lw=0.8, label=c)
            wins = (d.windows_before if which == "before" else d.windows_after)["windows"]
            for w in wins:
                if w["run"] == run.name:
                    ax.axvspan(w["t_start"], w["t_end"], color="tab:red", alpha=0.12)
            ax.axhspan(-3, 3, color="0.9", zorder=0)
            ax.set_title(f"{run.name} ({run.role}): {which}", fontsize=8)
            ax.set_ylabel("(model - data) / sigma (1)", fontsize=8)
            ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7, ncol=3)
    for j in (0, 1):
        axes[-1, j].set_xlabel(label("t", "s"), fontsize=8)
    return fig


def ranking(d: Diagnosis, runs: Sequence[MeasuredRun] = ()) -> Figure:
    """Delta BIC of each usable candidate per round against the round's model (symlog;
    the evidence threshold dashed, the candidates past it green)."""
    n = max(len(d.rounds), 1)
    fig = Figure(figsize=(5 * n, 4), layout="constrained")
    axes = fig.subplots(1, n, squeeze=False)
    if not d.rounds:  # stopped by its time budget right after the calibration
        ax = axes[0, 0]
        ax.text(0.5, 0.5, "no round screened\n(stopped after the calibration)",
                ha="center", va="center", transform=ax.transAxes)  # fmt: skip
        ax.set_axis_off()
    for k, s in enumerate(d.rounds):
        ax = axes[0, k]
        rows = [c for c in s.candidates if c.usable]
        names = [c.effect for c in rows]
        vals = [c.delta_bic for c in rows]
        ax.barh(
            names[::-1],
            vals[::-1],
            color=["tab:green" if v < -BIC_EVIDENCE else "0.6" for v in vals[::-1]],
        )
        ax.axvline(-BIC_EVIDENCE, ls="--", color="k", lw=0.8)
        ax.set_xscale("symlog", linthresh=10)
        ax.set_xlabel("delta BIC (1; lower is better)", fontsize=8)
        ax.set_title(f"round {k + 1}: against {s.baseline.effect}", fontsize=9)
        ax.tick_params(labelsize=7)
    return fig


def conditions(d: Diagnosis, runs: Sequence[MeasuredRun]) -> Figure:
    """The baseline's moving residual energy on the training runs against the conditions
    it correlates with most (Spearman's rho in each title; the noise threshold dashed)."""
    wb = d.windows_before
    conds = list(wb["correlations"])[:3] or ["speed"]
    train = [r for r in runs if r.role == "train"]
    fig = Figure(figsize=(4 * len(conds), 3.4), layout="constrained")
    axes = fig.subplots(1, len(conds), squeeze=False)
    for j, cname in enumerate(conds):
        ax = axes[0, j]
        for i, run in enumerate(train):
            tr = d.baseline_models[run.name]
            c = conditions_along(tr["model"], tr["ts"], tr["ys"])[cname]
            ax.plot(c, wb["moving"][i], ".", ms=3, label=run.name)
        ax.axhline(wb["threshold"], ls="--", color="k", lw=0.8)
        ax.set_yscale("log")
        rho = wb["correlations"].get(cname, float("nan"))
        ax.set_xlabel(label(cname, CONDITION_UNITS.get(cname)), fontsize=8)
        ax.set_ylabel("moving mean of (residual / sigma)^2 (1)", fontsize=8)
        ax.set_title(f"Spearman rho {rho:+.2f}", fontsize=9)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7)
    return fig
