"""Experiment kinds that fit parameters to data: ``fit_curve``, ``fit_dynamics``, ``fit_tir``.

``fit_curve`` (:func:`jaxslip.fit_curve`): a traction curve fitted to slip samples::

    data:                       # CSV; file relative to the config (--data replaces it)
      file: data/samples.csv
      slip_column: slip         # dimensionless
      mu_column: null           # null: 'mu' if the file has it, else 'force' and 'load'
      force_column: null        # N (then mu = force / load)
      load_column: null         # N, > 0
    curve: {model: magic_formula, B: 10.0, C: 1.65, D: 0.9, E: 0.0}  # start values
    params: [B, C, D, E]        # null: every float field of the curve
    bounds: {C: [0.5, 3.0], E: [null, 1.0]}   # [lo, hi], null for none; open bounds
    method: levenberg_marquardt # gauss_newton, dogleg, or an optax name (adam, ...)
    sigma: null                 # known noise sd of mu; null: estimated from the residuals

``fit_dynamics`` (:func:`jaxslip.fit_dynamics`): model parameters fitted through the ODE
solve to a measured run of a single wheel or of the three-omni-wheel robot in open loop.
``model.vehicle`` picks the vehicle: ``single_wheel`` (the default; the keys of the
``single_wheel`` kind's model) or ``omni_robot`` (``jaxslip.OmniRobot``; the keys of the
``robot`` kind's model). Input signals (the wheel's ``torque``, the robot's
``torques.0..2``, N m) may be data columns, turned into ``jaxslip.Sampled`` signals; the
run's time span is the data's time column::

    model:                      # the start model
      vehicle: omni_robot       # single_wheel (default) | omni_robot
      wheel_angles: false
      traction: {model: smooth_piecewise_linear, mu_peak: 0.45, lambda_peak: 0.225}
    initial_state: {}           # {state: value} (others 0, i.e. rest), or from_data: the
                                # measured states at the first sample, the others as given
    data:
      file: data/robot_run.csv
      time_column: t            # s, strictly increasing
      channels: {V1: V1, thetadot1: thetadot1}   # channel: column; null -> every other column
      sigma_columns: {V1: sigma_V1}              # per-sample noise sd columns (optional)
      inputs: {torques: [tau1, tau2, tau3]}      # target: column; a list: torques.0, .1, .2
                                                 # (single wheel: {torque: tau}, N m)
      input_interpolation: linear                # linear | cubic
    params: [curve.mu_peak, curve.lambda_peak]   # dotted paths into the library model
    bounds: {}
    sigma: null                 # a number, or {channel: number}
    method: single              # single | multiple (shooting)
    n_segments: 8               # multiple shooting
    solver: {name: Rodas4, rtol: 1e-8, atol: 1e-10, adjoint: forward}

``fit_tir`` (:func:`jaxslip.identification.tire_fit.fit_tir`): jaxslip's curves fitted to ``.tir``
files' Magic Formula ``Fx0`` (braking, mirrored) at several loads::

    tir_files: [335_65R22_5_G275MSA_40psi, my_tire.tir]   # built-in names or paths
    loads: [0.5, 1.0, 1.5]      # fractions of FNOMIN, clipped to [FZMIN, FZMAX]
    curves: [piecewise_linear, smooth_piecewise_linear, bi_parametric, burckhardt,
             magic_formula]

``fit_curve`` and ``fit_tir`` simulate nothing, so they take no ``time`` or ``solver``
section; ``fit_dynamics`` takes ``solver`` (the ODE solve; default Rodas4 at rtol 1e-8,
atol 1e-10 with the forward adjoint, for accurate sensitivities). A sweep of
``fit_curve`` / ``fit_dynamics`` runs one fit per member (e.g. over start values); the data
cannot be swept.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import (
    Field,
    PlainValidator,
    PrivateAttr,
    SerializeAsAny,
    ValidationInfo,
    create_model,
    field_validator,
    model_serializer,
    model_validator,
)

import jaxslip
from jaxslip.cli.config import (
    Allowed,
    ExperimentConfig,
    Finite,
    Flag,
    Integer,
    ModuleSpec,
    Plan,
    RegistryRef,
    SolverSection,
    StrictModel,
    SweepConfig,
    Text,
    TimeConfig,
    _fail,
    _fail_at,
    _finite_number,
    _got,
    registry_field,
)
from jaxslip.cli.data import DataFile
from jaxslip.cli.errors import Loc, Problem
from jaxslip.cli.experiments.base import EXPERIMENTS, Experiment, MemberStatus, RunResult
from jaxslip.cli.experiments.robot import RobotModelConfig
from jaxslip.cli.experiments.single_wheel import VEHICLE, SingleWheelModelConfig
from jaxslip.cli.output import atomic_write_text
from jaxslip.identification import tire_fit as tirfit
from jaxslip.io import runs as runs_io
from jaxslip.io.limits import FileReadError, check_regular
from jaxslip.io.tables import CsvText, DataFileError, Table, sha256_of

__all__ = [
    "FitCurveConfig",
    "FitCurveData",
    "FitCurveExperiment",
    "FitDynamicsConfig",
    "FitDynamicsData",
    "FitDynamicsExperiment",
    "FitInitialState",
    "FitRobotModelConfig",
    "FitWheelModelConfig",
    "FitTirConfig",
    "FitTirExperiment",
]

_Wheel = jaxslip.VEHICLE_MODELS[VEHICLE]


# --------------------------------------------------------------------------------------
# Field types


def _bounds(v: Any) -> dict[str, list[float | None]]:
    desc = "a mapping from parameter names to [lo, hi] (either may be null)"
    if not isinstance(v, Mapping):
        raise _fail(f"must be {desc}, got {_got(v)}")
    out: dict[str, list[float | None]] = {}
    bad = []
    for k, b in v.items():
        if not isinstance(k, str) or not k:
            bad.append(((str(k),), "a parameter name must be a non-empty string", k))
            continue
        if not isinstance(b, list) or len(b) != 2:
            bad.append(((k,), f"must be [lo, hi] (either may be null), got {_got(b)}", b))
            continue
        ok = True
        for j, x in enumerate(b):
            if x is not None and _finite_number(x) is None:
                bad.append(((k, j), f"must be a finite number or null, got {_got(x)}", x))
                ok = False
        if ok and b[0] is not None and b[1] is not None and not float(b[0]) < float(b[1]):
            bad.append(((k,), f"needs lo < hi, got [{b[0]:g}, {b[1]:g}]", b))
        out[k] = [None if x is None else float(x) for x in b]
    if bad:
        raise _fail_at("bounds", bad)
    return out


Bounds = Annotated[
    dict[str, list[float | None]],
    PlainValidator(_bounds),
    Allowed("a mapping from parameter names to [lo, hi] (either may be null)"),
]


def _names(v: Any) -> list[str]:
    desc = "a non-empty list of names"
    if not isinstance(v, list) or not v:
        raise _fail(f"must be {desc}, got {_got(v)}")
    bad = [
        ((i,), f"must be a non-empty string, got {_got(x)}", x)
        for i, x in enumerate(v)
        if not isinstance(x, str) or not x
    ]
    for i, x in enumerate(v):
        if isinstance(x, str) and x in v[:i]:
            bad.append(((i,), f"{x!r} is listed more than once", x))
    if bad:
        raise _fail_at("names", bad)
    return list(v)


Names = Annotated[list[str], PlainValidator(_names), Allowed("a non-empty list of names")]


def _name_map(v: Any) -> dict[str, str]:
    desc = "a mapping from names to column names"
    if not isinstance(v, Mapping):
        raise _fail(f"must be {desc}, got {_got(v)}")
    bad = [
        ((str(k),), f"must be a column name (a string), got {_got(c)}", c)
        for k, c in v.items()
        if not isinstance(k, str) or not isinstance(c, str) or not c
    ]
    if bad:
        raise _fail_at("columns", bad)
    return dict(v)


NameMap = Annotated[dict[str, str], PlainValidator(_name_map), Allowed("a mapping to column names")]


def _solver_names() -> list[str]:
    return list(jaxslip.identification.curves.LEAST_SQUARES_SOLVERS)


def _check_method(v: Any) -> str:
    """A least-squares solver name, or an optax optimiser taking a learning rate."""
    import optax

    allowed = ", ".join(_solver_names())
    msg = f"must be one of {allowed}, or an optax optimiser name (adam, sgd, ...)"
    if not isinstance(v, str):
        raise _fail(f"{msg}, got {_got(v)}")
    if v in jaxslip.identification.curves.LEAST_SQUARES_SOLVERS:
        return v
    factory = getattr(optax, v, None) if not v.startswith("_") else None
    if callable(factory):
        try:
            if isinstance(factory(0.05), optax.GradientTransformation):
                return v
        except TypeError:
            pass
    raise _fail(f"unknown method {v!r}; {msg}")


Method = Annotated[
    str,
    PlainValidator(_check_method),
    Allowed("levenberg_marquardt, gauss_newton, dogleg or an optax optimiser name"),
]


def _sigma(v: Any) -> float | dict[str, float] | None:
    desc = "null, a number > 0, or a mapping from channels to numbers > 0"
    if v is None:
        return None
    if isinstance(v, Mapping):
        bad = [
            ((str(k),), f"must be a finite number > 0, got {_got(x)}", x)
            for k, x in v.items()
            if _finite_number(x, gt=0) is None
        ]
        if bad:
            raise _fail_at("sigma", bad)
        return {str(k): float(x) for k, x in v.items()}
    x = _finite_number(v, gt=0)
    if x is None:
        raise _fail(f"must be {desc}, got {_got(v)}")
    return x


Sigma = Annotated[
    float | dict[str, float] | None,
    PlainValidator(_sigma),
    Allowed("null, a number > 0, or a mapping from channels to numbers > 0"),
]


def _positive_list(v: Any) -> list[float]:
    desc = "a non-empty list of numbers > 0"
    if not isinstance(v, list) or not v:
        raise _fail(f"must be {desc}, got {_got(v)}")
    bad = [
        ((i,), f"must be a finite number > 0, got {_got(x)}", x)
        for i, x in enumerate(v)
        if _finite_number(x, gt=0) is None
    ]
    if bad:
        raise _fail_at("list", bad)
    return [float(x) for x in v]


PositiveList = Annotated[list[float], PlainValidator(_positive_list), Allowed("numbers > 0")]


# --------------------------------------------------------------------------------------
# Common config pieces


def _placeholder_time() -> TimeConfig:
    # ExperimentConfig (and the runner's summary) expect a time section; kinds that
    # simulate nothing get this one, never written to the resolved config.
    return TimeConfig.model_construct(t0=0.0, t1=1.0, n_save=2)


class _FitConfig(ExperimentConfig):
    """Base of the fitting kinds' configs: no time section (the data give the time)."""

    time: TimeConfig = Field(default_factory=_placeholder_time, exclude=True)


