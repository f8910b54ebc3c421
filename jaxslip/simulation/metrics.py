"""Key figures of solved runs of the single wheel (the quantities of Fig. 4 of Balakrishna &
Ghosal): peak slip, time beyond the curve's peak, deviation from rolling, final state.
Imports the vehicle layer and :mod:`jaxslip.simulation.integrate`."""

from __future__ import annotations

from typing import Any

import equinox as eqx
import numpy as np
from jaxtyping import Float

from jaxslip._precision import float64_mode

__all__ = ["WHEEL_METRIC_DEFINITIONS", "wheel_metrics", "wheel_run_metrics"]

WHEEL_METRIC_DEFINITIONS = {
    "peak_abs_slip": "max |slip| over the save grid (dimensionless)",
    "final_v_over_r_thetadot": "v / (r thetadot) at t1 (1 = rolling; null if thetadot = 0)",
    "time_beyond_peak_s": (
        "time with |slip| > the curve's peak slip (curve.peak()[0]), s: the trapezoidal "
        "integral of the indicator on the save grid, so resolved to about one save-grid "
        "spacing (time.dt_s) per crossing"
    ),
    "max_deviation_from_rolling_rad_s": "max |thetadot - v/r| over the save grid, rad/s",
    "curve_peak_slip": "slip at the traction curve's peak, curve.peak()[0] (dimensionless)",
    "curve_peak_mu": "adhesion coefficient at the curve's peak (dimensionless)",
    "peak_abs_mu": "max |mu| used over the save grid (dimensionless)",
    "final_x_m": "x at t1, m",
    "final_v_m_s": "v at t1, m/s",
    "final_thetadot_rad_s": "thetadot at t1, rad/s",
}
"""Key figures of :func:`wheel_metrics` (what the ``single_wheel`` kind writes)."""


def wheel_metrics(
    ts: Float[np.ndarray, " n"],
    x: Float[np.ndarray, " n"],
    v: Float[np.ndarray, " n"],
    thetadot: Float[np.ndarray, " n"],
    slip: Float[np.ndarray, " n"],
    mu: Float[np.ndarray, " n"],
    radius: float,
    peak: tuple[float, float],
) -> dict[str, float | None]:
    """Key figures of one trajectory (see :data:`WHEEL_METRIC_DEFINITIONS`).

    Arguments:
        ts: save times, s, shape ``(n,)``.
        x, v, thetadot: states at ``ts`` (m, m/s, rad/s).
        slip, mu: slip and adhesion coefficient at ``ts`` (dimensionless).
        radius: wheel radius, m.
        peak: ``(slip, mu)`` at the traction curve's peak.
    """
    v_over_r = v / radius
    beyond = (np.abs(slip) > peak[0]).astype(np.float64)
    final_ratio = v_over_r[-1] / thetadot[-1] if thetadot[-1] != 0 else None
    return {
        "peak_abs_slip": float(np.max(np.abs(slip))),
        "final_v_over_r_thetadot": None if final_ratio is None else float(final_ratio),
        "time_beyond_peak_s": float(np.trapezoid(beyond, ts)),
        "max_deviation_from_rolling_rad_s": float(np.max(np.abs(thetadot - v_over_r))),
        "curve_peak_slip": float(peak[0]),
        "curve_peak_mu": float(peak[1]),
        "peak_abs_mu": float(np.max(np.abs(mu))),
        "final_x_m": float(x[-1]),
        "final_v_m_s": float(v[-1]),
        "final_thetadot_rad_s": float(thetadot[-1]),
    }


def wheel_run_metrics(solution: Any, models: Any, dataset: Any = None) -> list[dict[str, Any]]:
    """:func:`wheel_metrics` of every member of a batch solve of single wheels.

    Arguments:
        solution: a :func:`~jaxslip.simulate_batch` solution of ``m`` members, one batch axis.
        models: the members' :class:`~jaxslip.SingleWheel` models, stacked
            (:func:`~jaxslip.stack_models`).
        dataset: ``solution.to_xarray(models)`` if already computed (its ``slip`` and ``mu``
            are used), else computed here.

    Returns:
        One dict per member (keys :data:`WHEEL_METRIC_DEFINITIONS`), every value ``None``
        for a member whose solve failed.
    """
    ds = solution.to_xarray(models) if dataset is None else dataset
    ok = np.asarray(solution.result_codes()) == 0
    ys = np.asarray(solution.ys)
    ts = ds["time"].values
    slip, mu = ds["slip"].values, ds["mu"].values
    with float64_mode():
        peak_slip, peak_mu = eqx.filter_vmap(lambda c: c.peak())(models.curve)
    peak_slip, peak_mu, radius = (
        np.asarray(peak_slip),
        np.asarray(peak_mu),
        np.asarray(models.radius),
    )
    out = []
    for k in range(ys.shape[0]):
        if not ok[k]:
            out.append(dict.fromkeys(WHEEL_METRIC_DEFINITIONS))
            continue
        out.append(
            wheel_metrics(ts, ys[k, :, 0], ys[k, :, 1], ys[k, :, 3], slip[k], mu[k],
                          float(radius[k]), (float(peak_slip[k]), float(peak_mu[k])))
        )  # fmt: skip
    return out
