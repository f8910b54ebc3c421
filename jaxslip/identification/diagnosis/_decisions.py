"""Deciding a round: contenders refitted and vetoed, restarts, pairs, backward
elimination, alternatives and swaps."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from jaxslip.identification.diagnosis._candidates import _generalises
from jaxslip.identification.diagnosis._fits import DECIDE_STALL, _fit_one, _gaps, _polish, _record
from jaxslip.identification.diagnosis._results import CandidateFit, Screening
from jaxslip.identification.diagnosis._screening import _probe_scores, _scores
from jaxslip.identification.diagnosis._statistics import BIC_EVIDENCE, _bic
from jaxslip.identification.diagnosis._superset import _num_free, _Setup
from jaxslip.identification.dynamics import DynamicsFit

MAX_CONTENDERS = 3
"""Contenders of a round refitted, at most, before the round gives up (each costs a fit)."""


def _worsens_heldout(current: CandidateFit, c: CandidateFit) -> bool:
    base, cand = current.gap_rms, c.gap_rms
    return bool(np.isfinite(base) and np.isfinite(cand) and cand > base)


def _first_kept(
    contenders,
    polish,
    current: CandidateFit,
    implausible=lambda fit, effects: [],
    out_of_time=lambda: False,
):
    """The first contender whose converged refit (``polish(c) -> (fit, effects)``) is
    physically plausible (``implausible(fit, effects)`` empty) and does not make the
    held-out gap worse than ``current``'s: ``((fit, effects) | None, [(vetoed fit,
    reason)])``. A model that fits the training runs better but the held-out runs worse
    is a wrong or overfitted effect; one that fits them with a friction that drives the
    wheel or a drag that pushes it is a stand-in for another effect, however much it
    explains (measured: Stribeck friction with a negative breakaway torque, reported as
    an alternative to viscous bearing friction on the robot). Contenders after the first
    are refitted only while not ``out_of_time()`` (each refit cost 40-50 s on the robot,
    measured). Judged after the refit, not on the round's batch fits, which stop at
    ``max_steps``: with two effects missing, the first added can worsen the held-out run
    while the other still distorts the calibration (measured: lag alone 99 -> 280 with
    rolling resistance also hidden), and then the other is taken first."""
    vetoed = []
    for n, c in enumerate(contenders):
        if n and out_of_time():
            break
        fit, effects = polish(c)
        why = implausible(fit, effects)
        if why:
            vetoed.append((fit, "implausible: " + "; ".join(why)))
        elif _worsens_heldout(current, fit):
            vetoed.append((fit, "worsens the held-out gap"))
        else:
            return (fit, effects), vetoed
    return None, vetoed


def _implausible(setup: _Setup, c: CandidateFit, idx) -> list[str]:
    """Why the fitted effects ``idx`` (indices into ``setup.model_effects``) of ``c`` are
    not physical (:meth:`jaxslip.vehicles.effects.AbstractEffect.implausible`); empty if they
    are."""
    out = []
    for i in idx:
        pre = f"effects.{i}."
        vals = {k[len(pre) :]: v for k, v in c.values.items() if k.startswith(pre)}
        ses = {k[len(pre) :]: v for k, v in c.standard_errors.items() if k.startswith(pre)}
        out += type(setup.model_effects[i]).implausible(vals, ses)
    return out


def _restarted(setup: _Setup, trial: list[int], p: CandidateFit, ref_bic: float,
               out_of_time=lambda: False, cut=None, beat=math.inf) -> CandidateFit:  # fmt: skip
    """``p``, the refit of the model ``trial`` whose last effect is the candidate, or, if
    that effect's fitted size is not physical, its best plausible refit from the effect's
    :attr:`~jaxslip.vehicles.effects.AbstractEffect.restarts` (each from ``p``'s values projected
    into the plausible ranges, with the restart's values), even at a higher BIC: a
    nonlinear parameter can take the fit to an unphysical optimum (measured: a Stribeck
    friction with w_s = 1 rad/s fitted from w_s = 0.1 to w_s = 0.019, T_s = -0.58 N m and a
    negative viscous part standing in for the decay). ``p`` if none is plausible.

    A restart is given up after a chunk whose refit is unphysical again or still above
    ``beat`` (the BIC of the round's next contender): the effect is then a stand-in, and
    crawling on to its unphysical optimum costs minutes (measured: a Stribeck friction
    standing in for quadratic drag and a speed-sensor bias, refitted from its restarts
    back to T_c < 0 in 46 s)."""
    i = trial[-1]
    cls = type(setup.effects[i])
    if not cls.restarts or not _implausible(setup, p, [i]):
        return p
    pre = f"effects.{i}."
    projected = {}
    for k, v in p.values.items():
        lo, hi = (
            cls.plausible.get(k[len(pre) :], (None, None)) if k.startswith(pre) else (None, None)
        )
        projected[k] = np.clip(v, -np.inf if lo is None else lo, np.inf if hi is None else hi)

    def give_up(g: DynamicsFit) -> bool:
        return _bic(g) > beat or bool(_implausible(setup, g, [i]))

    best = None
    for r in cls.restarts:
        if out_of_time():
            break
        start = dataclasses.replace(
            p, values=projected | {pre + q: v for q, v in r.items()}, bic=math.inf
        )
        q = _polish(setup, trial, start, ref_bic, _num_free(setup, len(trial)),
                    out_of_time=out_of_time, cut=cut, give_up=give_up)  # fmt: skip
        if q is start or not q.usable or _implausible(setup, q, [i]) or q.bic > beat:
            continue
        if best is None or q.bic < best.bic:
            best = q
    return p if best is None else best


MAX_PAIRS = 4
"""Candidates tried beside a vetoed first contender, at most (see :func:`_pair_with`)."""


def _pairs_first(
    rejected: list[tuple[CandidateFit, str]],
    first: CandidateFit,
    n_current: int,
    max_effects: int,
) -> bool:
    """Whether the round's strongest contender ``first`` is tried beside a second effect
    (:func:`_pair_with`): only when it was vetoed for worsening the held-out runs (it may
    be right, distorted by a second missing effect) and two more effects are allowed. An
    implausible one is a stand-in, and its pairs start from its unphysical values
    (measured: Stribeck friction with T_c < 0 for quadratic drag and a sensor bias, its
    pair with the drag 79 s for nothing)."""
    return (
        bool(rejected)
        and rejected[0][0].effect == first.effect
        and rejected[0][1] == "worsens the held-out gap"
        and n_current + 2 <= max_effects
    )


def _pair_with(
    setup: _Setup,
    current: list[int],
    first: CandidateFit,
    ref_bic: float,
    num_free: int,
    s: Screening,
    out_of_time=lambda: False,
    cut: list[str] | None = None,
) -> tuple[CandidateFit, list[int]] | None:
    """The round's strongest contender ``first`` was vetoed (it worsens the held-out runs):
    it may still be right, distorted by a second missing effect that the calibration
    absorbs (measured on the shipped wheel runs, rolling resistance and a lag hidden: the
    lag alone 99 -> 280 held out, the pair to the noise floor). Each other candidate,
    fitted or not this round, is added beside it and the pair refitted; the pair with the
    lowest BIC that does not worsen the held-out gap and whose two effects are physically
    plausible is returned (``None`` if none is). Each pair is one fit through the shared
    program.

    The partners tried are the :data:`MAX_PAIRS` best by the score test at ``first``'s
    refit (:func:`_partner_order`). Every candidate of the library beside it was
    most of a diagnosis (measured on an adhesion patch, no pair kept: 183 s of 233 s; with
    four partners, 24 s); none are tried once ``out_of_time()``, and each pair's refit
    looks at the clock between chunks (:func:`_polish`)."""
    i1 = setup.labels.index(first.effect)
    fitted = {c.effect: c for c in s.candidates if c.usable}
    partners = _partner_order(setup, current, i1, first, num_free, s)
    # Not an effect the first holds as a special case, or one that holds it: the pair has
    # a direction that moves neither prediction (Stribeck's viscous part against a viscous
    # friction, measured: b = -0.0017 and +0.0015 N m s/rad, each "plausible" within its
    # inflated errors, named together for a Stribeck friction with no viscous part).
    partners = [
        i
        for i in partners
        if i not in current
        and i != i1
        and not _generalises(first.effect, setup.labels[i])
        and not _generalises(setup.labels[i], first.effect)
    ][:MAX_PAIRS]
    setup.say(
        f"{first.effect} worsens the held-out runs alone: trying it beside "
        + ", ".join(setup.labels[i] for i in partners)
    )
    best: tuple[CandidateFit, list[int]] | None = None
    for i2 in partners:
        if out_of_time():
            break
        trial = [*current, i1, i2]
        other = fitted.get(setup.labels[i2])
        start = (
            {k: v for k, v in other.values.items() if k.startswith(f"effects.{i2}.")}
            if other is not None
            else {f"effects.{i2}.{p}": v for p, v in setup.start[i2].items()}
        )
        vals = setup.absent_values() | dict(first.values) | start
        label = f"{first.effect}+{setup.labels[i2]}"
        seed = dataclasses.replace(first, effect=label, values=vals, bic=math.inf)
        rec = _polish(setup, trial, seed, ref_bic, num_free, DECIDE_STALL, out_of_time, cut)
        if rec is seed:  # the start does not solve
            continue
        if not rec.usable or rec.delta_bic >= -BIC_EVIDENCE or _worsens_heldout(s.baseline, rec):
            continue
        if _implausible(setup, rec, [i1, i2]):
            continue
        if best is None or rec.bic < best[0].bic:
            best = (rec, trial)
    return best


def _partner_order(
    setup: _Setup,
    current: list[int],
    i1: int,
    first: CandidateFit,
    num_free: int,
    s: Screening,
) -> list[int]:
    """The candidates to try beside ``first``, best first: by the score test at ``first``'s
    refit (what each would add to the model that already has ``first``), the candidates
    that start away from absent by their predicted optimum from there
    (:func:`_probe_scores`).

    Not the round's ranking against the baseline: there the second effect competes with
    what ``first`` explains (measured on the shipped wheel runs, a lag and rolling
    resistance hidden: rolling resistance sixth against the baseline, outside the four
    pairs tried, so Stribeck friction was named in its place; first beside the lag). If
    the conditional scores cannot be computed (``first``'s values do not solve), the
    round's order: its fitted candidates by BIC, then the others by their score test."""
    trial = [*current, i1]
    values = setup.absent_values() | dict(first.values)
    try:
        scores, chi2, n = _scores(setup, trial, values, num_free)
    except ValueError:
        fitted = {c.effect: c for c in s.candidates if c.usable}
        order = [setup.labels.index(c.effect) for c in sorted(fitted.values(), key=lambda c: c.bic)]
        return order + sorted(
            (setup.labels.index(k) for k in s.scores if k not in fitted),
            key=lambda i: s.scores[setup.labels[i]],
        )
    forced = [
        i for i in range(len(setup.effects))
        if i not in trial and i not in scores and setup.start_differs(i)
    ]  # fmt: skip
    scores = scores | _probe_scores(setup, trial, values, num_free, forced, chi2, n)
    return sorted(scores, key=lambda i: scores[i])


def _prune(setup: _Setup, current: list[int], best: CandidateFit, num_free: int):
    """Backward elimination: an effect added earlier that the later ones make unnecessary
    (dropping it raises the BIC by less than ``BIC_EVIDENCE``) is dropped, e.g. viscous
    friction standing in for quadratic drag until the drag is added (``current`` is
    updated in place)."""
    for j in list(current[:-1]):
        keep = [i for i in current if i != j]
        free = setup.base_paths + [p for i in keep for p in setup.cand_paths(i)]
        vals = setup.absent_values() | {
            k: v for k, v in best.values.items() if not k.startswith(f"effects.{j}.")
        }
        f = _fit_one(setup, free, vals, num_free, max(200, 4 * setup.max_steps), DECIDE_STALL)
        if f is None:
            continue
        rec = _record(best.effect, f, _gaps(setup, [f])[0], best.bic - best.delta_bic, setup)
        if rec.usable and rec.bic < best.bic + BIC_EVIDENCE:
            current.remove(j)
            best = rec
    return best


EQUIVALENT_CHI2 = BIC_EVIDENCE
"""Two fits whose predictions on the training runs differ by less than this (the sum over
samples of their squared difference in noise units) are one ambiguous finding: were one
of them the truth, the runs would favour it over the other by a likelihood ratio of at
most ``exp(EQUIVALENT_CHI2 / 2)``, less than strong evidence."""


def _prediction_chi2(a: CandidateFit, b: CandidateFit) -> float:
    """``sum(((pred_a - pred_b) / sigma)**2)`` over the training runs' samples: the
    difference of the normalised residuals, in which the data cancel."""
    ra, rb = np.asarray(a.fit.residuals), np.asarray(b.fit.residuals)
    if ra.shape != rb.shape:
        return math.inf
    d = np.square(ra - rb)
    return float(np.sum(d[np.isfinite(d)])) if np.isfinite(d).any() else math.inf


def _equivalents(
    chosen: str, rows: list[CandidateFit], implausible=lambda c: []
) -> list[tuple[CandidateFit, float]]:
    """The round's other contenders whose predictions on the training runs are those of
    ``chosen``'s fit within :data:`EQUIVALENT_CHI2` (judged on the round's fits, which
    share one set of runs), with that distance, closest first; not those whose fit is
    not physical (``implausible(c)`` not empty) and not those that hold ``chosen`` or
    another of the set as a special case: a Stribeck friction that predicts the runs as a
    viscous one is that viscous friction (measured on the robot: T_c = -2e-4, w_s = 4e-4
    rad/s and an undetermined T_s = -3.4 N m reported as the alternative to b = 0.030
    N m s/rad)."""
    ref = next((c for c in rows if c.effect == chosen and c.fit is not None), None)
    if ref is None:
        return []
    out = []
    for c in rows:
        if c.effect == chosen or c.fit is None or not c.usable:
            continue
        if c.delta_bic >= -BIC_EVIDENCE or _generalises(c.effect, chosen) or implausible(c):
            continue
        d2 = _prediction_chi2(ref, c)
        if d2 < EQUIVALENT_CHI2:
            out.append((c, d2))
    return sorted(_drop_nested(out), key=lambda x: x[1])


def _drop_nested(alike: list[tuple[CandidateFit, float]]) -> list[tuple[CandidateFit, float]]:
    """``alike`` without those that hold another of it as a special case: a Stribeck
    friction that predicts the runs as the Coulomb friction beside it is that Coulomb
    friction (measured on the independent smooth-Coulomb case: a rolling moment named, "or
    Coulomb friction, or Stribeck friction", the last refitted to the same torque)."""
    names = {c.effect for c, _ in alike}
    return [
        (c, d2) for c, d2 in alike if not any(_generalises(c.effect, o) for o in names - {c.effect})
    ]


MAX_SWAPS = 3
"""Candidates tried in place of each named effect once the others are named (each costs a
fit): the best of the round that named it, by BIC."""


def _swaps(setup: _Setup, current: list[int], final: CandidateFit, rounds, named_in):
    """Each named effect's alternatives judged beside the effects named after it.

    A round judges its candidates against the model of that round, in which a later-named
    effect is still missing and distorts them: measured, an actuator lag hidden beside a
    Coulomb torque, Stribeck friction (which holds Coulomb as a limit) named first with no
    alternative, as it alone absorbed part of the lag. So each named effect is swapped for
    the :data:`MAX_SWAPS` best candidates of its round that explained much there, the
    others kept, and each swap refitted: those physically plausible whose predictions on
    the training runs are the final model's within :data:`EQUIVALENT_CHI2` are its
    alternatives. A swap that
    lowers the BIC by more than :data:`BIC_EVIDENCE` without worsening the held-out gap
    replaces it. ``current`` is updated in place; returns ``(final, {label: [(fit,
    prediction chi2)]})``."""
    num_free = _num_free(setup, len(current))
    out: dict[str, list[tuple[CandidateFit, float]]] = {}
    for i in list(current):
        lab = setup.labels[i]
        k = named_in.get(lab)
        if k is None or k >= len(rounds):
            continue
        pool = [
            c
            for c in rounds[k].candidates
            if c.usable
            and c.delta_bic < -BIC_EVIDENCE
            and c.effect != lab
            and setup.labels.index(c.effect) not in current
        ]
        tried = []
        for c in sorted(pool, key=lambda c: c.bic)[:MAX_SWAPS]:
            j = setup.labels.index(c.effect)
            trial = [j if x == i else x for x in current]
            free = setup.base_paths + [p for x in trial for p in setup.cand_paths(x)]
            vals = (
                setup.absent_values()
                | {q: v for q, v in final.values.items() if not q.startswith(f"effects.{i}.")}
                | {q: v for q, v in c.values.items() if q.startswith(f"effects.{j}.")}
            )
            f = _fit_one(setup, free, vals, num_free, max(200, 4 * setup.max_steps), DECIDE_STALL)
            rec = _record(c.effect, f, _gaps(setup, [f])[0] if f else {}, None, setup)
            if rec.usable and not _implausible(setup, rec, trial):
                tried.append((rec, j))
        better = [
            (r, j)
            for r, j in tried
            if r.bic < final.bic - BIC_EVIDENCE and not _worsens_heldout(final, r)
        ]
        if better:
            (r, j), old = min(better, key=lambda x: x[0].bic), final
            current[current.index(i)] = j
            # (the replaced one, labelled as itself, is now one of the alternatives tried)
            tried = [(dataclasses.replace(old, effect=lab), i)] + [
                (t, m) for t, m in tried if m != j
            ]
            final = dataclasses.replace(r, delta_bic=r.bic - (old.bic - old.delta_bic))
            lab = r.effect
        eq = [
            (r, d2)
            for r, _ in tried
            if not _generalises(r.effect, lab)
            and (d2 := _prediction_chi2(final, r)) < EQUIVALENT_CHI2
        ]
        out[lab] = sorted(_drop_nested(eq), key=lambda x: x[1])
    return final, out