def _summary_solver(cfg: Any, keys: Sequence[str]) -> dict[str, Any]:
    return {k: getattr(cfg, k) for k in keys}


def _coord_values(values: list[Any]) -> np.ndarray:
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=np.float64)
    return np.asarray([str(v) for v in values])


def _sweep_coords(plan: Plan) -> dict[str, Any]:
    coords: dict[str, Any] = {}
    for path in plan.sweep_paths:
        values = [m.values[path] for m in plan.members]
        coords[plan.coord_names[path]] = ("member", _coord_values(values), {"config_path": path})
    return coords


def _correlations(names: Sequence[str], corr: np.ndarray) -> dict[str, dict[str, float | None]]:
    out: dict[str, dict[str, float | None]] = {}
    for i, a in enumerate(names):
        out[a] = {}
        for j, b in enumerate(names):
            x = float(corr[i, j])
            out[a][b] = x if math.isfinite(x) else None
    return out


def _rel(se: float, value: float) -> float | None:
    if value == 0 or not math.isfinite(se):
        return None
    return abs(se / value)


def _figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _title(plan: Plan, what: str) -> str:
    desc = plan.config.description.strip().splitlines()
    second = f"\n{desc[0]}" if desc and len(desc[0]) <= 100 else ""
    return f"{plan.config.name}: {what}{second}"


def _label(plan: Plan, k: int) -> str:
    """Legend label of member ``k``: its swept values, or "" without a sweep."""
    return plan.label(plan.members[k]) + ": " if plan.sweep_paths else ""


def _status_of(success: bool, status: str, message: str = "") -> MemberStatus:
    return MemberStatus(ok=success, result=status, message="" if success else message or status)


# ======================================================================================
# fit_curve


class FitCurveData(DataFile):
    """The samples of ``fit_curve``: slip and mu, or slip, force and load (see the module
    docstring).

    Attributes:
        file, sha256: see :class:`~jaxslip.cli.data.DataFile`.
        slip_column: the slip column, dimensionless.
        mu_column: the adhesion-coefficient column, dimensionless; null (with
            ``force_column`` and ``load_column`` null too): ``mu`` if the file has it.
        force_column, load_column: force and normal load columns, N (``mu = force / load``;
            loads > 0); null (with ``mu_column`` null): ``force`` and ``load`` if the file
            has both and no ``mu``.
    """

    slip_column: Text() = "slip"
    mu_column: Text(optional=True) = None
    force_column: Text(optional=True) = None
    load_column: Text(optional=True) = None

    def read(self, text: CsvText) -> Table:
        header = set(text.header)
        force_given = self.force_column is not None or self.load_column is not None
        if self.mu_column is not None and force_given:
            key = "force_column" if self.force_column is not None else "load_column"
            raise DataFileError(
                "give either mu_column or force_column and load_column, not both",
                path=text.path,
                key=key,
            )
        if self.mu_column is None and not force_given:
            if "mu" in header:
                self.mu_column = "mu"
            elif {"force", "load"} <= header:
                self.force_column, self.load_column = "force", "load"
            else:
                raise DataFileError(
                    f"{text.path}: no column 'mu' (nor 'force' and 'load'); "
                    f"{text.columns_text()}; name them with data.mu_column, or "
                    "data.force_column and data.load_column",
                    path=text.path,
                )
        elif force_given:
            for key in ("force_column", "load_column"):
                if getattr(self, key) is None:
                    other = "load_column" if key == "force_column" else "force_column"
                    raise DataFileError(
                        f"required with {other} (mu = force / load)", path=text.path, key=key
                    )
        keys = {self.slip_column: "slip_column"}
        if self.mu_column is not None:
            keys[self.mu_column] = "mu_column"
            cols = [self.slip_column, self.mu_column]
        else:
            keys.update({self.force_column: "force_column", self.load_column: "load_column"})
            cols = [self.slip_column, self.force_column, self.load_column]
        table = text.numeric(cols, min_rows=self.min_rows, keys=keys)
        if self.load_column is not None:
            table.check_positive(self.load_column, "the load", " N")
        return table

    def samples(self) -> dict[str, np.ndarray]:
        """``{"slip", "mu"}`` or ``{"slip", "force", "load"}`` arrays."""
        t = self.table
        out = {"slip": t[self.slip_column]}
        if self.mu_column is not None:
            out["mu"] = t[self.mu_column]
        else:
            out.update(force=t[self.force_column], load=t[self.load_column])
        return out


class FitCurveConfig(_FitConfig):
    """Config of the ``fit_curve`` experiment kind (see the module docstring).

    Attributes:
        data: :class:`FitCurveData`.
        curve: the curve and its start values, ``{model: NAME, PARAM: VALUE, ...}`` from
            ``jaxslip.TRACTION_CURVES``.
        params: the fields to fit; null: every float field (the resolved config lists them).
        bounds: ``{param: [lo, hi]}``, null for no bound; open bounds (the start must lie
            strictly inside).
        method: ``levenberg_marquardt`` (default), ``gauss_newton``, ``dogleg``, or the name
            of an optax optimiser (``adam``, ``sgd``, ...; with ``learning_rate``).
        sigma: known noise standard deviation of mu (dimensionless); null: the noise
            variance is estimated from the residuals.
        max_steps: solver step budget per solve; null: 256 (least squares), 20000 (optax).
        rtol, atol: termination tolerances; null: 1e-8 / 1e-10.
        learning_rate: of an optax optimiser.
    """

    unused_keys: ClassVar = {
        "time": "it fits samples, it simulates no run",
        "solver": "it solves no ODE (the optimiser is `method`)",
    }
    plot_names: ClassVar[tuple[str, ...]] = ("fit",)
    default_plots: ClassVar[tuple[str, ...]] = ("fit",)

    experiment: Literal["fit_curve"]
    solver: SolverSection = Field(default_factory=SolverSection, exclude=True)
    data: FitCurveData
    curve: registry_field(jaxslip.TRACTION_CURVES, "model") = Field(
        description="the curve and its start values: {model: NAME, PARAM: VALUE, ...}"
    )
    params: Names | None = Field(None, description="fields to fit; null: every float field")
    bounds: Bounds = Field(default_factory=dict, description="{param: [lo, hi]}")
    method: Method = Field("levenberg_marquardt", description="the optimiser")
    sigma: Finite(gt=0, optional=True) = Field(None, description="noise sd of mu; null: estimated")
    max_steps: Integer(ge=1, le=10_000_000) | None = Field(None, description="step budget")
    rtol: Finite(gt=0, optional=True) = None
    atol: Finite(gt=0, optional=True) = None
    learning_rate: Finite(gt=0) = Field(0.05, description="of an optax optimiser")

    @model_validator(mode="after")
    def _check_fit(self) -> FitCurveConfig:
        curve = self.curve.module
        cname = type(curve).__name__
        fittable = jaxslip.identification.curves.fittable_parameters(curve)
        problems = []
        names = list(self.params) if self.params is not None else list(fittable)
        for i, n in enumerate(names):
            if n not in fittable:
                loc = ("params", i) if self.params is not None else ("params",)
                problems.append(
                    (loc, f"unknown parameter {n!r} of {cname}; fittable: {', '.join(fittable)}", n)
                )
            elif np.shape(getattr(curve, n)) != ():
                problems.append(
                    (("params", i), f"{cname}.{n} is not a scalar; only scalars are fitted", n)
                )
        for k, (lo, hi) in self.bounds.items():
            if k not in names:
                problems.append(
                    (("bounds", k), f"{k!r} is not fitted; fitted: {', '.join(names)}", None)
                )
                continue
            if k not in fittable:
                continue
            x = float(np.asarray(getattr(curve, k)))
            if (lo is not None and not x > lo) or (hi is not None and not x < hi):
                problems.append(
                    (
                        ("bounds", k),
                        f"the start value curve.{k} = {x:g} must lie "
                        f"strictly inside the bounds [{lo}, {hi}]",
                        None,
                    )
                )
        n = self.data.table.n_rows
        if not problems and n < len(names):
            problems.append(
                (("params",), f"{n} samples cannot determine {len(names)} parameters", None)
            )
        if problems:
            raise _fail_at("fit_curve", problems)
        self.params = names
        return self


