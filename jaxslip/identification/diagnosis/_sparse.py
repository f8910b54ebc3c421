"""The sparse regression of the residual dynamics on library terms, through the ODE (an
unnamed effect)."""

from __future__ import annotations

import math

import numpy as np

from jaxslip.identification.diagnosis._fits import (
    REFIT_STALL,
    SCREENING_STALL,
    _fit_one,
    _gaps,
    _jacobian_columns,
    _record,
    _split_jacobian,
)
from jaxslip.identification.diagnosis._results import CandidateFit
from jaxslip.identification.diagnosis._statistics import BIC_EVIDENCE
from jaxslip.identification.diagnosis._superset import _num_free, _Setup
from jaxslip.identification.dynamics import DynamicsFit
from jaxslip.vehicles import effects as fx


def _sparse_terms(setup: _Setup, current: list[int], final: CandidateFit):
    """Sparse regression of the residual dynamics on a library of terms, through the ODE,
    on top of the named effects found (``current``) and, if there are any, also on the
    baseline alone: the named effects were chosen while the unnamed one was missing and
    may stand in for part of it (a viscous friction for a linear body damping, measured),
    so the regression from the baseline can end simpler. The one of lower BIC is kept."""
    if not setup.extra:
        raise ValueError("the sparse regression needs the setup's library terms (terms=True)")
    # A program already compiled with a free slot for terms beside the current model's
    # parameters, the smallest such (fewest tangents); else the next round's.
    need = sum(setup.sizes[p] for p in setup.base_paths) + sum(
        len(setup.cand_paths(i)) for i in current
    )
    ready = sorted(n for n in setup.programs if n > need)
    num_free = ready[0] if ready else _num_free(setup, len(current) + 1)
    runs = [_sparse_from(setup, current, final, num_free)]
    # From the baseline alone, its parameters from the current fit and from the user's
    # start: the fitted ones may have moved to stand in for the missing effect as well
    # (measured: after a radius error stood in for a 10 % low torque constant, the torque
    # term from the current fit's traction curve ended at chi-square 340, from the user's
    # start at the noise floor, 177, on 202 residuals).
    for user in [False, True] if current else [True]:
        alone = _sparse_from(setup, [], final, num_free, user_start=user)
        if alone is not None:
            alone["dropped"] = list(current)  # every named effect replaced by the terms
        runs.append(alone)
    ok = [r for r in runs if r is not None]
    if not ok:
        return None
    acc = [r for r in ok if r["accepted"]] or ok
    return min(acc, key=lambda r: r.get("delta_bic", math.inf))


SPARSE_T = 3.0
"""A library term stays in the sparse regression while its coefficient is more than this
many standard errors from zero."""


SPARSE_SINGLES = 3
"""How many single terms, the best by the linearised prediction, are fitted through the ODE
against the term set the elimination ends on."""


SPARSE_REFITS = 4
"""At most this many fits through the ODE thin the linearised choice of terms."""


SPARSE_CANCEL = 3.0
"""A term set whose terms' separate effects on the predicted channels add up to more than
this many times their joint effect is a collinear stand-in, not accepted: measured, with a
radius error named as a stand-in for a 10 % low torque constant, a constant force of
-18 N (94 % of the wheel's weight) against a constant torque of +6.5 N m fitted the runs
better than the torque term, their effects cancelling to a net drive of 3 N."""


def _cancellation(f: DynamicsFit, elems: list[str], c: np.ndarray) -> float:
    """``sum_k |J_k c_k| / |sum_k J_k c_k|`` over the fitted terms ``elems`` (1 for one
    term; large when large terms cancel)."""
    parts = list((_split_jacobian(f, elems)[2] * np.asarray(c)).T)
    joint = float(np.linalg.norm(np.sum(parts, axis=0)))
    total = float(sum(np.linalg.norm(p) for p in parts))
    return total / joint if joint > 0 else (1.0 if total == 0 else math.inf)


