"""Figures of a single wheel's solution: the four panels of Balakrishna & Ghosal's Fig. 4."""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from matplotlib.figure import Figure

from jaxslip._precision import float64_mode
from jaxslip.simulation.integrate import Solution
from jaxslip.vehicles.single_wheel import SingleWheel

__all__ = ["fig4"]


def fig4(
    solution: Solution,
    model: SingleWheel,
    *,
    member_labels: Sequence[str] | None = None,
    title: str | None = None,
) -> Figure:
    """The four panels of Fig. 4 of Balakrishna & Ghosal, one colour per member.

    (a) slip against time with each curve's peak slip; (b) ``v/r`` against ``thetadot``
    beside the ideal-rolling line ``v/r = thetadot``; (c) the axle torque; (d) the adhesion
    coefficient against slip on each member's traction curve (the part the run visited
    drawn thick, the peak marked). A failed member's label says so.

    Arguments:
        solution: of :func:`jaxslip.simulate` (one wheel) or :func:`jaxslip.simulate_batch`
            (one batch axis), all members saved at the same times.
        model: the wheel solved, batched like the solution (:func:`jaxslip.stack_models`).
        member_labels: a legend label per member (default ``member 0``, ...).
        title: the figure's title.
    """
    batched = np.ndim(solution.result_codes()) == 1
    if np.ndim(solution.result_codes()) > 1:
        raise ValueError("fig4 draws a solution with at most one batch axis")
    ds = solution.to_xarray(model)
    if not batched:
        ds = ds.expand_dims("member")
    n = ds.sizes["member"]
    if member_labels is not None and len(member_labels) != n:
        raise ValueError(f"member_labels has {len(member_labels)} labels for {n} members")
    labels = list(member_labels) if member_labels is not None else [f"member {k}" for k in range(n)]
    failed = np.atleast_1d(solution.status_names())
    codes = ds["status"].values
    labels = [
        lab if codes[k] == 0 else f"{lab} (failed: {failed[k]})" for k, lab in enumerate(labels)
    ]
    s_grid = _slip_grid(ds["slip"].values)
    with float64_mode():
        curve = model.curve
        peak = (lambda c: c.peak()) if not batched else eqx.filter_vmap(lambda c: c.peak())
        at = (lambda c: c(jnp.asarray(s_grid))) if not batched else eqx.filter_vmap(
            lambda c: c(jnp.asarray(s_grid))
        )  # fmt: skip
        peaks, peak_mu = (np.atleast_1d(np.asarray(p)) for p in peak(curve))
        mu_grid = np.asarray(at(curve)).reshape(n, -1)

    t = ds["time"].values
    fig = Figure(figsize=(11.0, 8.5), layout="constrained")
    (ax_a, ax_b), (ax_c, ax_d) = fig.subplots(2, 2)
    colors = [f"C{k % 10}" for k in range(n)]

    slip = ds["slip"].values
    for k in range(n):
        ax_a.plot(t, slip[k], color=colors[k], lw=1.6, label=labels[k])
    for k, p in enumerate(peaks):
        if k == 0 or not np.isclose(p, peaks[:k]).any():
            kw = {"label": "curve's peak slip"} if k == 0 else {}
            ax_a.axhline(p, color="0.4", ls=":", lw=1.0, **kw)
    ax_a.set(xlabel="time t (s)", ylabel=r"slip $\lambda$ (1)", title="(a) slip")
    ax_a.legend(fontsize=8, loc="best")

    thetadot, v_over_r = ds["thetadot"].values, ds["v_over_r"].values
    for k in range(n):
        ax_b.plot(thetadot[k], v_over_r[k], color=colors[k], lw=1.6, label=labels[k])
    finite = np.concatenate([thetadot[np.isfinite(thetadot)], v_over_r[np.isfinite(v_over_r)]])
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    ax_b.plot([lo, hi], [lo, hi], color="k", ls="--", lw=1.0,
              label=r"ideal rolling $v/r = \dot\theta$")  # fmt: skip
    ax_b.set(xlabel=r"wheel rate $\dot\theta$ (rad/s)", ylabel=r"ground rate $v/r$ (rad/s)",
             title=r"(b) $v/r$ against $\dot\theta$")  # fmt: skip
    ax_b.legend(fontsize=8, loc="upper left")

    torque = ds["torque"].values
    if np.allclose(torque, torque[:1], equal_nan=True):
        ax_c.plot(t, torque[0], color="k", lw=1.6, label="all members")
    else:
        for k in range(n):
            ax_c.plot(t, torque[k], color=colors[k], lw=1.6, label=labels[k])
    ax_c.set(xlabel="time t (s)", ylabel=r"axle torque $\tau$ (N m)", title="(c) torque")
    ax_c.legend(fontsize=8, loc="best")

    mu = ds["mu"].values
    for k in range(n):
        ax_d.plot(s_grid, mu_grid[k], color=colors[k], lw=0.8, ls="--")
        ax_d.plot(slip[k], mu[k], color=colors[k], lw=3.0, alpha=0.8, label=labels[k])
        if np.isfinite(peaks[k]):
            ax_d.plot([peaks[k]], [peak_mu[k]], "o", color=colors[k], ms=5)
    ax_d.axvline(0.0, color="0.7", lw=0.6)
    ax_d.axhline(0.0, color="0.7", lw=0.6)
    ax_d.set(xlabel=r"slip $\lambda$ (1)", ylabel=r"adhesion coefficient $\mu$ (1)",
             title=r"(d) $\mu(\lambda)$: curve (dashed), visited (thick), peak (dot)")  # fmt: skip
    ax_d.legend(fontsize=8, loc="lower right")
    if title:
        fig.suptitle(title)
    return fig


def _slip_grid(slip: np.ndarray) -> np.ndarray:
    """Slip values (1) to draw the curves on: from below the least visited slip to 1."""
    visited = slip[np.isfinite(slip)]
    lo = min(-0.05, float(visited.min()) - 0.05) if visited.size else -0.05
    return np.linspace(lo, 1.0, 801)
