"""The diagnosis' data and results: measured runs, candidate fits, screening rounds, local
changes and the diagnosis, and their plain-number records (``to_dict``)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from jaxslip._fields import json_ready
from jaxslip.identification.diagnosis._statistics import (
    BIC_EVIDENCE,
    NOISE_FLOOR_Z,
    WHITENESS_ALPHA,
)
from jaxslip.identification.dynamics import DynamicsFit
from jaxslip.vehicles.omni_robot import OmniRobot
from jaxslip.vehicles.single_wheel import SingleWheel

OK_STATUSES = ("explained", "ambiguous", "no_missing_effect", "unnamed_effect", "local_effect")
"""The statuses of a :class:`Diagnosis` that answer its question (:attr:`Diagnosis.ok`)."""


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

    def to_dict(self) -> dict[str, Any]:
        """The fit as plain numbers (a row of a round's record, :meth:`Screening.to_dict`).

        Returns:
            ``{model, chi2_per_dof, delta_bic, noise_floor_z, whiteness_p, gap: {channel:
            normalised RMS (1)}, fitted: {path: value}, standard_errors: {path: value},
            detectable: {path: 3 standard errors}, status}``: the effects' parameters only
            (paths ``effects.I.NAME``, in the parameter's unit; arrays as lists), NaN and
            inf as ``None``.
        """
        return _jsonable(
            {
                "model": self.effect,
                "chi2_per_dof": self.chi2 / max(self.dof, 1),
                "delta_bic": self.delta_bic,
                "noise_floor_z": self.noise_floor_z,
                "whiteness_p": self.whiteness_p,
                "gap": self.gap,
                "fitted": {p: json_ready(v) for p, v in self.effect_values().items()},
                "standard_errors": {
                    p: json_ready(v)
                    for p, v in self.standard_errors.items()
                    if p.startswith("effects.")
                },
                "detectable": self.detectable,
                "status": self.status,
            }
        )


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

    def to_dict(self, number: int) -> dict[str, Any]:
        """The round as plain numbers (a line of the CLI's ``rounds.jsonl``).

        Arguments:
            number: the round's number (1 for the first).

        Returns:
            ``{round, current, candidates, scores, alike, verdict}``: the current model's
            and each candidate's :meth:`CandidateFit.to_dict`, best first; the score
            test's predicted delta BIC per candidate (1); the alike pairs as ``[a, b,
            sensitivity correlation]``; NaN and inf as ``None``.
        """
        return _jsonable(
            {
                "round": number,
                "current": self.baseline.to_dict(),
                "candidates": [c.to_dict() for c in self.candidates],
                "scores": self.scores,
                "alike": [list(a) for a in self.alike],
                "verdict": self.verdict,
            }
        )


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

    def to_dict(self) -> dict[str, Any]:
        """The change as plain numbers (``summary.json``'s ``local_changes``).

        Returns:
            ``{run, effect: "local_adhesion", factor (1), t_on_s, t_off_s (s),
            standard_errors: {factor, t_on, t_off}, training_gap_before,
            training_gap_after (1 = noise), at_noise_floor, formula}``.
        """
        return {
            "run": self.run,
            "effect": "local_adhesion",
            "factor": self.factor,
            "t_on_s": self.t_on,
            "t_off_s": self.t_off,
            "standard_errors": self.standard_errors,
            "training_gap_before": self.gap_before,
            "training_gap_after": self.gap_after,
            "at_noise_floor": self.at_noise_floor,
            "formula": self.formula,
        }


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

    @property
    def ok(self) -> bool:
        """Whether the diagnosis answered: the misfit is explained (by named effects, an
        unnamed term set or a local change, or ambiguously) or there was none; not for
        ``partial``, ``unexplained`` or ``stopped``."""
        return self.status in OK_STATUSES

    def to_dict(self) -> dict[str, Any]:
        """The diagnosis as plain numbers (the CLI's ``summary.json`` entries of it).

        Returns:
            ``{verdict, diagnosis_status, named_effects, vetoed_effects, unnamed_effect,
            local_changes, gap_before, gap_after, gap_on, noise_floor, rounds,
            residual_windows, identifiability, timings_s}``: the attributes of the same
            meaning (gaps per channel, 1 = noise; fitted values in their parameters'
            units), every round's :meth:`Screening.to_dict`, each
            :meth:`LocalChange.to_dict`, the residual windows before and after without the
            moving mean squares and at most 20 windows each, timings in s; NaN and inf
            as ``None``.
        """
        win = {
            k: {kk: vv for kk, vv in w.items() if kk != "moving"}
            for k, w in (("before", self.windows_before), ("after", self.windows_after))
        }
        for w in win.values():
            w["windows"] = w["windows"][:20]
        return _jsonable(
            {
                "verdict": self.verdict,
                "diagnosis_status": self.status,
                "named_effects": self.named_effects,
                "vetoed_effects": self.vetoed,
                "unnamed_effect": self.unnamed,
                "local_changes": [lc.to_dict() for lc in self.local_changes],
                "gap_before": self.gap_before,
                "gap_after": self.gap_after,
                "gap_on": (
                    "held-out runs" if self.heldout else "training runs (no run has role validate)"
                ),
                "noise_floor": {
                    "chi2_z": self.final.noise_floor_z,
                    "whiteness_p": self.final.whiteness_p,
                    "at_noise_floor": self.final.at_noise_floor,
                },
                "rounds": [s.to_dict(k + 1) for k, s in enumerate(self.rounds)],
                "residual_windows": win,
                "identifiability": self.suggestions,
                "timings_s": self.timings,
            }
        )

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


def _jsonable(x):
    """``x`` with every container a dict (string keys) or list and every number a Python
    one, NaN and inf as ``None`` (JSON as the CLI writes it)."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if np.isfinite(v) else None
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.integer):
        return int(x)
    return x


def _fmt(v):
    a = np.asarray(v)
    return f"{float(a):.4g}" if a.ndim == 0 else str(np.round(a, 4).tolist())