def _linear_elimination(r, B, U, c0=None, t_min=SPARSE_T):
    """Backward elimination on the linearised problem ``r + B d + U (c - c0) = 0``
    (Gauss-Newton from a fit with the terms at ``c0``, default zero, which they enter
    linearly): drop the least significant active term until every term left has
    ``|c| / SE > t_min``. Standard errors use the
    residual variance (at least 1, the normalised noise), so that a misfit far above the
    noise does not make every term look significant. Returns the active mask, the
    t-values and the coefficients ``c`` (in the Jacobian's units; zero for dropped terms) of
    the last solve."""
    n = U.shape[1]
    c0 = np.zeros(n) if c0 is None else np.asarray(c0, np.float64)
    active = np.ones(n, bool)
    t = np.zeros(n)
    coef = np.zeros(n)
    while active.any():
        X = np.concatenate([B, U[:, active]], axis=1)
        beta, *_ = np.linalg.lstsq(X, -r, rcond=None)
        res = r + X @ beta
        dof = max(X.shape[0] - X.shape[1], 1)
        s2 = max(float(res @ res) / dof, 1.0)
        cov = s2 * np.linalg.pinv(X.T @ X)
        se = np.sqrt(np.clip(np.diag(cov)[B.shape[1] :], 0.0, None))
        c = c0[active] + beta[B.shape[1] :]
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = np.where(se > 0, np.abs(c) / se, 0.0)
        t, coef = np.zeros(n), np.zeros(n)
        t[active], coef[active] = ta, c
        worst = np.flatnonzero(active)[int(np.argmin(ta))]
        if ta.min() > t_min:
            break
        active[worst] = False
    if not active.any():
        coef[:] = 0.0
    return active, t, coef


def _single_term_gains(r, B, U):
    """Predicted chi-square reduction of each term alone (the current free parameters
    refitted beside it), on the linearised problem, and each term's coefficient there (in
    the Jacobian's units)."""
    proj = lambda X: X - B @ np.linalg.lstsq(B, X, rcond=None)[0]  # noqa: E731
    rp, Up = proj(r), proj(U)
    den = np.einsum("ij,ij->j", Up, Up)
    num = Up.T @ rp
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, num**2 / den, 0.0), np.where(den > 0, -num / den, 0.0)


