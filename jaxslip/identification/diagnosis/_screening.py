"""A screening round: the score test at the current model, the finalists, their fits and
ranking (:func:`screen_effects` on one run)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from jaxslip._precision import float64_entry
from jaxslip.identification.diagnosis._candidates import _generalises
from jaxslip.identification.diagnosis._fits import (
    _calibrate,
    _candidate_start,
    _fit_one,
    _fit_round,
    _gaps,
    _jacobian_columns,
    _record,
)
from jaxslip.identification.diagnosis._results import CandidateFit, MeasuredRun, Screening
from jaxslip.identification.diagnosis._statistics import BIC_EVIDENCE
from jaxslip.identification.diagnosis._superset import _num_free, _Setup, _setup
from jaxslip.simulation.integrate import SolverConfig
from jaxslip.vehicles import effects as fx
from jaxslip.vehicles.omni_robot import OmniRobot
from jaxslip.vehicles.single_wheel import SingleWheel


def _linearised(setup: _Setup, current: list[int], values: dict[str, Any], num_free: int):
    """The current model's normalised residuals ``r`` at ``values``, their Jacobian ``B``
    w.r.t. its free parameters, and ``{candidate: its parameters' Jacobian}`` for every
    candidate not in ``current`` that starts at absent.

    Computed by the fit program itself (one Levenberg-Marquardt step evaluates the residuals
    and their Jacobian at the start, then stops): the current parameters and as many
    candidate parameters as the program has free slots per call, a few calls in all, instead
    of a differentiated solve of its own (a program of its own: 9 s of tracing and
    compilation out of the 13 s the separate linearisation cost on 3 runs of 2000 samples,
    measured)."""
    base_free = setup.base_paths + [p for i in current for p in setup.cand_paths(i)]
    todo = [i for i in range(len(setup.effects)) if i not in current and not setup.start_differs(i)]
    got = _jacobian_columns(
        setup, base_free, [setup.cand_paths(i) for i in todo], setup.absent_values() | dict(values),
        num_free,
    )  # fmt: skip
    if got is None:
        raise ValueError("the current model's fit failed: its values do not solve")
    r, B, U = got
    bounds = np.cumsum([0] + [len(setup.cand_paths(i)) for i in todo])
    return r, B, {i: U[:, a:b] for i, a, b in zip(todo, bounds[:-1], bounds[1:], strict=True)}


def _scores(
    setup: _Setup, current: list[int], current_values: dict[str, Any], num_free: int
) -> dict:
    """Predicted delta BIC of adding each candidate, from the score test at the current
    model: the chi-square reduction ``(U^T r)^T (U^T U)^-1 (U^T r)`` of the candidate's
    sensitivities ``U`` with the current free parameters' projected out."""
    r, B, cand_cols = _linearised(setup, current, current_values, num_free)
    proj = lambda X: X - B @ np.linalg.lstsq(B, X, rcond=None)[0]  # noqa: E731
    rp = proj(r)
    n = int(np.count_nonzero(r)) or r.shape[0]
    out = {}
    for i, U in cand_cols.items():
        U = proj(U)
        coef = np.linalg.lstsq(U, rp, rcond=None)[0]
        red = float(rp @ (U @ coef))
        out[i] = -red + U.shape[1] * math.log(n)
    return out, float(r @ r), n


def _probe_scores(
    setup: _Setup,
    current: list[int],
    values: dict[str, Any],
    num_free: int,
    cands: list[int],
    chi2_current: float,
    n: int,
) -> dict[int, float]:
    """Predicted delta BIC of candidates that start away from absent (saturation, limits,
    lags: the score test at absent says nothing about them): one Levenberg-Marquardt
    evaluation at the start the round's fit would use gives the residuals ``r`` and their
    Jacobian ``J`` over every free parameter, and the Gauss-Newton optimum from there is
    predicted at chi-square ``|r - J J^+ r|^2``. A start that does not solve scores
    ``-inf`` (it is fitted, and fails there, on the record)."""
    out = {}
    for i in cands:
        free, v = _candidate_start(setup, current, values, i)
        f = _fit_one(setup, free, v, num_free, 1)
        if f is None:
            out[i] = -math.inf
            continue
        J = np.nan_to_num(np.asarray(f.jacobian))
        r = np.nan_to_num(np.asarray(f.residuals)).reshape(-1)
        rest = r - J @ np.linalg.lstsq(J, r, rcond=None)[0]
        out[i] = float(rest @ rest) - chi2_current + len(setup.cand_paths(i)) * math.log(n)
    return out


def _finalists(
    setup: _Setup, current: list[int], values: dict, prescreen: int | None, num_free: int
):
    """The candidates to fit in full this round: all (``prescreen`` None or at least their
    number), else the ``prescreen`` best by the score test, and those that start away from
    absent (saturation, limits, lags) whose predicted delta BIC from their start
    (:func:`_probe_scores`) ranks among the ``prescreen`` best as well.

    The second rule: those candidates were fitted in every round, and the dynamic ones
    cost the most, on runs without them too (measured on the robot: an actuator lag 49 s
    and a rate limit 39 s for 15 steps each, out of a 130 s round, neither improving on
    the baseline by much; the effects of the library, 4-7 steps and 4-8 s each).

    Not fitted: a candidate that holds an effect of the current model as a special case,
    or that one holds (Coulomb friction beside Stribeck friction): the two share a
    direction that changes no prediction, and would be named together."""
    n = len(setup.effects)
    lab = setup.labels
    nested = {
        i
        for i in range(n)
        for j in current
        if i != j and (_generalises(lab[i], lab[j]) or _generalises(lab[j], lab[i]))
    }
    forced = [i for i in range(n) if setup.start_differs(i) and i not in nested]
    if prescreen is None or prescreen + len(forced) >= n - len(nested):
        return [i for i in range(n) if i not in nested], {}
    scores, chi2, n_res = _scores(setup, current, values, num_free)
    ranked = sorted(
        (i for i in scores if i not in forced and i not in nested), key=lambda i: scores[i]
    )
    picks = ranked[:prescreen]
    probed = _probe_scores(
        setup, current, values, num_free, [i for i in forced if i not in current], chi2, n_res
    )
    scores = scores | probed
    bar = scores[picks[-1]] if picks else math.inf
    return [i for i in forced if i in probed and probed[i] <= bar] + picks, scores


def _alike(rows: list[CandidateFit], n_base: int) -> list[tuple[str, str, float]]:
    """Pairs of candidates the runs cannot tell apart: both explain much (delta BIC below
    ``-BIC_EVIDENCE``), their BICs differ by less than ``BIC_EVIDENCE``, with the correlation
    of their own-parameter sensitivities (the baseline's parameters projected out)."""
    cols = {}
    for c in rows:
        f = c.fit
        if f is None or f.jacobian.shape[1] <= n_base:
            continue
        J = np.nan_to_num(f.jacobian)
        B, e = J[:, :n_base], J[:, -1]
        # The part of the effect's sensitivity the baseline parameters cannot mimic.
        u = e - B @ np.linalg.lstsq(B, e, rcond=None)[0] if n_base else e
        nrm = np.linalg.norm(u)
        if nrm > 0:
            cols[c.effect] = u / nrm
    good = [c for c in rows if c.usable and c.delta_bic < -BIC_EVIDENCE]
    out = []
    for a in range(len(good)):
        for b in range(a + 1, len(good)):
            ca, cb = good[a], good[b]
            if abs(ca.bic - cb.bic) < BIC_EVIDENCE:
                rho = (
                    float(cols[ca.effect] @ cols[cb.effect])
                    if ca.effect in cols and cb.effect in cols
                    else float("nan")
                )
                out.append((ca.effect, cb.effect, rho))
    return out


def _screen(
    setup: _Setup,
    current: list[int],
    current_values: dict[str, Any],
    num_free: int,
    ref_bic: float | None = None,
    prescreen: int | None = None,
    latest: CandidateFit | None = None,
) -> Screening:
    """One round: the finalists fitted on top of the current model. ``latest``, the
    current model's own fit at ``current_values`` (the calibration or the last polish), is
    its row as it is; else the current model is refitted within the round's budget
    (measured: 20 steps that moved its chi-square by 0.1 after a converged calibration)."""
    setup.say(f"score test of {len(setup.effects)} candidates at the current model")
    cands, scores = _finalists(setup, current, current_values, prescreen, num_free)
    named = [setup.labels[i] for i in cands if i is not None and i not in current]
    setup.say(f"fitting {len(named)} candidates beside the current model: {', '.join(named)}")
    fits = _fit_round(setup, current, current_values, cands, num_free, with_current=latest is None)
    if latest is not None:
        fits = [latest.fit, *fits]
    gaps = _gaps(setup, fits)
    base = _record("current" if current else "baseline", fits[0], gaps[0], ref_bic, setup)
    if not base.usable:
        raise ValueError("the baseline fit failed: its start does not solve")
    rows = []
    for i, f, g in zip(cands, fits[1:], gaps[1:], strict=True):
        if i is None or i in current:
            continue
        rows.append(_record(setup.labels[i], f, g, base.bic, setup))
    rows.sort(key=lambda c: (not c.usable, c.bic))
    n_base = len(base.fit.element_names)
    return Screening(
        baseline=base,
        candidates=rows,
        alike=_alike(rows, n_base),
        scores={setup.labels[i]: v for i, v in scores.items()},
    )


def _as_runs(model, ts, data, sigma, y0):
    if not isinstance(sigma, Mapping):
        if sigma is None:
            raise ValueError("sigma: screening needs the noise level of every channel")
        sigma = {c: sigma for c in data}
    return [MeasuredRun("run", model, ts, data, sigma, y0)]


@float64_entry
def screen_effects(
    model: SingleWheel | OmniRobot,
    ts: Any,
    data: Mapping[str, Any],
    *,
    sigma: Mapping[str, Any] | float,
    params: Sequence[str],
    candidates: Sequence[fx.AbstractEffect] | None = None,
    y0: Any = None,
    config: SolverConfig | None = None,
    max_steps: int = 100,
    executor: Any = None,
    group_size: int | None = None,
) -> Screening:
    """One screening round on one run: fit the baseline and each candidate effect added to
    it (all in one vmapped fit), rank by BIC.

    Arguments:
        model: the baseline vehicle (a :class:`SingleWheel` or an open-loop
            :class:`OmniRobot`), its parameters the start of every fit.
        ts, data, sigma: the run (as for :func:`jaxslip.fit_dynamics`); ``sigma`` must be
            given (the criteria need the noise level).
        params: the baseline's free parameters (paths into ``model``: ``curve.mu_peak``).
        candidates: effects at their start values (default :func:`candidate_effects`).
        y0: the baseline's initial state (the effects' own states are appended).
        config: the solve (default :data:`DEFAULT_CONFIG`).
        max_steps: Levenberg-Marquardt steps per fit.
        executor, group_size: run the candidate fits as tasks of an executor, in groups of
            ``group_size`` sub-models vmapped together (see
            :func:`jaxslip.identification.dynamics.fit_nested`); default: here, one fit after
            another through one compiled program.
    """
    if not isinstance(model, (SingleWheel, OmniRobot)):
        raise TypeError(f"model must be a SingleWheel or an OmniRobot, got {type(model).__name__}")
    runs = _as_runs(model, ts, data, sigma, y0)
    setup = _setup(runs, params, candidates, config, max_steps, executor, group_size)
    nf = _num_free(setup, 1)
    return _screen(setup, [], dict(_calibrate(setup, nf).values), nf)