@dataclasses.dataclass
class _CurvePrepared:
    samples: dict[str, np.ndarray]


_CURVE_METRICS = {
    "rmse": "root mean square of curve(slip) - mu over the samples (dimensionless)",
    "max_abs_error": "max |curve(slip) - mu| over the samples (dimensionless)",
    "cost": "0.5 * sum(w r^2) at the optimum",
    "initial_cost": "0.5 * sum(w r^2) at the start values",
    "condition_number": "condition number of the magnitude-scaled Fisher information",
    "num_steps": "optimiser steps (summed over the re-solves after pinning at bounds)",
    "peak_slip": "slip at the fitted curve's peak, curve.peak()[0] (dimensionless)",
    "peak_mu": "mu at the fitted curve's peak (dimensionless)",
}


@EXPERIMENTS.register("fit_curve")
class FitCurveExperiment(Experiment):
    """A traction curve fitted to slip samples by least squares (jaxslip.fit_curve)."""

    name: ClassVar[str] = "fit_curve"
    Config: ClassVar = FitCurveConfig
    sweepable: ClassVar[tuple[str, ...]] = ("curve", "params", "bounds", "method", "sigma")
    plots: ClassVar[dict[str, str]] = {
        "fit": "the samples with the fitted curve(s), and the residuals against slip",
    }

    def reserved_names(self, config: Any) -> set[str]:
        return {
            *super().reserved_names(config),
            "sample",
            "param",
            "slip",
            "mu",
            "force",
            "load",
            "mu_fit",
            "residual",
            "value",
            "standard_error",
            "rmse",
        }

    def prepare(self, plan: Plan) -> _CurvePrepared:
        return _CurvePrepared(plan.config.data.samples())

    def run(self, plan: Plan, prepared: _CurvePrepared, reporter: Any) -> RunResult:
        import xarray as xr

        s = prepared.samples
        n = len(plan.members)
        fits: list[Any] = []
        errors: list[str | None] = []
        with reporter.stage("fit", f"fitting {n} member{'s' * (n != 1)} (the first compiles)"):
            for member in reporter.progress(plan.members, "fitting"):
                cfg = member.config
                kwargs = {"mu": s["mu"]} if "mu" in s else {"force": s["force"], "load": s["load"]}
                try:
                    fit = jaxslip.fit_curve(
                        cfg.curve.module,
                        s["slip"],
                        params=cfg.params,
                        bounds={k: tuple(b) for k, b in cfg.bounds.items()},
                        sigma=cfg.sigma,
                        solver=cfg.method,
                        max_steps=cfg.max_steps,
                        rtol=cfg.rtol,
                        atol=cfg.atol,
                        learning_rate=cfg.learning_rate,
                        warn=False,  # the findings are in the summary
                        **kwargs,
                    )
                except ValueError as e:
                    fit, err = None, str(e)
                else:
                    err = None
                fits.append(fit)
                errors.append(err)

        mu = s["mu"] if "mu" in s else s["force"] / s["load"]
        all_params = list(dict.fromkeys(p for m in plan.members for p in m.config.params))
        ns = mu.shape[0]
        mu_fit = np.full((n, ns), np.nan)
        value = np.full((n, len(all_params)), np.nan)
        se = np.full((n, len(all_params)), np.nan)
        statuses, metrics, extra = [], [], []
        defs = dict(_CURVE_METRICS)
        for k, (member, fit, err) in enumerate(zip(plan.members, fits, errors, strict=True)):
            cfg = member.config
            if fit is None:
                statuses.append(MemberStatus(ok=False, result="error", message=err or ""))
                metrics.append(dict.fromkeys(defs))
                extra.append({"fit": {"error": err}})
                continue
            statuses.append(_status_of(fit.success, fit.status, fit.message))
            mu_fit[k] = mu + fit.residuals
            with jaxslip.float64_mode():
                peak_s, peak_m = (float(x) for x in fit.curve.peak())
            m: dict[str, float | None] = {
                "rmse": fit.rmse,
                "max_abs_error": float(np.max(np.abs(fit.residuals))),
                "cost": fit.cost,
                "initial_cost": fit.initial_cost,
                "condition_number": fit.condition_number,
                "num_steps": float(fit.num_steps),
                "peak_slip": peak_s,
                "peak_mu": peak_m,
            }
            for p in fit.param_names:
                j = all_params.index(p)
                value[k, j], se[k, j] = fit.values[p], fit.standard_errors[p]
                m[p] = fit.values[p]
                m[f"{p}_se"] = fit.standard_errors[p]
                defs[p] = f"fitted {p}"
                defs[f"{p}_se"] = f"standard error of {p} (Gauss-Newton)"
            metrics.append(m)
            curve_name = jaxslip.TRACTION_CURVES.name_of(fit.curve)
            extra.append(
                {
                    "fit": {
                        "status": fit.status,
                        "message": fit.message,
                        "values": fit.values,
                        "standard_errors": fit.standard_errors,
                        "relative_standard_errors": {
                            p: _rel(fit.standard_errors[p], fit.values[p]) for p in fit.param_names
                        },
                        "correlation": _correlations(fit.param_names, fit.correlation),
                        "condition_number": fit.condition_number,
                        "identifiable": fit.identifiable,
                        "identifiability_warnings": list(fit.identifiability_issues),
                        "at_bound": fit.at_bound,
                        "notes": list(fit.notes),
                        "start": {
                            p: float(np.asarray(getattr(cfg.curve.module, p)))
                            for p in fit.param_names
                        },
                        "bounds": {p: list(b) for p, b in fit.bounds.items()},
                        "num_samples": fit.num_samples,
                        "dof": fit.dof,
                        "sigma2": fit.sigma2,
                        "rmse": fit.rmse,
                    },
                    # The fitted curve as a config section, ready to paste into another config.
                    "fitted_curve": {
                        "model": curve_name,
                        **{
                            f.name: _plain(getattr(fit.curve, f.name))
                            for f in dataclasses.fields(fit.curve)
                            if f.init and not f.name.startswith("_")
                        },
                    },
                }
            )
        data_vars: dict[str, Any] = {
            "slip": (("sample",), s["slip"], {"units": "1"}),
            "mu": (("sample",), mu, {"units": "1", "long_name": "measured mu"}),
            "mu_fit": (("member", "sample"), mu_fit, {"units": "1"}),
            "residual": (("member", "sample"), mu_fit - mu[None], {"units": "1"}),
            "value": (("member", "param"), value, {"long_name": "fitted value (NaN: not fitted)"}),
            "standard_error": (("member", "param"), se, {}),
            "status": (
                ("member",),
                np.asarray([0 if st.ok else 1 for st in statuses], np.int16),
                {"long_name": "0 = the fit succeeded"},
            ),
        }
        if "force" in s:
            data_vars["force"] = (("sample",), s["force"], {"units": "N"})
            data_vars["load"] = (("sample",), s["load"], {"units": "N"})
        coords = {
            "member": ("member", np.arange(n)),
            "sample": ("sample", np.arange(ns)),
            "param": ("param", np.asarray(all_params)),
            **_sweep_coords(plan),
        }
        ds = xr.Dataset(data_vars, coords=coords)
        ds.attrs.update(name=plan.config.name, experiment=self.name)
        cfg = plan.config
        return RunResult(
            dataset=ds,
            members=statuses,
            metrics=metrics,
            metric_definitions=defs,
            extra={
                "member_extra": extra,
                "data": cfg.data.describe(),
                "time": None,
                "solver": _summary_solver(
                    cfg, ("method", "max_steps", "rtol", "atol", "learning_rate")
                ),
            },
            context={"fits": fits, "mu": mu},
        )

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        if name != "fit":  # pragma: no cover - names are validated in the config
            raise ValueError(f"unknown plot {name!r}")
        from jaxslip.plot import curves

        ds = result.dataset
        fits = result.context["fits"]
        n = len(plan.members)
        starts = [m.config.curve.module if k == 0 or n <= 3 else None
                  for k, m in enumerate(plan.members)]  # fmt: skip
        fig = curves.fit(
            fits,
            ds["slip"].values,
            ds["mu"].values,
            labels=[_label(plan, k).removesuffix(": ") or "" for k in range(n)] if n > 1 else None,
            starts=starts,
            title=_title(plan, "data, start (dashed), fit (solid), peak (dot)"),
        )
        fig.savefig(path, format="png", dpi=dpi)


def _plain(v: Any) -> Any:
    if hasattr(v, "dtype") and hasattr(v, "shape"):
        a = np.asarray(v)
        return float(a) if a.ndim == 0 else a.tolist()
    return v


# ======================================================================================
# fit_dynamics

_ROBOT = "omni_robot"
_INTERPOLATIONS = ("linear", "cubic")


def _optional_registry_field(registry: jaxslip.Registry, key: str) -> Any:
    """A :func:`registry_field` that may be left out (``None``)."""
    ref = RegistryRef(registry, key)

    def check(v: Any, info: ValidationInfo) -> ModuleSpec | None:
        return None if v is None else ref.validate(v, info)

    desc = f"null or a mapping with {key!r}: one of {', '.join(registry.names())}"
    return Annotated[
        SerializeAsAny[ModuleSpec] | None,
        PlainValidator(check, json_schema_input_type=dict | None),
        ref,
        Allowed(desc),
    ]