def _sparse_from(
    setup: _Setup, current: list[int], final: CandidateFit, num_free: int, user_start=False
):
    """:func:`_sparse_terms` with the named effects ``current`` free (the others absent).

    The terms enter the dynamics linearly, so they are chosen on the linearised problem at
    the current fit (its residuals and their sensitivities to every term, from a few
    evaluations through the rounds' fit program), by backward elimination; the surviving
    terms are then fitted through the ODE with the same program (its free slots bound how
    many: the most significant are kept), insignificant ones dropped by refits, the best
    single terms by the linear prediction tried against the set, and the named effects the
    terms make unnecessary dropped (backward elimination). Before, every step of the
    elimination was a fit through the ODE of a program with a slot per term: on 3 runs of
    2000 samples, 144 s for the first fit (its compilation) and 34 s per refit."""
    k = len(setup.effects)
    path = f"effects.{k}.coefficients"
    lib = setup.extra[0].terms
    n_terms = len(lib)
    elems = [f"{path}[{i}]" for i in range(n_terms)]
    base_free = setup.base_paths + [p for i in current for p in setup.cand_paths(i)]
    keep_eff = tuple(f"effects.{i}." for i in current)
    fixed = setup.absent_values() | {
        p: v
        for p, v in final.values.items()
        if (not p.startswith("effects.") or p.startswith(keep_eff)) and p != path
    }
    if user_start:
        from jaxslip.identification.dynamics import _get, _parts

        m0 = setup.train[0].model
        fixed |= {p: np.asarray(_get(m0, _parts(p[len("base.") :]))) for p in setup.base_paths}
    zero = {path: np.zeros(n_terms)}
    lin = _jacobian_columns(setup, base_free, [[e] for e in elems], fixed | zero, num_free)
    if lin is None:
        return None
    r, B, U = lin
    active, t, coef = _linear_elimination(r, B, U)
    slots = num_free - sum(setup.sizes[p] for p in base_free)
    if active.sum() > slots:  # the program's free slots: the most significant terms
        keep = np.argsort(-np.where(active, t, -np.inf))[:slots]
        active = np.isin(np.arange(n_terms), keep)
    # (The fits' Jacobians are in the parameters' own units, so the linearised solution
    # starts each ODE fit near its optimum instead of at zero: from zero, a fit of four
    # terms on 3 x 2000 samples took its whole 60-step budget, 35-40 s.)

    def fit_terms(act, start, budget=4 * setup.max_steps, stall=REFIT_STALL):
        free = base_free + [e for e, a in zip(elems, act, strict=True) if a]
        vals = fixed | {path: np.where(act, start, 0.0)}
        return _fit_one(setup, free, vals, num_free, budget, stall)

    def t_values(f, act):
        c = np.asarray(f.values[path])
        se = np.asarray(f.standard_errors[path])
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            tt = np.where(np.isfinite(se) & (se > 0), np.abs(c) / se, 0.0)
        return c, np.where(act, tt, np.inf)

    # Through the ODE: refit, and while a term is insignificant, drop those that the
    # linearisation at the new optimum drops (at least the least significant one).
    f = None
    start_c = coef
    for _ in range(SPARSE_REFITS):
        if not active.any():
            break
        f = fit_terms(active, start_c)
        if f is None:
            return None
        c, tt = t_values(f, active)
        if tt.min() > SPARSE_T:
            break
        idx = np.flatnonzero(active)
        rf, Bf, Uf = _split_jacobian(f, [elems[i] for i in idx])
        sub, _, _ = _linear_elimination(rf, Bf, Uf, c[idx])
        if sub.all():
            sub[int(np.argmin(tt[idx]))] = False
        active[idx[~sub]] = False
        start_c = np.where(active, c, 0.0)
    act = active.copy()
    if f is None or act.sum() == 0:
        return {
            "accepted": False,
            "terms": [],
            "formula": "(none)",
            "gap": final.gap,
            "dropped": [],
        }
    rec = _record("unnamed", f, _gaps(setup, [f])[0], final.bic, setup)
    if act.sum() > 1:
        # The elimination can lose the right term early to a collinear one (a body force
        # ~ v against a wheel torque ~ w while the wheel rolls) and end on a larger set:
        # a single term of lower BIC replaces it (one missing effect is the common case),
        # and so does the best single term whatever its BIC when the set's terms cancel
        # each other (see SPARSE_CANCEL). The best few by the linear prediction, each at
        # screening effort; the one taken is polished.
        c = np.asarray(f.values[path])
        cancels = _cancellation(f, [e for e, a in zip(elems, act, strict=True) if a], c[act])
        gains, single = _single_term_gains(r, B, U)
        best = None
        for i in np.argsort(-gains)[:SPARSE_SINGLES]:
            one = np.arange(n_terms) == i
            fi = fit_terms(one, single, setup.max_steps, SCREENING_STALL)
            if fi is None:
                continue
            ri = _record("unnamed", fi, _gaps(setup, [fi])[0], final.bic, setup)
            ci, si = np.asarray(fi.values[path]), np.asarray(fi.standard_errors[path])
            better = best is None or ri.bic < best[1].bic
            if ri.usable and abs(ci[i]) > SPARSE_T * si[i] and better:
                best = (fi, ri, one)
        if best is not None and (best[1].bic < rec.bic or cancels > SPARSE_CANCEL):
            fi, ri, one = best
            fp = fit_terms(one, np.asarray(fi.values[path]))
            rp = None if fp is None else _record("unnamed", fp, _gaps(setup, [fp])[0],
                                                 final.bic, setup)  # fmt: skip
            if rp is not None and rp.usable and rp.bic <= ri.bic:
                fi, ri = fp, rp
            f, rec, act = fi, ri, one
    c, se = np.asarray(f.values[path]), np.asarray(f.standard_errors[path])
    # Named effects that only stood in for the unnamed one (they were added while it was
    # missing) are dropped when the terms make them unnecessary (backward elimination).
    dropped = []
    terms_free = [e for e, a in zip(elems, act, strict=True) if a]
    for j in list(current):
        keep = [i for i in current if i != j and i not in dropped]
        free = setup.base_paths + [p for i in keep for p in setup.cand_paths(i)] + terms_free
        vals = setup.absent_values() | {
            q: v for q, v in f.values.items() if not q.startswith(f"effects.{j}.")
        }
        fj = _fit_one(setup, free, vals, num_free, 4 * setup.max_steps)
        if fj is None:
            continue
        rj = _record("unnamed", fj, _gaps(setup, [fj])[0], final.bic, setup)
        if rj.usable and rj.bic < rec.bic + BIC_EVIDENCE:
            dropped.append(j)
            f, rec = fj, rj
            c, se = np.asarray(f.values[path]), np.asarray(f.standard_errors[path])
    terms = [
        {"term": lib[i], "coefficient": float(c[i]), "standard_error": float(se[i])}
        for i in range(n_terms)
        if act[i]
    ]
    formula = fx.DiscoveredTerms.formula(terms)
    cancel = _cancellation(f, [elems[i] for i in range(n_terms) if act[i]], c[act])
    return {
        # Only a term set that reaches the noise floor and does better held out, whose
        # terms do not cancel each other, is reported as the missing effect; otherwise the
        # residual stays unexplained.
        "accepted": bool(
            rec.delta_bic < -BIC_EVIDENCE
            and rec.at_noise_floor
            and rec.gap_rms <= final.gap_rms
            and cancel <= SPARSE_CANCEL
        ),
        "cancellation": cancel,
        "terms": terms,
        "formula": formula,
        "dropped": dropped,
        "values": dict(f.values),
        "standard_errors": dict(f.standard_errors),
        "gap": rec.gap,
        "delta_bic": rec.delta_bic,
        "noise_floor_z": rec.noise_floor_z,
        "at_noise_floor": rec.at_noise_floor,
        "fit": f,  # (with "setup": the model with the terms; taken out by diagnose)
        "setup": setup,
    }
