"""Scalar figures of merit of a run, computed from saved trajectories (traceable, so a
sweep reduces each member inside its compiled chunk)."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxslip.control.closed_loop import ClosedLoop
from jaxslip.vehicles.omni_robot import OmniRobot

__all__ = ["time_where", "tracking_metrics"]


def time_where(ts: Float[Array, " n"], mask) -> Float[Array, ""]:
    """Time (s) during which ``mask`` holds, by the trapezoidal rule on the save grid ``ts``
    (resolution: one save interval)."""
    w = mask.astype(ts.dtype)
    return jnp.sum(0.5 * (w[1:] + w[:-1]) * jnp.diff(ts))


def tracking_metrics(model: ClosedLoop, solution) -> dict[str, Float[Array, ""]]:
    """Figures of one closed-loop robot run, on its save grid.

    Returns (all scalars):
        max_radial_error_m: ``max |R_d - |(x, y) - c||`` (Table I; circle references only,
            else NaN), m.
        rms_tracking_error_m: RMS of ``|(x, y) - (x_d, y_d)|``, m.
        peak_abs_slip: largest ``|lambda_i|`` over wheels and time (slip plants only).
        peak_abs_torque_Nm: largest ``|tau_i|``, N m.
        time_beyond_peak_s: time with any wheel's ``|lambda|`` above the curve's peak slip, s.
    """
    out = model.evaluate_outputs(solution.ts, solution.ys)
    nan = jnp.asarray(jnp.nan)
    taus = jnp.stack([out[f"tau{i}"] for i in (1, 2, 3)], axis=-1)
    res = {
        "max_radial_error_m": jnp.max(out["radial_error"]) if "radial_error" in out else nan,
        "rms_tracking_error_m": jnp.sqrt(jnp.mean(out["tracking_error"] ** 2)),
        "peak_abs_torque_Nm": jnp.max(jnp.abs(taus)),
    }
    if isinstance(model.plant, OmniRobot):
        slips = jnp.stack([out[f"slip{i}"] for i in (1, 2, 3)], axis=-1)
        s_peak, _ = model.plant.curve.peak()
        beyond = jnp.any(jnp.abs(slips) > s_peak, axis=-1)
        res["peak_abs_slip"] = jnp.max(jnp.abs(slips))
        res["time_beyond_peak_s"] = time_where(solution.ts, beyond)
    else:
        res["peak_abs_slip"] = nan
        res["time_beyond_peak_s"] = nan
    return res
