"""Which physical effect is the model missing? The discrepancy workflow.

:func:`diagnose` takes measured runs of one vehicle (some for training, some held out),
calibrates the baseline model's free parameters on the training runs, and then looks for
the physics it misses:

1. **Where the disagreement lives** (:func:`residual_windows`): the normalised residuals
   ``(model - data) / sigma`` per channel, the time windows where their moving mean square
   exceeds the noise, and the conditions (speed, slip, acceleration, torque, load,
   direction of motion) that go with them.
2. **Which named effect explains it**: every candidate effect of :mod:`jaxslip.vehicles.effects`
   is added to the current model and fitted together with the baseline's parameters,
   through the ODE (:func:`jaxslip.identification.dynamics.fit_nested`). All candidates live in one
   *superset* model that carries every effect, each held where it is absent (its
   ``neutral`` value; torque saturation and limit at ``1e3`` times the largest command,
   actuator lag at ``T = 0``, which is exactly no lag), so the candidate fits are sub-models
   of one model and run one after another through one compiled program (the calibration's
   and the refits' as well; the step budget is traced). A score test at the current model
   (one forward-mode Jacobian w.r.t. every effect parameter) picks the most promising
   ``prescreen`` candidates for the full fit; a candidate that starts away from absent (a
   saturation, a limit, a lag) joins them if the Gauss-Newton optimum predicted from its
   start ranks among them. They are ranked by the Bayesian information
   criterion of the normalised residuals on the training runs::

       chi2 = sum_i ((h_i - d_i) / sigma_i)^2,     BIC = chi2 + k ln(n)

   and the best is added when it lowers the BIC by more than :data:`BIC_EVIDENCE` (strong
   evidence). A round's fits only rank, so they converge loosely (:data:`SCREENING_TOL`,
   :data:`SCREENING_STALL`: chi-squares within 1e-3 of converged fits, measured); the best
   is then refitted alone with a larger budget (:data:`DECIDE_STALL`), and an effect added
   earlier that the new one makes unnecessary is dropped (backward elimination). A refit
   is refused, and the next contender refitted, if it makes the held-out gap worse or
   if its fitted size is not physical (a parameter outside the effect's ``plausible``
   range by more than three standard errors: a friction that drives the wheel, a drag
   that pushes); implausible fits are no one's alternatives either. This
   repeats (greedy forward selection: two hidden effects are found one after the other)
   until the residuals are at the noise floor, which is tested by the chi-square statistic
   (``z = (chi2 - dof) / sqrt(2 dof) < 3``) and by the residuals' whiteness (Ljung-Box on
   the first :data:`WHITENESS_LAGS` lags per channel and run, Bonferroni-corrected at
   0.1 %). The final model must also beat the baseline on the held-out runs. With two or
   more effects named, each is then swapped for the best other candidates of its round
   with the rest kept: those that predict the runs alike are its alternatives, one that
   fits much better replaces it (a round judges its candidates while a later effect is
   still missing). The final model is refitted to convergence (:data:`REFIT_STALL`).
3. **When no named effect does**: the residual dynamics are regressed on a library of
   candidate terms (:class:`~jaxslip.vehicles.effects.DiscoveredTerms`: polynomial and smooth-sign
   terms of the speeds and torques, forces on the body and torques on the wheels) by
   sparse least squares *through the ODE* (SINDy-style, without differentiating noisy
   data; terms eliminated one at a time, least significant first, until every term left
   is significant at 3 standard errors, on the fit's linearisation and then through the
   ODE), and the discovered terms are reported in closed form as an *unnamed* effect
   instead of forcing a wrong name.
4. **Identifiability**: the candidates' sensitivities (Jacobian columns of their own
   parameter, the baseline's projected out) are correlated: two effects that look alike
   in these runs (|correlation| > :data:`ALIKE`) cannot be told apart, and the report says
   which run would excite them differently (each effect's ``excitation``).

The gap is the held-out RMS of the normalised residuals per channel (1 at the noise
floor); with no held-out run it is computed on the training runs (and says so).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import re
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxslip._precision import float64_entry
from jaxslip.identification.dynamics import DynamicsFit, fit_nested
from jaxslip.simulation.integrate import SolverConfig, simulate_batch, stack_models
from jaxslip.simulation.sweeps import InProcessExecutor
from jaxslip.vehicles import effects as fx
from jaxslip.vehicles.augmented import AugmentedOmniRobot, AugmentedWheel
from jaxslip.vehicles.inputs import Sampled
from jaxslip.vehicles.omni_robot import OmniRobot
from jaxslip.vehicles.single_wheel import SingleWheel

__all__ = [
    "BIC_EVIDENCE",
    "CandidateFit",
    "Diagnosis",
    "MeasuredRun",
    "Round",
    "Screening",
    "LocalChange",
    "candidate_effects",
    "diagnosis_fingerprint",
    "fit_local_change",
    "candidate_label",
    "diagnose",
    "residual_windows",
    "screen_effects",
]

BIC_EVIDENCE = 10.0
"""BIC drop that counts as strong evidence for a candidate (Kass & Raftery)."""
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
NOISE_FLOOR_Z = 3.0
"""Chi-square z-score below which residuals are at the noise floor."""


def _floor_z(chi2: float, dof: int) -> float:
    """The chi-square test's z-score ``(chi2 - dof) / sqrt(2 dof)`` (below
    :data:`NOISE_FLOOR_Z`: at the noise floor)."""
    dof = max(dof, 1)
    return (chi2 - dof) / math.sqrt(2.0 * dof)


WHITENESS_LAGS = 10
"""Lags of the Ljung-Box whiteness test."""
WHITENESS_ALPHA = 1e-3
"""Family-wise level of the whiteness test (Bonferroni over channels and runs)."""
ALIKE = 0.95
"""|Correlation| of two candidates' sensitivities above which the runs cannot tell them
apart."""

DEFAULT_CONFIG = SolverConfig(
    solver="Rodas4",
    rtol=1e-6,
    atol=1e-8,
    max_steps=16384,
    adjoint="forward",
    differentiate_jacobian=False,
)
"""The diagnosis' solve: at rtol 1e-6 the solver's error is far below 1 % noise and a 20 s
robot run takes 3x fewer steps than at 1e-8 (408 vs 1344, measured). The fits' Jacobians
hold each step's Jacobian constant (:class:`jaxslip.simulation.solvers.AbstractRosenbrock`): within
0.3 % of the exact ones and 1.6x (wheel) to 3x (robot) cheaper; the residuals, and so
the fitted optimum to a fraction of its standard error, are unchanged."""


# --------------------------------------------------------------------------------------
# Data and results
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class MeasuredRun:
    """One measured run of the vehicle.

    Attributes:
        name: the run's name (its file, for reports).
        model: the baseline vehicle under this run's inputs (a :class:`SingleWheel` or an
            open-loop :class:`OmniRobot`, e.g. with ``Sampled`` torques read from the run).
        ts: sample times, s, shape ``(n,)``.
        data: measured channels ``{name: (n,) array}`` (states or outputs of ``model``, as
            the sensors report them).
        sigma: noise standard deviation per channel (scalar or ``(n,)``), in the channel's
            units.
        y0: the initial state (default: the model's).
        role: ``"train"`` (calibrates the models) or ``"validate"`` (held out: scores them).
    """

    name: str
    model: SingleWheel | OmniRobot
    ts: Any
    data: Mapping[str, Any]
    sigma: Mapping[str, Any]
    y0: Any = None
    role: str = "train"

    def __post_init__(self):
        if self.role not in ("train", "validate"):
            raise ValueError(f"run {self.name!r}: role must be 'train' or 'validate'")
        if not isinstance(self.model, (SingleWheel, OmniRobot)):
            raise TypeError(
                f"run {self.name!r}: model must be a SingleWheel or an OmniRobot, got "
                f"{type(self.model).__name__}"
            )
        missing = [c for c in self.data if c not in self.sigma]
        if missing:
            raise ValueError(f"run {self.name!r}: no sigma for channels {missing}")


@dataclasses.dataclass(frozen=True)
class CandidateFit:
    """One fitted model of a screening round.

    Attributes:
        effect: the candidate's label (``"baseline"`` / the current model, an effect id,
            ``"sensor_bias:v"`` for a sensor effect on channel ``v``).
        values, standard_errors: fitted parameters by dotted path.
        chi2, dof, n, k: chi-square of the normalised training residuals, degrees of
            freedom, residuals, fitted parameters.
        bic: ``chi2 + k ln(n)``; ``delta_bic`` against the round's current model.
        noise_floor_z: ``(chi2 - dof) / sqrt(2 dof)`` (about N(0, 1) at the noise floor).
        whiteness_p: smallest Bonferroni-corrected Ljung-Box p-value over channels and
            runs (small: the residuals are still structured in time).
        gap: normalised RMS residual per channel on the held-out runs (1 = noise).
        success, status: of the fit (a fit that used all its steps is still ranked, by
            the best point it reached, and says so in ``status``).
        usable: the fit produced a solution (its start solved).
        detectable: per fitted effect parameter, three standard errors: the smallest
            strength these runs would tell from zero.
    """

    effect: str
    values: dict[str, Any]
    standard_errors: dict[str, Any]
    chi2: float
    dof: int
    n: int
    k: int
    bic: float
    delta_bic: float
    noise_floor_z: float
    success: bool
    status: str
    usable: bool = True
    whiteness_p: float = float("nan")
    gap: dict[str, float] = dataclasses.field(default_factory=dict)
    detectable: dict[str, float] = dataclasses.field(default_factory=dict)
    fit: DynamicsFit | None = dataclasses.field(default=None, repr=False, compare=False)

    @property
    def at_noise_floor(self) -> bool:
        white = not (self.whiteness_p < WHITENESS_ALPHA)  # NaN (untested) passes
        return self.noise_floor_z < NOISE_FLOOR_Z and white

    @property
    def gap_rms(self) -> float:
        """The gap over all channels: RMS of the per-channel gaps."""
        g = list(self.gap.values())
        return float(np.sqrt(np.mean(np.square(g)))) if g else float("nan")

    def effect_values(self) -> dict[str, Any]:
        return {p: v for p, v in self.values.items() if p.startswith("effects.")}


@dataclasses.dataclass(frozen=True)
class Screening:
    """One round: the current model refitted and each candidate added to it, best first."""

    baseline: CandidateFit
    candidates: list[CandidateFit]
    alike: list[tuple[str, str, float]] = dataclasses.field(default_factory=list)
    scores: dict[str, float] = dataclasses.field(default_factory=dict)
    """Predicted delta BIC of every candidate from the score test (when prescreened: only
    the best were then fitted in full)."""

    @property
    def contenders(self) -> list[CandidateFit]:
        """The candidates that explain enough (BIC below the current model's by
        :data:`BIC_EVIDENCE`), best first. Which of them is added is decided after each
        is refitted to convergence (:func:`diagnose`: one that makes the held-out gap
        worse, or whose fitted size is not physical, is vetoed)."""
        return [c for c in self.candidates if c.usable and c.delta_bic < -BIC_EVIDENCE]

    @property
    def best(self) -> CandidateFit | None:
        """The best contender (lowest BIC), if any."""
        c = self.contenders
        return c[0] if c else None

    @property
    def verdict(self) -> str:
        b = self.best
        if self.baseline.at_noise_floor and b is None:
            return "the model is at the noise floor: no missing effect found"
        if b is None:
            return "the model misfits, and no single candidate explains it"
        floor = "at" if b.at_noise_floor else "not yet at"
        return (
            f"missing effect: {b.effect} (delta BIC {b.delta_bic:.1f}; residuals {floor} the "
            "noise floor)"
        )

    def table(self) -> str:
        rows = [self.baseline, *self.candidates]
        lines = [
            "| model | chi2/dof | delta BIC | noise-floor z | held-out gap | fitted |",
            "|---|---|---|---|---|---|",
        ]
        for c in rows:
            fitted = ", ".join(f"{_short(p)}={_fmt(v)}" for p, v in c.effect_values().items())
            lines.append(
                f"| {c.effect} | {c.chi2 / max(c.dof, 1):.3f} | {c.delta_bic:.1f} | "
                f"{c.noise_floor_z:.1f} | {c.gap_rms:.3f} | {fitted} |"
            )
        return "\n".join(lines)


Round = Screening


@dataclasses.dataclass(frozen=True)
class Diagnosis:
    """The result of :func:`diagnose`.

    Attributes:
        named_effects: the effects added, in order: ``{id, label, parameters: {name:
            {value, standard_error}}, description, excitation, alternatives}``;
            ``alternatives`` lists the round's other effects whose fitted predictions on the
            training runs are the named one's within :data:`EQUIVALENT_CHI2` (``{id,
            label, parameters: {name: value}, description, excitation,
            prediction_chi2}``): the runs cannot tell them apart, and a run that excites
            what separates them (their ``excitation``) would.
        unnamed: the discovered terms when no named effect explained a structured
            residual (``None`` otherwise): ``{terms: [{term, coefficient,
            standard_error}], formula, gap}``.
        baseline, final: the first round's baseline fit and the final named model's fit.
        rounds: every screening round.
        windows_before, windows_after: :func:`residual_windows` of the baseline and final
            model on the training runs (for ``"unnamed_effect"``, the final model is the
            one with the discovered terms, as are ``final_models``).
        verdict, status: one line, and ``"explained"`` / ``"no_missing_effect"`` /
            ``"unnamed_effect"`` / ``"partial"`` (effects found explain part of the
            misfit, the rest is above the noise floor: they are *not* named, only
            reported in ``named_effects`` as partial findings) / ``"unexplained"`` /
            ``"stopped"`` (the ``max_time`` budget ran out; what was found so far) /
            ``"ambiguous"`` (explained as for ``"explained"``, but a named effect has
            alternatives that predict the runs equally: its entry's ``alternatives``) /
            ``"local_effect"`` (no effect of the library: a change of the ground in time
            windows of the runs explains them, see ``local_changes``).
        gap_before, gap_after: held-out gaps per channel (1 = noise).
        heldout: whether the gaps are on held-out runs (else on the training runs).
        suggestions: runs that would tell alike candidates apart.
        timings: seconds per stage.
    """

    named_effects: list[dict[str, Any]]
    unnamed: dict[str, Any] | None
    baseline: CandidateFit
    final: CandidateFit
    rounds: list[Screening]
    windows_before: dict[str, Any]
    windows_after: dict[str, Any]
    verdict: str
    status: str
    gap_before: dict[str, float]
    gap_after: dict[str, float]
    heldout: bool
    suggestions: list[str]
    timings: dict[str, float]
    final_models: dict[str, Any] = dataclasses.field(default_factory=dict, repr=False)
    baseline_models: dict[str, Any] = dataclasses.field(default_factory=dict, repr=False)
    vetoed: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    """Effects refused because, refitted, they were physically implausible (a parameter
    outside its :attr:`~jaxslip.vehicles.effects.AbstractEffect.plausible` range) or made the
    held-out gap worse: ``{round, effect, reason, gap, current_gap}``."""
    local_changes: list[LocalChange] = dataclasses.field(default_factory=list)
    """When no global effect explains the runs (``partial`` / ``unexplained``) and the
    baseline's residuals are concentrated in time windows (single wheel): per training run
    that the calibrated baseline leaves above the noise floor, its worst window fitted as a
    local change of adhesion (:func:`fit_local_change`), the worst run first on the
    calibrated baseline, the others from its fitted baseline values and only if still
    above the floor there (none once the first falls short). If every one reaches the
    noise floor, the status is ``"local_effect"`` and no effect is named."""

    def to_xarray(self, runs: Sequence[MeasuredRun]):
        """The measured channels beside the baseline's and final model's predictions.

        Arguments:
            runs: the runs diagnosed (their data and times).

        Returns:
            An ``xarray.Dataset`` with, per run ``R`` and channel ``C``, the variables
            ``R_C_data``, ``R_C_baseline`` and ``R_C_final`` on the run's own time axis
            ``time_R`` (s), units as attributes (``units``: the channel's; ``run``,
            ``channel``, ``what``), and the attributes ``status`` and ``verdict``.
        """
        import xarray as xr

        data: dict[str, Any] = {}
        coords: dict[str, Any] = {}
        for run in runs:
            tdim = f"time_{run.name}"
            coords[tdim] = (tdim, np.asarray(run.ts), {"units": "s"})
            units = channel_units(run.model)
            for c, x in run.data.items():
                series = {"data": x}
                for which, tr in (("baseline", self.baseline_models), ("final", self.final_models)):
                    series[which] = tr[run.name]["measured"][c]
                for which, y in series.items():
                    attrs = {"run": run.name, "channel": c, "what": which}
                    if units.get(c):
                        attrs["units"] = units[c]
                    data[f"{run.name}_{c}_{which}"] = ((tdim,), np.asarray(y), attrs)
        ds = xr.Dataset(data, coords=coords)
        ds.attrs.update(status=self.status, verdict=self.verdict)
        return ds


def channel_units(model: Any) -> dict[str, str]:
    """Unit of every state and output of ``model`` that declares one, by name."""
    units = dict(zip(model.state_names, model.state_units, strict=True))
    units.update(model.output_units())
    return units


def _short(path: str) -> str:
    return path.split(".")[-1]


def _fmt(v):
    a = np.asarray(v)
    return f"{float(a):.4g}" if a.ndim == 0 else str(np.round(a, 4).tolist())


# --------------------------------------------------------------------------------------
# Candidates
# --------------------------------------------------------------------------------------


def _max_command(model) -> float:
    ts = np.linspace(0.0, 1.0, 2)
    if isinstance(model, OmniRobot):
        sigs = model.torques
    else:
        sigs = [model.torque]
    peak = 0.0
    for s in sigs:
        t = np.asarray(getattr(s, "times", ts))
        t = np.linspace(float(t.min()), float(t.max()) + 1.0, 2001)
        peak = max(peak, float(np.max(np.abs(np.asarray(jax.vmap(s)(jnp.asarray(t)))))))
    return max(peak, 1e-6)


def _command_interval(model) -> float:
    """The median sample interval of the sampled commands, s (10 ms if none is sampled)."""
    sigs = model.torques if isinstance(model, OmniRobot) else [model.torque]
    dts = [np.median(np.diff(np.asarray(s.times))) for s in sigs if isinstance(s, Sampled)]
    return float(min(dts)) if dts else 0.01


def candidate_effects(model, channels: Sequence[str]) -> list[fx.AbstractEffect]:
    """Every library effect applicable to ``model``, at the values a candidate fit starts
    from: neutral where the effect has one (then the candidate starts at the baseline),
    else the multiple of the largest command in the effect's ``command_scaled`` (0.8 for
    torque saturation and limit) or 20 ms (actuator lag; the rate limit also at 10 times
    the largest command per second, its bandwidth floored at half the commands' sample
    interval); sensor effects once per measured
    channel; masses set to the model's."""
    robot = isinstance(model, OmniRobot)
    out = []
    for name in fx.EFFECTS.names():
        cls = fx.EFFECTS[name]
        if not cls.screened or (robot and cls is fx.LoadTransfer):
            continue  # a local effect, or not modelled for the robot
        kw = {"mass": model.mass} if "mass" in cls.parameters else {}
        kw.update(cls.neutral)
        for p, (start, _) in cls.command_scaled.items():
            kw[p] = start * _max_command(model)
        if cls is fx.ActuatorLag:
            kw["T"] = 0.02
        if cls is fx.ActuatorRateLimit:  # absent at T_f = 0 (its neutral); starts limiting
            kw.update(T_f=0.02, R=10.0 * _max_command(model), T_min=0.5 * _command_interval(model))
        if cls.kind == "sensor":
            out += [cls(channel=c, **cls.neutral) for c in channels]
        else:
            out.append(cls(**kw))
    return out


