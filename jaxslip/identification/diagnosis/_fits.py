"""Fits of sub-models of the superset: the calibration, a round's candidates, a refit in
chunks, their records (:class:`CandidateFit`), held-out gaps and Jacobian columns."""

from __future__ import annotations

import math
import warnings
from typing import Any

import equinox as eqx
import numpy as np

from jaxslip.identification.diagnosis._results import CandidateFit, MeasuredRun
from jaxslip.identification.diagnosis._statistics import _bic, _floor_z, _ljung_box_p
from jaxslip.identification.diagnosis._superset import _measured, _Setup
from jaxslip.identification.dynamics import DynamicsFit, fit_nested
from jaxslip.simulation.integrate import simulate_batch, stack_models
from jaxslip.vehicles.omni_robot import OmniRobot

SCREENING_TOL = 1e-4
"""Levenberg-Marquardt ``rtol`` and ``atol`` of a round's candidate fits (the calibration and
the refit of a chosen candidate converge at 1e-8). On 3 runs of 2000 samples with a hidden
lag, five candidates took 65 steps at 1e-4 against 131 at 1e-8 (24 s against 48 s), with
every chi-square and every prediction within 1e-3 (in noise units) of the 1e-8 fits: a
candidate that cannot explain the data crawled for up to 35 steps without changing its
fit."""


SCREENING_STALL = 0.1
"""A round's candidate fit also stops at a point whose next trial step would lower its
chi-square by less than this, by the Gauss-Newton model (``stall_chi2`` of
:func:`jaxslip.identification.dynamics.fit_nested`), a hundredth of :data:`BIC_EVIDENCE`: an effect
that cannot help runs its parameter off towards absent (a lag's log T towards -inf) and never
settles (measured: 30 steps for a chi-square change of 0.03)."""


REFIT_STALL = 1e-3
"""The same for the calibration and the refits of chosen effects, whose values are reported:
a chi-square within 1e-3 of the optimum puts the parameters within 0.03 standard errors
of it."""


DECIDE_STALL = 0.1
"""The stall threshold (chi-square) of the fits that decide between models (a chosen
candidate's refit, the pairs, the pruning, the swaps): a hundredth of :data:`BIC_EVIDENCE`.
The final model is then refitted at :data:`REFIT_STALL`, as its values are reported
(measured: a Stribeck friction standing in for quadratic drag, 200 steps and 91 s at
1e-3, crawling along a valley of parameters the runs hardly pin)."""


POLISH_CHUNK = 40
"""Levenberg-Marquardt steps of a refit between two looks at the clock (:func:`_polish`)."""


PUSHED_AWAY = 3.0
"""A calibrated baseline parameter more than this factor from the user's start (or of the
other sign) counts as pushed to an extreme by a missing effect."""


@eqx.filter_jit
def _measured_along(model, ts, ys):
    """What the sensors report along a trajectory, and the model's outputs (compiled: the
    superset model's outputs evaluated op by op would dominate the diagnosis' time)."""
    return model.measured(ts, ys), model.evaluate_outputs(ts, ys)


def _candidate_start(
    setup: _Setup, current: list[int], current_values: dict[str, Any], i: int | None
) -> tuple[list[str], dict[str, Any]]:
    """The free paths and start values of candidate ``i`` added to the current model
    (``None``, or one already in: the current model itself)."""
    free = setup.base_paths + [p for j in current for p in setup.cand_paths(j)]
    v = setup.absent_values() | dict(current_values)
    if i is not None and i not in current:
        free = free + setup.cand_paths(i)
        v.update({f"effects.{i}.{p}": x for p, x in setup.start[i].items()})
        if not current:
            # First round: a candidate starts from the calibrated baseline, except for
            # a parameter the calibration pushed to an extreme to absorb the missing
            # effect (lambda_peak -> 1e-10 against a hidden lag, measured), far from
            # where the candidate's optimum lies: that one starts from the user's start.
            # (Every candidate from the user's start redid the calibration's steps: a
            # robot's 20 steps, 1.1 -> 0.4 of the chi-square, in each of 9 fits.)
            v = {k: x for k, x in v.items() if not _pushed_away(setup, k, x)}
    return free, v


