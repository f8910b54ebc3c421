"""Experiment kind ``tune_gains``: controller gains of the robot tuned by gradient.

The ``model``, ``controller``, ``reference`` and ``initial_state`` sections are those of the
``robot`` kind (the controller's gains are the start); ``tune`` says what to tune and how
(:func:`jaxslip.tune_gains`), and the optional ``grid`` section runs a grid search over the
same gains with the same loss (:func:`jaxslip.identification.tuning.grid_search`) for comparison::

    tune:
      gains: [kp, kv]            # controller gains tuned (kp, kv; ki for pid)
      per_axis: false            # true, or a list of gains: separate x, y, psi values
      optimizer: adam            # any optax optimiser taking learning_rate
      learning_rate: 0.1         # on log gains
      schedule: constant         # constant | cosine | exponential
      steps: 40                  # gradient evaluations (each solves every scenario)
      loss: {mse_weight: 1.0, max_weight: 1.0, effort_weight: 1.0e-3, power: 8}
      scenarios:                 # members solved at every evaluation
        mu_peak: [0.15, 0.2, 0.3]          # or {distribution: uniform, low: .., high: .., n: ..}
      risk: mean                 # mean | cvar | max over the scenarios
    grid:                        # optional comparison
      kp: {low: 0.1, high: 30, n: 32}      # log-spaced
      kv: {low: 0.2, high: 30, n: 32}

Outputs (besides ``summary.json``, ``config.resolved.yaml``): ``history.csv``, one line per
evaluation, appended and flushed as tuning goes (an interrupted run keeps it); the
before/after runs of every scenario in ``trajectories.zarr``; plots ``loss``, ``gains``,
``paths`` and ``grid``.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import Field, PlainValidator, model_validator

import jaxslip
from jaxslip.cli.config import ExperimentConfig, KindSolverSection, Plan, unequal_lengths
from jaxslip.cli.errors import Problem
from jaxslip.cli.experiments.base import EXPERIMENTS, Experiment, MemberStatus, RunResult
from jaxslip.cli.experiments.closed_loop import ClosedLoopConfig, RobotBuilder
from jaxslip.cli.fields import (
    Allowed,
    Finite,
    Integer,
    StrictModel,
    Text,
    _fail,
    _fail_at,
    _finite_number,
    _got,
)
from jaxslip.identification import tuning

__all__ = ["TuneGainsConfig", "TuneGainsExperiment", "HISTORY_CSV"]

HISTORY_CSV = "history.csv"
_GAINS = ("kp", "kv", "ki")
_SCENARIO_ALIASES = {"mu_peak": "plant.curve.mu_peak", "lambda_peak": "plant.curve.lambda_peak"}

METRIC_DEFINITIONS = {
    "loss": "the run's tracking loss (tune.loss): w_mse mse + w_max smooth_max + w_effort effort",
    "mse_m2": "mean over the save grid of the squared tracking error, m^2",
    "smooth_max_radial_error_m": "power mean (p = tune.loss.power) of the radial error (circle) "
    "or tracking error, m: a smooth surrogate of its maximum",
    "max_radial_error_m": "maximum over the save grid of the radial error (circle) or tracking "
    "error, m",
    "effort_N2m2": "mean over the save grid of tau1^2 + tau2^2 + tau3^2, (N m)^2",
}


# --------------------------------------------------------------------------------------
# Config


_DIST_KEYS = {
    "uniform": ("low", "high"),
    "normal": ("mean", "std"),
    "lognormal": ("median", "sigma"),
}


def _scenario_values(v: Any) -> list[float] | dict[str, Any]:
    desc = (
        "a list of finite numbers, or {distribution: uniform|normal|lognormal, n: N, ...} "
        "(uniform: low, high; normal: mean, std, optional low/high; lognormal: median, sigma)"
    )
    if isinstance(v, list):
        if not v:
            raise _fail(f"must be {desc}, got an empty list")
        bad = [
            ((i,), f"must be a finite number, got {_got(x)}", x)
            for i, x in enumerate(v)
            if _finite_number(x) is None
        ]
        if bad:
            raise _fail_at("scenario", bad)
        return [float(x) for x in v]
    if not isinstance(v, dict) or "distribution" not in v:
        raise _fail(f"must be {desc}, got {_got(v)}")
    dist = v["distribution"]
    if dist not in _DIST_KEYS:
        raise _fail_at(
            "scenario",
            [
                (
                    ("distribution",),
                    f"must be one of {', '.join(_DIST_KEYS)}, got {_got(dist)}",
                    dist,
                )
            ],
        )
    allowed = {"distribution", "n", *_DIST_KEYS[dist], "low", "high"}
    bad = [
        ((k,), f"unknown key; allowed: {', '.join(sorted(allowed))}", k)
        for k in v
        if k not in allowed
    ]
    n = v.get("n")
    if not (isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 4096):
        bad.append((("n",), f"must be an integer in [1, 4096], got {_got(n)}", n))
    for k in (*_DIST_KEYS[dist], "low", "high"):
        if k in v and _finite_number(v[k]) is None:
            bad.append(((k,), f"must be a finite number, got {_got(v[k])}", v[k]))
        elif k in _DIST_KEYS[dist] and k not in v:
            bad.append(((k,), f"missing: the {dist} distribution needs it", None))
    if bad:
        raise _fail_at("scenario", bad)
    out = {"distribution": dist, "n": n}
    out.update({k: float(x) for k, x in v.items() if k not in ("distribution", "n")})
    try:
        _distribution_points(out)
    except ValueError as e:
        raise _fail(str(e)) from None
    return out


def _distribution_points(spec: dict[str, Any]) -> list[float]:
    kw = {k: x for k, x in spec.items() if k not in ("distribution", "n")}
    return [float(x) for x in tuning.scenario_points(spec["distribution"], spec["n"], **kw)]


ScenarioValues = Annotated[
    list[float] | dict[str, Any],
    PlainValidator(_scenario_values),
    Allowed("a list of numbers or a distribution mapping"),
]


class TuneLossConfig(StrictModel):
    """The per-run loss (:class:`jaxslip.TrackingLoss`).

    Attributes:
        mse_weight: weight of the mean squared tracking error, 1/m^2.
        max_weight: weight of the smooth maximum of the radial error, 1/m.
        effort_weight: weight of the mean squared wheel torque, 1/(N m)^2.
        power: exponent of the power mean standing in for the maximum (> 1).
    """

    mse_weight: Finite(ge=0, unit="1/m^2") = 1.0
    max_weight: Finite(ge=0, unit="1/m") = 1.0
    effort_weight: Finite(ge=0, unit="1/(N m)^2") = 0.0
    power: Finite(gt=1) = 8.0

    def module(self) -> tuning.TrackingLoss:
        return tuning.TrackingLoss(**self.model_dump())


def _gain_list(v: Any) -> list[str]:
    desc = f"a non-empty list of distinct gains from {', '.join(_GAINS)}"
    if not isinstance(v, list) or not v:
        raise _fail(f"must be {desc}, got {_got(v)}")
    bad = [
        ((i,), f"unknown gain {_got(g)}; allowed: {', '.join(_GAINS)}", g)
        for i, g in enumerate(v)
        if g not in _GAINS
    ]
    bad += [((i,), f"{g!r} is listed twice", g) for i, g in enumerate(v) if g in v[:i]]
    if bad:
        raise _fail_at("gains", bad)
    return list(v)


def _per_axis(v: Any) -> bool | list[str]:
    if isinstance(v, bool):
        return v
    try:
        return _gain_list(v)
    except Exception:  # noqa: BLE001 - re-raised with this field's wording
        raise _fail(f"must be true, false or a list of gains ({', '.join(_GAINS)})") from None


class TuneSection(StrictModel):
    """What is tuned and how (:func:`jaxslip.tune_gains`).

    Attributes:
        gains: the controller gains tuned (``kp``, ``kv``; ``ki`` for ``pid``).
        per_axis: ``true`` or a list of gains: tune ``x``, ``y``, ``psi`` separately.
        optimizer: an optax optimiser by name (``adam``, ``adamw``, ``sgd``, ...).
        learning_rate: on the log of the gains (0.1: about 10% per step).
        schedule: ``constant``, ``cosine`` or ``exponential`` (to ``final_fraction``).
        final_fraction: last learning rate / first, for a decaying schedule.
        steps: gradient evaluations (each solves every scenario member).
        patience, ftol: stop when the best loss has not improved by a relative ``ftol``
            in ``patience`` evaluations (null: never).
        gtol: stop when the gradient norm (w.r.t. log gains) falls below it.
        loss: :class:`TuneLossConfig`.
        scenarios: ``{path: values}``: ``mu_peak`` / ``lambda_peak`` (of the plant's
            traction curve) or a dotted path into the closed loop (``plant.mass``); values
            a list or a distribution (stratified points). All of equal length.
        risk: ``mean``, ``cvar`` or ``max`` of the loss over the scenarios.
        cvar_alpha: the worst fraction averaged by ``cvar``.
    """

    gains: Annotated[list[str], PlainValidator(_gain_list), Allowed("a list of kp, kv, ki")] = (
        Field(default_factory=lambda: ["kp", "kv"])
    )
    per_axis: Annotated[
        bool | list[str], PlainValidator(_per_axis), Allowed("true, false or a list of gains")
    ] = False
    optimizer: Text() = "adam"
    learning_rate: Finite(gt=0) = 0.1
    schedule: Text(choices=tuning.SCHEDULES) = "constant"
    final_fraction: Finite(gt=0, le=1) = 0.1
    steps: Integer(ge=1, le=100_000) = 40
    patience: Integer(ge=1, le=100_000) | None = None
    ftol: Finite(ge=0) = 1e-3
    gtol: Finite(gt=0) = 1e-6
    loss: TuneLossConfig = Field(default_factory=TuneLossConfig)
    scenarios: dict[str, ScenarioValues] = Field(default_factory=dict)
    risk: Text(choices=tuning.RISKS) = "mean"
    cvar_alpha: Finite(gt=0, le=1) = 0.25

    @model_validator(mode="after")
    def _check(self) -> TuneSection:
        problems = []
        if isinstance(self.per_axis, list):
            for i, g in enumerate(self.per_axis):
                if g not in self.gains:
                    problems.append(
                        (("per_axis", i), f"{g!r} is not tuned (tune.gains: {self.gains})", g)
                    )
        lengths = {k: len(self.points(k)) for k in self.scenarios}
        problems += unequal_lengths(lengths, ("scenarios",), "scenario")
        if problems:
            raise _fail_at("tune", problems)
        return self

    def points(self, key: str) -> list[float]:
        v = self.scenarios[key]
        return _distribution_points(v) if isinstance(v, dict) else v


class GridAxis(StrictModel):
    """One gain's axis of the comparison grid.

    Attributes:
        low: the smallest gain (> 0).
        high: the largest gain (> low).
        n: the number of grid points.
        spacing: ``log`` (geometric, the default) or ``linear``.
    """

    low: Finite(gt=0)
    high: Finite(gt=0)
    n: Integer(ge=2, le=10_000)
    spacing: Text(choices=("log", "linear")) = "log"

    @model_validator(mode="after")
    def _ordered(self) -> GridAxis:
        if not self.high > self.low:
            raise _fail_at("axis", [(("high",), f"must be > low = {self.low:g}", self.high)])
        return self

    def values(self) -> np.ndarray:
        if self.spacing == "log":
            return np.geomspace(self.low, self.high, self.n)
        return np.linspace(self.low, self.high, self.n)


class GridSection(StrictModel):
    """Grid search over the tuned gains with the same loss (forward solves only).

    Attributes:
        axes: ``{gain: {low, high, n, spacing}}``, one per tuned gain (scalar gains only).
        chunk_size: gain points per compiled, vmapped batch.
    """

    axes: dict[str, GridAxis]
    chunk_size: Integer(ge=1, le=100_000) = 64


class _TuneSolverSection(KindSolverSection):
    """The solver, defaulting for this kind to Rodas5 at rtol 1e-8, atol 1e-10 with the
    ``forward`` adjoint (one tangent per gain; ``recursive_checkpoint`` for tens of
    gains): gradients within 1% of the true ones."""

    defaults: ClassVar[dict[str, Any]] = {
        "name": "Rodas5",
        "rtol": 1e-8,
        "atol": 1e-10,
        "adjoint": "forward",
    }


class TuneGainsConfig(ClosedLoopConfig):
    """Config of the ``tune_gains`` experiment kind."""

    plot_names: ClassVar[tuple[str, ...]] = ("loss", "gains", "paths", "grid")
    default_plots: ClassVar[tuple[str, ...]] = ("loss", "gains", "paths", "grid")

    experiment: Literal["tune_gains"]
    tune: TuneSection = Field(default_factory=TuneSection)
    grid: GridSection | None = None
    solver: _TuneSolverSection = Field(
        default_factory=lambda: _TuneSolverSection.model_validate({})
    )

    @model_validator(mode="after")
    def _check(self) -> TuneGainsConfig:
        problems = []
        if self.sweep is not None:
            problems.append(
                (("sweep",), "not used by tune_gains: give the members as tune.scenarios", None)
            )
        if "ki" in self.tune.gains and self.controller.law != "pid":
            problems.append(
                (("tune", "gains"), "ki is only a gain of controller law pid", self.tune.gains)
            )
        if self.grid is not None:
            axes = self.grid.axes
            for g in self.tune.gains:
                if g not in axes:
                    problems.append((("grid", "axes"), f"needs an axis for tuned gain {g!r}", None))
            for g in axes:
                if g not in self.tune.gains:
                    problems.append((("grid", "axes", g), f"{g!r} is not tuned (tune.gains)", None))
            if self.tune.per_axis:
                problems.append((("grid",), "a grid needs scalar gains (tune.per_axis)", None))
        if problems:
            raise _fail_at("config", problems)
        return self


# --------------------------------------------------------------------------------------
# The kind


@dataclasses.dataclass
class _Prepared:
    model: jaxslip.ClosedLoop
    problem: tuning.TuningProblem
    params: list[str]
    scenarios: dict[str, np.ndarray]
    y0: Any
    out: Path | None = None


def _history_row(k: int, rec: dict[str, Any], names: list[str]) -> dict[str, Any]:
    row: dict[str, Any] = {"evaluation": k + 1, "loss": rec["loss"], "grad_norm": rec["grad_norm"]}
    for n in names:
        v = np.atleast_1d(np.asarray(rec["gains"][n]))
        if v.size == 1:
            row[n] = float(v[0])
        else:
            row.update({f"{n}[{a}]": float(x) for a, x in zip(("x", "y", "psi"), v, strict=True)})
    row.update(num_failed=rec["num_failed"], skipped=int(rec["skipped"]))
    return row


@EXPERIMENTS.register("tune_gains")
class TuneGainsExperiment(Experiment):
    """Gradient tuning of the robot's controller gains (optax through diffrax solves)."""

    output_files: ClassVar[tuple[str, ...]] = (HISTORY_CSV,)

    name: ClassVar[str] = "tune_gains"
    Config: ClassVar = TuneGainsConfig
    sweepable: ClassVar[tuple[str, ...]] = ()
    plots: ClassVar[dict[str, str]] = {
        "loss": "robust loss per evaluation (the grid search's best as a line, if run)",
        "gains": "each tuned gain per evaluation",
        "paths": "paths of every scenario with the start gains and the tuned gains",
        "grid": "the grid search's loss over two gains with the optimiser's path (needs grid)",
    }

    def reserved_names(self, config: ExperimentConfig) -> set[str]:
        return {
            *super().reserved_names(config),
            "x",
            "y",
            "psi",
            "x_ref",
            "y_ref",
            "tracking_error",
            "radial_error",
            "gains",
            "scenario",
            *METRIC_DEFINITIONS,
        }

    def prepare(self, plan: Plan) -> _Prepared:
        cfg: TuneGainsConfig = plan.config  # type: ignore[assignment]
        model, _ = RobotBuilder.from_config(cfg, {})({})
        params = [f"controller.{g}" for g in cfg.tune.gains]
        per_axis = cfg.tune.per_axis
        if isinstance(per_axis, list):
            per_axis = [f"controller.{g}" for g in per_axis]
        scen = {
            _SCENARIO_ALIASES.get(k, k): np.asarray(cfg.tune.points(k)) for k in cfg.tune.scenarios
        }
        init = cfg.initial_state

        def y0(m):
            kw = {} if init.speed_fraction is None else {"speed_fraction": init.speed_fraction}
            return m.initial_state(init.start, offset=init.offset, t0=cfg.time.t0, **kw)

        try:
            problem = tuning.make_problem(
                model,
                params=params,
                per_axis=per_axis,
                scenarios=scen,
                risk=cfg.tune.risk,
                cvar_alpha=cfg.tune.cvar_alpha,
                loss=cfg.tune.loss.module(),
                t0=cfg.time.t0,
                t1=cfg.time.t1,
                n_save=cfg.time.n_save,
                y0=y0,
                config=cfg.solver.config,
            )
        except ValueError as e:
            msg = str(e)
            if "scenario" in msg:
                loc: tuple = ("tune", "scenarios")
            elif "adjoint" in msg:
                loc = ("solver", "adjoint")
            elif "unknown parameter path" in msg:
                loc = ("tune", "gains")
            else:
                loc = ("tune",)
            raise plan.error([Problem(loc, msg)]) from None
        return _Prepared(model, problem, params, scen, y0)

    def open_out_dir(self, plan: Plan, prepared: _Prepared, out: Path) -> None:
        prepared.out = out

    def run(self, plan: Plan, prepared: _Prepared, reporter: Any) -> RunResult:
        cfg: TuneGainsConfig = plan.config  # type: ignore[assignment]
        t = cfg.tune
        prob = prepared.problem
        M = prob.num_members
        hist_path = None if prepared.out is None else prepared.out / HISTORY_CSV
        writer_state: dict[str, Any] = {}

        def callback(k: int, rec: dict[str, Any]) -> None:
            row = _history_row(k, rec, prepared.params)
            if hist_path is not None:
                # Appended and flushed per evaluation: an interrupted run keeps its history.
                if "file" not in writer_state:
                    f = open(hist_path, "w", newline="", encoding="utf-8")  # noqa: SIM115
                    writer_state["file"] = f
                    writer_state["w"] = csv.DictWriter(f, fieldnames=list(row))
                    writer_state["w"].writeheader()
                writer_state["w"].writerow(row)
                writer_state["file"].flush()
                os.fsync(writer_state["file"].fileno())
            if k == 0 or (k + 1) % max(1, t.steps // 10) == 0:
                gains = ", ".join(f"{n}={v}" for n, v in row.items() if n.startswith("controller"))
                reporter.info(f"  evaluation {k + 1}: loss {rec['loss']:.6g}; {gains}")

        msg = (
            f"tuning {', '.join(prepared.params)} over {M} scenario member{'s' * (M != 1)} "
            f"({t.optimizer}, learning rate {t.learning_rate:g}, up to {t.steps} evaluations; "
            "the first compiles)"
        )
        try:
            with reporter.stage("tune", msg):
                res = tuning.tune_gains(
                    prepared.model,
                    params=prepared.params,
                    per_axis=[n for n in prob.names if prob.shapes[prob.names.index(n)] == (3,)],
                    scenarios=prepared.scenarios,
                    risk=t.risk,
                    cvar_alpha=t.cvar_alpha,
                    loss=t.loss.module(),
                    optimizer=t.optimizer,
                    learning_rate=t.learning_rate,
                    schedule=t.schedule,
                    final_fraction=t.final_fraction,
                    steps=t.steps,
                    gtol=t.gtol,
                    patience=t.patience,
                    ftol=t.ftol,
                    t0=cfg.time.t0,
                    t1=cfg.time.t1,
                    n_save=cfg.time.n_save,
                    y0=prepared.y0,
                    config=cfg.solver.config,
                    callback=callback,
                )
        finally:
            if "file" in writer_state:
                writer_state["file"].close()
        reporter.info(res.summary())

        grid = None
        if cfg.grid is not None:
            axes = {f"controller.{g}": cfg.grid.axes[g].values() for g in t.gains}
            n = math.prod(len(v) for v in axes.values())
            with reporter.stage(
                "grid", f"grid search: {n} gain points x {M} members = {n * M} solves"
            ):
                grid = tuning.grid_search(prob, axes, tuned=res, chunk_size=cfg.grid.chunk_size)
            reporter.info(grid.summary())

        with reporter.stage("simulate", f"solving {2 * M} before/after runs"):
            compared = tuning.compare_runs(prob, res)
        runs = tuning.run_table(compared)
        failed_runs = [u for u in runs if u["status"] != "successful"]
        ok_all = res.success and not failed_runs
        why = [] if res.success else [f"tuning {res.status}: {res.message}"]
        why += [
            f"{u['gains']} run of scenario {u['scenario']} failed: {u['status']}"
            for u in failed_runs
        ]
        status = MemberStatus(
            ok=ok_all,
            result="successful"
            if ok_all
            else (f"tuning_{res.status}" if not res.success else "run_failed"),
            message="; ".join(why),
        )
        tuned_runs = [u for u in runs if u["gains"] == "tuned" and u["loss"] is not None]
        metrics = {
            "loss": res.loss,
            "initial_loss": res.initial_loss,
            **{
                k: float(np.mean([u[k] for u in tuned_runs])) if tuned_runs else None
                for k in METRIC_DEFINITIONS
                if k != "loss"
            },
        }
        ds = compared.drop_vars(["status", *tuning.RUN_METRICS])
        ds.attrs.update(name=cfg.name, experiment=self.name)
        history_file = HISTORY_CSV if hist_path is not None else None
        extra = {"tuning": {**res.to_dict(), "history_file": history_file, "runs": runs}}
        if grid is not None:
            extra["grid"] = grid.to_dict()
        return RunResult(
            dataset=ds,
            members=[status],
            metrics=[metrics],
            metric_definitions={
                "initial_loss": "the robust loss (tune.risk over the scenarios) at the start gains",
                **{
                    k: (
                        "the robust loss at the tuned gains"
                        if k == "loss"
                        else f"mean over the scenarios, tuned gains: {v}"
                    )
                    for k, v in METRIC_DEFINITIONS.items()
                },
            },
            extra=extra,
            context={"result": res, "grid": grid},
        )

    # ---------------------------------------------------------------- plots

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        """Each figure is :mod:`jaxslip.plot.tuning`'s, titled and saved."""
        from matplotlib.figure import Figure

        from jaxslip.plot import tuning as draw

        res: tuning.TuneResult = result.context["result"]
        grid: tuning.GridSearch | None = result.context["grid"]
        title = f"{plan.config.name}: {name}"
        losses = None if grid is None else grid.losses
        if name == "loss":
            fig = draw.loss(res, grid_losses=losses, risk=plan.config.tune.risk, title=title)
        elif name == "gains":
            fig = draw.gains(res, title=title)
        elif name == "paths":
            fig = draw.compared_paths(result.dataset, title=title)
        elif grid is not None and len(grid.names) == 2:
            fig = draw.grid(res, grid.axes, losses, title=title)
        else:
            fig = Figure(figsize=(6.0, 5.0))
            ax = fig.subplots()
            ax.text(0.5, 0.5, "no two-gain grid search in this run (grid section)",
                    ha="center", va="center")  # fmt: skip
            ax.set_axis_off()
            fig.suptitle(title)
        fig.savefig(path, dpi=dpi)  # the format from the suffix (output.format)