def _absent(e: fx.AbstractEffect, max_command: float) -> dict[str, float]:
    """Values at which ``e`` is absent (or indistinguishable from absent)."""
    if type(e).command_scaled:
        return {p: absent * max_command for p, (_, absent) in type(e).command_scaled.items()}
    if isinstance(e, fx.ActuatorLag):
        return {"T": 0.0}  # exactly no lag (and no stiff mode)
    return {p: type(e).neutral[p] for p in type(e).fitted_parameters()}


def candidate_label(e: fx.AbstractEffect) -> str:
    """A candidate's name in rankings: the effect id, with the channel for a sensor effect
    (``"sensor_bias:v"``)."""
    eid = fx.effect_id(e)
    return f"{eid}:{e.channel}" if e.kind == "sensor" else eid


def _typical(e: fx.AbstractEffect, model, data) -> dict[str, float]:
    """Expected magnitude of each parameter started at 0 (conditions the fit)."""
    tau = _max_command(model)
    g = fx.STANDARD_GRAVITY
    m = float(np.asarray(model.mass))
    speed = max(float(np.max(np.abs(np.asarray(data.get(c, [1.0]))))) for c in data)
    if isinstance(e, fx._SensorEffect):
        rms = float(np.sqrt(np.mean(np.asarray(data[e.channel]) ** 2))) if e.channel in data else 1
        return {"bias": 0.01 * max(rms, 1e-6), "scale_error": 0.01}
    return {
        "c_rr": 0.01,
        "f": 0.01,
        "b": 0.01 * tau / max(speed, 1e-3),
        "T_c": 0.01 * tau,
        "T_s": 0.01 * tau,
        "delta": 0.01,
        "k": 0.1,
        "c_d": 0.01 * m * g / max(speed, 1e-3) ** 2,
        "c_v": 0.01 * m * g / max(speed, 1e-3),
        "angle": 0.01,
    }