class _VehicleFirst(ModuleSpec):
    """Base of the ``model`` specs of ``fit_dynamics``: ``vehicle`` picks the spec, so it is
    no argument of the library class, and it comes first in the resolved config."""

    @classmethod
    def library_fields(cls) -> Sequence[str]:
        return [k for k in super().library_fields() if k != "vehicle"]

    @model_serializer(mode="wrap")
    def _vehicle_first(self, handler: Any) -> dict[str, Any]:
        out = handler(self)
        return {"vehicle": out.pop("vehicle"), **out}


class FitWheelModelConfig(_VehicleFirst, SingleWheelModelConfig):
    """``model`` of ``fit_dynamics`` for the single wheel (``vehicle: single_wheel``, the
    default): the keys of the ``single_wheel`` kind, where ``torque`` (N m) may instead be a
    data column (``data.inputs: {torque: COLUMN}``).
    """

    vehicle: Text(choices=(VEHICLE,)) = Field(VEHICLE, description="the vehicle model")
    torque: _optional_registry_field(jaxslip.SIGNALS, "signal") = Field(
        None, description="axle torque, N m: {signal: NAME, ...}; null: from data.inputs.torque"
    )


class FitRobotModelConfig(_VehicleFirst, RobotModelConfig):
    """``model`` of ``fit_dynamics`` for the open-loop robot (``vehicle: omni_robot``): the
    keys of the ``robot`` kind's model (:class:`~jaxslip.cli.experiments.robot.
    RobotModelConfig`), building ``jaxslip.OmniRobot``. Its wheel torques (N m) come from
    data columns, ``data.inputs: {torques: [COL1, COL2, COL3]}``; torques not given are 0.
    Only the slipping plant is fitted (the ideal one has no traction to identify).
    """

    vehicle: Text(choices=(_ROBOT,)) = Field(_ROBOT, description="the vehicle model")
    plant: Text(choices=("slip",)) = Field(
        "slip", description="slip (OmniRobot), the only plant fit_dynamics fits"
    )


_MODEL_SPECS: dict[str, type[ModuleSpec]] = {
    VEHICLE: FitWheelModelConfig,
    _ROBOT: FitRobotModelConfig,
}


class _VehicleRef(RegistryRef):
    """The ``model`` section of ``fit_dynamics``: the spec its ``vehicle`` key names
    (default ``single_wheel``), found the same way for validation, for the keys listed in
    error messages and for sweep paths."""

    def spec_for(self, value: Any) -> type[ModuleSpec] | None:
        if not isinstance(value, Mapping):
            return None
        name = value.get(self.key, VEHICLE)
        return _MODEL_SPECS.get(name) if isinstance(name, str) else None

    def validate(self, value: Any, info: ValidationInfo) -> ModuleSpec:
        if isinstance(value, ModuleSpec):
            return value
        allowed = ", ".join(_MODEL_SPECS)
        if not isinstance(value, Mapping):
            raise _fail(f"must be a mapping (vehicle: {allowed}, and its keys), got {_got(value)}")
        spec = self.spec_for(value)
        if spec is None:
            name = value.get(self.key)
            raise _fail_at(
                "model",
                [((self.key,), f"unknown vehicle {_got(name)}; allowed: {allowed}", name)],
            )
        return spec.model_validate(value, context=info.context)


_vehicle_ref = _VehicleRef(jaxslip.VEHICLE_MODELS, "vehicle")
FitModel = Annotated[
    SerializeAsAny[ModuleSpec],
    PlainValidator(_vehicle_ref.validate, json_schema_input_type=dict),
    _vehicle_ref,
    Allowed("a mapping: vehicle (single_wheel, the default, or omni_robot) and its keys"),
]


def _state_units() -> dict[str, str]:
    """State name -> unit of every vehicle ``fit_dynamics`` fits (the names are distinct)."""
    out = dict(zip(_Wheel.state_names, _Wheel.state_units, strict=True))
    robot = jaxslip.OmniRobot(wheel_angles=True)
    out.update(zip(robot.state_names, robot.state_units, strict=True))
    return out


class _InitialStateBase(StrictModel):
    from_data: Flag() = Field(
        False, description="measured states start at their first sample; the others as given"
    )

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, data: Any) -> Any:
        if data == "from_data":
            return {"from_data": True}
        if isinstance(data, str):
            raise _fail(
                f"must be a mapping of state names to values, or from_data, got {_got(data)}"
            )
        return data

    @model_serializer(mode="wrap")
    def _given_only(self, handler: Any) -> dict[str, Any]:
        # The other vehicle's states stay null; the resolved config lists only this one's.
        out = handler(self)
        return {k: v for k, v in out.items() if v is not None and k != "from_data"} | (
            {"from_data": True} if self.from_data else {}
        )

    def given(self) -> dict[str, float]:
        """The states given a value, by name."""
        return {
            k: getattr(self, k)
            for k in type(self).model_fields
            if k != "from_data" and getattr(self, k) is not None
        }


FitInitialState = create_model(
    "FitInitialState",
    __base__=_InitialStateBase,
    __doc__="""``initial_state`` of ``fit_dynamics``: the known state at the first sample time.

    A mapping of the vehicle's state names to values in the states' units (states left out
    are 0, i.e. rest), or ``from_data`` (the same as ``{from_data: true}``): the states
    that are data channels start at their first measured sample, the others at the values
    given (default 0).
    """,
    **{
        name: (Finite(unit=unit, optional=True), Field(None, description=f"initial {name}, {unit}"))
        for name, unit in _state_units().items()
    },
)


def _input_map(v: Any) -> dict[str, str | list[str]]:
    desc = "a mapping from input targets (torque, torques.0, ...) to columns, or lists of columns"
    if not isinstance(v, Mapping):
        raise _fail(f"must be {desc}, got {_got(v)}")
    bad = []
    for k, c in v.items():
        if not isinstance(k, str) or not k:
            bad.append(((str(k),), "an input target must be a non-empty string", k))
        elif isinstance(c, list):
            if not c:
                bad.append(((k,), "must be a non-empty list of column names", c))
            bad += [
                ((k, i), f"must be a column name (a string), got {_got(x)}", x)
                for i, x in enumerate(c)
                if not isinstance(x, str) or not x
            ]
        elif not isinstance(c, str) or not c:
            bad.append(((k,), f"must be a column name or a list of them, got {_got(c)}", c))
    if bad:
        raise _fail_at("inputs", bad)
    return {k: list(c) if isinstance(c, list) else c for k, c in v.items()}


InputMap = Annotated[
    dict[str, str | list[str]],
    PlainValidator(_input_map),
    Allowed("a mapping from input targets to columns (a list: TARGET.0, TARGET.1, ...)"),
]


class FitDynamicsData(DataFile):
    """The measured run of ``fit_dynamics``: a time column, channel columns and input columns.

    Attributes:
        file, sha256: see :class:`~jaxslip.cli.data.DataFile`.
        time_column: sample times, s, strictly increasing; the run starts at the first.
        channels: channel -> column, channels being the model's states (single wheel:
            ``x``, ``v``, ``theta``, ``thetadot``; robot: ``V1``, ``psidot``,
            ``thetadot1``, ...) or derived outputs (``slip``, ``mu``, ``slip1``,
            ``traction1``, ...); null: every column besides the time, sigma and input
            columns, each named as a channel.
        sigma_columns: channel -> column of its per-sample noise standard deviation (in the
            channel's unit, > 0).
        inputs: input target -> column: the model's input signals taken from the data
            (single wheel: ``torque``; robot: ``torques.0``, ``torques.1``, ``torques.2``,
            N m), each a ``jaxslip.Sampled`` signal through the column's samples (held at
            the end values outside the data's time span). A list of columns stands for
            ``TARGET.0``, ``TARGET.1``, ... (``torques: [tau1, tau2, tau3]``).
        input_interpolation: ``linear`` (exact for piecewise-linear inputs sampled at
            their corners; the solver steps onto every sample) or ``cubic`` (C1 Hermite).
    """

    time_column: Text() = "time"
    channels: NameMap | None = None
    sigma_columns: NameMap = Field(default_factory=dict)
    inputs: InputMap = Field(default_factory=dict)
    input_interpolation: Text(choices=_INTERPOLATIONS) = "linear"
    _auto_channels: bool = PrivateAttr(False)
    _columns: Any = PrivateAttr(None)  # the library's RunColumns, once read

    def input_columns(self) -> dict[str, tuple[str, tuple[str | int, ...]]]:
        """Input target -> (column, its config location below ``data``), lists expanded."""
        return dict(self._columns.inputs)

    def read(self, text: CsvText) -> Table:
        cols = runs_io.read_columns(
            text,
            time_column=self.time_column,
            channels=self.channels,
            sigma_columns=self.sigma_columns,
            inputs=self.inputs,
        )
        self._columns = cols
        self._auto_channels = cols.auto_channels
        self.channels = cols.channels  # the resolved config records the channels read
        return cols.table

    @property
    def times(self) -> np.ndarray:
        return self.table[self.time_column]

    def series(self) -> dict[str, np.ndarray]:
        """channel -> measured values."""
        return self._columns.series()

    def input_signals(self) -> dict[str, jaxslip.Sampled]:
        """Input target -> the ``jaxslip.Sampled`` signal through its column's samples."""
        return self._columns.input_signals(self.input_interpolation)