def _pushed_away(setup: _Setup, path: str, value: Any) -> bool:
    """Whether the baseline parameter ``path`` (``"base.curve.mu_peak"``) at the calibrated
    ``value`` lies more than :data:`PUSHED_AWAY` times from its start, or on the other side
    of zero (an effect's path: never)."""
    if not path.startswith("base."):
        return False
    from jaxslip.identification.dynamics import _get, _parts

    a = np.asarray(value, np.float64)
    s0 = np.asarray(_get(setup.train[0].model, _parts(path[len("base.") :])), np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = a / s0
    same = np.where(s0 == 0, np.abs(a) <= 0, ratio > 0)
    far = np.where(s0 == 0, False, (ratio > PUSHED_AWAY) | (ratio < 1.0 / PUSHED_AWAY))
    return bool(np.any(~same | far))


def _fit_round(
    setup: _Setup,
    current: list[int],
    current_values: dict[str, Any],
    cands: list[int | None],
    num_free: int | None,
    with_current: bool = True,
):
    """The current model (unless not ``with_current``) and each candidate added to it, as
    one nested fit."""
    models = setup.models(setup.train)
    dat = [_measured(r.data, r.sigma) for r in setup.train]
    y0s = [setup.y0(r, m) for r, m in zip(setup.train, models, strict=True)]
    subsets, values = [], []
    for i in ([None] if with_current else []) + list(cands):
        free, v = _candidate_start(setup, current, current_values, i)
        subsets.append(free)
        values.append(v)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # identifiability warnings are in the result
        fits = fit_nested(
            models if len(models) > 1 else models[0],
            [r.ts for r in setup.train] if len(models) > 1 else setup.train[0].ts,
            [d for d, _ in dat] if len(models) > 1 else dat[0][0],
            params=setup.all_paths,
            subsets=subsets,
            values=values,
            typical=setup.typical,
            sigma=[s for _, s in dat] if len(models) > 1 else dat[0][1],
            y0=y0s if len(models) > 1 else y0s[0],
            config=setup.config,
            max_steps=setup.max_steps,
            num_free=num_free,
            executor=setup.executor,
            group_size=setup.group_size,
            rtol=SCREENING_TOL,
            atol=SCREENING_TOL,
            stall_chi2=SCREENING_STALL,
        )
    return fits


def _fit_one(
    setup: _Setup,
    free: list[str],
    values: dict[str, Any],
    num_free: int,
    max_steps: int,
    stall: float = REFIT_STALL,
) -> DynamicsFit | None:
    """One sub-model of the superset fitted alone (the batch-of-one program, compiled once
    and shared by the calibration and every polish)."""
    setup.programs.add(num_free)
    models = setup.models(setup.train)
    dat = [_measured(r.data, r.sigma) for r in setup.train]
    y0s = [setup.y0(r, m) for r, m in zip(setup.train, models, strict=True)]
    multi = len(models) > 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        (fit,) = fit_nested(
            models if multi else models[0],
            [r.ts for r in setup.train] if multi else setup.train[0].ts,
            [d for d, _ in dat] if multi else dat[0][0],
            params=setup.all_paths,
            subsets=[free],
            values=[values],
            typical=setup.typical,
            sigma=[s for _, s in dat] if multi else dat[0][1],
            y0=y0s if multi else y0s[0],
            config=setup.config,
            max_steps=max_steps,
            num_free=num_free,
            stall_chi2=stall,
        )
    return fit


def _calibrate(setup: _Setup, num_free: int) -> DynamicsFit:
    """The baseline's parameters fitted alone (every effect absent), with a generous step
    budget: the start of the current model's refits."""
    fit = _fit_one(
        setup, setup.base_paths, setup.absent_values(), num_free, max(200, 4 * setup.max_steps)
    )
    if fit is None:
        raise ValueError("the baseline fit failed: its start does not solve")
    return fit


def _polish(
    setup: _Setup,
    current: list[int],
    best: CandidateFit,
    ref_bic: float,
    num_free: int,
    stall: float = DECIDE_STALL,
    out_of_time=lambda: False,
    cut: list[str] | None = None,
    give_up=lambda fit: False,
) -> CandidateFit:
    """The chosen candidate refitted alone from its batch optimum with a generous budget
    (the batch's fits stop at ``max_steps``); the better of the two is kept.

    The budget is spent in chunks of :data:`POLISH_CHUNK` steps, each from the last one's
    optimum (the step budget is traced: one program), and no further chunk starts once
    ``out_of_time()``; a refit cut short that way is named in ``cut``. Nor does one start
    once ``give_up(fit)`` says that the refit so far (a :class:`DynamicsFit`) is not worth
    finishing (a restart that is worse than another contender or unphysical again:
    :func:`_restarted`). An effect the runs
    hold converges in a few steps (0.7-1.6 s on the wheel, measured), one standing in for
    physics it does not have may not converge in 200 (131 s on the robot with uneven
    wheel loads, measured, past a 170 s budget)."""
    free = setup.base_paths + [p for i in current for p in setup.cand_paths(i)]
    vals = setup.absent_values() | dict(best.values)
    left, f = max(200, 4 * setup.max_steps), None
    while left > 0:
        n = min(POLISH_CHUNK, left)
        g = _fit_one(setup, free, vals, num_free, n, stall)
        if g is None:
            break
        f, left = g, left - n
        setup.say(f"refitting {best.effect}: chi-square {2 * g.cost:.6g} after {g.num_steps} steps")
        if g.num_steps < n:  # converged or stalled
            break
        if give_up(g):
            break
        if out_of_time():
            if cut is not None:
                cut.append(f"the refit of {best.effect} to convergence (cut short)")
            break
        vals = setup.absent_values() | dict(g.values)
    if f is None:
        return best
    pol = _record(best.effect, f, _gaps(setup, [f])[0], ref_bic, setup)
    return pol if pol.usable and pol.bic <= best.bic else best


def _solve_alone(setup: _Setup, run: MeasuredRun, model, measure: bool = False):
    """``model`` (a superset model under ``run``'s inputs) solved on ``run``'s samples
    through the batch-of-one program that every held-out gap and trajectory shares: a
    batch of a round's candidates compiled a program per batch size (14-17 s per round on
    3 runs of 2000 samples, for solves of 0.1-0.3 s each), and each run's length its own.
    ``measure``: also the sensors' readings and the outputs along it (``_measured_along``,
    at the same shared length)."""
    ts = np.asarray(run.ts)
    n = ts.shape[0]
    # Saved at the longest run's length (the last time repeated, sliced off after): runs of
    # other lengths share the compiled solve instead of compiling one each.
    n_pad = max(np.shape(r.ts)[0] for r in (*setup.train, *setup.valid))
    ts_pad = np.concatenate([ts, np.full(n_pad - n, ts[-1])]) if n_pad > n else ts
    sol = simulate_batch(
        stack_models([model]), setup.y0(run, model), t0=ts[0], t1=ts[-1], ts=ts_pad,
        config=setup.config,
    )  # fmt: skip
    if not measure:
        return sol.ts[0][:n], sol.ys[0][:n]
    meas, outs = _measured_along(model, sol.ts[0], sol.ys[0])
    cut = lambda d: {k: v[:n] for k, v in d.items()}  # noqa: E731
    return sol.ts[0][:n], sol.ys[0][:n], cut(meas), cut(outs)


def _gaps(setup: _Setup, fits: list[DynamicsFit | None]) -> list[dict[str, float]]:
    """Held-out (else training) normalised RMS per channel of each fit (``{}`` for a fit
    that is ``None``)."""
    runs = setup.valid or setup.train
    sums: list[dict[str, list[float]]] = [dict() for _ in fits]
    for run in runs:
        m0 = setup.wrap(run.model, setup.model_effects)
        for f, acc in zip(fits, sums, strict=True):
            if f is None:
                continue
            # The fitted run-0 model carries every parameter; move them onto this run.
            m = _with_inputs_of(f.model, m0)
            meas = _solve_alone(setup, run, m, measure=True)[2]
            for c, d in run.data.items():
                s = np.broadcast_to(np.asarray(run.sigma[c], np.float64), np.shape(run.ts))
                r = (np.asarray(meas[c]) - np.asarray(d)) / s
                acc.setdefault(c, []).extend(np.where(np.isfinite(r), r, 1e6).tolist())
    return [{c: float(np.sqrt(np.mean(np.square(v)))) for c, v in acc.items()} for acc in sums]


def _with_inputs_of(src, dst):
    """``dst`` (a superset model under another run's inputs) with the parameters of
    ``src`` (every array leaf except the inputs)."""
    base_src, base_dst = src.base, dst.base
    inputs = (lambda m: m.torques) if isinstance(base_dst, OmniRobot) else (lambda m: m.torque)
    new_base = eqx.tree_at(inputs, base_src, inputs(base_dst))
    return eqx.tree_at(lambda m: m.base, src, new_base)


def _record(label: str, f: DynamicsFit | None, gap, k_ref: float | None, setup: _Setup):
    if f is None:
        nan = float("nan")
        return CandidateFit(
            label,
            {},
            {},
            nan,
            0,
            0,
            0,
            math.inf,
            math.inf,
            nan,
            False,
            "start does not solve",
            usable=False,
        )
    chi2 = 2.0 * f.cost
    n, k = f.num_samples, len(f.element_names)
    dof = max(n - k, 1)
    bic = _bic(f)
    # Over the freed elements only: of an array parameter freed element by element (the
    # sparse regression's coefficients), the held elements have no standard error.
    det: dict[str, float] = {}
    var = np.diag(np.asarray(f.covariance)) if len(f.element_names) else np.zeros(0)
    for e, v in zip(f.element_names, var, strict=True):
        if e.startswith("effects."):
            p = e.split("[")[0]
            se = math.sqrt(v) if v >= 0 else math.inf
            det[p] = max(det.get(p, 0.0), 3.0 * (se if np.isfinite(se) else math.inf))
    # An effect parameter that trades off exactly against the baseline's (a peak-slip
    # stretch against a free lambda_peak) has no finite standard error: nothing is learnt.
    degenerate = [p for p, v in det.items() if not np.isfinite(v)]
    chi2_ok = np.isfinite(chi2) and all(np.isfinite(v) for v in gap.values())
    return CandidateFit(
        effect=label,
        values=dict(f.values),
        standard_errors=dict(f.standard_errors),
        chi2=chi2,
        dof=dof,
        n=n,
        k=k,
        bic=bic,
        delta_bic=0.0 if k_ref is None else bic - k_ref,
        noise_floor_z=_floor_z(chi2, dof),
        success=bool(f.success),
        status=(
            f"not identifiable with the baseline's parameters ({', '.join(degenerate)})"
            if degenerate
            else f.status
        ),
        whiteness_p=_ljung_box_p(f.residuals),
        gap=gap,
        detectable=det,
        fit=f,
        usable=chi2_ok and not degenerate,
    )


def _split_jacobian(f: DynamicsFit, elems: list[str]):
    """A fit's residuals (flat), its Jacobian's columns of every element but ``elems``, and
    those of ``elems`` in their order."""
    names = list(f.element_names)
    J = np.nan_to_num(np.asarray(f.jacobian))
    cols = [names.index(e) for e in elems]
    rest = [j for j in range(J.shape[1]) if j not in cols]
    return np.nan_to_num(np.asarray(f.residuals)).reshape(-1), J[:, rest], J[:, cols]


def _jacobian_columns(setup, base_free, groups, vals, num_free):
    """Residuals ``r`` at ``vals``, their Jacobian ``B`` w.r.t. ``base_free`` and ``U``
    w.r.t. every element of ``groups`` (lists of scalar paths, in order), from the fit
    program itself: one Levenberg-Marquardt step evaluates the residuals and their Jacobian
    at the start, then stops; as many groups per call as the program has free slots beside
    ``base_free``, a few calls in all, instead of a differentiated solve of its own (a
    program of its own: 9 s of tracing and compilation out of the 13 s the separate
    linearisation cost on 3 runs of 2000 samples, measured). ``None`` if the start does not
    solve."""
    room = num_free - sum(setup.sizes[p] for p in base_free)
    chunks, cur = [], []
    for g in groups:
        if cur and len(cur) + len(g) > room:
            chunks.append(cur)
            cur = []
        cur = cur + list(g)
    if cur or not chunks:
        chunks.append(cur)
    r = B = None
    blocks = []
    for chunk in chunks:
        f = _fit_one(setup, base_free + chunk, vals, num_free, 1)
        if f is None:
            return None
        rc, Bc, Uc = _split_jacobian(f, chunk)
        if r is None:
            r, B = rc, Bc
        blocks.append(Uc)
    return r, B, np.concatenate(blocks, axis=1)