# --------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------


def _ljung_box_p(res: np.ndarray, lags: int = WHITENESS_LAGS) -> float:
    """Smallest Bonferroni-corrected Ljung-Box p-value over the series ``res[r, :, c]``:
    ``Q = n (n + 2) sum_k rho_k^2 / (n - k)`` over the first ``lags`` autocorrelations,
    against the chi-square tail with ``lags`` degrees of freedom (``scipy.stats.chi2``)."""
    from scipy.stats import chi2

    ps = []
    k = np.arange(1, lags + 1)
    for r in range(res.shape[0]):
        for c in range(res.shape[2]):
            x = res[r, :, c]
            x = x[np.isfinite(x)]
            n = x.shape[0]
            if n <= lags + 2:
                continue
            x = x - x.mean()
            den = float(np.sum(x**2))
            if den == 0:
                continue
            rho = np.array([np.sum(x[j:] * x[:-j]) for j in k]) / den
            q = n * (n + 2) * np.sum(rho**2 / (n - k))
            ps.append(float(chi2.sf(q, lags)))
    if not ps:
        return float("nan")
    return float(min(1.0, min(ps) * len(ps)))


# --------------------------------------------------------------------------------------
# The superset and its fits
# --------------------------------------------------------------------------------------


@dataclasses.dataclass
class _Setup:
    wrap: type
    effects: tuple[fx.AbstractEffect, ...]
    labels: list[str]
    absent: list[dict[str, float]]
    start: list[dict[str, float]]
    base_paths: list[str]
    train: list[MeasuredRun]
    valid: list[MeasuredRun]
    typical: dict[str, float]
    config: SolverConfig
    max_steps: int
    executor: Any = None
    group_size: int | None = None
    # Effects in every model that are never candidates: the sparse regression's library
    # terms (all zero until it runs), so that it fits through the rounds' compiled program
    # instead of compiling one of its own for a model with one more effect.
    extra: tuple[fx.AbstractEffect, ...] = ()
    # The free-slot counts of the fit programs used so far (each compiled once).
    programs: set[int] = dataclasses.field(default_factory=set)
    progress: Any = None  # called with a one-line message at each stage (see `diagnose`)

    def say(self, message: str) -> None:
        if self.progress is not None:
            self.progress(message)

    @property
    def model_effects(self) -> tuple[fx.AbstractEffect, ...]:
        return (*self.effects, *self.extra)

    def cand_paths(self, i: int) -> list[str]:
        e = self.model_effects[i]
        return [f"effects.{i}.{p}" for p in type(e).fitted_parameters()]

    @property
    def all_paths(self) -> list[str]:
        n = len(self.model_effects)
        return self.base_paths + [p for i in range(n) for p in self.cand_paths(i)]

    def models(self, runs, effects=None):
        eff = self.model_effects if effects is None else effects
        return [self.wrap(r.model, eff) for r in runs]

    def y0(self, run, model):
        full = np.asarray(model.default_initial_state())
        if run.y0 is None:
            return full
        base = np.asarray(run.y0, dtype=np.float64)
        return np.concatenate([base, full[base.shape[0] :]])

    @property
    def sizes(self) -> dict[str, int]:
        from jaxslip.identification.dynamics import _get, _parts

        out = {
            p: int(np.size(_get(self.train[0].model, _parts(p[len("base.") :]))))
            for p in self.base_paths
        }
        out.update({p: 1 for i in range(len(self.effects)) for p in self.cand_paths(i)})
        for j, e in enumerate(self.extra, start=len(self.effects)):
            out.update(
                {q: int(np.size(getattr(e, q.rsplit(".", 1)[1]))) for q in self.cand_paths(j)}
            )
        return out

    def start_differs(self, i: int) -> bool:
        return any(self.start[i][p] != v for p, v in self.absent[i].items())

    def absent_values(self) -> dict[str, float]:
        out = {}
        for i in range(len(self.effects)):
            out.update({f"effects.{i}.{p}": v for p, v in self.absent[i].items()})
        sizes = self.sizes if self.extra else {}
        for j in range(len(self.effects), len(self.model_effects)):  # absent: zero terms
            out.update({q: np.zeros(sizes[q]) for q in self.cand_paths(j)})
        return out