_DYN_SOLVER_DEFAULTS = {"name": "Rodas4", "rtol": 1e-8, "atol": 1e-10, "adjoint": "forward"}


class FitDynamicsSolverSection(SolverSection):
    """The ODE solve of the fit, defaulting to Rodas4 at rtol 1e-8, atol 1e-10 with the
    ``forward`` adjoint (forward-mode Jacobian: few unknowns, many residuals); parameter
    gradients are only as accurate as the solve. Any key may be overridden."""

    @model_validator(mode="before")
    @classmethod
    def _fit_defaults(cls, data: Any) -> Any:
        if isinstance(data, Mapping):
            return {**_DYN_SOLVER_DEFAULTS, **data}
        return data


def _leaf_paths(module: Any) -> list[str]:
    """Dotted paths of the float array leaves of a module (what ``params`` may name)."""
    import jax.tree_util as jtu

    return [
        runs_io.path_text(path)
        for path, leaf in jtu.tree_flatten_with_path(module)[0]
        if hasattr(leaf, "dtype") and np.issubdtype(np.asarray(leaf).dtype, np.floating)
    ]


def _leaf(module: Any, path: str) -> np.ndarray:
    return np.asarray(runs_io.node_at(module, path), dtype=np.float64)


def _units(model: Any) -> dict[str, str]:
    """Unit of every state and output of ``model``, by name."""
    units = dict(zip(model.state_names, model.state_units, strict=True))
    known = model.output_units()
    units.update({k: known.get(k, "") for k in runs_io.output_names(model)})
    return units


def _input_var(target: str) -> str:
    """Dataset variable of an input signal: ``torques.0`` -> ``input_torques_0``."""
    return "input_" + target.replace(".", "_")


class FitDynamicsConfig(_FitConfig):
    """Config of the ``fit_dynamics`` experiment kind (see the module docstring).

    Attributes:
        model: the start model (its values are the start): ``vehicle: single_wheel`` (the
            default; the ``single_wheel`` kind's keys, :class:`FitWheelModelConfig`) or
            ``vehicle: omni_robot`` (the ``robot`` kind's model keys,
            :class:`FitRobotModelConfig`).
        initial_state: the known initial state at the first sample time
            (:class:`FitInitialState`).
        data: :class:`FitDynamicsData`.
        params: dotted paths of the fitted leaves of the library model
            (``curve.mu_peak``, ``inertia``, ``torque.peak``, ``wheel_loads``, ...).
        bounds: ``{path: [lo, hi]}``, null for no bound; without bounds a positive
            parameter is fitted in log (stays positive).
        sigma: noise standard deviation: a number for every channel, or ``{channel:
            number}`` (channel units); channels with neither this nor a sigma column are
            normalised by their data's RMS and the noise variance is estimated.
        method: ``single`` or ``multiple`` shooting.
        n_segments: multiple-shooting segments (2 .. samples - 1).
        continuity_weight: weight of the scaled continuity residuals (multiple shooting).
        max_steps, rtol, atol: Levenberg-Marquardt step budget and tolerances.
        solver: the ODE solve (:class:`FitDynamicsSolverSection`).

    After validation, :attr:`plant` is the start model with the data's input signals in
    place and :attr:`y0` the initial state vector.
    """

    unused_keys: ClassVar = {"time": "the run's time span is the data's time column"}
    plot_names: ClassVar[tuple[str, ...]] = ("fit",)
    default_plots: ClassVar[tuple[str, ...]] = ("fit",)

    experiment: Literal["fit_dynamics"]
    model: FitModel = Field(description="the start model: {vehicle: NAME, KEY: VALUE, ...}")
    initial_state: FitInitialState = Field(default_factory=FitInitialState)
    data: FitDynamicsData
    params: Names = Field(description="dotted paths into the model, e.g. curve.mu_peak")
    bounds: Bounds = Field(default_factory=dict, description="{path: [lo, hi]}")
    sigma: Sigma = Field(None, description="noise sd: a number or {channel: number}")
    method: Text(choices=("single", "multiple")) = "single"
    n_segments: Integer(ge=2, le=100_000) = 8
    continuity_weight: Finite(gt=0) = 100.0
    max_steps: Integer(ge=1, le=1_000_000) = 100
    rtol: Finite(gt=0) = 1e-8
    atol: Finite(gt=0) = 1e-8
    solver: FitDynamicsSolverSection = Field(
        default_factory=lambda: FitDynamicsSolverSection.model_validate({})
    )
    _plant: Any = PrivateAttr(None)
    _y0: Any = PrivateAttr(None)

    @property
    def plant(self) -> Any:
        """The start model with the data's input signals in place."""
        assert self._plant is not None, "the config was not validated"
        return self._plant

    @property
    def y0(self) -> np.ndarray:
        """The initial state at the first sample time, in ``plant.state_names`` order."""
        return self._y0

    @property
    def vehicle(self) -> str:
        return self.model.vehicle

    def _place_inputs(self, problems: list) -> Any:
        """The model with the data's input signals in place; unknown targets -> problems."""
        plant = self.model.module
        columns = self.data.input_columns()
        try:
            plant = runs_io.place_inputs(
                plant, self.data.input_signals(), {t: k for t, (_, k) in columns.items()}
            )
        except runs_io.RunFormatError as e:
            problems += [(("data", *p.key), p.message, p.value) for p in e.problems]
        if self.vehicle == VEHICLE:
            if self.model.torque is None and "torque" not in columns:
                problems.append(
                    (
                        ("model", "torque"),
                        "missing: the axle torque, N m: {signal: NAME, ...}, or a data column "
                        "(data.inputs: {torque: COLUMN})",
                        None,
                    )
                )
            elif self.model.torque is not None and "torque" in columns:
                problems.append(
                    (
                        ("data", *columns["torque"][1]),
                        "the torque is given by model.torque too; give one of the two",
                        None,
                    )
                )
        return plant

    def _initial_vector(self, plant: Any, problems: list) -> np.ndarray:
        """``y0`` from ``initial_state``; fills in the resolved config's values."""
        states = tuple(plant.state_names)
        init = self.initial_state
        first = {ch: float(x[0]) for ch, x in self.data.series().items()}
        try:
            y0 = runs_io.initial_state(
                plant, init.given(), from_data=init.from_data, first_samples=first
            )
        except runs_io.RunFormatError as e:
            problems += [(p.key, p.message, p.value) for p in e.problems]
            y0 = np.zeros(len(states))
        for i, name in enumerate(states):
            if getattr(init, name) is None and not (init.from_data and name in first):
                setattr(init, name, float(y0[i]))  # recorded in the resolved config
        return y0

    @model_validator(mode="after")
    def _check_fit(self) -> FitDynamicsConfig:
        problems: list[tuple[Loc, str, Any]] = []
        plant = self._place_inputs(problems)
        name = type(plant).__name__
        inputs = list(self.data.input_columns())
        params = [
            p
            for p in _leaf_paths(plant)
            if not any(p.startswith(f"{t}.") for t in inputs)  # data, not parameters
        ]
        for i, p in enumerate(self.params):
            if any(p == t or p.startswith(f"{t}.") for t in inputs):
                problems.append(
                    (("params", i), f"{p!r} is an input from the data (data.inputs)", p)
                )
            elif p not in params:
                problems.append(
                    (
                        ("params", i),
                        f"unknown parameter path {p!r} of {name}; allowed: {', '.join(params)}",
                        p,
                    )
                )
        for k, (lo, hi) in self.bounds.items():
            if k not in self.params:
                problems.append(
                    (("bounds", k), f"{k!r} is not fitted; fitted: {', '.join(self.params)}", None)
                )
            elif k in params:
                for x in _leaf(plant, k).ravel():
                    if (lo is not None and not x > lo) or (hi is not None and not x < hi):
                        problems.append(
                            (
                                ("bounds", k),
                                f"the start value {k} = {x:g} must lie "
                                f"strictly inside the bounds [{lo}, {hi}]",
                                None,
                            )
                        )
        for p in runs_io.channel_problems(
            plant,
            list(self.data.channels or {}),
            auto=self.data._auto_channels,
            path=self.data.path,
        ):
            problems.append((("data", *p.key), p.message, p.value))
        try:
            self.sigma_argument()
        except runs_io.RunFormatError as e:
            problems += [(p.key, p.message, p.value) for p in e.problems]
        y0 = self._initial_vector(plant, problems)
        n = self.data.table.n_rows
        if self.method == "multiple" and self.n_segments > n - 1:
            problems.append((("n_segments",), f"must be <= samples - 1 = {n - 1}", self.n_segments))
        if problems:
            raise _fail_at("fit_dynamics", problems)
        self._plant, self._y0 = plant, y0
        t = self.data.times
        self.time = TimeConfig.model_construct(t0=float(t[0]), t1=float(t[-1]), n_save=int(n))
        return self

    def sigma_argument(self) -> dict[str, Any] | float | None:
        """``sigma`` of :func:`jaxslip.fit_dynamics`: scalars and per-sample columns."""
        return runs_io.noise_levels(
            list(self.data.channels or {}), self.sigma, self.data._columns.sigma_series()
        )


@dataclasses.dataclass
class _DynPrepared:
    ts: np.ndarray
    series: dict[str, np.ndarray]
    inputs: dict[str, np.ndarray]


