"""A time-local change of adhesion fitted to a run's window (:func:`fit_local_change`)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from jaxslip._precision import float64_entry
from jaxslip.identification.diagnosis._fits import REFIT_STALL
from jaxslip.identification.diagnosis._results import LocalChange, MeasuredRun
from jaxslip.identification.diagnosis._statistics import NOISE_FLOOR_Z, _floor_z
from jaxslip.simulation.integrate import SolverConfig
from jaxslip.vehicles import effects as fx
from jaxslip.vehicles.augmented import AugmentedWheel
from jaxslip.vehicles.single_wheel import SingleWheel

LOCAL_SCREEN_STEPS = 10
"""Levenberg-Marquardt steps of each start of :func:`fit_local_change` before the best
start alone goes on to ``max_steps``."""


@float64_entry
def fit_local_change(
    run: MeasuredRun,
    *,
    params: Sequence[str],
    window: tuple[float, float],
    effects: Sequence[fx.AbstractEffect] = (),
    edge: float | None = None,
    config: SolverConfig | None = None,
    max_steps: int = 100,
    only_if_needed: bool = False,
) -> LocalChange | None:
    """Fit a time-local change of adhesion to one run of the single wheel: the run's model
    (with ``effects`` added) times a :class:`~jaxslip.vehicles.effects.LocalAdhesion`, whose
    ``factor``, ``t_on`` and ``t_off`` are fitted through the ODE together with ``params``
    (the baseline's, from their values in ``run.model``).

    Arguments:
        run: the measured run (its ``model`` a :class:`SingleWheel`).
        params: the baseline's free parameters (dotted paths into the wheel).
        window: ``(t_start, t_end)``, s: where the residuals say the change is (e.g. a
            :func:`residual_windows` window); the start of ``t_on`` and ``t_off``.
        effects: effects already in the model (at their values).
        edge: width of the window's smooth edges, s (default two sample intervals).
        config, max_steps: the solve and the Levenberg-Marquardt step budget.
        only_if_needed: return ``None``, fitting nothing, when the run's model without the
            change is already at the noise floor (the chi-square test below).

    Four starts (the end at half and all of the window, the factor at 0.5 and 2), each
    for :data:`LOCAL_SCREEN_STEPS` steps; the best goes on to ``max_steps``. The factor is
    fitted in log (stays positive); the window's times are bounded by the run's first and
    last samples. The refit of the best start stops once a step promises less than
    ``1 / max_steps`` of the chi-square still above the noise floor's bound (the change
    cannot reach the floor at that pace). The gap before is the baseline's (the run's
    model without the change: the factor at 1).
    """
    from jaxslip.identification.dynamics import fit_dynamics

    if not isinstance(run.model, SingleWheel):
        raise TypeError(
            f"fit_local_change: run {run.name!r} has a {type(run.model).__name__}; a local "
            "change of adhesion is modelled for the single wheel only"
        )
    ts = np.asarray(run.ts, np.float64)
    lo, hi = float(ts[0]), float(ts[-1])
    a, b = (float(x) for x in window)
    if not (math.isfinite(a) and math.isfinite(b) and lo <= a < b <= hi):
        raise ValueError(
            f"window must be (t_start, t_end) with {lo:g} <= t_start < t_end <= {hi:g} s (the "
            f"run's span), got {window!r}"
        )
    dt = float(np.median(np.diff(ts)))
    edge = 2.0 * dt if edge is None else float(edge)
    pad = 0.5 * dt  # the start strictly inside the bounds
    a, b = min(max(a, lo + pad), hi - 2 * pad), min(max(b, lo + 2 * pad), hi - pad)
    effects = tuple(effects)
    k = len(effects)
    names = [f"effects.{k}.{p}" for p in ("factor", "t_on", "t_off")]
    data = {c: np.asarray(x) for c, x in run.data.items()}

    def fit_from(model, budget, stall=None):
        return fit_dynamics(
            model,
            ts,
            data,
            params=[*(f"base.{p}" for p in params), *names],
            bounds={names[1]: (lo, hi), names[2]: (lo, hi)},
            sigma=dict(run.sigma),
            y0=run.y0,
            config=config,
            max_steps=budget,
            stall_chi2=stall,
        )  # one compiled program for every start, budget and stall (all traced values)

    def window_at(factor, end):
        return AugmentedWheel(
            run.model, (*effects, fx.LocalAdhesion(factor=factor, t_on=a, t_off=end, edge=edge))
        )

    # The gap before: the start cost of the same program with the change neutral (factor
    # 1 is the run's model), not a solve of the model without it (a program of its own).
    n_data = sum(int(np.size(x)) for x in data.values())
    chi2_before = 2.0 * fit_from(window_at(1.0, b), 1).initial_cost
    gap_before = math.sqrt(chi2_before / max(n_data, 1))
    if only_if_needed and _floor_z(chi2_before, n_data - len(params)) < NOISE_FLOOR_Z:
        return None
    fit = None
    # The residuals' window starts where the change does, but lasts until the states have
    # recovered, past the change's end: the end is searched from several starts, and the
    # factor from below and above 1 (at 1 the window's times have no effect to fit by).
    # Each start runs a few steps; the best goes on to convergence (four full fits per
    # run were the longest stage of an out-of-library diagnosis on 3 x 2000 samples).
    screen = min(LOCAL_SCREEN_STEPS, max_steps)
    for frac in (0.5, 1.0):
        for factor in (0.5, 2.0):
            f = fit_from(window_at(factor, max(a + frac * (b - a), a + 2 * pad)), screen)
            if fit is None or (np.isfinite(f.cost) and f.cost < fit.cost):
                fit = f
    dof = max(n_data - len(fit.element_names), 1)
    floor = dof + NOISE_FLOOR_Z * math.sqrt(2.0 * dof)  # the chi-square test's bound
    if screen < max_steps and not fit.success:
        # A step promising less than 1/max_steps of the way down to the noise floor ends
        # the refit: at that pace the budget cannot reach the floor, and the change does
        # not explain the run (measured: an actuator deadband's windows, 90 steps gaining
        # 0.02 % of a chi-square 7x the floor).
        stall = max(REFIT_STALL, (2.0 * fit.cost - floor) / max_steps)
        f = fit_from(fit.model, max_steps, stall)
        if np.isfinite(f.cost) and f.cost <= fit.cost:
            fit = f
    r = np.asarray(fit.residuals, np.float64)
    n = int(np.sum(np.isfinite(r)))
    chi2 = float(np.nansum(r**2))
    val = {p: float(np.asarray(fit.values[p])) for p in names}
    se = {p.split(".")[-1]: float(np.asarray(fit.standard_errors[p])) for p in names}
    values = {p.removeprefix("base."): v for p, v in fit.values.items()}
    factor, t_on, t_off = val[names[0]], val[names[1]], val[names[2]]
    if t_on > t_off and factor < 2.0:
        # Ends crossed: h(t) is minus the window from t_off to t_on, so the same adhesion
        # is the factor 2 - factor there (the fit's own values stay as fitted).
        factor, t_on, t_off = 2.0 - factor, t_off, t_on
        se["t_on"], se["t_off"] = se["t_off"], se["t_on"]
    return LocalChange(
        run=run.name,
        factor=factor,
        t_on=t_on,
        t_off=t_off,
        standard_errors=se,
        gap_before=gap_before,
        gap_after=float(np.sqrt(chi2 / max(n, 1))),
        at_noise_floor=bool(_floor_z(chi2, dof) < NOISE_FLOOR_Z),
        values=values,
        fit=fit,
    )


def _local_changes(
    setup, params, cal, windows, config, max_steps, out_of_time=lambda: False
) -> list[LocalChange] | None:
    """:func:`fit_local_change` on the worst window of each training run that the calibrated
    baseline leaves above the noise floor (single wheel runs only; none otherwise); ``None``
    when ``out_of_time()`` before a run's fit (the changes are judged together, so a part
    is not reported). A run at the noise floor has nothing to explain: its windows are the
    noise's excursions (measured: a patch in one run of three, and changes of factor 0.99
    and 1.01 fitted in the two others)."""
    from jaxslip.identification.dynamics import _place

    if not all(isinstance(r.model, SingleWheel) for r in setup.train):
        return []
    res = np.asarray(cal.fit.residuals, np.float64)
    todo = []
    for k, r in enumerate(setup.train):
        mine = [w for w in windows["windows"] if w["run"] == r.name]
        rk = res[k][np.isfinite(res[k])]
        z = _floor_z(float(rk @ rk), rk.size)
        if mine and z >= NOISE_FLOOR_Z:
            todo.append((z, r, max(mine, key=lambda w: w["excess"])))
    # The worst run first. A change in one run distorts the calibration of all of them (a
    # patch in one run of three left the two others above the floor), so the others start
    # from its fit's baseline values and are fitted only if still above the floor there;
    # if the worst run's change does not reach the floor, no run's can make the diagnosis
    # a local effect, and the others are not fitted.
    out: list[LocalChange] = []
    vals = None
    for _, r, w in sorted(todo, key=lambda x: -x[0]):
        if out_of_time():
            return None
        if vals is None:
            vals = {p: jnp.asarray(cal.values[f"base.{p}"]) for p in params}
        run = dataclasses.replace(r, model=_place(r.model, list(params), list(vals.values())))
        lc = fit_local_change(
            run,
            params=params,
            window=(w["t_start"], w["t_end"]),
            config=config,
            max_steps=max(100, max_steps),
            only_if_needed=bool(out),
        )
        if lc is None:
            continue
        out.append(lc)
        if not lc.at_noise_floor:
            break
        if len(out) == 1:
            vals = {p: jnp.asarray(lc.values[p]) for p in params}
    return out