def _measured(data, sigma):
    return (
        {f"{c}_measured": np.asarray(v) for c, v in data.items()},
        {f"{c}_measured": v for c, v in sigma.items()},
    )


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


PUSHED_AWAY = 3.0
"""A calibrated baseline parameter more than this factor from the user's start (or of the
other sign) counts as pushed to an extreme by a missing effect."""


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


DECIDE_STALL = 0.1
"""The stall threshold (chi-square) of the fits that decide between models (a chosen
candidate's refit, the pairs, the pruning, the swaps): a hundredth of :data:`BIC_EVIDENCE`.
The final model is then refitted at :data:`REFIT_STALL`, as its values are reported
(measured: a Stribeck friction standing in for quadratic drag, 200 steps and 91 s at
1e-3, crawling along a valley of parameters the runs hardly pin)."""


POLISH_CHUNK = 40
"""Levenberg-Marquardt steps of a refit between two looks at the clock (:func:`_polish`)."""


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


def _solve_alone(setup: _Setup, run: MeasuredRun, model):
    """``model`` (a superset model under ``run``'s inputs) solved on ``run``'s samples
    through the batch-of-one program that every held-out gap and trajectory shares: a
    batch of a round's candidates compiled a program per batch size (14-17 s per round on
    3 runs of 2000 samples, for solves of 0.1-0.3 s each)."""
    ts = np.asarray(run.ts)
    sol = simulate_batch(
        stack_models([model]), setup.y0(run, model), t0=ts[0], t1=ts[-1], ts=ts,
        config=setup.config,
    )  # fmt: skip
    return sol.ts[0], sol.ys[0]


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
            meas = _measured_along(m, *_solve_alone(setup, run, m))[0]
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