_DYN_METRICS = {
    "cost": "0.5 * sum of squared normalised (+ continuity) residuals at the optimum",
    "initial_cost": "the same at the start values",
    "condition_number": "condition number of the magnitude-scaled Fisher information",
    "num_steps": "Levenberg-Marquardt steps",
    "continuity_defect": "max scaled continuity defect at segment joints (0: single shooting)",
    "sigma2": "noise variance of unit weight (1 when every channel's sigma is given)",
}


@EXPERIMENTS.register("fit_dynamics")
class FitDynamicsExperiment(Experiment):
    """Single-wheel or open-loop robot parameters fitted to a measured run through the ODE
    (jaxslip.fit_dynamics)."""

    name: ClassVar[str] = "fit_dynamics"
    Config: ClassVar = FitDynamicsConfig
    sweepable: ClassVar[tuple[str, ...]] = (
        "model",
        "initial_state",
        "params",
        "bounds",
        "sigma",
        "method",
        "n_segments",
        "continuity_weight",
    )
    plots: ClassVar[dict[str, str]] = {
        "fit": "per channel the data, the start model's run and the fitted run, with "
        "residuals; the start and fitted traction curves over the visited slips",
    }

    def reserved_names(self, config: Any) -> set[str]:
        channels = set(_units(config.plant))
        prefixed = {f"{p}_{c}" for p in ("data", "start") for c in channels}
        inputs = {_input_var(t) for t in config.data.input_columns()}
        return {*super().reserved_names(config), *channels, *prefixed, *inputs}

    def prepare(self, plan: Plan) -> _DynPrepared:
        # The members' runs share one dataset: the same vehicle and states for all.
        first = plan.members[0].config
        for m in plan.members[1:]:
            if _units(m.config.plant) != _units(first.plant):
                raise plan.error(
                    [
                        Problem(
                            ("model",),
                            f"sweep member {plan.label(m)} has other states or outputs than "
                            f"member {plan.label(plan.members[0])} (vehicle "
                            f"{m.config.vehicle} vs {first.vehicle}); the members must "
                            "share the vehicle and its states",
                        )
                    ]
                )
        data = first.data
        inputs = {t: data.table[c] for t, (c, _) in data.input_columns().items()}
        return _DynPrepared(data.times, data.series(), inputs)

    def run(self, plan: Plan, prepared: _DynPrepared, reporter: Any) -> RunResult:
        import xarray as xr

        ts = prepared.ts
        n = len(plan.members)
        fits: list[Any] = []
        errors: list[str | None] = []
        method = plan.config.method
        with reporter.stage(
            "fit",
            f"fitting {n} member{'s' * (n != 1)} through the ODE ({method} shooting, "
            f"{plan.config.solver.name}; the first fit compiles)",
        ):
            for member in reporter.progress(plan.members, "fitting"):
                cfg = member.config
                try:
                    fit = jaxslip.fit_dynamics(
                        cfg.plant,
                        ts,
                        prepared.series,
                        params=cfg.params,
                        bounds={k: tuple(b) for k, b in cfg.bounds.items()} or None,
                        sigma=cfg.sigma_argument(),
                        y0=cfg.y0,
                        method=cfg.method,
                        n_segments=cfg.n_segments,
                        continuity_weight=cfg.continuity_weight,
                        config=cfg.solver.config,
                        max_steps=cfg.max_steps,
                        rtol=cfg.rtol,
                        atol=cfg.atol,
                    )
                except ValueError as e:
                    fit, err = None, str(e)
                else:
                    err = None
                fits.append(fit)
                errors.append(err)

        with reporter.stage("simulate", "simulating the start and fitted models on the data"):
            runs = [
                _start_and_fit_runs(m.config, f, ts)
                for m, f in zip(plan.members, fits, strict=True)
            ]

        chans = list(prepared.series)
        statuses, metrics, extra = [], [], []
        defs = dict(_DYN_METRICS)
        for c in chans:
            defs[f"rmse_{c}"] = f"rms of fitted run - data for channel {c} (channel units)"
        for k, (member, fit, err) in enumerate(zip(plan.members, fits, errors, strict=True)):
            cfg = member.config
            if fit is None:
                statuses.append(MemberStatus(ok=False, result="error", message=err or ""))
                metrics.append(dict.fromkeys(defs))
                extra.append({"fit": {"error": err}})
                continue
            statuses.append(_status_of(fit.success, fit.status))
            m: dict[str, float | None] = {
                "cost": fit.cost,
                "initial_cost": fit.initial_cost,
                "condition_number": fit.condition_number,
                "num_steps": float(fit.num_steps),
                "continuity_defect": fit.continuity_defect,
                "sigma2": fit.sigma2,
                **{f"rmse_{c}": float(fit.rmse[c]) for c in chans},
            }
            start = {p: _plain(_leaf(cfg.plant, p)) for p in fit.param_names}
            for p in fit.param_names:
                v, s = fit.values[p], fit.standard_errors[p]
                if np.ndim(v) == 0:
                    m[p], m[f"{p}_se"] = float(v), float(s)
                    defs[p] = f"fitted {p}"
                    defs[f"{p}_se"] = f"standard error of {p} (Gauss-Newton)"
            metrics.append(m)
            extra.append(
                {
                    "fit": {
                        "status": fit.status,
                        "method": fit.method,
                        "n_segments": fit.n_segments,
                        "values": {p: _plain(v) for p, v in fit.values.items()},
                        "standard_errors": {p: _plain(v) for p, v in fit.standard_errors.items()},
                        "relative_standard_errors": {
                            p: _rel(float(fit.standard_errors[p]), float(fit.values[p]))
                            for p in fit.param_names
                            if np.ndim(fit.values[p]) == 0
                        },
                        "start": start,
                        "correlation": _correlations(fit.element_names, fit.correlation),
                        "condition_number": fit.condition_number,
                        "rmse": fit.rmse,
                        "num_samples": fit.num_samples,
                        "dof": fit.dof,
                        "sigma2": fit.sigma2,
                        "cost": fit.cost,
                        "initial_cost": fit.initial_cost,
                        "continuity_defect": fit.continuity_defect,
                        "simulation_ok": runs[k]["ok"],
                    },
                    "initial_state": dict(
                        zip(cfg.plant.state_names, (float(x) for x in cfg.y0), strict=True)
                    ),
                }
            )

        nt = ts.shape[0]
        data_vars: dict[str, Any] = {}
        units = _units(plan.members[0].config.plant)
        for c in chans:
            data_vars[f"data_{c}"] = (("time",), prepared.series[c], {"units": units.get(c, "")})
        for target, values in prepared.inputs.items():
            col = plan.config.data.input_columns()[target][0]
            attrs = {"long_name": f"input {target} (data column {col})"}
            data_vars[_input_var(target)] = (("time",), values, attrs)
        for which in ("start", "fit"):
            for name in units:
                arr = np.full((n, nt), np.nan)
                for k, r in enumerate(runs):
                    if r[which] is not None:
                        arr[k] = r[which][name]
                key = name if which == "fit" else f"start_{name}"
                data_vars[key] = (("member", "time"), arr, {"units": units[name]})
        data_vars["status"] = (
            ("member",),
            np.asarray([0 if st.ok else 1 for st in statuses], np.int16),
            {"long_name": "0 = the fit succeeded"},
        )
        coords = {
            "member": ("member", np.arange(n)),
            "time": ("time", ts, {"units": "s"}),
            **_sweep_coords(plan),
        }
        ds = xr.Dataset(data_vars, coords=coords)
        cfg = plan.config
        ds.attrs.update(name=cfg.name, experiment=self.name, vehicle_model=cfg.vehicle)
        return RunResult(
            dataset=ds,
            members=statuses,
            metrics=metrics,
            metric_definitions=defs,
            extra={
                "member_extra": extra,
                "data": {
                    **cfg.data.describe(),
                    "channels": cfg.data.channels,
                    "inputs": {t: c for t, (c, _) in cfg.data.input_columns().items()},
                    "input_interpolation": cfg.data.input_interpolation,
                },
                "vehicle": cfg.vehicle,
                "solver": {
                    "ode": cfg.solver.model_dump(),
                    **_summary_solver(cfg, ("method", "n_segments", "max_steps", "rtol", "atol")),
                },
            },
            context={"fits": fits, "channels": chans},
        )

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        if name != "fit":  # pragma: no cover - names are validated in the config
            raise ValueError(f"unknown plot {name!r}")
        plot_dynamics_fit(plan, result, path, dpi)


def _start_and_fit_runs(cfg: FitDynamicsConfig, fit: Any, ts: np.ndarray) -> dict[str, Any]:
    """States and outputs of the start and the fitted model on the data's times."""
    import equinox as eqx
    import jax

    models = [cfg.plant] + ([fit.model] if fit is not None else [])
    stacked = jaxslip.stack_models(models)
    sol = jaxslip.simulate_batch(
        stacked,
        cfg.y0,
        t0=float(ts[0]),
        t1=float(ts[-1]),
        ts=ts,
        config=cfg.solver.config,
    )
    with jaxslip.float64_mode():
        t_grid = jax.numpy.asarray(ts)
        outs = eqx.filter_vmap(lambda m, y: m.evaluate_outputs(t_grid, y))(stacked, sol.ys)
    ys = np.asarray(sol.ys)
    codes = np.asarray(sol.result_codes())
    out: dict[str, Any] = {"start": None, "fit": None, "ok": bool(np.all(codes == 0))}
    for i, which in enumerate(("start", "fit")[: len(models)]):
        run = {s: ys[i, :, j] for j, s in enumerate(cfg.plant.state_names)}
        run.update({k: np.asarray(v)[i] for k, v in outs.items()})
        out[which] = run
    return out


