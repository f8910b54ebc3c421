"""The plots of the ``diagnose`` kind (see :mod:`.diagnose`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_fit(d, runs, path: Path, dpi: int) -> None:
    """Per run (rows) and channel (columns): measured, baseline, augmented model."""
    plt = _plt()
    chans = list(runs[0].data)
    fig, axes = plt.subplots(
        len(runs),
        len(chans),
        figsize=(3.2 * len(chans), 2.4 * len(runs)),
        layout="constrained",
        squeeze=False,
    )
    for i, run in enumerate(runs):
        for j, c in enumerate(chans):
            ax = axes[i, j]
            ts = np.asarray(run.ts)
            ax.plot(ts, np.asarray(run.data[c]), ".", ms=2, color="0.4", label="measured")
            ax.plot(ts, d.baseline_models[run.name]["measured"][c], lw=1.2, label="baseline")
            ax.plot(ts, d.final_models[run.name]["measured"][c], lw=1.2, ls="--", label="augmented")
            ax.set_title(f"{run.name} ({run.role}): {c}", fontsize=8)
            ax.tick_params(labelsize=7)
            if i == len(runs) - 1:
                ax.set_xlabel("t (s)", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def _normalised(d, run, which):
    tr = (d.baseline_models if which == "before" else d.final_models)[run.name]["measured"]
    return {
        c: (np.asarray(tr[c]) - np.asarray(x))
        / np.broadcast_to(np.asarray(run.sigma[c], np.float64), np.shape(x))
        for c, x in run.data.items()
    }


def plot_residuals(d, runs, path: Path, dpi: int) -> None:
    """Normalised residuals before (left) and after (right) per run, windows shaded."""
    plt = _plt()
    fig, axes = plt.subplots(
        len(runs), 2, figsize=(10, 2.4 * len(runs)), layout="constrained", squeeze=False
    )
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
            ax.set_title(f"{run.name} ({run.role}): residuals {which} / sigma", fontsize=8)
            ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7, ncol=3)
    axes[-1, 0].set_xlabel("t (s)", fontsize=8)
    axes[-1, 1].set_xlabel("t (s)", fontsize=8)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def plot_ranking(d, runs, path: Path, dpi: int) -> None:
    """Delta BIC of each candidate per round (symlog; the evidence threshold dashed)."""
    from jaxslip.identification.diagnosis import BIC_EVIDENCE

    plt = _plt()
    n = max(len(d.rounds), 1)
    fig, axes = plt.subplots(1, n, figsize=(5 * n, 4), layout="constrained", squeeze=False)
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
        ax.set_title(f"round {k + 1}: delta BIC vs {s.baseline.effect}", fontsize=9)
        ax.tick_params(labelsize=7)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def plot_conditions(d, runs, path: Path, dpi: int) -> None:
    """The baseline's moving residual energy against its best-correlated conditions."""
    plt = _plt()
    wb = d.windows_before
    conds = list(wb["correlations"])[:3] or ["speed"]
    train = [r for r in runs if r.role == "train"]
    fig, axes = plt.subplots(
        1, len(conds), figsize=(4 * len(conds), 3.4), layout="constrained", squeeze=False
    )
    from jaxslip.identification.diagnosis import _conditions

    for j, cname in enumerate(conds):
        ax = axes[0, j]
        for i, run in enumerate(train):
            tr = d.baseline_models[run.name]
            c = _conditions(tr["model"], tr["ts"], tr["ys"])[cname]
            ax.plot(c, wb["moving"][i], ".", ms=3, label=run.name)
        ax.axhline(wb["threshold"], ls="--", color="k", lw=0.8)
        ax.set_yscale("log")
        rho = wb["correlations"].get(cname, float("nan"))
        ax.set_xlabel(cname, fontsize=8)
        ax.set_ylabel("moving mean square of residual / sigma", fontsize=8)
        ax.set_title(f"Spearman rho {rho:+.2f}", fontsize=9)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