def _bic(f: DynamicsFit) -> float:
    """Bayesian information criterion of a fit: chi-square + (fitted elements) ln(samples)."""
    return 2.0 * f.cost + len(f.element_names) * math.log(f.num_samples)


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


def _generalises(general: str, special: str) -> bool:
    """Whether the candidate labelled ``general`` holds ``special`` as a special case
    (:attr:`jaxslip.vehicles.effects.AbstractEffect.special_cases`; labels are effect ids, a sensor
    effect's with ``:channel``)."""
    cls = fx.EFFECTS[general.split(":")[0]]
    return special.split(":")[0] in cls.special_cases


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


def _setup(
    runs, params, candidates, config, max_steps, executor=None, group_size=None, terms=False
) -> _Setup:
    runs = list(runs)
    if not runs:
        raise ValueError("runs: give at least one measured run")
    train = [r for r in runs if r.role == "train"]
    valid = [r for r in runs if r.role == "validate"]
    if not train:
        raise ValueError("runs: at least one run must have role 'train'")
    kinds = {type(r.model) for r in runs}
    if len(kinds) > 1:
        raise ValueError(f"runs: every run must be of one vehicle, got {sorted(map(str, kinds))}")
    chans = list(train[0].data)
    for r in runs:
        if list(r.data) != chans:
            raise ValueError(f"run {r.name!r} has channels {list(r.data)}; expected {chans}")
    runs = _padded_inputs(runs)
    train = [r for r in runs if r.role == "train"]
    valid = [r for r in runs if r.role == "validate"]
    model0 = train[0].model
    wrap = AugmentedWheel if isinstance(model0, SingleWheel) else AugmentedOmniRobot
    effects = tuple(candidate_effects(model0, chans) if candidates is None else candidates)
    tau = max(_max_command(r.model) for r in runs)
    absent = [_absent(e, tau) for e in effects]
    start = [
        {p: float(np.asarray(getattr(e, p))) for p in type(e).fitted_parameters()} for e in effects
    ]
    typical = {}
    for i, e in enumerate(effects):
        t = _typical(e, model0, train[0].data)
        typical.update({f"effects.{i}.{p}": t[p] for p in type(e).fitted_parameters() if p in t})
    # The superset's effects keep their start values: they set each parameter's transform
    # (log about the start for a positive one, so a lag's T stays positive and T = 0, held
    # at exp(-inf), is exactly absent). Every fit passes the values it holds.
    if isinstance(params, str):
        params = [params]
    if executor is None:
        # The candidate fits one after another, each through the program of the
        # calibration and the refits (a batch of one; the step budget is traced), rather
        # than one vmapped program per round: on 3 runs of 2000 samples with a hidden lag
        # this saved a 16 s compilation and ran the round as fast (134 s against 160 s),
        # since a vmapped Levenberg-Marquardt runs every member to the slowest one's steps.
        executor, group_size = InProcessExecutor(), (group_size or 1)
    extra = ()
    if terms:
        lib = fx.DiscoveredTerms.library(wrap is AugmentedOmniRobot)
        extra = (fx.DiscoveredTerms(terms=lib, coefficients=np.zeros(len(lib))),)
        scales = fx.DiscoveredTerms.term_scales(model0, train[0].data, lib)
        typical[f"effects.{len(effects)}.coefficients"] = scales
    return _Setup(
        wrap,
        effects,
        [candidate_label(e) for e in effects],
        absent,
        start,
        [f"base.{p}" for p in params],
        train,
        valid,
        typical,
        config or DEFAULT_CONFIG,
        max_steps,
        executor,
        group_size,
        extra,
    )


