"""Designed runs: the multistart optimisation of a criterion (:mod:`jaxslip.design.criteria`)
within the rig's limits, Fisher information from the runs a user has, and the nonlinear
check of the separation found."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import ArrayLike, Float, PRNGKeyArray

from jaxslip._precision import float64_entry
from jaxslip.design.criteria import (
    INSEPARABLE_CHI2,
    Candidate,
    _check_inputs,
    _checked,
    _input_paths,
    _value_and_grad,
    check_design,
    discrimination,
    fisher_information,
    predict,
)
from jaxslip.design.inputs import InputLimits, chirp_input, knot_input, project_knots
from jaxslip.identification.dynamics import fit_dynamics
from jaxslip.simulation.integrate import SolverConfig
from jaxslip.vehicles import effects as fx

__all__ = [
    "METRIC_DEFINITIONS",
    "DesignResult",
    "check_separation",
    "design_input",
    "fisher_from_fit",
    "fisher_from_record",
]


METRIC_DEFINITIONS = {
    "criterion_value": "the design's criterion (log smallest refit chi-square, or log "
    "det / log smallest eigenvalue of the relative Fisher information)",
    "reference_value": "the same for the reference chirp of the same limits",
    "gain_over_reference": "exp(criterion_value - reference_value)",
    "smallest_separation_chi2": "smallest chi-square a candidate, refitted to first "
    "order, leaves on another's predicted channels under the design (1)",
    "reference_smallest_separation_chi2": "the same under the reference chirp (1)",
    "checked_smallest_separation_chi2": "the same by nonlinear refits (1)",
}
"""What each of :meth:`DesignResult.metrics` means."""


@dataclasses.dataclass(frozen=True)
class DesignResult:
    """The result of :func:`design_input`.

    Attributes:
        criterion: ``"discriminate"``, ``"d_optimal"`` or ``"e_optimal"``.
        knots: the designed torques' knot values, N m, shape
            :attr:`InputLimits.knot_shape` (``(n_knots,)`` for one input); ``knot_times``
            their times, s.
        signal: the designed torque as a :class:`~jaxslip.Sampled` signal (a tuple of
            them for several inputs).
        value: the criterion at the design (log smallest refit chi-square, or log det /
            log smallest eigenvalue of the relative Fisher information).
        reference_value: the same for the hand-made reference run (:func:`chirp_input` of
            the same limits, scaled towards zero as the design is where it would break a
            speed, slip or position limit).
        separation, reference_separation: the discrimination matrices (linearised refits;
            ``None`` for a Fisher design) of the design and of the reference.
        fisher, reference_fisher: the relative Fisher information (``None`` for a
            discrimination design).
        predicted: ``{candidate: {"t", channel: (n,)}}`` under the design.
        history: the best criterion over the starts at each step, ``(steps,)``.
        start_values: the final criterion of each start.
        limits_ok: whether the design meets every limit (checked on the knots and the
            predicted speeds); ``limit_report`` says by how much.
        status: ``"successful"``, ``"failed"`` (no start gave a finite criterion; see
            ``message``) or ``"inseparable"`` (no probe run separates any pair: the knots
            are the reference run's).
        inseparable: the pairs of candidates that no probe run separated (left out of the
            criterion; named in ``message``).
        pairs: the ordered pairs ``(a, b)`` the criterion counts (``b`` refitted to ``a``'s
            run; the smallest of their separations is the criterion).
        relative_standard_errors: for a Fisher design, ``{"before", "after",
            "after_reference"}``: each parameter's predicted relative standard error from
            the prior runs alone (``None`` without ``prior_fisher``), with the designed run
            added, and with the reference run added instead.
        timings: wall seconds by stage.
        reference_knots: the reference run's knots, N m, shaped as ``knots`` (the chirp,
            scaled into the state limits).
        input_paths: the designed inputs, in the order of the knots' rows (the first
            candidate's :attr:`Candidate.input_paths`: ``base.torque``, ``torques.0``...).
    """

    criterion: str
    knot_times: np.ndarray
    knots: np.ndarray
    signal: Any
    value: float
    reference_value: float
    separation: np.ndarray | None
    reference_separation: np.ndarray | None
    fisher: np.ndarray | None
    reference_fisher: np.ndarray | None
    predicted: dict[str, dict[str, np.ndarray]]
    history: np.ndarray
    start_values: np.ndarray
    limits_ok: bool
    limit_report: dict[str, float]
    status: str
    message: str
    candidates: tuple[str, ...]
    timings: dict[str, float]
    inseparable: list[tuple[str, str]] = dataclasses.field(default_factory=list)
    pairs: list[tuple[str, str]] = dataclasses.field(default_factory=list)
    relative_standard_errors: dict[str, Any] | None = None
    reference_knots: np.ndarray | None = None
    input_paths: tuple[str, ...] = ()

    @property
    def gain_over_reference(self) -> float:
        """How much better the design is than the reference run: the ratio of the
        smallest refit chi-squares (discrimination), or of the Fisher criteria
        (``exp`` of the difference of their logs)."""
        if not (math.isfinite(self.value) and math.isfinite(self.reference_value)):
            return float("nan")
        return float(math.exp(self.value - self.reference_value))

    def smallest_separation(
        self, reference: bool = False, separation: ArrayLike | None = None
    ) -> float | None:
        """The smallest separation (chi-square) over the counted :attr:`pairs`, of the
        design, of the reference run, or of a given ``separation`` matrix (e.g.
        :func:`check_separation`'s, shape ``(n_candidates, n_candidates)``); ``None`` for a
        Fisher design."""
        if separation is not None:
            D = np.asarray(separation)
        else:
            D = self.reference_separation if reference else self.separation
        if D is None or not self.pairs:
            return None
        idx = {n: i for i, n in enumerate(self.candidates)}
        return float(min(D[idx[a], idx[b]] for a, b in self.pairs))

    def input_columns(self, limits: InputLimits) -> dict[str, np.ndarray]:
        """The designed inputs on the rig's sample grid, each column ``(n,)``: ``t`` (s)
        and one column per input, named as the measured-data format names it (``torque``
        N m for the wheel, with ``load_change`` N when the load is designed too; the
        robot's ``tau1``, ``tau2``, ``tau3`` N m), to feed to the vehicle."""
        t = limits.sample_times()
        rows = np.asarray(self.knots).reshape(limits.n_inputs, limits.n_knots)
        if self.input_paths:
            names = [_column(p) for p in self.input_paths]
        else:
            names = ["torque"] if len(rows) == 1 else [f"tau{i + 1}" for i in range(len(rows))]
        return {"t": t, **{n: np.interp(t, self.knot_times, r)
                           for n, r in zip(names, rows, strict=True)}}  # fmt: skip

    def predicted_columns(self) -> dict[str, np.ndarray]:
        """Every candidate's predicted channels under the design, ``{"t": s,
        "<candidate>.<channel>": values}`` (the channels' own units), each ``(n,)``."""
        cols: dict[str, np.ndarray] = {"t": next(iter(self.predicted.values()))["t"]}
        for n, pred in self.predicted.items():
            cols |= {f"{n}.{c}": pred[c] for c in pred if c != "t"}
        return cols

    def to_xarray(self, limits: InputLimits) -> Any:
        """The designed inputs (named as in :meth:`input_columns`, with units) on the rig's sample
        grid and each candidate's predicted channels (``<candidate>_<channel>``), as an
        ``xarray.Dataset`` along ``time`` (s)."""
        import xarray as xr

        cols = self.input_columns(limits)
        data = {n: (("time",), v, {"units": "N" if n == "load_change" else "N m"})
                for n, v in cols.items() if n != "t"}  # fmt: skip
        for n, pred in self.predicted.items():
            data |= {f"{n}_{c}": (("time",), pred[c]) for c in pred if c != "t"}
        return xr.Dataset(data, coords={"time": ("time", cols["t"], {"units": "s"})})

    def metrics(self, checked: ArrayLike | None = None) -> dict[str, float | None]:
        """The design's figures (:data:`METRIC_DEFINITIONS`); ``checked`` is
        :func:`check_separation`'s matrix, if it was run."""
        return {
            "criterion_value": self.value,
            "reference_value": self.reference_value,
            "gain_over_reference": self.gain_over_reference,
            "smallest_separation_chi2": self.smallest_separation(),
            "reference_smallest_separation_chi2": self.smallest_separation(True),
            "checked_smallest_separation_chi2": None
            if checked is None
            else self.smallest_separation(separation=checked),
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready values (no trajectories)."""

        def mat(m):
            return None if m is None else np.asarray(m).tolist()

        return {
            "criterion": self.criterion, "status": self.status, "message": self.message,
            "candidates": list(self.candidates), "value": self.value,
            "reference_value": self.reference_value,
            "gain_over_reference": self.gain_over_reference,
            "smallest_separation": self.smallest_separation(),
            "reference_smallest_separation": self.smallest_separation(reference=True),
            "separation": mat(self.separation),
            "reference_separation": mat(self.reference_separation),
            "fisher": mat(self.fisher), "reference_fisher": mat(self.reference_fisher),
            "knot_times_s": self.knot_times.tolist(), "knots_N_m": self.knots.tolist(),
            "reference_knots_N_m": mat(self.reference_knots),
            "start_values": self.start_values.tolist(), "history": self.history.tolist(),
            "limits_ok": self.limits_ok, "limit_report": dict(self.limit_report),
            "inseparable": [list(p) for p in self.inseparable],
            "pairs": [list(p) for p in self.pairs],
            "relative_standard_errors": self.relative_standard_errors,
            "timings_s": dict(self.timings),
        }  # fmt: skip


@float64_entry
def design_input(
    candidates: Sequence[Candidate],
    limits: InputLimits,
    sigma: Mapping[str, float],
    *,
    criterion: str = "discriminate",
    starts: int = 4,
    steps: int = 40,
    learning_rate: float = 0.05,
    key: PRNGKeyArray | None = None,
    config: SolverConfig | None = None,
    prior_fisher: ArrayLike | None = None,
) -> DesignResult:
    """Design the torque of a new run within ``limits``, by gradient through the solves.

    Arguments:
        candidates: for ``"discriminate"``, the models to tell apart (two or more, each
            with its fitted values and the parameters refitted when it is confronted with
            another's data); for ``"d_optimal"`` / ``"e_optimal"``, one model whose
            ``free`` parameters the run should pin.
        limits: duration, sample rate, torque and torque-rate limits per input, knots,
            speed, slip and position limits.
        sigma: ``{channel: noise sd}`` of the channels the run will measure (states or
            outputs; channel units).
        criterion: ``"discriminate"``, ``"d_optimal"`` or ``"e_optimal"``.
        starts: starts optimised together (vmapped): the reference chirp, then random
            knots (uniform within the amplitude limit, mapped into the rate limit).
        steps: Adam steps; the best iterate of every start is kept.
        learning_rate: Adam's step, in units of ``torque_max``.
        key: PRNG key of the random starts (default ``PRNGKey(0)``).
        config: the solves (default :data:`DEFAULT_CONFIG`: forward mode is required).
        prior_fisher: for a Fisher design, the relative Fisher information of the runs the
            user already has, shape ``(p, p)`` in the order of ``candidate.free``
            (:func:`fisher_from_fit`): the design maximises the criterion of the sum, and
            the result gives the relative standard errors before and after.

    Returns:
        A :class:`DesignResult`; the separation it reports is the linearised one (check it
        with :func:`check_separation`).
    """
    check_design(candidates, sigma, criterion)
    if not (isinstance(starts, int) and starts >= 1):
        raise ValueError(f"starts must be an integer >= 1, got {starts!r}")
    if not (isinstance(steps, int) and steps >= 0):
        raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
    cands, channels, sig, config = _checked(candidates, sigma, config, criterion)
    _check_inputs(cands, limits)
    prior = None
    if prior_fisher is not None:
        p = len(cands[0].free)
        prior = np.asarray(prior_fisher, dtype=np.float64)
        if criterion == "discriminate" or prior.shape != (p, p) or not np.all(np.isfinite(prior)):
            raise ValueError(f"prior_fisher must be a finite ({p}, {p}) matrix (the order of "
                             f"candidate.free) for a Fisher design, got shape {prior.shape} "
                             f"with criterion {criterion!r}")  # fmt: skip
        prior = jnp.asarray(0.5 * (prior + prior.T))
    if config.adjoint != "forward":
        raise ValueError(f"config.adjoint must be 'forward' for a design (forward-mode "
                         f"sensitivities and gradient), got {config.adjoint!r}")  # fmt: skip
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    key = jax.random.PRNGKey(0) if key is None else key
    # The search runs on flattened knots in units of each input's amplitude limit.
    k = limits.n_inputs * limits.n_knots
    scale = limits.knot_scale()
    # The reference is the chirp within the state limits too (scaled like the optimum), or
    # the comparison would set a run the rig may not drive beside one it may.
    ref, _ = _into_state_limits(cands, chirp_input(limits), limits, config)
    rand = np.asarray(jax.random.uniform(key, (max(starts - 1, 0), k), minval=-1.0, maxval=1.0))
    z = np.concatenate([ref.reshape(1, k) / scale, rand])[:starts]
    z = jnp.asarray(np.asarray(_projected(z, limits)))
    pairs, inseparable, one_way = None, [], []
    if criterion == "discriminate":
        # A pair that no probe run separates (the chirp and the random starts: a chi-square
        # below INSEPARABLE_CHI2) is left out of the criterion, or its min would be all the
        # design looks at: e.g. a friction torque and a rolling moment at one normal load
        # predict every torque profile alike (measured: 5e-4, against 8-10 for the pairs
        # with a Stribeck friction, on the benchmark's smooth-Coulomb case).
        probes = np.stack([discrimination(cands, np.asarray(zi) * scale, limits,
                                          sig, config=config) for zi in z])  # fmt: skip
        n = len(cands)
        most = probes.max(axis=0)
        cut = INSEPARABLE_CHI2
        holds = {
            (a, b) for a in range(n) for b in range(n) if a != b and _holds(cands[b], cands[a])
        }
        pairs = tuple((a, b) for a in range(n) for b in range(n)
                      if a != b and (a, b) not in holds and most[a, b] > cut)  # fmt: skip
        inseparable = sorted({tuple(sorted((cands[a].name, cands[b].name)))
                              for a in range(n) for b in range(n)
                              if a != b and max(most[a, b], most[b, a]) <= cut})  # fmt: skip
        # One way only: b refitted reproduces a's runs (b holds a as a special case), so
        # the run is judged by how well a mimics b's.
        one_way = [(cands[b].name, cands[a].name) for a in range(n) for b in range(n)
                   if a != b and ((a, b) in holds or most[a, b] <= cut < most[b, a])
                   and (b, a) in pairs]  # fmt: skip
        if not pairs:
            return _inseparable_result(cands, limits, ref, probes[0], inseparable, criterion,
                                       channels, config, t0)  # fmt: skip
    opt = optax.adam(learning_rate)
    state = opt.init(z)
    best_z, best_v = np.asarray(z), np.full(starts, -np.inf)
    history = []
    for step in range(steps + 1):
        vals, grads = _value_and_grad(z, cands, limits, channels, sig, config, criterion, pairs,
                                      prior)  # fmt: skip
        vals, grads = np.asarray(vals), np.asarray(grads)
        if step == 0:
            ref_v = float(vals[0])  # start 0 is the reference chirp
        better = np.isfinite(vals) & (vals > best_v)
        best_v = np.where(better, vals, best_v)
        best_z = np.where(better[:, None], np.asarray(z), best_z)
        history.append(float(np.max(best_v)))
        if len(history) > steps:
            break
        grads = np.where(np.isfinite(grads), grads, 0.0)  # a failed start stops moving
        upd, state = opt.update(jnp.asarray(-grads), state, z)
        z = optax.apply_updates(z, upd)
        z = _projected(z, limits)
    timings["optimise"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    i = int(np.argmax(best_v))
    knots = np.asarray(project_knots(best_z[i] * scale, limits)).reshape(limits.knot_shape)
    knots, factor = _into_state_limits(cands, knots, limits, config)
    status, message = "successful", ""
    if factor < 1.0:  # the value at the knots returned (the optimiser's compiled program)
        vals, _ = _value_and_grad(jnp.asarray(knots.reshape(k) / scale)[None], cands, limits,
                                  channels, sig, config, criterion, pairs, prior)  # fmt: skip
        best_v[i] = float(np.asarray(vals)[0])
        message = (
            f"the optimum's torque was scaled by {factor:.2f} to keep the speed, "
            "slip and position limits (the criterion's penalty keeps them only approximately)"
        )
    if inseparable:
        message = (message + "; " if message else "") + _inseparable_text(inseparable, cands)
    if one_way:
        message += (" " if message else "") + "; ".join(
            f"{g} refitted reproduces every run of {sp} (it holds {sp} as a special case): "
            f"the design separates them by how far {sp} is from {g}'s fitted runs"
            for g, sp in one_way)  # fmt: skip
    if not np.isfinite(best_v[i]):
        status, message = "failed", "no start gave a finite criterion (every solve failed?)"
    sep = ref_sep = fish = ref_fish = se = None
    if criterion == "discriminate":
        sep = discrimination(cands, knots, limits, sig, config=config)
        ref_sep = probes[0]  # the chirp was probe 0
    else:
        fish = fisher_information(cands[0], knots, limits, sig, config=config)
        ref_fish = fisher_information(cands[0], ref, limits, sig, config=config)
        F0 = 0.0 if prior is None else np.asarray(prior)
        se = {
            "before": None if prior is None else _relative_se(np.asarray(prior), cands[0]),
            "after": _relative_se(fish + F0, cands[0]),
            "after_reference": _relative_se(ref_fish + F0, cands[0]),
        }
    predicted = _predict_all(cands, knots, limits, channels, config)
    report = _limit_report(knots, limits, predicted)
    ok = all(v <= 1e-9 for v in report.values())
    timings["evaluate"] = time.perf_counter() - t1
    return DesignResult(
        criterion=criterion, knot_times=limits.knot_times(), knots=knots,
        signal=knot_input(knots, limits), value=float(best_v[i]), reference_value=ref_v,
        separation=sep, reference_separation=ref_sep, fisher=fish, reference_fisher=ref_fish,
        predicted=predicted, history=np.asarray(history), start_values=best_v, limits_ok=ok,
        limit_report=report, status=status, message=message,
        candidates=tuple(c.name for c in cands), timings=timings, inseparable=inseparable,
        pairs=[] if pairs is None else [(cands[a].name, cands[b].name) for a, b in pairs],
        relative_standard_errors=se, reference_knots=np.asarray(ref),
        input_paths=_input_paths(cands[0]),
    )  # fmt: skip


def _column(path: str) -> str:
    """The measured-data column of an input path: ``torque``, ``load_change``, the robot's
    ``torques.i`` as ``tau<i+1>``."""
    parts = path.split(".")
    if len(parts) >= 2 and parts[-2] == "torques" and parts[-1].isdigit():
        return f"tau{int(parts[-1]) + 1}"
    return parts[-1]


def _relative_se(F: np.ndarray, c: Candidate) -> dict[str, float | None]:
    """Relative standard errors ``sqrt(diag(F^-1))`` by parameter (``None`` where ``F`` is
    singular: the runs do not pin it)."""
    try:
        cov = np.linalg.inv(F)
    except np.linalg.LinAlgError:
        return dict.fromkeys(c.free)
    d = np.diag(cov)
    return {p: (float(np.sqrt(v)) if v > 0 and np.isfinite(v) else None)
            for p, v in zip(c.free, d, strict=True)}  # fmt: skip


def fisher_from_fit(fit: Any, candidate: Candidate) -> np.ndarray:
    """The relative Fisher information of ``candidate.free`` in the runs a fit used:
    ``J^T J`` of the fit's Jacobian of normalised residuals (:attr:`DynamicsFit.jacobian`)
    on those parameters, each column times the parameter's fitted value (1 where it is 0),
    for :func:`design_input`'s ``prior_fisher``. The fit's parameter paths must be the
    candidate's (``fit_dynamics(candidate.model, ..., params=candidate.free)``)."""
    names = list(fit.element_names)
    missing = [p for p in candidate.free if p not in names]
    if missing:
        raise ValueError(f"the fit did not free {missing} (it freed {names}): fit the "
                         "candidate's free parameters")  # fmt: skip
    J = np.nan_to_num(np.asarray(fit.jacobian))[:, [names.index(p) for p in candidate.free]]
    v = np.asarray([float(np.asarray(fit.values[p])) for p in candidate.free])
    J = J * np.where(v == 0, 1.0, np.abs(v))
    return J.T @ J


def fisher_from_record(record: Mapping[str, Any], candidate: Candidate) -> np.ndarray:
    """:func:`fisher_from_fit` from a fit's JSON record (:meth:`DynamicsFit.to_dict`, as in
    a ``fit_dynamics`` summary's ``members[k]["fit"]``): the inverse of the covariance
    ``diag(se) R diag(se)`` of ``candidate.free``, each row and column times the fitted
    value. A path ``base.X`` of an augmented candidate is the fit's ``X``."""
    vals, ses, corr = record["values"], record["standard_errors"], record["correlation"]
    paths = [p if p in vals or not p.startswith("base.") else p[len("base."):]
             for p in candidate.free]  # fmt: skip
    missing = [p for p in paths if p not in vals]
    if missing:
        raise ValueError(f"the fit record has no {missing} (it fitted {sorted(vals)}): fit the "
                         "candidate's free parameters")  # fmt: skip
    bad = [p for p in paths if ses.get(p) is None or not np.isfinite(ses[p]) or ses[p] <= 0]
    if bad:
        raise ValueError(f"the fit does not determine {bad} (no finite standard error): its "
                         "runs carry no information on them to add")  # fmt: skip
    se = np.asarray([float(ses[p]) for p in paths])
    R = np.asarray([[1.0 if a == b else float(corr[a][b] or 0.0) for b in paths] for a in paths])
    F = np.linalg.inv(se[:, None] * R * se[None, :])
    v = np.asarray([float(vals[p]) for p in paths])
    d = np.where(v == 0, 1.0, np.abs(v))
    return d[:, None] * F * d[None, :]


def _inseparable_text(pairs, cands) -> str:
    names = "; ".join(f"{a} and {b}" for a, b in pairs)
    return (f"no torque profile within the limits separates {names}: they predict every "
            "probe run alike (they differ in what this rig does not vary, e.g. the normal "
            "load)")  # fmt: skip


def _inseparable_result(cands, limits, ref, D, inseparable, criterion, channels, config, t0):
    predicted = _predict_all(cands, ref, limits, channels, config)
    return DesignResult(
        criterion=criterion, knot_times=limits.knot_times(), knots=np.asarray(ref),
        signal=knot_input(ref, limits), value=-math.inf, reference_value=-math.inf,
        separation=D, reference_separation=D, fisher=None, reference_fisher=None,
        predicted=predicted, history=np.zeros(0), start_values=np.zeros(0),
        limits_ok=True, limit_report=_limit_report(ref, limits, predicted),
        status="inseparable", message=_inseparable_text(inseparable, cands),
        candidates=tuple(c.name for c in cands),
        timings={"probe": time.perf_counter() - t0}, inseparable=inseparable,
        reference_knots=np.asarray(ref),
        input_paths=_input_paths(cands[0]),
    )  # fmt: skip


def _holds(general: Candidate, special: Candidate) -> bool:
    """Whether ``general``'s effect holds ``special``'s as a special case."""
    if not general.effect or not special.effect or general.effect not in fx.EFFECTS.names():
        return False
    return special.effect in fx.EFFECTS[general.effect].special_cases


def _into_state_limits(cands, knots, limits: InputLimits, config) -> tuple[np.ndarray, float]:
    """``knots`` scaled towards zero, by the largest factor of 1, 0.95, ..., 0.05 under which
    every candidate keeps the speed, slip and position limits, and the factor (1 when they hold, or
    when no factor does: the limit report then says by how much). Scaling keeps the torque
    and rate limits and the zero first knot: the result stays feasible for those too."""
    if limits.speed_max is None and limits.slip_max is None and limits.position_max is None:
        return knots, 1.0
    for factor in np.linspace(1.0, 0.05, 20):
        trial = knots * factor
        report = _limit_report(trial, limits, _predict_all(cands, trial, limits, [], config))
        keys = ("speed_over_max_m_s", "slip_over_max", "position_over_max_m")
        if all(report.get(key, 0.0) <= 0 for key in keys):
            return trial, float(factor)
    return knots, 1.0


def _predict_all(cands, knots, limits, channels, config) -> dict[str, dict[str, np.ndarray]]:
    """Each candidate's channels and limited signals under ``knots`` (:func:`predict`)."""
    return {c.name: predict(c, knots, limits, channels, config=config, watched=True) for c in cands}


def _limit_report(knots, limits: InputLimits, predicted) -> dict[str, float]:
    """Excess over each limit (0 where it is met; the largest over the inputs): amplitude
    N m, rate N m/s, first knot N m, speed m/s, slip (1), distance from the start m."""
    rows = np.asarray(knots).reshape(limits.n_inputs, limits.n_knots)
    rate = np.abs(np.diff(rows, axis=1)) / limits.knot_spacing
    over_t = np.max(np.abs(rows), axis=1) - limits.torque_maxes()
    over_r = np.max(rate, axis=1) - limits.torque_rate_maxes()
    out = {
        "torque_over_max_N_m": float(max(np.max(over_t), 0.0)),
        "rate_over_max_N_m_s": float(max(np.max(over_r), 0.0)),
        "first_knot_N_m": float(np.max(np.abs(rows[:, 0]))),
    }
    if limits.speed_max is not None:
        v = max(float(np.max(np.abs(p["v"]))) for p in predicted.values() if "v" in p)
        out["speed_over_max_m_s"] = max(v - limits.speed_max, 0.0)
    if limits.slip_max is not None:
        s = max(float(np.max(np.abs(p["slip"]))) for p in predicted.values() if "slip" in p)
        out["slip_over_max"] = max(s - limits.slip_max, 0.0)
    if limits.position_max is not None:
        d = max(float(np.max(p["position"])) for p in predicted.values() if "position" in p)
        out["position_over_max_m"] = max(d - limits.position_max, 0.0)
    return out


def _projected(z, limits: InputLimits):
    """Starts ``z`` ``(S, n_inputs n_knots)``, in units of the amplitude limits, mapped into
    the limits."""
    scale = jnp.asarray(limits.knot_scale())
    return jax.vmap(lambda x: project_knots(x * scale, limits))(jnp.asarray(z)) / scale


@float64_entry
def check_separation(
    candidates: Sequence[Candidate],
    knots: Float[ArrayLike, "*m k"],
    limits: InputLimits,
    sigma: Mapping[str, float],
    *,
    config: SolverConfig | None = None,
) -> np.ndarray:
    """The separation by nonlinear refits: ``D[a, b]`` is ``2 x`` the cost of
    :func:`jaxslip.fit_dynamics` of ``b.free`` to ``a``'s noise-free predicted channels
    under the run (the chi-square ``b`` leaves at its best), 0 on the diagonal. Lower than
    :func:`discrimination` where ``b`` mimics ``a`` beyond first order."""
    cands, channels, sig, _ = _checked(candidates, sigma, None, "discriminate")
    _check_inputs(cands, limits)
    ts = limits.sample_times()
    signal = knot_input(np.asarray(knots, np.float64), limits)
    n = len(cands)
    D = np.zeros((n, n))
    for a in range(n):
        data = predict(cands[a], knots, limits, channels, config=config)
        for b in range(n):
            if a == b:
                continue
            model = cands[b].with_input(signal)
            if not cands[b].free:
                pred = predict(cands[b], knots, limits, channels, config=config)
                D[a, b] = sum(float(np.sum(((pred[c] - data[c]) / sig[c]) ** 2)) for c in channels)
                continue
            f = fit_dynamics(model, ts, {c: data[c] for c in channels}, params=list(cands[b].free),
                             sigma=sig, y0=np.asarray(model.default_initial_state()),
                             max_steps=60)  # fmt: skip
            D[a, b] = 2.0 * float(f.cost)
    return D
