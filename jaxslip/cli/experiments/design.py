"""Experiment kind ``design``: the run of the single wheel or the omni robot (its three
wheel torques) that separates candidate models, or pins parameters
(:func:`jaxslip.design.design_input`)::

    model: {vehicle: single_wheel, mass: 2.0, radius: 0.3,      # the baseline, with its
            traction: {model: smooth_piecewise_linear, mu_peak: 0.8}}   # calibrated values
    candidates:                    # a diagnosis's ambiguous finding ...
      from_diagnosis: runs/diagnose_wheel/summary.json   # (relative to the config)
      finding: null                # index into its named_effects; null: the first ambiguous
    # ... or by hand: {effects: [{effect: NAME, values: {PARAM: VALUE}}, ...]}
    params: [curve.mu_peak]        # baseline parameters refitted with every candidate
    inputs: null                   # designed inputs; null: the torques; the wheel's
                                   # [torque, load_change] designs its normal load too
    criterion: discriminate        # discriminate | d_optimal | e_optimal (one candidate)
    limits: {duration: 10.0, sample_rate: 100.0, torque_max: 9.0, torque_rate_max: 30.0,
             n_knots: 41, speed_max: null, slip_max: null}   # s, Hz, N m, N m/s, -, m/s, 1
    # the robot: torque_max / torque_rate_max one number or one per wheel ([20, 20, 10]),
    # and position_max: m, how far the body may move from its start (a safety limit)
    sigma: {v: 0.01, thetadot: 0.03}           # noise sd of the measured channels
    prior_fit: null                # a fit_dynamics summary.json of the runs the user has: a
                                   # Fisher design adds the new run's information to theirs
    starts: 4                      # optimised together (vmapped); the first is the chirp
    steps: 40                      # Adam steps
    check: true                    # nonlinear refits of the separation found

Writes ``input.csv`` (``t`` s, ``torque`` N m, or the robot's ``tau1..3``, at the sample
rate: the measured-data format's columns, ready for the rig), ``predicted.csv`` (each
candidate's channels), the usual ``summary.json`` (the criterion, the separation matrices
of the design and of the reference chirp, the limits' check) and the plots ``torque``,
``predicted``, ``history``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import Field, PlainValidator, PrivateAttr, model_validator

from jaxslip.cli.config import ExperimentConfig, Plan, SolverSection, SweepConfig, TimeConfig
from jaxslip.cli.experiments.base import EXPERIMENTS, Experiment, MemberStatus, RunResult
from jaxslip.cli.experiments.fit_dynamics import FitModel
from jaxslip.cli.fields import (
    Allowed,
    ConfigFile,
    Finite,
    Integer,
    StrictModel,
    Text,
    _fail,
    _fail_at,
    _finite_number,
    _got,
)
from jaxslip.io.runs import input_targets
from jaxslip.io.store import atomic_write_text

__all__ = ["DesignConfig", "DesignExperiment"]

INPUT_CSV = "input.csv"
PREDICTED_CSV = "predicted.csv"


def _PerInput(unit: str) -> Any:
    """A finite number > 0, or a list of them (one per actuator)."""
    desc = f"a finite number > 0 {unit}, or a list of them (one per actuator)"

    def check(v: Any) -> float | list[float]:
        vals = v if isinstance(v, list) else [v]
        bad = [x for x in vals if _finite_number(x, 0.0, None, None, None) is None]
        if bad or not vals:
            raise _fail(f"must be {desc}, got {_got(v)}")
        return [float(x) for x in v] if isinstance(v, list) else float(v)

    return Annotated[float | list[float], PlainValidator(check), Allowed(desc)]


class LimitsConfig(StrictModel):
    """The limits of the designed run (:class:`jaxslip.design.InputLimits`).

    Attributes:
        duration: length of the run, s.
        sample_rate: samples per second of the input and the channels, Hz.
        torque_max: the largest torque magnitude the rig may apply, N m: one number, or
            one per actuator (the robot's three wheels).
        torque_rate_max: the largest torque rate, N m/s, the same way.
        n_knots: knots of each piecewise-linear input (equally spaced, the first at 0 N m).
        speed_max: the largest speed allowed, m/s; null: none.
        slip_max: the largest slip allowed (0 < slip_max <= 1); null: none.
        position_max: the robot's pose limit: how far the body may move from its start,
            m; null: none.
    """

    duration: Finite(gt=0, le=3600, unit="s") = 10.0
    sample_rate: Finite(gt=0, le=10_000, unit="Hz") = 100.0
    torque_max: _PerInput("N m")
    torque_rate_max: _PerInput("N m/s")
    n_knots: Integer(ge=3, le=1000) = 41
    speed_max: Finite(gt=0, unit="m/s", optional=True) = None
    slip_max: Finite(gt=0, le=1, optional=True) = None
    position_max: Finite(gt=0, unit="m", optional=True) = None

    def module(self, n_inputs: int = 1):
        from jaxslip.design import InputLimits

        return InputLimits(**self.model_dump(), n_inputs=n_inputs)


class CandidateSpec(StrictModel):
    """A candidate by hand: a library effect at a size."""

    effect: Text()
    values: dict[str, float] = Field(default_factory=dict)


class CandidatesConfig(StrictModel):
    """Where the candidates come from: a diagnosis's ``summary.json``, or ``effects`` by
    hand (``effect: none`` is the baseline itself).

    Attributes:
        from_diagnosis: a diagnosis's summary.json (relative to the config).
        finding: index into its named effects; null: the first ambiguous finding.
        effects: candidates by hand, ``[{effect: NAME, values: {PARAM: VALUE}}, ...]``.
    """

    from_diagnosis: ConfigFile("a diagnosis's summary.json") = None
    finding: int | None = Field(None, ge=0)
    effects: list[CandidateSpec] | None = None

    @model_validator(mode="after")
    def _one_source(self) -> CandidatesConfig:
        if (self.from_diagnosis is None) == (self.effects is None):
            raise _fail("give one of from_diagnosis (a diagnosis's summary.json) or effects "
                        "([{effect: NAME, values: {...}}, ...])")  # fmt: skip
        return self


class DesignConfig(ExperimentConfig):
    """Config of the ``design`` experiment kind (see the module docstring). After
    validation, :attr:`built_candidates` and :attr:`input_limits` are the library's
    objects.

    Attributes:
        criterion: ``discriminate`` (separate the candidates) or ``d_optimal`` /
            ``e_optimal`` (pin the parameters of one candidate).
        prior_fit: a fit_dynamics summary.json of the runs the user has: a Fisher design
            adds the new run's information to theirs.
        starts: designs optimised together (vmapped); the first starts from a chirp.
        steps: Adam steps.
        check: refit each candidate to the others' predicted runs (nonlinear) to check
            the separation found.
    """

    plot_names: ClassVar[tuple[str, ...]] = ("torque", "predicted", "history")
    default_plots: ClassVar[tuple[str, ...]] = ("torque", "predicted", "history")
    unused_keys: ClassVar = {"time": "the run's length is limits.duration"}

    experiment: Literal["design"]
    time: TimeConfig = Field(
        default_factory=lambda: TimeConfig.model_construct(t0=0.0, t1=1.0, n_save=2),
        exclude=True,
    )
    model: FitModel = Field(description="the baseline: {vehicle: single_wheel, ...}")
    candidates: CandidatesConfig
    params: list[str] = Field(default_factory=list, description="baseline paths refitted")
    inputs: list[str] | None = Field(
        None,
        description="the model's input signals the run designs, in the order of limits' "
        "per-input values; null: its torques ([torque], the robot's torques.0..2); the wheel's "
        "[torque, load_change] designs its normal load as well (torque_max: [N m, N])",
    )
    criterion: Text(choices=("discriminate", "d_optimal", "e_optimal")) = "discriminate"
    limits: LimitsConfig
    sigma: dict[str, Finite(gt=0)] = Field(description="{channel: noise sd}")
    prior_fit: ConfigFile("a fit_dynamics summary.json") = None
    starts: Integer(ge=1, le=64) = 4
    steps: Integer(ge=0, le=10_000) = 40
    check: bool = True
    solver: SolverSection = Field(default_factory=SolverSection, exclude=True)
    sweep: SweepConfig | None = Field(None, exclude=True)
    _candidates: Any = PrivateAttr(None)
    _limits: Any = PrivateAttr(None)
    _prior: Any = PrivateAttr(None)

    @property
    def built_candidates(self) -> list[Any]:
        return self._candidates

    @property
    def input_limits(self) -> Any:
        return self._limits

    @model_validator(mode="after")
    def _build(self) -> DesignConfig:
        problems = []
        if not self.sigma:
            problems.append((("sigma",), "give the noise sd of at least one channel", None))
        from jaxslip import design

        base = self.model.module
        n_inputs = None
        if self.inputs is not None:
            allowed = input_targets(base)
            bad = [x for x in self.inputs if x not in allowed]
            if bad or not self.inputs:
                msg = (f"must name input signals of the model: allowed {', '.join(allowed)}; "
                       f"got {_got(self.inputs)}")  # fmt: skip
                problems.append((("inputs",), msg, None))
            n_inputs = len(self.inputs)
        else:
            try:
                n_inputs = design.Candidate("baseline", base).num_inputs
            except ValueError as e:
                problems.append((("model",), str(e), None))
        try:
            self._limits = self.limits.module(n_inputs=n_inputs or 1)
        except ValueError as e:
            problems.append((("limits",), str(e), None))
        if not problems:
            try:
                self._candidates = _candidates(self)
                if self.inputs is not None:
                    self._candidates = design.with_inputs(self._candidates, self.inputs)
                design.check_design(self._candidates, self.sigma, self.criterion, self._limits)
            except (ValueError, KeyError, OSError, json.JSONDecodeError) as e:
                problems.append((("candidates",), str(e), None))
        if not problems and self.prior_fit is not None:
            try:
                self._prior = _prior(self)
            except (ValueError, KeyError, IndexError, OSError, json.JSONDecodeError) as e:
                problems.append((("prior_fit",), str(e), None))
        if problems:
            raise _fail_at("design", problems)
        self.time = TimeConfig.model_construct(t0=0.0, t1=self.limits.duration, n_save=2)
        return self


def _prior(cfg) -> Any:
    """The relative Fisher information of the runs a ``fit_dynamics`` summary fitted."""
    from jaxslip.design import fisher_from_record

    if cfg.criterion == "discriminate":
        raise ValueError("a prior fit adds information for a Fisher design (criterion "
                         "d_optimal or e_optimal), not for discriminate")  # fmt: skip
    s = json.loads(Path(cfg.prior_fit).read_text())
    try:
        record = s["members"][0]["fit"]
    except (KeyError, IndexError, TypeError):
        raise ValueError(f"{cfg.prior_fit}: not a fit_dynamics summary.json (no "
                         "members[0].fit)") from None  # fmt: skip
    return fisher_from_record(record, cfg.built_candidates[0])


def _candidates(cfg) -> list[Any]:
    from jaxslip import design
    from jaxslip.vehicles import effects as fx

    base = cfg.model.module
    channels = list(cfg.sigma)
    if cfg.candidates.from_diagnosis is not None:
        s = json.loads(Path(cfg.candidates.from_diagnosis).read_text())
        if "named_effects" not in s:
            raise ValueError(f"{cfg.candidates.from_diagnosis}: not a diagnosis's summary.json "
                             "(no named_effects)")  # fmt: skip
        return design.candidates_from_findings(
            s["named_effects"], base, cfg.params, channels=channels,
            finding=cfg.candidates.finding, status=s.get("diagnosis_status", ""),
        )  # fmt: skip
    out = []
    for i, c in enumerate(cfg.candidates.effects):
        if c.effect == "none":
            out.append(design.Candidate("baseline", base, tuple(cfg.params)))
            continue
        if c.effect.split(":")[0] not in fx.EFFECTS.names():
            raise ValueError(f"effects[{i}].effect: unknown effect {_got(c.effect)}; allowed: "
                             "none, "
                             f"{', '.join(fx.EFFECTS.names())}")  # fmt: skip
        record = {"id": c.effect.split(":")[0], "label": c.effect, "parameters": c.values}
        out.append(design.candidate_from_effect(record, base, cfg.params, channels=channels))
    return out


@dataclasses.dataclass
class _Prepared:
    out: Path | None = None


@EXPERIMENTS.register("design")
class DesignExperiment(Experiment):
    """The run that separates candidate models or pins parameters (jaxslip.design)."""

    name: ClassVar[str] = "design"
    Config: ClassVar = DesignConfig
    sweepable: ClassVar[tuple[str, ...]] = ()
    output_files: ClassVar[tuple[str, ...]] = (INPUT_CSV, PREDICTED_CSV)
    plots: ClassVar[dict[str, str]] = {
        "torque": "the designed torque beside the reference chirp, with the limits",
        "predicted": "each candidate's channels under the design, and their differences in "
        "noise units",
        "history": "the criterion over the Adam steps, beside the reference chirp's",
    }

    def prepare(self, plan: Plan) -> _Prepared:
        return _Prepared()

    def open_out_dir(self, plan: Plan, prepared: _Prepared, out: Path) -> None:
        prepared.out = out

    def run(self, plan: Plan, prepared: _Prepared, reporter: Any) -> RunResult:

        from jaxslip import design

        cfg = plan.config
        cands, limits = cfg.built_candidates, cfg.input_limits
        with reporter.stage(
            "design",
            f"designing a {limits.duration:g} s run ({cfg.criterion}; {len(cands)} "
            f"candidate(s), {cfg.starts} starts x {cfg.steps} steps; the first step compiles)",
        ):
            res = design.design_input(cands, limits, cfg.sigma, criterion=cfg.criterion,
                                      starts=cfg.starts, steps=cfg.steps,
                                      prior_fisher=cfg._prior)  # fmt: skip
        checked = None
        if cfg.check and cfg.criterion == "discriminate" and res.status == "successful":
            with reporter.stage("check", "nonlinear refits of each candidate to the others"):
                checked = design.check_separation(cands, res.knots, limits, cfg.sigma)
        if res.message:
            reporter.info(res.message)
        if prepared.out is not None:
            atomic_write_text(prepared.out / INPUT_CSV, _csv(res.input_columns(limits)))
            atomic_write_text(prepared.out / PREDICTED_CSV, _csv(res.predicted_columns()))
        ds = res.to_xarray(limits)
        ds.attrs.update(name=cfg.name, experiment=self.name)
        ok = res.status == "successful" and res.limits_ok
        return RunResult(
            dataset=ds,
            members=[MemberStatus(ok=ok, result=res.status, message=res.message)],
            metrics=[res.metrics(checked)],
            metric_definitions=design.METRIC_DEFINITIONS,
            extra={"design": res.to_dict(), "checked_separation": None if checked is None
                   else checked.tolist(), "files": {"input": INPUT_CSV,
                   "predicted": PREDICTED_CSV}},
            context={"result": res},
        )  # fmt: skip

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        from jaxslip.plot import design as draw

        res, cfg = result.context["result"], plan.config
        title = f"{cfg.name}: {name}"
        fig = {"torque": lambda: draw.torque(res, cfg.input_limits, title=title),
               "predicted": lambda: draw.predicted(res, cfg.sigma, title=title),
               "history": lambda: draw.history(res, title=title)}[name]()  # fmt: skip
        fig.savefig(path, dpi=dpi)  # the format from the suffix (output.format)


def _csv(cols: dict[str, np.ndarray]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(list(cols))
    for row in zip(*cols.values(), strict=True):
        w.writerow([f"{x:.10g}" for x in row])
    return buf.getvalue()