def _slip_names(names: Sequence[str]) -> list[str]:
    """The slip outputs: ``slip`` (single wheel) or ``slip1``, ``slip2``, ... (robot)."""
    return [n for n in names if n == "slip" or (n.startswith("slip") and n[4:].isdigit())]


def plot_dynamics_fit(plan: Plan, result: RunResult, path: Path, dpi: int = 150) -> None:
    """Per channel: data (dots), start model (dashed), fitted run (solid), and residuals;
    last row: the start and fitted traction curves, the visited slips drawn thick."""
    import jax.numpy as jnp

    ds = result.dataset
    chans = result.context["channels"]
    t = ds["time"].values
    rows = len(chans) + 1
    fig = _figure(12.0, 3.0 * rows)
    axes = fig.subplots(rows, 2, squeeze=False)
    for i, c in enumerate(chans):
        ax, ax_r = axes[i]
        unit = ds[f"data_{c}"].attrs.get("units", "")
        data = ds[f"data_{c}"].values
        ax.plot(t, data, ".", color="0.3", ms=2.5, label="data")
        for k in range(ds.sizes["member"]):
            color = f"C{k % 10}"
            label = _label(plan, k)
            ax.plot(
                t, ds[f"start_{c}"].values[k], color=color, ls="--", lw=1.0, label=f"{label}start"
            )
            ax.plot(t, ds[c].values[k], color=color, lw=1.6, label=f"{label}fit")
            ax_r.plot(t, ds[c].values[k] - data, ".", color=color, ms=2.5)
        ax.set(ylabel=f"{c} [{unit}]")
        ax_r.axhline(0.0, color="0.5", lw=0.8)
        ax_r.set(ylabel=f"fit - data [{unit}]")
        for a in (ax, ax_r):
            a.grid(alpha=0.3)
        if i == 0:
            ax.legend(fontsize=7, loc="best")
            ax.set_title(_title(plan, "data, start (dashed), fit (solid)"), fontsize=10)
            ax_r.set_title("residuals of the fitted run", fontsize=10)
    for a in axes[-2]:
        a.set_xlabel("time t [s]")
    ax_c, ax_text = axes[-1]
    slips = _slip_names(list(ds.data_vars))
    visited = np.concatenate([ds[s].values.ravel() for s in slips])
    finite = visited[np.isfinite(visited)]
    hi = max(0.3, float(finite.max()) * 1.3) if finite.size else 1.0
    lo = min(0.0, float(finite.min()) * 1.3) if finite.size else 0.0
    grid = np.linspace(max(lo, -1.0), min(hi, 1.0), 400)

    def curve_at(curve: Any, x: np.ndarray) -> np.ndarray | None:
        # A fit without bounds may end where the curve refuses its values (lambda_peak >= 1
        # after a bad fit): then it is not drawn, which the text says.
        try:
            with jaxslip.float64_mode():
                return np.asarray(curve(jnp.asarray(x)))
        except ValueError:
            return None

    lines = []
    for k, fit in enumerate(result.context["fits"]):
        color = f"C{k % 10}"
        start = curve_at(plan.members[k].config.plant.curve, grid)
        if start is not None:
            ax_c.plot(grid, start, color=color, ls="--", lw=1.0)
        drawn = fit is not None and (mu_fit := curve_at(fit.model.curve, grid)) is not None
        if drawn:
            ax_c.plot(grid, mu_fit, color=color, lw=1.6)
            for s in slips:
                lam = ds[s].values[k]
                ax_c.plot(lam, curve_at(fit.model.curve, lam), color=color, lw=3.5, alpha=0.5)
        if fit is not None:
            vals = ", ".join(
                f"{p} = {fit.values[p]:.4g} +- {fit.standard_errors[p]:.2g}"
                for p in fit.param_names
                if np.ndim(fit.values[p]) == 0
            )
            note = "" if drawn else " (the fitted curve rejects these values: not drawn)"
            lines.append(f"{_label(plan, k)}{fit.status}; {vals}{note}")
        else:
            lines.append(f"{_label(plan, k)}error: {result.members[k].message}")
    ax_c.set(
        xlabel=r"slip $\lambda$ [-]",
        ylabel=r"$\mu$ [-]",
        title="traction curve: start (dashed), fit (solid), visited (thick)",
    )
    ax_c.grid(alpha=0.3)
    ax_text.axis("off")
    ax_text.text(
        0.0,
        1.0,
        "\n".join(lines),
        va="top",
        ha="left",
        fontsize=8,
        wrap=True,
        transform=ax_text.transAxes,
    )
    fig.savefig(path, format="png", dpi=dpi)


# ======================================================================================
# fit_tir


def _tir_files(v: Any, info: ValidationInfo) -> list[str]:
    """Built-in ``.tir`` names, or paths relative to the config's folder (made absolute)."""
    desc = "a non-empty list of built-in .tir names or file paths"
    if not isinstance(v, list) or not v:
        raise _fail(f"must be {desc}, got {_got(v)}")
    base = Path((info.context or {}).get("base_dir", "."))
    out, bad = [], []
    for i, x in enumerate(v):
        if not isinstance(x, str) or not x:
            bad.append(((i,), f"must be a built-in .tir name or a file path, got {_got(x)}", x))
            continue
        stem = x[:-4] if x.endswith(".tir") else x
        p = Path(x) if Path(x).is_absolute() else base / x
        if stem in jaxslip.tires.tir.BUILTIN_TIR_FILES and not p.exists():
            out.append(stem)
            continue
        if not p.is_file():
            builtin = ", ".join(jaxslip.tires.tir.BUILTIN_TIR_FILES)
            why = "is not a file" if p.exists() else "file not found"
            bad.append(((i,), f"{p.resolve()}: {why} (nor a built-in name: {builtin})", x))
            continue
        out.append(str(p.resolve()))
    if bad:
        raise _fail_at("tir_files", bad)
    return out


TirFiles = Annotated[
    list[str],
    PlainValidator(_tir_files),
    Allowed("a non-empty list of built-in .tir names or file paths"),
]


class FitTirConfig(_FitConfig):
    """Config of the ``fit_tir`` experiment kind (see the module docstring).

    Attributes:
        tir_files: ``.tir`` files: built-in names (``jaxslip.tires.tir.BUILTIN_TIR_FILES``) or
            paths relative to the config's folder (the resolved config has them absolute).
        loads: loads as fractions of each file's ``FNOMIN``, clipped to ``[FZMIN, FZMAX]``.
        curves: the curves to fit (``jaxslip.identification.tire_fit.FIT_RECIPES``).
        num_slips: samples on ``[0, s_max]``.
        slip_max: ``s_max``, dimensionless; null: ``min(-KPUMIN, 1)`` of each file.
    """

    unused_keys: ClassVar = {
        "time": "it samples tyre models, it simulates no run",
        "solver": "it solves no ODE",
        "sweep": "one run fits every file, load and curve",
    }
    plot_names: ClassVar[tuple[str, ...]] = ("fits", "peaks")
    default_plots: ClassVar[tuple[str, ...]] = ("fits", "peaks")

    experiment: Literal["fit_tir"]
    solver: SolverSection = Field(default_factory=SolverSection, exclude=True)
    sweep: SweepConfig | None = Field(None, exclude=True)
    tir_files: TirFiles = Field(default_factory=lambda: list(jaxslip.tires.tir.BUILTIN_TIR_FILES))
    loads: PositiveList = Field(default_factory=lambda: list(tirfit.DEFAULT_LOAD_FACTORS))
    curves: Names = Field(default_factory=lambda: list(tirfit.DEFAULT_CURVES))
    num_slips: Integer(ge=10, le=100_000) = tirfit.DEFAULT_NUM_SLIPS
    slip_max: Finite(gt=0, le=1, optional=True) = None

    @field_validator("curves", mode="after")
    @classmethod
    def _known_curves(cls, v: list[str]) -> list[str]:
        allowed = ", ".join(tirfit.FIT_RECIPES)
        bad = [
            ((i,), f"no start recipe for curve {c!r}; allowed: {allowed}", c)
            for i, c in enumerate(v)
            if c not in tirfit.FIT_RECIPES
        ]
        if bad:
            raise _fail_at("curves", bad)
        return v

    @model_validator(mode="after")
    def _check_files(self) -> FitTirConfig:
        problems = []
        for i, f in enumerate(self.tir_files):
            try:
                tir = _read_tir_file(f)
                jaxslip.tires.tir.MagicFormula52.from_tir(tir)
                kpumin = tir.number("KPUMIN")
            except (OSError, ValueError) as e:
                problems.append((("tir_files", i), f"{_tir_path(f)}: {e}", f))
                continue
            if not kpumin < 0:
                problems.append(
                    (
                        ("tir_files", i),
                        f"{_tir_path(f)}: KPUMIN = {kpumin:g}, the file has no braking slip range",
                        f,
                    )
                )
            elif self.slip_max is not None and self.slip_max > -kpumin:
                problems.append(
                    (
                        ("slip_max",),
                        f"must be <= -KPUMIN = {-kpumin:g} of {_tir_path(f)}",
                        self.slip_max,
                    )
                )
        if problems:
            raise _fail_at("fit_tir", problems)
        return self


