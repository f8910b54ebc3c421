"""The diagnosis: calibration, rounds of screening and decisions, the checks that follow
(:func:`diagnose`)."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from jaxslip._precision import float64_entry
from jaxslip.identification.diagnosis._checkpoint import (
    _Checkpoint,
    _LoopState,
    diagnosis_fingerprint,
)
from jaxslip.identification.diagnosis._decisions import (
    MAX_CONTENDERS,
    _equivalents,
    _first_kept,
    _implausible,
    _pair_with,
    _pairs_first,
    _prune,
    _restarted,
    _swaps,
)
from jaxslip.identification.diagnosis._fits import REFIT_STALL, _calibrate, _gaps, _polish, _record
from jaxslip.identification.diagnosis._local import _local_changes
from jaxslip.identification.diagnosis._results import (
    CandidateFit,
    Diagnosis,
    LocalChange,
    MeasuredRun,
    Screening,
)
from jaxslip.identification.diagnosis._screening import _screen
from jaxslip.identification.diagnosis._sparse import _sparse_terms
from jaxslip.identification.diagnosis._superset import _num_free, _setup
from jaxslip.identification.diagnosis._verdict import (
    _correlated_at_floor,
    _relevant,
    _suggest,
    _verdict,
)
from jaxslip.identification.diagnosis._windows import _trajectories, _windows_of
from jaxslip.simulation.integrate import SolverConfig
from jaxslip.vehicles import effects as fx


@float64_entry
def diagnose(
    runs: Sequence[MeasuredRun],
    *,
    params: Sequence[str],
    candidates: Sequence[fx.AbstractEffect] | None = None,
    max_effects: int = 2,
    sparse_fallback: bool = True,
    prescreen: int | None = 5,
    config: SolverConfig | None = None,
    max_steps: int = 15,
    on_round: Any = None,
    executor: Any = None,
    group_size: int | None = None,
    max_time: float | None = None,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
    progress: Callable[[str], None] | None = None,
) -> Diagnosis:
    """Find the physical effects the model misses (the method: the package docstring).

    Arguments:
        runs: measured runs of one vehicle (:class:`MeasuredRun`), ``role="train"`` ones
            calibrate, ``role="validate"`` ones are held out.
        params: the baseline's free parameters (paths into the vehicle: ``curve.mu_peak``).
        candidates: candidate effects at their start values (default
            :func:`candidate_effects`: the whole library).
        max_effects: at most this many effects are added.
        sparse_fallback: regress a structured residual that no named effect explains on a
            library of terms (:class:`~jaxslip.vehicles.effects.DiscoveredTerms`).
        prescreen: fit in full only this many candidates per round, the best by the score
            test at the current model, plus those that start away from absent (torque
            saturation and limit, actuator lag and rate limit: their score at absent says
            nothing) whose Gauss-Newton prediction from their start ranks among these
            as well; ``None`` fits every candidate.
        config: the solve (default :data:`DEFAULT_CONFIG`: Rodas4, rtol 1e-6, forward
            mode, each step's Jacobian held constant under differentiation).
        max_steps: Levenberg-Marquardt steps per candidate fit of a round (they only rank:
            the chosen one is refitted with ``max(200, 4 max_steps)``). A candidate still
            far from its optimum after 15 steps is one that explains little (a rate limit
            on runs without one: 40 steps, 8 min of a robot round, measured); the true
            effect converges in 3-13 from the calibration.
        on_round: called as ``on_round(k, screening)`` after each round (to save it).
        progress: called with a one-line message as each stage starts (the calibration,
            each round's score test and candidate fits, each chunk of a refit, the checks
            that follow), e.g. ``print`` or a logger's ``info``, so a long diagnosis shows
            what it is doing.
        executor: run each round's candidate fits as tasks of a
            :class:`jaxslip.simulation.executors.AbstractExecutor` (local processes, a Dask
            cluster), in groups of ``group_size`` (default: spread over its workers); the
            calibration, score tests and refits stay here. The result is the same as in-process.
            Default: here, one fit after another (``group_size`` 1) through the one
            compiled program that the calibration and the refits use as well.
        max_time: a wall-clock budget in seconds (compilation included). It is checked after
            the calibration, after each round (a round is not interrupted), before each
            refit of a round's contenders after the first, and before the stages that follow
            unexplained rounds (the sparse regression, each run's local-change fit): once it
            is spent, nothing further starts. Spent before or during the rounds, the
            diagnosis ends with status ``"stopped"``, reporting what the finished rounds
            found; spent after them, with their verdict (``partial``, ``unexplained``) and
            what was not run. With ``resume``, it counts from this call.
        checkpoint: a file where the diagnosis keeps its state (pickled, written
            atomically) after the calibration, after each round's screening and after each
            round's decision, so that a killed diagnosis can continue; it is removed when
            the diagnosis finishes. Only load checkpoints you wrote: a pickle can run code.
        resume: continue from ``checkpoint`` if it holds the state of a diagnosis of the
            same runs and settings (see :func:`diagnosis_fingerprint`): the finished rounds
            are not repeated (``on_round`` is called again for each of them first) and the
            result is the uninterrupted diagnosis'. A missing, unreadable or foreign
            checkpoint starts afresh, with a warning for the last two.
    """
    if resume and checkpoint is None:
        raise ValueError("resume=True needs the checkpoint file to resume from")
    if not (isinstance(max_effects, int) and max_effects >= 0):
        raise ValueError(f"max_effects must be a non-negative integer, got {max_effects!r}")
    if max_time is not None and not (
        isinstance(max_time, (int, float)) and math.isfinite(max_time) and max_time >= 0
    ):
        raise ValueError(f"max_time must be a non-negative number of seconds, got {max_time!r}")

    def out_of_time() -> bool:
        return max_time is not None and time.perf_counter() - t_start > max_time

    t_start = time.perf_counter()
    cut: list[str] = []  # refits cut short and stages left out once max_time is spent
    setup = _setup(
        runs, params, candidates, config, max_steps, executor, group_size, terms=sparse_fallback
    )
    setup.progress = progress

    store = None
    if checkpoint is not None:
        key = diagnosis_fingerprint(
            runs,
            params=params,
            candidates=candidates,
            max_effects=max_effects,
            sparse_fallback=sparse_fallback,
            prescreen=prescreen,
            config=config,
            max_steps=max_steps,
        )
        store = _Checkpoint(os.fspath(checkpoint), key)
    st = store.load() if (store is not None and resume) else None
    if st is None:
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        setup.say(
            f"calibrating {', '.join(params) or 'the baseline'} on {len(setup.train)} training "
            "runs (the first fit compiles the program every later fit shares)"
        )
        # (the first round's program: the calibration is its first use)
        calibrated = _calibrate(setup, _num_free(setup, min(1, max_effects)))
        timings["calibrate"] = time.perf_counter() - t0
        setup.say(f"calibrated in {timings['calibrate']:.1f} s")
        # A baseline already at the noise floor needs no screening: its round is the
        # calibration alone (no candidate fitted).
        cal = _record("baseline", calibrated, _gaps(setup, [calibrated])[0], None, setup)
        st = _LoopState(
            cal=cal,
            values=dict(calibrated.values),
            latest=cal,  # the current model's latest fit
            skip=cal.at_noise_floor,
            timings=timings,
        )
        if store is not None:
            store.save(st)
    else:
        st.timings["resumed_after_round"] = float(len(st.rounds))
        if on_round is not None:  # the restored rounds, so a caller's record is whole
            for k, s in enumerate(st.rounds, start=1):
                on_round(k, s)
    rounds, current, timings, cal = st.rounds, st.current, st.timings, st.cal
    while st.final is None:
        if st.pending is None:
            if not st.skip and out_of_time():
                st.stopped, st.final = True, st.latest
                break
            t0 = time.perf_counter()
            if not st.skip:
                setup.say(f"round {len(rounds) + 1}: screening the effect library")
            s = (
                Screening(baseline=cal, candidates=[])
                if st.skip
                else _screen(
                    setup,
                    current,
                    st.values,
                    _num_free(setup, len(current) + 1),
                    st.ref,
                    prescreen,
                    st.latest,
                )
            )
            timings[f"round_{len(rounds) + 1}"] = time.perf_counter() - t0
            rounds.append(s)
            st.pending = s
            if store is not None:
                store.save(st)
            if on_round is not None:
                on_round(len(rounds), s)
        s = st.pending
        st.ref = s.baseline.bic
        if s.baseline.at_noise_floor or not s.contenders or len(current) >= max_effects:
            st.final = s.baseline
            break

        def polish(c: CandidateFit, s=s) -> tuple[CandidateFit, list[int]]:
            trial = [*current, setup.labels.index(c.effect)]
            p = _polish(setup, trial, c, s.baseline.bic, _num_free(setup, len(trial)),
                        out_of_time=out_of_time, cut=cut)  # fmt: skip
            others = [o.bic for o in s.contenders[:MAX_CONTENDERS] if o.effect != c.effect]
            p = _restarted(setup, trial, p, s.baseline.bic, out_of_time, cut,
                           min(others, default=math.inf))  # fmt: skip
            if len(trial) > 1:
                p = _prune(setup, trial, p, _num_free(setup, len(trial)))  # may drop an earlier one
            return p, trial

        t0 = time.perf_counter()
        setup.say(
            f"round {len(rounds)}: refitting the contenders to convergence, best first "
            f"({', '.join(c.effect for c in s.contenders[:MAX_CONTENDERS])})"
        )
        kept, rejected = _first_kept(
            s.contenders[:MAX_CONTENDERS],
            polish,
            s.baseline,
            lambda fit, trial: _implausible(setup, fit, trial),
            out_of_time,
        )
        if _pairs_first(rejected, s.contenders[0], len(current), max_effects):
            pair = _pair_with(
                setup,
                current,
                rejected[0][0],
                s.baseline.bic,
                _num_free(setup, len(current) + 2),
                s,
                out_of_time,
                cut,
            )
            if pair is not None and (kept is None or pair[0].bic < kept[0].bic):
                kept, rejected = pair, rejected[1:]  # the first is named, in the pair
        timings[f"polish_{len(rounds)}"] = time.perf_counter() - t0
        st.vetoed += [
            {"round": len(rounds), "effect": r.effect, "reason": why, "gap": r.gap_rms,
             "current_gap": s.baseline.gap_rms}
            for r, why in rejected
        ]  # fmt: skip
        if kept is None:  # every contender is implausible or worsens the held-out runs
            st.final = s.baseline
            break
        best, current[:] = kept
        for i in current:
            st.named_in.setdefault(setup.labels[i], len(rounds) - 1)
        st.alternatives[best.effect] = _equivalents(
            best.effect,
            s.candidates,
            lambda c: _implausible(setup, c, [setup.labels.index(c.effect)]),
        )
        st.values = dict(best.values)
        st.latest = best
        st.pending = None
        if best.at_noise_floor or len(current) >= max_effects:
            st.final = best  # nothing left to look for: no further round
            break
        if store is not None:
            store.save(st)
    if store is not None:
        store.save(st)
    final, stopped, vetoed, alternatives = st.final, st.stopped, st.vetoed, st.alternatives
    baseline = rounds[0].baseline if rounds else cal
    skipped: list[str] = cut  # stages left out (or cut short) when the budget is spent
    # Alternatives matter for names: effects of a model that leaves a misfit are partial
    # findings, not names (the swaps cost 17-36 s on such models, measured).
    explains = final.at_noise_floor or _correlated_at_floor(final)
    if len(current) > 1 and not stopped and explains:
        if out_of_time():
            skipped.append("the check of each named effect's alternatives beside the others")
        else:
            t0 = time.perf_counter()
            setup.say("checking each named effect's alternatives beside the others")
            final, swapped = _swaps(setup, current, final, rounds, st.named_in)
            alternatives = {**alternatives, **swapped}
            timings["alternatives"] = time.perf_counter() - t0
    if current and not stopped and not out_of_time():
        t0 = time.perf_counter()
        setup.say("the final refit of the named effects")
        final = _polish(setup, current, final, final.bic - final.delta_bic,
                        _num_free(setup, len(current)), REFIT_STALL, out_of_time, cut)  # fmt: skip
        timings["final_refit"] = time.perf_counter() - t0
    named = []
    for i in current:
        e = setup.effects[i]
        pars = {}
        for p in type(e).fitted_parameters():
            path = f"effects.{i}.{p}"
            pars[p] = {
                "value": float(np.asarray(final.values[path])),
                "standard_error": float(np.asarray(final.standard_errors[path])),
            }
        alts = []
        for c, d2 in alternatives.get(setup.labels[i], []):
            j = setup.labels.index(c.effect)
            alts.append(
                {
                    "id": fx.effect_id(setup.effects[j]),
                    "label": c.effect,
                    "parameters": {
                        p: float(np.asarray(c.values[f"effects.{j}.{p}"]))
                        for p in type(setup.effects[j]).fitted_parameters()
                    },
                    "description": type(setup.effects[j]).description,
                    "excitation": type(setup.effects[j]).excitation,
                    "prediction_chi2": d2,
                }
            )
        named.append(
            {
                "id": fx.effect_id(e),
                "label": setup.labels[i],
                "parameters": pars,
                "description": type(e).description,
                "excitation": type(e).excitation,
                "alternatives": alts,
            }
        )
    unnamed = None
    status = "no_missing_effect" if not current else "explained"
    if stopped:
        status = "stopped"
    elif not final.at_noise_floor and not _correlated_at_floor(final):
        # Effects that explain only part of the misfit are partial findings, not names.
        status = "partial" if current else "unexplained"
        if sparse_fallback and out_of_time():
            skipped.append("the sparse regression on library terms")
        elif sparse_fallback:
            t0 = time.perf_counter()
            setup.say("no named effect explains the runs: regressing on a library of terms")
            unnamed = _sparse_terms(setup, current, final)
            timings["sparse_regression"] = time.perf_counter() - t0
            if unnamed is not None and unnamed["accepted"]:
                status = "unnamed_effect"
                gone = {setup.labels[j] for j in unnamed["dropped"]}
                named = [n for n in named if n["label"] not in gone]
                for n in named:  # the values refitted together with the terms
                    i = setup.labels.index(n["label"])
                    for p in n["parameters"]:
                        q = f"effects.{i}.{p}"
                        n["parameters"][p] = {
                            "value": float(np.asarray(unnamed["values"][q])),
                            "standard_error": float(np.asarray(unnamed["standard_errors"][q])),
                        }
            if unnamed is not None:
                unnamed["dropped"] = [setup.labels[j] for j in unnamed["dropped"]]
                unnamed.pop("values", None)
                unnamed.pop("standard_errors", None)
    after = (setup, final.fit)
    if unnamed is not None:
        u_fit, u_setup = unnamed.pop("fit", None), unnamed.pop("setup", None)
        if status == "unnamed_effect":  # "after" is the model with the discovered terms
            after = (u_setup, u_fit)
    t0 = time.perf_counter()
    tr_before = _trajectories(setup, baseline.fit, setup.train + setup.valid)
    tr_after = _trajectories(after[0], after[1], setup.train + setup.valid)
    win_before = _windows_of(setup, baseline.fit, tr_before)
    win_after = _windows_of(after[0], after[1], tr_after)
    timings["windows"] = time.perf_counter() - t0
    alike = [p for s in rounds for p in s.alike if p[0] in setup.labels]
    sugg = _suggest(_relevant(alike, rounds), setup.effects)
    for n in named:  # (those the sparse regression made unnecessary are gone)
        i = setup.labels.index(n["label"])
        # A named effect whose strength the runs pin only loosely: say what would pin it.
        for p, v in n["parameters"].items():
            ref = setup.absent[i].get(p, 0.0)
            if v["standard_error"] > 0.1 * abs(v["value"] - ref):
                what = type(setup.effects[i]).excitation or "a run that excites it"
                sugg.append(
                    f"{n['label']}.{p} = {v['value']:.4g} +- {v['standard_error']:.2g} is only "
                    f"weakly excited by these runs; {what} would pin it"
                )
    gap_after = final.gap
    if status == "unnamed_effect":
        gap_after = unnamed["gap"]
    if current and final.gap_rms > baseline.gap_rms and status == "explained":
        status = "unexplained"  # better on the training runs, worse held out
    if status == "explained" and any(n["alternatives"] for n in named):
        status = "ambiguous"
    local: list[LocalChange] = []
    if status in ("partial", "unexplained") and win_before.get("windows"):
        t0 = time.perf_counter()
        setup.say("fitting each run's worst window as a local change of adhesion")
        got = _local_changes(setup, params, cal, win_before, config, max_steps, out_of_time)
        timings["local_change"] = time.perf_counter() - t0
        if got is None:
            skipped.append("the fit of a local change in the windows")
        local = got or []
        if local and all(lc.at_noise_floor for lc in local):
            # The runs are explained by a change of the ground in time windows, without the
            # partial findings, which stood in for it.
            status, named = "local_effect", []
    verdict = _verdict(status, named, unnamed, final, baseline, len(rounds), local)
    if skipped:
        verdict += f"; not run for lack of time: {' and '.join(skipped)}"
    timings["total"] = time.perf_counter() - t_start
    if store is not None:
        store.remove()
    return Diagnosis(
        named_effects=named,
        unnamed=unnamed,
        baseline=baseline,
        final=final,
        rounds=rounds,
        windows_before=win_before,
        windows_after=win_after,
        verdict=verdict,
        status=status,
        gap_before=baseline.gap,
        gap_after=gap_after,
        heldout=bool(setup.valid),
        suggestions=sugg,
        timings=timings,
        final_models=tr_after,
        baseline_models=tr_before,
        vetoed=vetoed,
        local_changes=local,
    )
