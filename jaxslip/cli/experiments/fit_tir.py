"""``fit_tir`` (:func:`jaxslip.identification.tire_fit.fit_tir`): jaxslip's curves fitted
to ``.tir`` files' Magic Formula ``Fx0`` (braking, mirrored) at several loads::

    tir_files: [335_65R22_5_G275MSA_40psi, my_tire.tir]   # built-in names or paths
    loads: [0.5, 1.0, 1.5]      # fractions of FNOMIN, clipped to [FZMIN, FZMAX]
    curves: [piecewise_linear, smooth_piecewise_linear, bi_parametric, burckhardt,
             magic_formula]

It simulates nothing, so it takes no ``time`` or ``solver`` section.
"""

from __future__ import annotations

import dataclasses
import os
import re
import warnings
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

from pydantic import (
    Field,
    PlainValidator,
    ValidationInfo,
    field_validator,
    model_validator,
)

import jaxslip
from jaxslip.cli.config import Plan, SolverSection, SweepConfig
from jaxslip.cli.experiments._fitting_common import (
    Names,
    PositiveList,
    _FitConfig,
    _title,
)
from jaxslip.cli.experiments.base import EXPERIMENTS, Experiment, MemberStatus, RunResult
from jaxslip.cli.fields import Allowed, Finite, Integer, _fail, _fail_at, _got
from jaxslip.identification import tire_fit as tirfit
from jaxslip.io.limits import FileReadError, check_regular
from jaxslip.io.store import atomic_write_text
from jaxslip.io.tables import sha256_of

__all__ = ["FitTirConfig", "FitTirExperiment"]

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
            report = result.markdown_report(cfg.name, cfg.description)
            atomic_write_text(prepared.out / TABLE_MD, report + "\n")
            atomic_write_text(prepared.out / TABLE_CSV, result.csv_text())
            files = {"markdown": TABLE_MD, "csv": TABLE_CSV}
        reporter.info("fit table:\n" + result.markdown_wide())

        ds = result.to_xarray()
        ds.attrs.update(name=cfg.name, experiment=self.name)
        ok = result.success
        status = MemberStatus(
            ok=ok,
            result="successful" if ok else "some_fits_failed",
            message="" if ok else "; ".join(result.failures()),
        )
        tir_info = []
        for f in cfg.tir_files:
            p = _tir_path(f)
            digest = sha256_of(Path(p).read_bytes())
            tir_info.append({"name": f, "path": os.path.abspath(p), "sha256": digest})
        return RunResult(
            dataset=ds,
            members=[status],
            metrics=[result.metrics()],
            metric_definitions=result.metric_definitions(),
            extra={
                "time": None,
                "solver": None,
                "tir_files": tir_info,
                "tables": files,
                "table": result.rows(),
                "curve_summary": result.curve_summary(),
                "issues": result.issues(),
                "cases": [c.record(samples=False) for c in result.cases],
                "fit_time_s_per_curve": result.fit_time_s(),
            },
            context={"result": result},
        )

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        from jaxslip.plot import tir

        fig = {"fits": tir.fits, "peaks": tir.peaks}[name](result.context["result"])
        fig.suptitle(_title(plan, name))
        fig.savefig(path, dpi=dpi)  # the format from the suffix (output.format)
