"""``fit_curve`` (:func:`jaxslip.fit_curve`): a traction curve fitted to slip samples::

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

It simulates nothing, so it takes no ``time`` or ``solver`` section. A sweep runs one
fit per member (e.g. over start values); the data cannot be swept.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import (
    Field,
    model_validator,
)

import jaxslip
from jaxslip.cli.config import Plan, SolverSection
from jaxslip.cli.data import DataFile
from jaxslip.cli.experiments._fitting_common import (
    Bounds,
    Method,
    Names,
    _FitConfig,
    _label,
    _status_of,
    _summary_solver,
    _title,
)
from jaxslip.cli.experiments.base import EXPERIMENTS, Experiment, MemberStatus, RunResult
from jaxslip.cli.fields import Finite, Integer, Text, _fail_at
from jaxslip.cli.specs import registry_field
from jaxslip.identification import curves
from jaxslip.io.tables import CsvText, DataFileError, Table

__all__ = ["FitCurveConfig", "FitCurveData", "FitCurveExperiment"]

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

        all_params = list(dict.fromkeys(p for m in plan.members for p in m.config.params))
        samples = {k: v for k, v in s.items() if k != "slip"}
        ds = curves.fits_dataset(fits, s["slip"], params=all_params, **samples)
        ds = ds.assign_coords(plan.sweep_coords())
        ds.attrs.update(name=plan.config.name, experiment=self.name)
        metrics, defs = curves.metric_table(fits)
        statuses, extra = [], []
        for member, fit, err in zip(plan.members, fits, errors, strict=True):
            if fit is None:
                statuses.append(MemberStatus(ok=False, result="error", message=err or ""))
                extra.append({"fit": {"error": err}})
                continue
            statuses.append(_status_of(fit.success, fit.status, fit.message))
            # The fitted curve as a config section, ready to paste into another config.
            start = member.config.curve.module
            extra.append({"fit": fit.to_dict(start=start), "fitted_curve": fit.curve_spec()})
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
            context={"fits": fits},
        )

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        if name != "fit":  # pragma: no cover - names are validated in the config
            raise ValueError(f"unknown plot {name!r}")
        from jaxslip.plot import curves as draw

        ds = result.dataset
        fits = result.context["fits"]
        n = len(plan.members)
        starts = [m.config.curve.module if k == 0 or n <= 3 else None
                  for k, m in enumerate(plan.members)]  # fmt: skip
        fig = draw.fit(
            fits,
            ds["slip"].values,
            ds["mu"].values,
            labels=[_label(plan, k).removesuffix(": ") or "" for k in range(n)] if n > 1 else None,
            starts=starts,
            title=_title(plan, "data, start (dashed), fit (solid), peak (dot)"),
        )
        fig.savefig(path, dpi=dpi)  # the format from the suffix (output.format)
