"""Where the residuals exceed the noise (:func:`residual_windows`), the conditions along a
trajectory (:func:`conditions_along`) and the fitted models' trajectories."""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxslip.identification.diagnosis._fits import _measured_along, _solve_alone, _with_inputs_of
from jaxslip.identification.diagnosis._results import MeasuredRun
from jaxslip.identification.diagnosis._superset import _Setup
from jaxslip.identification.dynamics import DynamicsFit
from jaxslip.vehicles.augmented import AugmentedWheel


def residual_windows(
    ts: Sequence[Any],
    residuals: np.ndarray,
    channels: Sequence[str],
    conditions: Sequence[Mapping[str, Any]],
    names: Sequence[str],
    *,
    window: int | None = None,
) -> dict[str, Any]:
    """Where the residuals exceed the noise, and what goes with it.

    Arguments:
        ts: per run, the sample times (s).
        residuals: normalised residuals, shape ``(R, n_max, C)`` (NaN past a run's end).
        channels: the ``C`` channel names.
        conditions: per run, ``{condition: (n,) array}`` (speed, slip, ...).
        names: the runs' names.
        window: moving-window length in samples (default 5 % of a run, at least 5).

    Returns:
        ``{windows: [{run, t_start, t_end, excess, channel, conditions}], correlations:
        {condition: Spearman rho of the moving mean square with the condition},
        threshold, per_channel_rms, moving: per run (n,) moving mean square}``. The
        threshold is the chi-square bound ``1 + 3 sqrt(2 / (w C))`` of a mean of ``w C``
        unit-variance squares.
    """
    C = len(channels)
    out_windows, moving, allm, allc = [], [], [], {}
    thr = None
    for r, t in enumerate(ts):
        t = np.asarray(t)
        n = t.shape[0]
        w = window or max(5, n // 20)
        thr = 1.0 + 3.0 * math.sqrt(2.0 / (w * C))
        e2 = np.nanmean(residuals[r, :n] ** 2, axis=1)
        k = np.ones(w) / w
        mv = np.convolve(e2, k, mode="same")
        moving.append(mv)
        allm.append(mv)
        for cname, v in conditions[r].items():
            allc.setdefault(cname, []).append(np.asarray(v, np.float64)[:n])
        above = mv > thr
        i = 0
        while i < n:
            if not above[i]:
                i += 1
                continue
            j = i
            while j + 1 < n and above[j + 1]:
                j += 1
            seg = slice(i, j + 1)
            per_ch = np.nanmean(residuals[r, seg] ** 2, axis=0)
            out_windows.append(
                {
                    "run": names[r],
                    "t_start": float(t[i]),
                    "t_end": float(t[j]),
                    "excess": float(np.max(mv[seg])),
                    "channel": channels[int(np.argmax(per_ch))],
                    "conditions": {
                        c: float(np.mean(np.asarray(v, np.float64)[seg]))
                        for c, v in conditions[r].items()
                    },
                }
            )
            i = j + 1
    m = np.concatenate(allm)
    corr = {}
    for cname, parts in allc.items():
        v = np.concatenate(parts)
        if np.std(v) > 0 and np.std(m) > 0:
            # Spearman's rho with tied values at their average rank (a condition such as
            # the direction takes a few values only).
            from scipy.stats import spearmanr

            with warnings.catch_warnings():  # all-tied values: no correlation (NaN)
                warnings.simplefilter("ignore")
                rho = float(spearmanr(m, v).statistic)
            if math.isfinite(rho):
                corr[cname] = rho
    rms = {c: float(np.sqrt(np.nanmean(residuals[..., j] ** 2))) for j, c in enumerate(channels)}
    return {
        "windows": sorted(out_windows, key=lambda w: -w["excess"]),
        "correlations": dict(sorted(corr.items(), key=lambda kv: -abs(kv[1]))),
        "threshold": thr,
        "per_channel_rms": rms,
        "moving": moving,
    }


CONDITION_UNITS = {
    "speed": "m/s",
    "slip": "1",
    "acceleration": "m/s^2",
    "torque": "N m",
    "load": "N",
    "direction": "1",
}
"""Units of the conditions of :func:`conditions_along`."""


def conditions_along(model, ts, ys, outs=None) -> dict[str, np.ndarray]:
    """Speed (m/s), slip (1), acceleration (m/s^2), torque (N m), load (N) and direction
    (sign of the speed) along a trajectory, each shape ``(n,)``; for the robot the body
    speed, the largest wheel slip and torque and the total load."""
    ts = np.asarray(ts)
    ys = np.asarray(ys)
    if outs is None:
        outs = _measured_along(model, jnp.asarray(ts), jnp.asarray(ys))[1]
    outs = {k: np.asarray(v) for k, v in outs.items()}
    if isinstance(model, AugmentedWheel):
        v = ys[:, 1]
        slip = outs["slip"]
        torque = outs["torque"]
        load = outs["normal_load"]
    else:
        V = ys[:, 3:6]
        v = np.hypot(V[:, 0], V[:, 1]) * np.sign(V[:, 0] + 1e-12)
        slip = np.max(np.abs(np.stack([outs[f"slip{i}"] for i in (1, 2, 3)], 1)), axis=1)
        tau = np.stack([np.asarray(jax.vmap(s)(jnp.asarray(ts))) for s in model.base.torques], 1)
        torque = np.max(np.abs(tau), axis=1)
        load = np.full_like(v, float(np.sum(np.asarray(model.base.wheel_loads))))
    acc = np.gradient(v, ts)
    return {
        "speed": np.abs(v),
        "slip": np.abs(slip),
        "acceleration": np.abs(acc),
        "torque": np.abs(torque),
        "load": load,
        "direction": np.sign(v),
    }


def _trajectories(setup: _Setup, fit: DynamicsFit, runs: list[MeasuredRun]):
    """Per run: the fitted model, its trajectory, measured channels and outputs."""
    out = {}
    for run in runs:
        m = _with_inputs_of(fit.model, setup.wrap(run.model, setup.model_effects))
        ts = np.asarray(run.ts)
        _, ys, meas, outs = _solve_alone(setup, run, m, measure=True)
        ys = np.asarray(ys)
        out[run.name] = {
            "model": m,
            "ts": ts,
            "ys": ys,
            "measured": {k: np.asarray(v) for k, v in meas.items()},
            "outputs": {k: np.asarray(v) for k, v in outs.items()},
        }
    return out


def _windows_of(setup: _Setup, fit: DynamicsFit, tr: dict[str, Any]) -> dict[str, Any]:
    conds = [
        conditions_along(
            tr[r.name]["model"], tr[r.name]["ts"], tr[r.name]["ys"], tr[r.name]["outputs"]
        )
        for r in setup.train
    ]
    return residual_windows(
        [r.ts for r in setup.train],
        fit.residuals,
        [c.removesuffix("_measured") for c in fit.channels],
        conds,
        [r.name for r in setup.train],
    )
