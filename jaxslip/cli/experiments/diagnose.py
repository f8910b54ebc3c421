"""The ``diagnose`` experiment kind: which physical effect is the model missing?

A config names the vehicle (the ``fit_dynamics`` model keys), its free parameters, the
column layout shared by every run (``data``: time column, input columns, measured channels,
noise columns), and the runs: CSV files, each for training (``role: train``, calibrates the
models) or held out (``role: validate``, scores them).
:func:`jaxslip.identification.diagnosis.diagnose` then calibrates the baseline, locates the
disagreement, screens the effect library, adds the effects that explain it (greedy, BIC + held-out
gap, stopping at the noise floor) and, when no named effect does, regresses the residual dynamics
on a library of terms.

Outputs besides the runner's: ``report.md`` (verdict, gaps, rounds, windows,
identifiability), ``rounds.jsonl`` (one line per finished screening round: a crash keeps
what was done) and the plots ``fit``, ``residuals``, ``ranking``, ``conditions``. While a
diagnosis is unfinished, ``diagnosis.ckpt`` holds its state after the last finished step
(the library's ``checkpoint``): a rerun of the same config on the same folder (or
``--resume``) continues from there and gives the uninterrupted result; ``--force`` removes
it.
``summary.json`` carries ``named_effects`` (ids in the order added, fitted parameters and
standard errors), ``gap_before``, ``gap_after`` (held-out RMS of ``(model - data) /
sigma`` per channel; 1 is the noise floor), ``verdict`` and the rest of the diagnosis.
The library makes every one of these: ``Diagnosis.to_dict`` (the summary's entries),
``Screening.to_dict`` (a line of ``rounds.jsonl``), ``diagnosis.report`` (``report.md``),
``Diagnosis.to_xarray`` (``trajectories.zarr``) and :mod:`jaxslip.plot.diagnosis` (the
plots); this kind reads the config's runs, calls them and writes what they return.

    jaxslip diagnose configs/diagnose_wheel.yaml --out DIR
    jaxslip run configs/diagnose_wheel.yaml --out DIR      # the same
"""

from __future__ import annotations

import contextlib
import dataclasses
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import Field, PrivateAttr, ValidationError, ValidationInfo, model_validator

from jaxslip.cli.config import ExecutorConfig, Plan, SolverSection, TimeConfig
from jaxslip.cli.data import DATA_OVERRIDE
from jaxslip.cli.experiments._fitting_common import Names, Sigma, _FitConfig
from jaxslip.cli.experiments.base import EXPERIMENTS, Experiment, MemberStatus, RunResult
from jaxslip.cli.experiments.fit_dynamics import FitDynamicsConfig, FitInitialState, FitModel
from jaxslip.cli.fields import Flag, Integer, StrictModel, Text, _fail_at
from jaxslip.identification import diagnosis as dg
from jaxslip.io.store import SUMMARY, append_jsonl, atomic_write_json, atomic_write_text
from jaxslip.vehicles import effects as fx

__all__ = ["DiagnoseConfig", "DiagnoseExperiment", "DiagnoseRun"]

REPORT = "report.md"
ROUNDS = "rounds.jsonl"
CHECKPOINT = "diagnosis.ckpt"


class DiagnoseRun(StrictModel):
    """One measured run of a diagnosis.

    Attributes:
        file: the CSV file (relative to the config's folder), in the layout of ``data``.
        role: ``train`` (calibrates the models) or ``validate`` (held out: scores them).
        name: the run's name in reports (default: the file's stem).
        sha256: if given, the file must match it.
    """

    file: Text()
    role: Text(choices=("train", "validate")) = "train"
    name: Text(optional=True) = None
    sha256: Text(optional=True) = None


class DiagnoseSolverSection(SolverSection):
    """The diagnosis' ODE solve, defaulting to the library's
    ``jaxslip.identification.diagnosis.DEFAULT_CONFIG`` (Rodas4, rtol 1e-6, atol 1e-8, forward
    mode, each step's Jacobian held constant under differentiation). Any key may be overridden."""

    @model_validator(mode="before")
    @classmethod
    def _diagnose_defaults(cls, data: Any) -> Any:
        if isinstance(data, dict):
            d = dg.DEFAULT_CONFIG
            defaults = {f.name: getattr(d, f.name) for f in dataclasses.fields(d)}
            defaults["name"] = defaults.pop("solver")
            return {**defaults, **data}
        return data


