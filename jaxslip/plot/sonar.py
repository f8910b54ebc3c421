"""Figures of the sonar ring (Borenstein & Koren's EERUF): error rates against the firing
rate (:class:`~jaxslip.sensing.sonar.RateSweep`) and the robot's paths through a course of
poles (:class:`~jaxslip.sensing.avoidance.CourseResult`, or the runs of
:func:`~jaxslip.sensing.avoidance.courses_dataset`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from jaxtyping import ArrayLike
from matplotlib.figure import Figure

from jaxslip.plot._style import label
from jaxslip.sensing.sonar import RateSweep, World

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["course", "course_paths", "rates"]

_COLORS = {"conventional": "C3", "eeruf": "C0"}


def rates(sweep: RateSweep, *, title: str | None = None) -> Figure:
    """(a) erroneous readings passed on per firing, EERUF's also before its ``T_delta``
    test; (b) obstacle firings without a correct reading; both against the firing rate
    per sensor ``1 / T_p``, each schedule with its 1-standard-error bars
    (:meth:`~jaxslip.sensing.sonar.RateSweep.rate`)."""
    f = 1.0 / np.asarray(sweep.T_p)
    fig = Figure(figsize=(11, 4.8), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    positive = []
    for s in sweep.stats:
        c = _COLORS.get(s)
        p, se = sweep.rate(s, "errors")
        positive.append(p)
        ax1.errorbar(f, p, yerr=se, color=c, marker="o", capsize=3,
                     label=f"{s}: erroneous readings passed on")  # fmt: skip
        p, se = sweep.rate(s, "missed", "obstacle_firings")
        ax2.errorbar(f, p, yerr=se, color=c, marker="s", capsize=3, label=s)
    if "eeruf" in sweep.stats:
        ax1.plot(f, sweep.rate("eeruf", "errors_raw")[0], color=_COLORS["eeruf"], ls=":",
                 label="eeruf: before the T_delta test")  # fmt: skip
    rate = label("firing rate per sensor 1/T_p", "Hz")
    ax1.set(xscale="log", xlabel=rate, ylabel="erroneous readings per firing (1)",
            title="(a) erroneous readings (T_err)")  # fmt: skip
    if np.any(np.concatenate(positive) > 0):
        ax1.set_yscale("log")
    ax2.set(xscale="log", xlabel=rate, ylabel="obstacle firings without a correct reading (1)",
            title="(b) true obstacles missed")  # fmt: skip
    for ax in (ax1, ax2):
        ax.legend(fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    if title:
        fig.suptitle(title)
    return fig


def course(
    world: World,
    panels: Mapping[str, Sequence[tuple[str, Any]]],
    *,
    start: ArrayLike | None = None,
    goal: ArrayLike | None = None,
    corridor: float | None = None,
    title: str | None = None,
) -> Figure:
    """The robot's paths through the poles, one panel per firing set-up.

    Arguments:
        world: the course (its circles are drawn as the poles).
        panels: ``{panel title: [(legend label, run), ...]}``; a run is a
            :class:`~jaxslip.sensing.avoidance.CourseResult` (its ``pose``) or an
            ``(K, 2)`` array of ``(X, Y)``, m.
        start, goal: ``(x, y)`` marked, m.
        corridor: the corridor's half width, m (its edges drawn at ``Y = +-corridor``).
    """
    c = np.asarray(world.circles)
    fig = Figure(figsize=(12, 2.4 * len(panels) + 1.0), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0])
    for ax, (name, runs) in zip(axes, panels.items(), strict=True):
        ax.plot(c[:, 0], c[:, 1], "k.", ms=4, label="poles")
        for lab, run in runs:
            xy = np.asarray(run.pose)[:, :2] if hasattr(run, "pose") else np.asarray(run)
            ax.plot(xy[:, 0], xy[:, 1], lw=1.2, label=lab)
        if start is not None:
            ax.plot(*np.asarray(start)[:2], "go", ms=6)
        if goal is not None:
            ax.plot(*np.asarray(goal)[:2], "r*", ms=10)
        if corridor is not None:
            ax.axhline(corridor, color="0.5", lw=1.0)
            ax.axhline(-corridor, color="0.5", lw=1.0)
        ax.set(title=name, ylabel=label("Y", "m"), aspect="equal")
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel(label("X", "m"))
    if title:
        fig.suptitle(title)
    return fig


def course_paths(
    ds: xr.Dataset,
    world: World,
    *,
    member_labels: Sequence[str] | None = None,
    body_radius: float | None = None,
    start: ArrayLike | None = None,
    goal: ArrayLike | None = None,
    corridor: float | None = None,
    title: str | None = None,
) -> Figure:
    """:func:`course` of the runs of a :func:`~jaxslip.sensing.avoidance.courses_dataset` on
    its first course seed: one panel per set-up (its label, ``T_p`` and the seed in the
    title), one path per member labelled with the poles it touched.

    Arguments:
        ds: dims ``(member, setup, seed, step)``, with ``X``, ``Y`` (m), ``poles_touched``
            and the ``T_p`` (s) and ``seed`` coordinates.
        world: the first seed's course.
        member_labels: legend label per member (default ``member k``).
        body_radius: the robot's collision radius, m, named in the panel titles.
        start, goal, corridor: as :func:`course`'s.
    """
    n = ds.sizes["member"]
    member_labels = [f"member {k}" for k in range(n)] if member_labels is None else member_labels
    seed = int(ds["seed"].values[0])
    body = "" if body_radius is None else f"; body radius {body_radius:g} m"
    panels = {}
    for j, s in enumerate(str(s) for s in ds["setup"].values):
        runs = []
        for k in range(n):
            touched = int(ds["poles_touched"].values[k, j, 0])
            xy = np.stack([ds["X"].values[k, j, 0], ds["Y"].values[k, j, 0]], axis=-1)
            runs.append((f"{member_labels[k]} ({touched} poles touched)", xy))
        tp = float(ds["T_p"].values[j])
        panels[f"{s} (T_p = {tp:g} s), course seed {seed}{body}"] = runs
    return course(world, panels, start=start, goal=goal, corridor=corridor, title=title)