def _input_signals(model):
    return (lambda m: m.torques) if isinstance(model, OmniRobot) else (lambda m: (m.torque,))


def _padded_inputs(runs: list[MeasuredRun]) -> list[MeasuredRun]:
    """Runs whose sampled inputs are padded to the longest run's (one structure)."""
    sigs = [_input_signals(r.model)(r.model) for r in runs]
    if not all(isinstance(s, Sampled) for ss in sigs for s in ss):
        return runs
    n = max(np.shape(s.times)[0] for ss in sigs for s in ss)
    out = []
    for r, ss in zip(runs, sigs, strict=True):
        new = tuple(s.padded(n) for s in ss)
        get = _input_signals(r.model)
        m = eqx.tree_at(get, r.model, new)
        out.append(dataclasses.replace(r, model=m))
    return out


# --------------------------------------------------------------------------------------
# Entry points
# --------------------------------------------------------------------------------------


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


def _base_size(setup: _Setup) -> int:
    """Elements of the baseline's free parameters (an array parameter counts its size)."""
    from jaxslip.identification.dynamics import _get, _parts

    return sum(
        int(np.size(_get(setup.train[0].model, _parts(p[len("base.") :]))))
        for p in setup.base_paths
    )


def _num_free(setup: _Setup, max_effects: int) -> int:
    """Free slots of the fit program: the baseline's and those of ``max_effects`` effects.
    Each slot is a tangent of every forward-mode Jacobian, used or not, so a round fits
    with the slots of its own models (round ``k``: ``k`` effects; a pair one more), not
    those of the largest model a diagnosis may reach: a robot's first round with 5 slots
    instead of 9 (measured: the Jacobian of a step is 0.85 s for 9 tangents, 0.18 s for the
    solve alone). A later round compiles its own program (10-25 s), only if it runs."""
    per = max((len(setup.cand_paths(i)) for i in range(len(setup.effects))), default=0)
    return _base_size(setup) + per * max_effects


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


@eqx.filter_jit
def _measured_along(model, ts, ys):
    """What the sensors report along a trajectory, and the model's outputs (compiled: the
    superset model's outputs evaluated op by op would dominate the diagnosis' time)."""
    return model.measured(ts, ys), model.evaluate_outputs(ts, ys)


def _trajectories(setup: _Setup, fit: DynamicsFit, runs: list[MeasuredRun]):
    """Per run: the fitted model, its trajectory, measured channels and outputs."""
    out = {}
    for run in runs:
        m = _with_inputs_of(fit.model, setup.wrap(run.model, setup.model_effects))
        ts = np.asarray(run.ts)
        ys = np.asarray(_solve_alone(setup, run, m)[1])
        meas, outs = _measured_along(m, jnp.asarray(ts), jnp.asarray(ys))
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