class DiagnoseConfig(_FitConfig):
    """Config of the ``diagnose`` experiment kind (see the module docstring).

    Attributes:
        model: the baseline vehicle (``fit_dynamics``'s model keys: ``vehicle:
            single_wheel`` or ``omni_robot``); its values start every fit.
        initial_state: the known initial state of every run (``from_data`` takes each
            run's first samples).
        data: the column layout shared by the runs: ``time_column``, ``channels``,
            ``sigma_columns``, ``inputs``, ``input_interpolation`` (as ``fit_dynamics``'s
            ``data`` section, without ``file``).
        runs: the runs (:class:`DiagnoseRun`); at least one with ``role: train``.
        params: the baseline's free parameters (dotted paths, e.g. ``curve.mu_peak``).
        sigma: noise standard deviation for channels without a sigma column (a number or
            ``{channel: number}``); every channel needs one (the tests need the noise).
        candidates: effect ids to test (``jaxslip effects`` lists them), or ``all``.
        max_effects: at most this many effects are added.
        prescreen: candidates fitted in full per round, the best by the score test (and
            the saturation, limits and lags that rank among them by a prediction from their
            start); null fits every candidate.
        sparse_fallback: regress an unexplained structured residual on library terms.
        max_steps: Levenberg-Marquardt steps per candidate fit.
        solver: the ODE solve (default the library's
        ``jaxslip.identification.diagnosis.DEFAULT_CONFIG``:
            Rodas4, rtol 1e-6, atol 1e-8, forward mode, each step's Jacobian held constant
            under differentiation).
        executor: where each round's candidate fits run (:class:`ExecutorConfig`:
            ``in_process``, the default; ``processes``; ``dask``); the result is the same.
        max_time: a wall-clock budget in s (null: none), checked after the calibration
            and after each round; then the diagnosis ends with status ``stopped``.
    """

    unused_keys: ClassVar = {"time": "each run's time span is its data's time column"}
    plot_names: ClassVar[tuple[str, ...]] = ("fit", "residuals", "ranking", "conditions")
    default_plots: ClassVar[tuple[str, ...]] = ("fit", "residuals", "ranking", "conditions")

    experiment: Literal["diagnose"]
    model: FitModel = Field(description="the baseline model: {vehicle: NAME, KEY: VALUE, ...}")
    initial_state: FitInitialState = Field(default_factory=FitInitialState)
    data: dict[str, Any] = Field(description="column layout: time_column, channels, inputs, ...")
    runs: list[DiagnoseRun] = Field(min_length=1, description="the runs: [{file, role}, ...]")
    params: Names = Field(description="dotted paths into the model, e.g. curve.mu_peak")
    sigma: Sigma = Field(None, description="noise sd: a number or {channel: number}")
    candidates: list[str] | Literal["all"] = "all"
    max_effects: Integer(ge=0, le=5) = 2
    prescreen: Integer(ge=1, le=100) | None = 5
    sparse_fallback: Flag() = True
    max_steps: Integer(ge=1, le=10_000) = 15
    max_time: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = None
    solver: DiagnoseSolverSection = Field(
        default_factory=lambda: DiagnoseSolverSection.model_validate({})
    )
    executor: ExecutorConfig | None = None
    _runs: list[Any] = PrivateAttr(default_factory=list)

    @model_validator(mode="after")
    def _read_runs(self, info: ValidationInfo) -> DiagnoseConfig:
        if "file" in self.data:
            raise _fail_at(
                "diagnose",
                [
                    (
                        ("data", "file"),
                        "name the files in runs: [{file: ...}], not in data",
                        self.data["file"],
                    )
                ],
            )
        if not any(r.role == "train" for r in self.runs):
            raise _fail_at("diagnose", [(("runs",), "at least one run needs role: train", None)])
        bad = [
            c
            for c in ([] if self.candidates == "all" else self.candidates)
            if c.split(":")[0] not in fx.EFFECTS
        ]
        screened = [n for n in fx.EFFECTS.names() if fx.EFFECTS[n].screened]
        if bad:
            allowed = ", ".join(screened)
            raise _fail_at(
                "diagnose",
                [(("candidates",), f"unknown effects {bad}; allowed: {allowed} or all", bad)],
            )
        local = [
            c
            for c in ([] if self.candidates == "all" else self.candidates)
            if c.split(":")[0] not in screened
        ]
        if local:
            raise _fail_at(
                "diagnose",
                [
                    (
                        ("candidates",),
                        f"{local} is a local effect, not a candidate: the diagnosis fits it "
                        "itself where the residuals sit in a time window; allowed: "
                        f"{', '.join(screened)} or all",
                        local,
                    )
                ],
            )
        ctx = {k: v for k, v in (info.context or {}).items() if k != DATA_OVERRIDE}
        runs, problems = [], []
        for i, r in enumerate(self.runs):
            raw = {
                "experiment": "fit_dynamics",
                "name": self.name,
                "model": self.model.model_dump(mode="python"),
                "initial_state": self.initial_state.model_dump(mode="python"),
                "data": {
                    "file": r.file,
                    **({"sha256": r.sha256} if r.sha256 else {}),
                    **self.data,
                },
                "params": list(self.params),
                "sigma": self.sigma,
                "solver": self.solver.model_dump(mode="python"),
            }
            try:
                cfg = FitDynamicsConfig.model_validate(raw, context=ctx)
            except ValidationError as e:
                for err in e.errors():
                    loc = tuple(err["loc"])
                    if loc[:2] in (("data", "file"), ("data", "sha256")):
                        loc = ("runs", i, loc[1], *loc[2:])
                    msg = err["msg"].removeprefix("Value error, ")
                    problems.append((loc, f"run {i} ({r.file}): {msg}", err.get("input")))
                continue
            missing = [
                c
                for c in cfg.data.channels or {}
                if c not in cfg.data.sigma_columns
                and not (
                    isinstance(self.sigma, float)
                    or (isinstance(self.sigma, dict) and c in self.sigma)
                )
            ]
            if missing:
                problems.append(
                    (
                        ("sigma",),
                        f"run {i} ({r.file}): no noise level for channels "
                        f"{missing}: give sigma_columns or sigma",
                        None,
                    )
                )
            runs.append(cfg)
        if problems:
            raise _fail_at("diagnose", problems)
        chans = [list(c.data.channels or {}) for c in runs]
        for i, c in enumerate(chans[1:], 1):
            if c != chans[0]:
                raise _fail_at(
                    "diagnose",
                    [
                        (
                            ("runs", i, "file"),
                            f"run {i} has channels {c}; run 0 has {chans[0]}",
                            None,
                        )
                    ],
                )
        self._runs = runs
        t = runs[0].data.times
        self.time = TimeConfig.model_construct(t0=float(t[0]), t1=float(t[-1]), n_save=len(t))
        return self

    @property
    def run_configs(self) -> list[FitDynamicsConfig]:
        return self._runs

    def run_name(self, i: int) -> str:
        r = self.runs[i]
        return r.name or Path(r.file).stem

    def measured_runs(self) -> list[dg.MeasuredRun]:
        out = []
        for i, (spec, cfg) in enumerate(zip(self.runs, self._runs, strict=True)):
            sig = cfg.sigma_argument()
            if not isinstance(sig, dict):
                sig = {c: sig for c in cfg.data.channels or {}}
            out.append(
                dg.MeasuredRun(
                    self.run_name(i),
                    cfg.plant,
                    cfg.data.times,
                    cfg.data.series(),
                    sig,
                    cfg.y0,
                    spec.role,
                )
            )
        return out

    def candidate_effects(self, model) -> list[fx.AbstractEffect] | None:
        if self.candidates == "all":
            return None
        chans = list(self._runs[0].data.channels or {})
        allc = dg.candidate_effects(model, chans)
        want = set(self.candidates)
        return [e for e in allc if fx.effect_id(e) in want or dg.candidate_label(e) in want]