def _tir_path(f: str) -> str:
    return jaxslip.tires.tir.builtin_tir(f) if f in jaxslip.tires.tir.BUILTIN_TIR_FILES else f


def _read_tir_file(f: str) -> jaxslip.tires.tir.TirFile:
    """``jaxslip.tires.tir.read_tir`` of a built-in name or a path, within the limits of
    :mod:`jaxslip.io.limits` (a regular file of at most ``JAXSLIP_MAX_DATA_MB``). A file
    that does not parse as ``.tir`` is reported by line, never by what the line holds
    (the path may name any file)."""
    path = _tir_path(f)
    if f not in jaxslip.tires.tir.BUILTIN_TIR_FILES:
        try:
            check_regular(Path(path), "data_bytes")
        except FileReadError as e:
            raise ValueError(f"cannot read it: {str(e).removeprefix(path).strip()}") from None
    try:
        return jaxslip.tires.tir.read_tir(path)
    except jaxslip.tires.tir.TirFormatError as e:
        rest = str(e).removeprefix(str(path))
        rest = re.sub(r"""(: )?['"].*$""", "", rest, flags=re.S)  # drop the line's text
        m = re.match(r"^:(\d+): (.*)$", rest, flags=re.S)
        why = f"line {m.group(1)}: {m.group(2)}" if m else rest.lstrip(": ")
        raise ValueError(f"not a .tir file ({why})" if why else "not a .tir file") from None


@dataclasses.dataclass
class _TirPrepared:
    out: Path | None = None


TABLE_MD = "fit_tir.md"
TABLE_CSV = "fit_tir.csv"


@EXPERIMENTS.register("fit_tir")
class FitTirExperiment(Experiment):
    """Traction curves fitted to .tir files' Magic Formula Fx0 at several loads (tirfit)."""

    output_files: ClassVar[tuple[str, ...]] = (TABLE_MD, TABLE_CSV)

    name: ClassVar[str] = "fit_tir"
    Config: ClassVar = FitTirConfig
    sweepable: ClassVar[tuple[str, ...]] = ()
    plots: ClassVar[dict[str, str]] = {
        "fits": "data and fitted curves: one row per file (pressure), one panel per load",
        "peaks": "fitted peak mu and slip at peak against load, per file, beside the MF peak",
    }

    def prepare(self, plan: Plan) -> _TirPrepared:
        return _TirPrepared()

    def open_out_dir(self, plan: Plan, prepared: _TirPrepared, out: Path) -> None:
        prepared.out = out  # the tables are written beside summary.json

    def run(self, plan: Plan, prepared: _TirPrepared, reporter: Any) -> RunResult:
        import xarray as xr

        cfg = plan.config
        n_fits = len(cfg.tir_files) * len(cfg.loads) * len(cfg.curves)
        with reporter.stage(
            "fit",
            f"fitting {len(cfg.curves)} curves to {len(cfg.tir_files)} file(s) x "
            f"{len(cfg.loads)} load(s) ({n_fits} fits; the first of each curve compiles)",
        ):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # recorded per fit in the result
                result = tirfit.fit_tir(
                    [_tir_path(f) for f in cfg.tir_files],
                    load_factors=cfg.loads,
                    curves=cfg.curves,
                    num_slips=cfg.num_slips,
                    slip_max=cfg.slip_max,
                    progress=lambda msg: reporter.info(f"  {msg}"),
                )
        files: dict[str, str] = {}
        if prepared.out is not None:
            atomic_write_text(prepared.out / TABLE_MD, _tir_markdown(plan, result) + "\n")
            atomic_write_text(prepared.out / TABLE_CSV, result.csv_text())
            files = {"markdown": TABLE_MD, "csv": TABLE_CSV}
        reporter.info("fit table:\n" + result.markdown_wide())

        cases, curves = result.cases, list(result.curves)
        ns = max(c.slip.shape[0] for c in cases)
        shape = (len(cases), len(curves))

        def per_fit(attr):
            return np.asarray([[getattr(c.fits[n], attr) for n in curves] for c in cases])

        slip = np.full((len(cases), ns), np.nan)
        mu = np.full((len(cases), ns), np.nan)
        mu_fit = np.full((*shape, ns), np.nan)
        for i, c in enumerate(cases):
            m = c.slip.shape[0]
            slip[i, :m], mu[i, :m] = c.slip, c.mu
            for j, n in enumerate(curves):
                mu_fit[i, j, :m] = c.mu + c.fits[n].fit.residuals
        ok = bool(all(f.fit.success for c in cases for f in c.fits.values()))
        ds = xr.Dataset(
            {
                "slip": (("case", "sample"), slip, {"units": "1", "long_name": "s = -kappa"}),
                "mu": (("case", "sample"), mu, {"units": "1", "long_name": "-Fx0(-s) / Fz"}),
                "mu_fit": (("case", "curve", "sample"), mu_fit, {"units": "1"}),
                "rmse": (("case", "curve"), per_fit("rmse"), {"units": "1"}),
                "max_abs_error": (("case", "curve"), per_fit("max_abs_error"), {"units": "1"}),
                "peak_mu": (("case", "curve"), per_fit("peak_mu"), {"units": "1"}),
                "peak_slip": (("case", "curve"), per_fit("peak_slip"), {"units": "1"}),
                "mf_peak_mu": (("case",), [c.mf_peak_mu for c in cases], {"units": "1"}),
                "mf_peak_slip": (("case",), [c.mf_peak_slip for c in cases], {"units": "1"}),
            },
            coords={
                "case": ("case", np.arange(len(cases))),
                "curve": ("curve", np.asarray(curves)),
                "file": ("case", np.asarray([c.label for c in cases])),
                "pressure_psi": (
                    "case",
                    np.asarray(
                        [np.nan if c.pressure_psi is None else c.pressure_psi for c in cases]
                    ),
                ),
                "load_factor": ("case", np.asarray([c.load_factor for c in cases])),
                "load_N": ("case", np.asarray([c.load_N for c in cases]), {"units": "N"}),
            },
        )
        ds.attrs.update(name=cfg.name, experiment=self.name)
        summary = result.curve_summary()
        metrics = {f"{c}.{k}": float(v) for c, s in summary.items() for k, v in s.items()}
        defs = {
            f"{c}.{k}": f"{k.replace('_', ' ')} of curve {c} over the {len(cases)} file x load "
            "cases (dimensionless)"
            for c, s in summary.items()
            for k in s
        }
        issues = result.issues()
        status = MemberStatus(
            ok=ok,
            result="successful" if ok else "some_fits_failed",
            message="" if ok else "; ".join(i for i in issues if "successful;" not in i),
        )
        tir_info = []
        for f in cfg.tir_files:
            p = _tir_path(f)
            digest = sha256_of(Path(p).read_bytes())
            tir_info.append({"name": f, "path": os.path.abspath(p), "sha256": digest})
        return RunResult(
            dataset=ds,
            members=[status],
            metrics=[metrics],
            metric_definitions=defs,
            extra={
                "time": None,
                "solver": None,
                "tir_files": tir_info,
                "tables": files,
                "table": result.rows(),
                "curve_summary": summary,
                "issues": issues,
                "cases": [c.record(samples=False) for c in cases],
                "fit_time_s_per_curve": result.fit_time_s(),
            },
            context={"result": result},
        )

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        res = result.context["result"]
        if name == "fits":
            ncols = max(len(res.cases_of(f)) for f in res.files)
            fig = _figure(4.6 * ncols, 3.6 * len(res.files))
            tirfit.draw_fits(fig, res)
        elif name == "peaks":
            fig = _figure(max(4.0 * len(res.files), 5.0), 7.0)
            tirfit.draw_peaks(fig, res)
        else:  # pragma: no cover - names are validated in the config
            raise ValueError(f"unknown plot {name!r}")
        fig.suptitle(_title(plan, name))
        fig.savefig(path, format="png", dpi=dpi)


def _tir_markdown(plan: Plan, result: tirfit.TirFitResult) -> str:
    cfg = plan.config
    loads = "; ".join(
        f"{cs[0].pressure_label}: "
        + ", ".join(
            f"{c.load_N:.0f}" + (f" ({c.load_label})" if c.load_clipped else "") for c in cs
        )
        for cs in (result.cases_of(f) for f in result.files)
    )
    s_max = ", ".join(sorted({f"{c.slip[-1]:g}" for c in result.cases}))
    return "\n\n".join(
        [
            f"# {cfg.name}: traction curves fitted to .tir Magic Formula Fx0 (braking, mirrored)",
            *([cfg.description.strip()] if cfg.description.strip() else []),
            f"Data: `-Fx0(-s, Fz) / Fz` of each file's MagicFormula52 on s = -kappa in "
            f"[0, {s_max}] ({cfg.num_slips} points), at Fz = "
            f"{', '.join(f'{x:g}' for x in cfg.loads)} x FNOMIN clipped to [FZMIN, FZMAX]. "
            f"Loads [N]: {loads}.",
            "MF mu_pk / s_pk: the .tir model's own peak (braking side). Per curve: rmse and "
            "max abs error of mu on the samples, fitted peak (`curve.peak()`) and its "
            "difference d = fit - MF. `*` after an rmse: a parameter not identifiable or at a "
            "bound; `!`: solver not successful (details in summary.json).",
            "## Per file and load",
            result.markdown_wide(),
            f"## Per curve, over the {len(result.cases)} file x load cases",
            result.markdown_summary(),
            "## Every fit",
            result.markdown_long(),
        ]
    )
