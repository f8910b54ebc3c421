"""Figures of a :class:`~jaxslip.identification.tuning.TuneResult`: the loss and the gains
along the gradient tuning, the tuning over a grid search's loss surface, and the paths
before and after."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from jaxtyping import ArrayLike
from matplotlib.figure import Figure

from jaxslip.identification.tuning import TuneResult
from jaxslip.plot._style import label

__all__ = ["compared_paths", "gains", "grid", "loss", "paths"]


def loss(
    result: TuneResult,
    *,
    grid_losses: ArrayLike | None = None,
    risk: str | None = None,
    title: str | None = None,
) -> Figure:
    """The loss at each evaluation (log scale), the best marked; with a grid search's
    losses, its best (and best + 5 %) for comparison.

    Arguments:
        result: of :func:`jaxslip.identification.tuning.tune_gains`.
        grid_losses: the losses of a grid search over the same scenarios
            (:func:`jaxslip.identification.tuning.grid_losses`; NaN where a point failed).
        risk: the risk measure named on the axis (``"mean"``, ``"cvar"``, ...).
    """
    k = np.arange(1, len(result.history["loss"]) + 1)
    fig = Figure(figsize=(6.5, 4.0), layout="constrained")
    ax = fig.subplots()
    ax.plot(k, result.history["loss"], "o-", ms=3, label="gradient tuning")
    ax.plot(result.best_iteration + 1, result.loss, "r*", ms=12, label="best")
    if grid_losses is not None:
        g = np.asarray(grid_losses, dtype=np.float64)
        if np.isfinite(g).any():
            best = float(np.nanmin(g))
            ax.axhline(best, color="k", ls="--", label=f"grid best ({g.size} points)")
            ax.axhline(1.05 * best, color="0.5", ls=":", label="grid best + 5%")
    ax.set_yscale("log")
    ax.set_xlabel("evaluation (each solves every scenario member)")
    ax.set_ylabel(f"loss ({risk} over the scenarios)" if risk else "loss")
    ax.legend()
    if title:
        fig.suptitle(title)
    return fig


def gains(result: TuneResult, *, title: str | None = None) -> Figure:
    """Each gain at each evaluation (log scale; a per-axis gain one line per axis)."""
    h = result.history
    k = np.arange(1, len(h["loss"]) + 1)
    fig = Figure(figsize=(6.5, 4.0), layout="constrained")
    ax = fig.subplots()
    for n, v in h["gains"].items():
        v = np.asarray(v)
        short = n.split(".")[-1]
        if v.ndim == 1:
            ax.plot(k, v, "o-", ms=3, label=short)
        else:
            for a, axis in enumerate(("x", "y", "psi")):
                ax.plot(k, v[:, a], "o-", ms=3, label=f"{short}[{axis}]")
    ax.set_yscale("log")
    ax.set_xlabel("evaluation")
    ax.set_ylabel("gain (controller units)")
    ax.legend()
    if title:
        fig.suptitle(title)
    return fig


def grid(
    result: TuneResult,
    axes: Mapping[str, ArrayLike],
    grid_losses: ArrayLike,
    *,
    title: str | None = None,
) -> Figure:
    """The gradient tuning's path over a two-gain grid search's loss surface
    (``log10`` colour scale), the tuned gains and the grid's best marked.

    Arguments:
        result: of :func:`~jaxslip.identification.tuning.tune_gains` over two scalar gains.
        axes: ``{gain path: grid values}`` of the two gains, in the grid's order.
        grid_losses: shape ``(len(a), len(b))``, the grid search's losses (NaN: failed).
    """
    if len(axes) != 2:
        raise ValueError(f"grid draws a search over two gains, got {len(axes)}: {list(axes)}")
    (ga, a), (gb, b) = ((g, np.asarray(v, dtype=np.float64)) for g, v in axes.items())
    L = np.asarray(grid_losses, dtype=np.float64).reshape(len(a), len(b))
    fig = Figure(figsize=(6.0, 5.0), layout="constrained")
    ax = fig.subplots()
    with np.errstate(divide="ignore", invalid="ignore"):
        pc = ax.pcolormesh(a, b, np.log10(L.T), shading="nearest", cmap="viridis")
    fig.colorbar(pc, ax=ax, label="log10 loss")
    h = result.history["gains"]
    ax.plot(h[ga], h[gb], "w.-", ms=4, label="gradient tuning")
    ax.plot(result.gains[ga], result.gains[gb], "r*", ms=14, label="tuned")
    if np.isfinite(L).any():
        i, j = np.unravel_index(np.nanargmin(L), L.shape)
        ax.plot(a[i], b[j], "kx", ms=10, mew=2, label="grid best")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(ga.split(".")[-1])
    ax.set_ylabel(gb.split(".")[-1])
    ax.legend(loc="upper right")
    if title:
        fig.suptitle(title)
    return fig


def paths(
    start: Mapping[str, Any],
    tuned: Mapping[str, Any],
    *,
    scenario_labels: Sequence[str] | None = None,
    title: str | None = None,
) -> Figure:
    """One panel per scenario: the reference path, the path with the start gains and the
    path with the tuned gains.

    Arguments:
        start, tuned: ``{"X", "Y", "x_ref", "y_ref": (scenarios, n) arrays}`` (m), e.g. the
            states and outputs of :func:`jaxslip.identification.tuning.evaluate_runs` at the
            start and at the tuned gains (:func:`compared_paths` draws them from
            :func:`~jaxslip.identification.tuning.compare_runs`).
        scenario_labels: a title per panel (default ``scenario 0``, ...).
    """
    m = np.shape(start["X"])[0]
    fig = Figure(figsize=(4.2 * m, 4.2), layout="constrained")
    axs = fig.subplots(1, m, squeeze=False)
    for i in range(m):
        ax = axs[0, i]
        ax.plot(start["x_ref"][i], start["y_ref"][i], "k--", lw=1, label="reference")
        ax.plot(start["X"][i], start["Y"][i], color="C3", label="start gains")
        ax.plot(tuned["X"][i], tuned["Y"][i], color="C0", label="tuned gains")
        ax.set_title(scenario_labels[i] if scenario_labels else f"scenario {i}")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(label("x", "m"))
        ax.set_ylabel(label("y", "m"))
    axs[0, 0].legend()
    if title:
        fig.suptitle(title)
    return fig


def compared_paths(runs: Any, *, title: str | None = None) -> Figure:
    """:func:`paths` of the runs of :func:`jaxslip.identification.tuning.compare_runs`: one
    panel per scenario member, titled by its scenario values (``mu_peak 0.15``).

    Arguments:
        runs: its Dataset (dims ``(run, time)``: the start gains' runs, then the tuned
            ones; ``x``, ``y``, ``x_ref``, ``y_ref`` in m).
    """
    m = int(np.count_nonzero(runs["gains"].values == "initial"))
    names = {"X": "x", "Y": "y", "x_ref": "x_ref", "y_ref": "y_ref"}
    start = {k: runs[v].values[:m] for k, v in names.items()}
    tuned = {k: runs[v].values[m:] for k, v in names.items()}
    skip = ("run", "time", "gains", "scenario")
    labels = [
        ", ".join(f"{c} {float(runs[c][i]):.3g}" for c in runs.coords if c not in skip)
        or f"scenario {i}"
        for i in range(m)
    ]
    return paths(start, tuned, scenario_labels=labels, title=title)