@dataclasses.dataclass
class _Prepared:
    runs: list[dg.MeasuredRun]
    out: Path | None = None


@EXPERIMENTS.register("diagnose")
class DiagnoseExperiment(Experiment):
    """The discrepancy workflow on measured runs (jaxslip.identification.diagnosis.diagnose)."""

    output_files: ClassVar[tuple[str, ...]] = (REPORT, ROUNDS, CHECKPOINT)

    name: ClassVar[str] = "diagnose"
    Config: ClassVar = DiagnoseConfig
    sweepable: ClassVar[tuple[str, ...]] = ()
    plots: ClassVar[dict[str, str]] = {
        "fit": "per run and channel: measured, the calibrated baseline and the augmented model",
        "residuals": "normalised residuals before and after, the windows above the noise shaded",
        "ranking": "delta BIC of every candidate in each round (lower is better)",
        "conditions": "the baseline's residual energy against the condition it goes with most",
    }

    def prepare(self, plan: Plan) -> _Prepared:
        return _Prepared(plan.config.measured_runs())

    def open_out_dir(self, plan: Plan, prepared: _Prepared, out: Path) -> None:
        prepared.out = out
        # Rewritten from the start: a resumed diagnosis reports its restored rounds again.
        (out / ROUNDS).unlink(missing_ok=True)

    def run(self, plan: Plan, prepared: _Prepared, reporter: Any) -> RunResult:

        cfg: DiagnoseConfig = plan.config  # type: ignore[assignment]
        rounds_path = None if prepared.out is None else prepared.out / ROUNDS

        done: list[dict[str, Any]] = []

        def on_round(k: int, s: dg.Screening) -> None:
            reporter.info(f"round {k}: {s.verdict}")
            done.append(s.to_dict(k))
            if prepared.out is not None:
                append_jsonl(rounds_path, done[-1])  # kept if interrupted
                # A readable summary at every round: a killed diagnosis leaves one.
                atomic_write_json(
                    prepared.out / SUMMARY,
                    {
                        "name": cfg.name,
                        "experiment": self.name,
                        "status": "running",
                        "message": f"diagnosing: {k} round(s) finished (or interrupted after "
                        "them); the last round's verdict: " + s.verdict,
                        "rounds": done,
                    },
                )

        model0 = prepared.runs[0].model
        checkpoint = None if prepared.out is None else prepared.out / CHECKPOINT
        if checkpoint is not None and checkpoint.is_file():
            reporter.info(f"continuing the unfinished diagnosis in {checkpoint}")
        with reporter.stage(
            "diagnose",
            f"diagnosing {len(prepared.runs)} runs ({sum(r.role == 'train' for r in prepared.runs)}"
            " for training; the first round compiles)",
        ):
            executor = cfg.executor.make() if cfg.executor is not None else None
            # One pool or cluster for every round: its workers compile the candidate
            # fit once.
            with executor if executor is not None else contextlib.nullcontext():
                d = dg.diagnose(
                    prepared.runs,
                    params=list(cfg.params),
                    candidates=cfg.candidate_effects(model0),
                    max_effects=cfg.max_effects,
                    sparse_fallback=cfg.sparse_fallback,
                    prescreen=cfg.prescreen,
                    config=cfg.solver.config,
                    max_steps=cfg.max_steps,
                    on_round=on_round,
                    executor=executor,
                    max_time=cfg.max_time,
                    checkpoint=checkpoint,
                    resume=checkpoint is not None,
                    progress=reporter.info,
                )
        ok = d.ok
        ds = d.to_xarray(prepared.runs).expand_dims(member=[0])
        ds["status"] = (("member",), np.asarray([0 if ok else 1]))
        ds.attrs.update(name=cfg.name, experiment=self.name)
        if prepared.out is not None:
            atomic_write_text(prepared.out / REPORT, dg.report(d, prepared.runs, name=cfg.name))
        metrics = {
            "gap_before": d.baseline.gap_rms,
            "gap_after": float(np.sqrt(np.mean(np.square(list(d.gap_after.values()))))),
            "num_named_effects": float(len(d.named_effects)),
            "diagnosis_time_s": d.timings["total"],
        }
        defs = {
            "gap_before": "held-out RMS of (model - data) / sigma over channels, baseline "
            "(1 = noise)",
            "gap_after": "the same for the final model",
            "num_named_effects": "named effects added",
            "diagnosis_time_s": "wall time of the diagnosis, s (compile included)",
        }
        status = MemberStatus(ok=ok, result=d.status, message="" if ok else d.verdict)
        return RunResult(
            dataset=ds,
            members=[status],
            metrics=[metrics],
            metric_definitions=defs,
            extra={"time": None, **d.to_dict(), "report": REPORT, "rounds_file": ROUNDS},
            context={"diagnosis": d, "runs": prepared.runs},
        )

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        from jaxslip.plot import diagnosis as P

        draw = {"fit": P.fit, "residuals": P.residuals, "ranking": P.ranking,
                "conditions": P.conditions}  # fmt: skip
        fig = draw[name](result.context["diagnosis"], result.context["runs"])
        fig.savefig(path, dpi=dpi)