def _suggest(alike: list[tuple[str, str, float]], effects) -> list[str]:
    by = {}
    for e in effects:
        by[candidate_label(e)] = getattr(type(e), "excitation", "")
    out = []
    for a, b, rho in alike:
        ea, eb = by.get(a, ""), by.get(b, "")
        out.append(
            f"{a} and {b} look alike in these runs (sensitivity correlation {rho:+.3f}): "
            f"{a} is excited by {ea or 'its own conditions'}; {b} by {eb or 'its own'}; a run "
            "that excites one and not the other tells them apart"
        )
    return out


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
    """Find the physical effects the model misses (see the module docstring).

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
            :class:`jaxslip.simulation.sweeps.AbstractExecutor` (local processes, a Dask cluster),
            in groups of ``group_size`` (default: spread over its workers); the calibration,
            score tests and refits stay here. The result is the same as in-process.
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


LOCAL_SCREEN_STEPS = 10
"""Levenberg-Marquardt steps of each start of :func:`fit_local_change` before the best
start alone goes on to ``max_steps``."""


@dataclasses.dataclass(frozen=True, eq=False)
class LocalChange:
    """A change of the ground's adhesion inside a time window of one run, fitted through
    the ODE (:func:`fit_local_change`).

    Attributes:
        run: the run's name.
        factor, t_on, t_off: the fitted :class:`~jaxslip.vehicles.effects.LocalAdhesion`: adhesion
            times ``factor`` (1) between ``t_on`` and ``t_off`` (s).
        standard_errors: ``{"factor", "t_on", "t_off"}`` (1, s, s).
        gap_before, gap_after: RMS of the run's normalised residuals (1 = noise) without
            and with the change (the baseline's parameters refitted with it).
        at_noise_floor: the chi-square test of the residuals with the change
            (``z = (chi2 - dof) / sqrt(2 dof) < 3``).
        values: every fitted parameter by dotted path.
        fit: the :class:`~jaxslip.identification.dynamics.DynamicsFit`.
    """

    run: str
    factor: float
    t_on: float
    t_off: float
    standard_errors: dict[str, float]
    gap_before: float
    gap_after: float
    at_noise_floor: bool
    values: dict[str, Any]
    fit: DynamicsFit = dataclasses.field(repr=False)

    @property
    def formula(self) -> str:
        se = self.standard_errors
        return (
            f"mu(t) = mu_curve(slip) x {self.factor:.3g} (+- {se['factor']:.2g}) for "
            f"{self.t_on:.3g} s < t < {self.t_off:.3g} s (+- {max(se['t_on'], se['t_off']):.2g}"
            f" s) in run {self.run}"
        )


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


@dataclasses.dataclass
class _LoopState:
    """What :func:`diagnose` knows between rounds: enough to continue it elsewhere.
    ``pending`` is the last round's screening while its contenders are being decided."""

    cal: CandidateFit
    values: dict[str, Any]
    latest: CandidateFit
    skip: bool
    timings: dict[str, float]
    rounds: list[Screening] = dataclasses.field(default_factory=list)
    current: list[int] = dataclasses.field(default_factory=list)
    ref: float | None = None
    vetoed: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    alternatives: dict[str, list[tuple[CandidateFit, float]]] = dataclasses.field(
        default_factory=dict
    )
    pending: Screening | None = None
    final: CandidateFit | None = None
    stopped: bool = False
    named_in: dict[str, int] = dataclasses.field(default_factory=dict)  # label -> round


_CHECKPOINT_FORMAT = 2


@dataclasses.dataclass(frozen=True)
class _Checkpoint:
    """A diagnosis' :class:`_LoopState` in a file, tagged with its inputs' fingerprint."""

    path: str
    key: str

    def save(self, state: _LoopState) -> None:
        import cloudpickle

        tmp = f"{self.path}.tmp-{os.getpid()}"
        with open(tmp, "wb") as f:
            cloudpickle.dump(
                {"format": _CHECKPOINT_FORMAT, "fingerprint": self.key, "state": state}, f
            )
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)  # a kill leaves the old checkpoint or the new one

    def load(self) -> _LoopState | None:
        import pickle

        if not os.path.exists(self.path):
            return None
        try:
            with open(self.path, "rb") as f:
                saved = pickle.load(f)
        except Exception as e:  # noqa: BLE001 - any unreadable file: start afresh
            warnings.warn(
                f"checkpoint {self.path} cannot be read ({type(e).__name__}: {e}); the "
                "diagnosis starts afresh",
                stacklevel=3,
            )
            return None
        if not isinstance(saved, dict) or saved.get("format") != _CHECKPOINT_FORMAT:
            warnings.warn(
                f"checkpoint {self.path} is not one this version writes; the diagnosis "
                "starts afresh",
                stacklevel=3,
            )
            return None
        if saved.get("fingerprint") != self.key:
            warnings.warn(
                f"checkpoint {self.path} belongs to a diagnosis of other runs or settings; "
                "the diagnosis starts afresh",
                stacklevel=3,
            )
            return None
        return saved["state"]

    def remove(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            os.remove(self.path)


def _hash_tree(h, tree) -> None:
    """Feed a pytree's structure (memory addresses removed) and leaf values to ``h``."""
    leaves, treedef = jax.tree.flatten(tree, is_leaf=lambda x: x is None)
    h.update(re.sub(r" at 0x[0-9a-f]+", "", str(treedef)).encode())
    for x in leaves:
        if isinstance(x, (str, bool, int, float, type(None))):
            h.update(repr(x).encode())
        else:
            try:
                a = np.asarray(x)
            except Exception:  # noqa: BLE001 - an opaque leaf: its type only
                h.update(type(x).__qualname__.encode())
                continue
            if a.dtype == object:
                h.update(type(x).__qualname__.encode())
                continue
            h.update(f"{a.dtype}{a.shape}".encode())
            h.update(np.ascontiguousarray(a).tobytes())


def diagnosis_fingerprint(
    runs: Sequence[MeasuredRun],
    *,
    params: Sequence[str],
    candidates: Sequence[fx.AbstractEffect] | None = None,
    max_effects: int = 2,
    sparse_fallback: bool = True,
    prescreen: int | None = 5,
    config: SolverConfig | None = None,
    max_steps: int = 40,
) -> str:
    """A SHA-256 of everything that decides a :func:`diagnose` result: the runs (names,
    roles, times, data, noise levels, initial states, the models and their inputs), the
    parameters, the candidates and the settings. A checkpoint resumes only a diagnosis
    with the same fingerprint."""
    import hashlib

    h = hashlib.sha256()
    for r in runs:
        h.update(f"run {r.name} {r.role}".encode())
        _hash_tree(h, (r.model, r.ts, dict(r.data), dict(r.sigma), r.y0))
    h.update(repr(list(params)).encode())
    if candidates is None:
        h.update(b"library")
    else:
        _hash_tree(h, list(candidates))
    h.update(repr((max_effects, sparse_fallback, prescreen, max_steps, config)).encode())
    return h.hexdigest()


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


def _relevant(alike, rounds):
    """Alike pairs that matter: among the best few candidates of some round."""
    top = set()
    for s in rounds:
        top |= {c.effect for c in s.candidates[:3] if c.delta_bic < -BIC_EVIDENCE}
    seen, out = set(), []
    for a, b, rho in alike:
        if (a in top or b in top) and (a, b) not in seen:
            seen.add((a, b))
            out.append((a, b, rho))
    return out


def _finding(n: dict[str, Any]) -> str:
    vals = n["parameters"]
    txt = ", ".join(
        f"{p}={_fmt(v['value'] if isinstance(v, dict) else v)}" for p, v in vals.items()
    )
    return f"{n['label']} ({txt})"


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


def _correlated_at_floor(c: CandidateFit) -> bool:
    """The residuals' size is the noise's (chi-square test passed) but they are correlated
    (the whiteness test failed): quantised or coloured measurement noise, or an effect too
    small for the runs to name. Nothing is left to explain in size, so the fit is not
    ``partial``; the verdict says so."""
    return c.noise_floor_z < NOISE_FLOOR_Z and c.whiteness_p < WHITENESS_ALPHA


def _correlation_note(c: CandidateFit) -> str:
    if not _correlated_at_floor(c):
        return ""
    return (
        f"; the residuals have the noise's size (z = {c.noise_floor_z:.1f}) but are correlated "
        f"(Ljung-Box p = {c.whiteness_p:.2g}): quantised or coloured measurement noise, or an "
        "effect too small for these runs to name"
    )


def _verdict(status, named, unnamed, final, baseline, n_rounds, local=()) -> str:
    text = _verdict_text(status, named, unnamed, final, baseline, n_rounds, local)
    if status in ("no_missing_effect", "explained", "ambiguous"):
        text += _correlation_note(final)
    return text


def _verdict_text(status, named, unnamed, final, baseline, n_rounds, local=()) -> str:
    if status == "local_effect":
        parts = "; ".join(lc.formula for lc in local)
        before = max(lc.gap_before for lc in local)
        after = max(lc.gap_after for lc in local)
        return (
            "local effect: no effect of the library explains the runs; the ground's adhesion "
            f"changes in a time window: {parts} (training gap {before:.3g} -> {after:.3g}, at "
            "the noise floor); not named"
        )
    ids = ", ".join(n["label"] for n in named)
    gaps = f"held-out gap {baseline.gap_rms:.3g} -> {final.gap_rms:.3g}"
    if status == "stopped":
        found = f"so far {ids} ({gaps})" if ids else "no effect so far"
        return (
            f"stopped: the time budget ran out after {n_rounds} round(s); {found}; the "
            f"residuals are {'at' if final.at_noise_floor else 'above'} the noise floor"
        )
    if status == "partial":
        return (
            f"partial: {ids} {'explains' if len(named) == 1 else 'explain'} part of the "
            f"misfit ({gaps}), but the residuals are "
            f"still above the noise floor (z = {final.noise_floor_z:.1f}); not named, "
            "something else is missing (see the residual windows)"
        )
    if status == "no_missing_effect":
        if _correlated_at_floor(final):
            return "no missing effect found: no candidate explains the residuals"
        return "the baseline is at the noise floor: no missing effect found"
    if status == "explained":
        return f"missing effect(s): {ids}; the residuals are at the noise floor"
    if status == "ambiguous":
        parts = []
        for n in named:
            if not n["alternatives"]:
                parts.append(n["label"])
                continue
            options = [_finding(n)] + [_finding(a) for a in n["alternatives"]]
            worst = max(a["prediction_chi2"] for a in n["alternatives"])
            tell = "; ".join(f"{a['label']}: {a['excitation']}" for a in n["alternatives"])
            parts.append(
                f"one of {' or '.join(options)} (equivalent on these runs: their predictions "
                f"differ by chi2 {worst:.2g} in noise units; what separates them: "
                f"{n['label']}: {n['excitation']}; {tell})"
            )
        return (
            f"ambiguous: missing effect(s) {'; '.join(parts)}; the residuals are at the noise floor"
        )
    if status == "unnamed_effect":
        pre = f"named: {ids}; " if ids else ""
        return (
            f"{pre}no library effect explains the rest: an unnamed effect "
            f"{unnamed['formula']} brings the residuals to the noise floor"
        )
    pre = f"named: {ids}; " if ids else ""
    if final.at_noise_floor:
        return (
            f"{pre}the training residuals are at the noise floor, but the held-out run "
            "fits worse than with the baseline: a wrong or overfitted effect"
        )
    tried = "; sparse regression did not explain them either" if unnamed else ""
    return (
        f"{pre}the residuals are still above the noise floor (z = "
        f"{final.noise_floor_z:.1f}) and no candidate explains them{tried}"
    )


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
