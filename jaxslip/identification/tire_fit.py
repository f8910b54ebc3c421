"""Fitting jaxslip's traction curves to the longitudinal force of ``.tir`` tyre files.

For each ``.tir`` file and each load (a fraction of the file's ``FNOMIN``, clipped to its
``[FZMIN, FZMAX]``; below ``FZMIN`` that changes nothing, as the model's force is the one at
``FZMIN`` scaled by ``Fz / FZMIN`` there, so ``Fx0 / Fz`` is that of ``FZMIN``), the pure
longitudinal force of the file's MF 5.2 model (:class:`jaxslip.tires.tir.MagicFormula52`) is
sampled on the braking side, which is the slip range such files are fitted on (the shipped
Goodyear files have ``KPUMIN..KPUMAX = -0.8..0``). jaxslip's curves are odd in slip, so the
data are mirrored:

    ``s = -kappa`` in ``[0, s_max]``,   ``mu(s) = -Fx0(-s, Fz) / Fz``  (>= 0)

with ``s_max = min(-KPUMIN, 1)``, and each requested curve is fitted to ``mu(s)`` by least
squares with :func:`jaxslip.fit_curve`. Start values come from the MF's own peak
(``longitudinal_peak`` on the braking side) and the data's initial slope; the bounds keep
every parameter in its physical range (:func:`start_and_bounds`). Per fit,
:class:`TirCurveFit` records the rmse and max abs error on the samples, the fitted peak
(``curve.peak()``, on slip in ``[0, 1]``) against the reference MF peak, the solver status,
identifiability flags, parameters at bounds and notes.

:func:`fit_tir` returns a :class:`TirFitResult`, which renders the tables (markdown, CSV,
JSON-ready records); :mod:`jaxslip.plot.tir` draws its figures.
``experiments/fit_tir.py`` and the ``fit_tir`` kind of ``jaxslip run`` are both built on
these.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
import re
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import equinox as eqx
import numpy as np

from jaxslip._precision import float64_entry
from jaxslip.identification.curves import CurveFit, fit_curve
from jaxslip.tires import traction as _traction
from jaxslip.tires.tir import BUILTIN_TIR_FILES, MagicFormula52, TirFile, builtin_tir, read_tir

__all__ = [
    "DEFAULT_CURVES",
    "DEFAULT_LOAD_FACTORS",
    "DEFAULT_NUM_SLIPS",
    "SHORT_NAMES",
    "TirCurveFit",
    "TirFitResult",
    "TirLoadCase",
    "fit_tir",
    "start_and_bounds",
]

DEFAULT_LOAD_FACTORS: tuple[float, ...] = (0.5, 1.0, 1.5)
"""Loads as fractions of ``FNOMIN`` (clipped to ``[FZMIN, FZMAX]``)."""

DEFAULT_CURVES: tuple[str, ...] = (
    "piecewise_linear",
    "smooth_piecewise_linear",
    "bi_parametric",
    "burckhardt",
    "magic_formula",
)
"""The curves fitted by default (names in :data:`jaxslip.TRACTION_CURVES`): the paper's
piecewise-linear eq. (23), its C1 variant, the bi-parametric curve, Burckhardt's and a
4-parameter Magic Formula (B, C, D, E; no shifts)."""

DEFAULT_NUM_SLIPS = 81
"""Samples on ``[0, s_max]``."""

SHORT_NAMES: dict[str, str] = {
    "piecewise_linear": "PWL",
    "smooth_piecewise_linear": "SPWL",
    "bi_parametric": "BiP",
    "burckhardt": "Burck",
    "magic_formula": "MF4",
}
"""Column labels of the tables."""

_PSI_RE = re.compile(r"(\d+(?:\.\d+)?)\s*psi", re.IGNORECASE)


# --------------------------------------------------------------------------------------
# Start values and bounds per curve


def start_and_bounds(
    name: str, mu_peak: float, slip_peak: float, mu_end: float, slip_end: float, slope0: float
) -> tuple[_traction.AbstractTractionCurve, tuple[str, ...], dict[str, tuple[float, float]]]:
    """Start curve, fitted parameters and bounds for one curve type.

    Arguments:
        name: the curve (:data:`FIT_RECIPES`).
        mu_peak, slip_peak: the data's peak (the reference MF peak), dimensionless.
        mu_end, slip_end: the last sample, dimensionless.
        slope0: the data's initial slope ``d mu / d s``, dimensionless.

    The bound *kinds* per parameter are the same for every data set, so fit_curve's
    compiled solve is reused across the data sets of a curve type.
    """
    if name not in FIT_RECIPES:
        raise ValueError(
            f"no start recipe for curve {name!r}; fit_tir fits: {', '.join(FIT_RECIPES)}"
        )
    curve, bounds = FIT_RECIPES[name](mu_peak, slip_peak, mu_end, slip_end, slope0)
    return curve, tuple(bounds), bounds


def _full_slip_ratio(mu_peak, mu_end):
    # mu(s_end) / mu_peak as mu(1) / mu_peak, kept inside (0, 1)
    return float(np.clip(mu_end / mu_peak, 0.05, 0.95))


def _piecewise_linear(mu_pk, s_pk, mu_end, s_end, slope0):
    curve = _traction.PiecewiseLinear(
        mu_peak=mu_pk, lambda_peak=s_pk, full_slip_ratio=_full_slip_ratio(mu_pk, mu_end)
    )
    return curve, {"mu_peak": (0.0, 3.0), "lambda_peak": (0.01, 0.8), "full_slip_ratio": (0.0, 1.0)}


def _smooth_piecewise_linear(mu_pk, s_pk, mu_end, s_end, slope0):
    curve = _traction.SmoothPiecewiseLinear(
        mu_peak=mu_pk,
        lambda_peak=s_pk,
        full_slip_ratio=_full_slip_ratio(mu_pk, mu_end),
        width=0.03,
    )
    bounds = {
        "mu_peak": (0.0, 3.0),
        "lambda_peak": (0.01, 0.8),
        "full_slip_ratio": (0.0, 1.0),
        # <= min(lambda_peak, (1 - lambda_peak)/2) is the curve's own validity limit; 0.1
        # keeps it for lambda_peak >= 0.1 (checked after the fit, see the notes).
        "width": (1e-3, 0.1),
    }
    return curve, bounds


def _bi_parametric(mu_pk, s_pk, mu_end, s_end, slope0):
    curve = _traction.BiParametric(mu_max=mu_pk, s_kr=s_pk)
    return curve, {"mu_max": (0.0, 3.0), "s_kr": (0.01, 0.8)}


def _burckhardt(mu_pk, s_pk, mu_end, s_end, slope0):
    c3 = max((mu_pk - mu_end) / max(s_end - s_pk, 1e-3), 0.01)  # post-peak decline
    curve = _traction.Burckhardt(c1=mu_pk + c3 * s_pk, c2=20.0, c3=c3)
    return curve, {"c1": (0.0, 5.0), "c2": (0.1, 1000.0), "c3": (0.0, 5.0)}


def _magic_formula(mu_pk, s_pk, mu_end, s_end, slope0):
    C, D = 1.65, mu_pk
    B = float(np.clip(slope0 / (C * D), 0.2, 150.0))  # BCD = initial slope
    curve = _traction.MagicFormula(B=B, C=C, D=D, E=0.0, shift_h=0.0, shift_v=0.0)
    return curve, {"B": (0.1, 200.0), "C": (0.5, 3.0), "D": (0.0, 3.0), "E": (-20.0, 1.0)}


FIT_RECIPES: dict[str, Callable[..., Any]] = {
    "piecewise_linear": _piecewise_linear,
    "smooth_piecewise_linear": _smooth_piecewise_linear,
    "bi_parametric": _bi_parametric,
    "burckhardt": _burckhardt,
    "magic_formula": _magic_formula,
}
"""Curve name -> ``(mu_peak, slip_peak, mu_end, slip_end, slope0) -> (start curve,
bounds)``; the curves :func:`fit_tir` can fit."""


# --------------------------------------------------------------------------------------
# Results


@dataclasses.dataclass(frozen=True, eq=False)
class TirCurveFit:
    """One curve fitted to one load case.

    Attributes:
        name: the curve's registry name.
        fit: the :class:`jaxslip.CurveFit`.
        start: start value per fitted parameter.
        bounds: ``(lo, hi)`` per fitted parameter.
        rmse: rms of ``curve - data`` on the samples, dimensionless (adhesion coefficient).
        max_abs_error: largest ``|curve - data|`` on the samples, dimensionless.
        peak_slip, peak_mu: the fitted curve's peak (``curve.peak()`` on ``[0, 1]``).
        peak_slip_error, peak_mu_error: fitted peak minus the reference MF peak.
        warnings: warnings issued by the fit (identifiability, bounds), as text.
        fit_time_s: wall time of the fit, s (the first fit of a curve type compiles).
    """

    name: str
    fit: CurveFit
    start: dict[str, float]
    bounds: dict[str, tuple[float, float]]
    rmse: float
    max_abs_error: float
    peak_slip: float
    peak_mu: float
    peak_slip_error: float
    peak_mu_error: float
    warnings: tuple[str, ...]
    fit_time_s: float

    @property
    def flagged(self) -> bool:
        """A parameter not identifiable or at a bound."""
        return bool(self.not_identifiable or self.at_bound)

    @property
    def not_identifiable(self) -> list[str]:
        return [p for p, ok in self.fit.identifiable.items() if not ok]

    @property
    def at_bound(self) -> dict[str, str]:
        return {p: b for p, b in self.fit.at_bound.items() if b}

    def record(self) -> dict[str, Any]:
        """JSON-ready summary."""
        f = self.fit
        return {
            "curve": self.name,
            "curve_class": type(f.curve).__name__,
            "rmse": self.rmse,
            "max_abs_error": self.max_abs_error,
            "peak_mu": self.peak_mu,
            "peak_slip": self.peak_slip,
            "peak_mu_error": self.peak_mu_error,
            "peak_slip_error": self.peak_slip_error,
            "status": f.status,
            "num_steps": f.num_steps,
            "values": f.values,
            "standard_errors": f.standard_errors,
            "start": self.start,
            "bounds": {p: list(b) for p, b in self.bounds.items()},
            "at_bound": self.at_bound,
            "all_identifiable": f.all_identifiable,
            "not_identifiable": self.not_identifiable,
            "identifiability_issues": list(f.identifiability_issues),
            "condition_number": f.condition_number,
            "notes": list(f.notes),
            "warnings": list(self.warnings),
            "fit_time_s": self.fit_time_s,
        }


@dataclasses.dataclass(frozen=True, eq=False)
class TirLoadCase:
    """One ``.tir`` file at one load: the sampled data and the fits.

    Attributes:
        source: the file read.
        label: its name without folder and ``.tir``.
        pressure_psi: inflation pressure from a ``<N>psi`` in the name, psi (or ``None``).
        inflation_pressure: the file's ``INFLATION_PRESSURE`` as written (unit not stated
            by the files; the shipped ones are in bar), or ``None``.
        load_factor: the requested load as a fraction of ``FNOMIN``.
        load_requested_N, load_N: requested and used (clipped) load, N.
        FNOMIN, FZMIN, FZMAX: the file's nominal load and load range, N.
        mf_peak_slip, mf_peak_mu: the reference MF peak (braking side, mirrored).
        slip, mu: the samples, dimensionless.
        fits: curve name -> :class:`TirCurveFit`.
    """

    source: str
    label: str
    pressure_psi: float | None
    inflation_pressure: float | None
    load_factor: float
    load_requested_N: float
    load_N: float
    FNOMIN: float
    FZMIN: float
    FZMAX: float
    mf_peak_slip: float
    mf_peak_mu: float
    slip: np.ndarray
    mu: np.ndarray
    fits: dict[str, TirCurveFit]

    @property
    def load_clipped(self) -> bool:
        return self.load_N != self.load_requested_N

    @property
    def load_label(self) -> str:
        clip = ""
        if self.load_N < self.load_requested_N:
            clip = " -> FZMAX"
        elif self.load_N > self.load_requested_N:
            clip = " -> FZMIN"
        return f"{self.load_factor:g} FNOMIN{clip}"

    @property
    def pressure_label(self) -> str:
        """``"40 psi"``, else the file's label."""
        return f"{self.pressure_psi:g} psi" if self.pressure_psi is not None else self.label

    def record(self, samples: bool = True) -> dict[str, Any]:
        """JSON-ready summary (with the samples unless ``samples=False``)."""
        out = {
            "file": self.label,
            "source": self.source,
            "pressure_psi": self.pressure_psi,
            "inflation_pressure": self.inflation_pressure,
            "load_factor": self.load_factor,
            "load_requested_N": self.load_requested_N,
            "load_N": self.load_N,
            "load_clipped": self.load_clipped,
            "load_label": self.load_label,
            "FNOMIN": self.FNOMIN,
            "FZMIN": self.FZMIN,
            "FZMAX": self.FZMAX,
            "mf_peak_mu": self.mf_peak_mu,
            "mf_peak_slip": self.mf_peak_slip,
        }
        if samples:
            out.update(slip=self.slip.tolist(), mu=self.mu.tolist())
        out["fits"] = {c: f.record() for c, f in self.fits.items()}
        return out


_TABLE_FIELDS = (
    "file",
    "pressure_psi",
    "load_factor",
    "load_N",
    "load_clipped",
    "curve",
    "rmse",
    "max_abs_error",
    "peak_mu",
    "mf_peak_mu",
    "peak_mu_error",
    "peak_slip",
    "mf_peak_slip",
    "peak_slip_error",
    "status",
    "flagged",
)


@dataclasses.dataclass(frozen=True, eq=False)
class TirFitResult:
    """What :func:`fit_tir` returns: one :class:`TirLoadCase` per file and load.

    Attributes:
        cases: in file order, loads in the given order within a file.
        curves: the curve names fitted.
        load_factors: the requested loads, fractions of ``FNOMIN``.
        wall_time_s: reading and fitting, s.
    """

    cases: tuple[TirLoadCase, ...]
    curves: tuple[str, ...]
    load_factors: tuple[float, ...]
    wall_time_s: float

    @property
    def files(self) -> list[str]:
        """The files' labels, in order."""
        return list(dict.fromkeys(c.label for c in self.cases))

    def cases_of(self, label: str) -> list[TirLoadCase]:
        return [c for c in self.cases if c.label == label]

    def fit_time_s(self) -> dict[str, float]:
        """Total fit time per curve type, s."""
        return {n: float(sum(c.fits[n].fit_time_s for c in self.cases)) for n in self.curves}

    def rows(self) -> list[dict[str, Any]]:
        """The long table: one row per file x load x curve (see :data:`_TABLE_FIELDS`)."""
        out = []
        for case in self.cases:
            for name in self.curves:
                f = case.fits[name]
                out.append(
                    {
                        "file": case.label,
                        "pressure_psi": case.pressure_psi,
                        "load_factor": case.load_factor,
                        "load_N": case.load_N,
                        "load_clipped": case.load_clipped,
                        "curve": name,
                        "rmse": f.rmse,
                        "max_abs_error": f.max_abs_error,
                        "peak_mu": f.peak_mu,
                        "mf_peak_mu": case.mf_peak_mu,
                        "peak_mu_error": f.peak_mu_error,
                        "peak_slip": f.peak_slip,
                        "mf_peak_slip": case.mf_peak_slip,
                        "peak_slip_error": f.peak_slip_error,
                        "status": f.fit.status,
                        "flagged": f.flagged,
                    }
                )
        return out

    def csv_text(self) -> str:
        """:meth:`rows` as CSV (header row first)."""
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(_TABLE_FIELDS), lineterminator="\n")
        writer.writeheader()
        for r in self.rows():
            writer.writerow({k: ("" if v is None else v) for k, v in r.items()})
        return buf.getvalue()

    def markdown_long(self) -> str:
        """The long table in markdown: per file x load x curve, errors and peaks."""
        head = ["tire", "Fz [N]", "curve", "rmse", "max err", "mu_pk", "MF mu_pk", "d mu_pk",
                "s_pk", "MF s_pk", "d s_pk", "status"]  # fmt: skip
        lines = ["| " + " | ".join(head) + " |", "|---|---:|---|" + "---:|" * 8 + "---|"]
        for case in self.cases:
            for name in self.curves:
                f = case.fits[name]
                status = f.fit.status + (" (flagged)" if f.flagged else "")
                lines.append(
                    f"| {case.pressure_label} | {case.load_N:.0f} | {name} | {f.rmse:.4f} | "
                    f"{f.max_abs_error:.4f} | {f.peak_mu:.4f} | {case.mf_peak_mu:.4f} | "
                    f"{f.peak_mu_error:+.4f} | {f.peak_slip:.4f} | {case.mf_peak_slip:.4f} | "
                    f"{f.peak_slip_error:+.4f} | {status} |"
                )
        return "\n".join(lines)

    def markdown_wide(self) -> str:
        """One row per file x load: the MF peak, then rmse and fitted peak per curve.

        ``*`` after an rmse: a parameter not identifiable or at a bound; ``!``: solver not
        successful.
        """
        head = ["tire", "Fz [N]", "MF mu_pk", "MF s_pk"]
        for c in self.curves:
            s = SHORT_NAMES.get(c, c)
            head += [f"{s} rmse", f"{s} mu_pk", f"{s} s_pk"]
        lines = ["| " + " | ".join(head) + " |", "|" + "---:|" * len(head)]
        for case in self.cases:
            cells = [case.pressure_label, f"{case.load_N:.0f}", f"{case.mf_peak_mu:.4f}",
                     f"{case.mf_peak_slip:.4f}"]  # fmt: skip
            for c in self.curves:
                f = case.fits[c]
                flag = ("" if f.fit.success else "!") + ("*" if f.flagged else "")
                cells += [f"{f.rmse:.4f}{flag}", f"{f.peak_mu:.4f}", f"{f.peak_slip:.4f}"]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def curve_summary(self) -> dict[str, dict[str, float | int]]:
        """Per curve over all cases: mean/max rmse, max abs error, mean abs peak errors,
        number flagged and not successful."""
        out = {}
        for c in self.curves:
            fs = [case.fits[c] for case in self.cases]
            out[c] = {
                "mean_rmse": float(np.mean([f.rmse for f in fs])),
                "max_rmse": float(np.max([f.rmse for f in fs])),
                "max_abs_error": float(np.max([f.max_abs_error for f in fs])),
                "mean_abs_peak_mu_error": float(np.mean([abs(f.peak_mu_error) for f in fs])),
                "mean_abs_peak_slip_error": float(np.mean([abs(f.peak_slip_error) for f in fs])),
                "n_flagged": sum(f.flagged for f in fs),
                "n_not_successful": sum(not f.fit.success for f in fs),
            }
        return out

    def markdown_summary(self) -> str:
        """:meth:`curve_summary` as a markdown table."""
        lines = ["| curve | mean rmse | max rmse | max abs err | mean abs peak-mu err | "
                 "mean abs peak-slip err | fits flagged (*) | not successful |",
                 "|---|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
        for c, s in self.curve_summary().items():
            lines.append(
                f"| {c} | {s['mean_rmse']:.4f} | {s['max_rmse']:.4f} | "
                f"{s['max_abs_error']:.4f} | {s['mean_abs_peak_mu_error']:.4f} | "
                f"{s['mean_abs_peak_slip_error']:.4f} | {s['n_flagged']} | "
                f"{s['n_not_successful']} |"
            )
        return "\n".join(lines)

    def issues(self) -> list[str]:
        """One line per fit that did not succeed, is flagged or carries notes."""
        return [x for case in self.cases for x in self._issue_lines(case) if x is not None]

    def _issue_lines(self, case: TirLoadCase) -> list[str | None]:
        """Per curve of ``case``, its line of :meth:`issues` (``None``: no issue)."""
        out: list[str | None] = []
        for c in self.curves:
            f = case.fits[c]
            out.append(
                f"{case.pressure_label} {case.load_N:.0f} N {c}: {f.fit.status}; "
                f"not identifiable {f.not_identifiable}; at bound {f.at_bound}; "
                f"notes {list(f.fit.notes)}"
                if not f.fit.success or f.flagged or f.fit.notes
                else None
            )
        return out

    def record(self, samples: bool = True) -> dict[str, Any]:
        """JSON-ready summary of every case (with the samples unless ``samples=False``)."""
        return {
            "curves": list(self.curves),
            "load_factors": list(self.load_factors),
            "fit_time_s_per_curve": self.fit_time_s(),
            "wall_time_s": self.wall_time_s,
            "curve_summary": self.curve_summary(),
            "cases": [c.record(samples) for c in self.cases],
        }

    @property
    def success(self) -> bool:
        """Whether every fit's solver succeeded."""
        return all(f.fit.success for c in self.cases for f in c.fits.values())

    def failures(self) -> list[str]:
        """The lines of :meth:`issues` of the fits whose solver did not succeed."""
        return [
            line
            for case in self.cases
            for c, line in zip(self.curves, self._issue_lines(case), strict=True)
            if line is not None and not case.fits[c].fit.success
        ]

    def metrics(self) -> dict[str, float]:
        """:meth:`curve_summary` flattened to ``{"CURVE.FIGURE": value}``, dimensionless
        (counts as floats)."""
        summary = self.curve_summary()
        return {f"{c}.{k}": float(v) for c, s in summary.items() for k, v in s.items()}

    def metric_definitions(self) -> dict[str, str]:
        """What each key of :meth:`metrics` is."""
        n = len(self.cases)
        return {
            f"{c}.{k}": f"{k.replace('_', ' ')} of curve {c} over the {n} file x load "
            "cases (dimensionless)"
            for c, s in self.curve_summary().items()
            for k in s
        }

    def markdown_report(self, name: str, description: str = "") -> str:
        """The tables of every fit as one markdown page: a heading after ``name``, the
        ``description``, what the data are, then :meth:`markdown_wide`,
        :meth:`markdown_summary` and :meth:`markdown_long` with their legends."""
        loads = "; ".join(
            f"{cs[0].pressure_label}: "
            + ", ".join(
                f"{c.load_N:.0f}" + (f" ({c.load_label})" if c.load_clipped else "") for c in cs
            )
            for cs in (self.cases_of(f) for f in self.files)
        )
        s_max = ", ".join(sorted({f"{c.slip[-1]:g}" for c in self.cases}))
        num_slips = self.cases[0].slip.shape[0] if self.cases else 0
        factors = ", ".join(f"{x:g}" for x in self.load_factors)
        return "\n\n".join(
            [
                f"# {name}: traction curves fitted to .tir Magic Formula Fx0 (braking, mirrored)",
                *([description.strip()] if description.strip() else []),
                f"Data: `-Fx0(-s, Fz) / Fz` of each file's MagicFormula52 on s = -kappa in "
                f"[0, {s_max}] ({num_slips} points), at Fz = {factors} x FNOMIN clipped to "
                f"[FZMIN, FZMAX]. Loads [N]: {loads}.",
                "MF mu_pk / s_pk: the .tir model's own peak (braking side). Per curve: rmse and "
                "max abs error of mu on the samples, fitted peak (`curve.peak()`) and its "
                "difference d = fit - MF. `*` after an rmse: a parameter not identifiable or at "
                "a bound; `!`: solver not successful (details in summary.json).",
                "## Per file and load",
                self.markdown_wide(),
                f"## Per curve, over the {len(self.cases)} file x load cases",
                self.markdown_summary(),
                "## Every fit",
                self.markdown_long(),
            ]
        )

    def to_xarray(self) -> Any:
        """The samples and fits as an xarray Dataset, with units as attributes.

        Returns:
            Dims ``(case, curve, sample)`` (cases in :attr:`cases` order; shorter sample
            sets padded with NaN): ``slip`` (``s = -kappa``) and ``mu`` (``-Fx0(-s) / Fz``)
            per case and sample, ``mu_fit`` per case, curve and sample, ``rmse``,
            ``max_abs_error``, ``peak_mu`` and ``peak_slip`` per case and curve, the MF's own
            ``mf_peak_mu`` and ``mf_peak_slip`` per case, all dimensionless; coordinates
            ``file``, ``pressure_psi`` (NaN: not in the name), ``load_factor`` and
            ``load_N`` (N) per case.
        """
        import xarray as xr

        cases, curves = self.cases, list(self.curves)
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
        pressure = [np.nan if c.pressure_psi is None else c.pressure_psi for c in cases]
        return xr.Dataset(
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
                "pressure_psi": ("case", np.asarray(pressure)),
                "load_factor": ("case", np.asarray([c.load_factor for c in cases])),
                "load_N": ("case", np.asarray([c.load_N for c in cases]), {"units": "N"}),
            },
        )


# --------------------------------------------------------------------------------------
# Fitting


def _open_tir(source: str | os.PathLike[str] | TirFile) -> tuple[TirFile, str]:
    if isinstance(source, TirFile):
        return source, source.path or "<text>"
    s = os.fspath(source)
    stem = s[:-4] if s.endswith(".tir") else s
    if stem in BUILTIN_TIR_FILES and not os.path.exists(s):
        s = builtin_tir(stem)
    return read_tir(s), s


def _label(path: str) -> str:
    name = Path(path).name
    return name[:-4] if name.lower().endswith(".tir") else name


def _number_or_none(tir: TirFile, key: str) -> float | None:
    v = tir.get(key)
    return float(v) if isinstance(v, int | float) else None


def _fit_one(name, slip, mu, mu_pk, s_pk) -> TirCurveFit:
    slope0 = float(mu[1] / slip[1]) if slip[1] > 0 else 10.0
    curve, params, bounds = start_and_bounds(
        name, mu_pk, s_pk, float(mu[-1]), float(slip[-1]), slope0
    )
    t = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fit = fit_curve(curve, slip, mu, params=params, bounds=bounds)
    elapsed = time.perf_counter() - t
    s_fit, mu_fit = (float(x) for x in fit.curve.peak())
    return TirCurveFit(
        name=name,
        fit=fit,
        start={p: float(np.asarray(getattr(curve, p))) for p in params},
        bounds=bounds,
        rmse=fit.rmse,
        max_abs_error=float(np.max(np.abs(fit.residuals))),
        peak_slip=s_fit,
        peak_mu=mu_fit,
        peak_slip_error=s_fit - s_pk,
        peak_mu_error=mu_fit - mu_pk,
        warnings=tuple(sorted({f"{w.category.__name__}: {w.message}" for w in caught})),
        fit_time_s=elapsed,
    )


@float64_entry
def fit_tir(
    sources: Iterable[str | os.PathLike[str] | TirFile] = BUILTIN_TIR_FILES,
    *,
    load_factors: Sequence[float] = DEFAULT_LOAD_FACTORS,
    curves: Sequence[str] = DEFAULT_CURVES,
    num_slips: int = DEFAULT_NUM_SLIPS,
    slip_max: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> TirFitResult:
    """Fit traction curves to the braking ``Fx0`` of ``.tir`` files (see the module docstring).

    Arguments:
        sources: ``.tir`` files: paths, built-in names (:data:`jaxslip.tires.tir.BUILTIN_TIR_FILES`)
            or :class:`jaxslip.tires.tir.TirFile` objects.
        load_factors: loads as fractions of each file's ``FNOMIN``, clipped to its
            ``[FZMIN, FZMAX]`` (each > 0).
        curves: curve names, each in :data:`FIT_RECIPES`.
        num_slips: samples on ``[0, s_max]`` (>= 10).
        slip_max: ``s_max``, in ``(0, -KPUMIN]``; default ``min(-KPUMIN, 1)``.
        progress: called with a message before each file and load.

    Returns:
        A :class:`TirFitResult`.

    Raises:
        ValueError: an unknown curve, a bad load factor or slip range, a file without a
            braking slip range; :class:`jaxslip.tires.tir.TirFormatError` for a bad file.
    """
    curves = tuple(curves)
    for c in curves:
        if c not in FIT_RECIPES:
            raise ValueError(
                f"no start recipe for curve {c!r}; fit_tir fits: {', '.join(FIT_RECIPES)}"
            )
    load_factors = tuple(float(x) for x in load_factors)
    if not load_factors or not all(np.isfinite(x) and x > 0 for x in load_factors):
        raise ValueError(f"load_factors must be finite and > 0, got {load_factors}")
    if not (isinstance(num_slips, int) and num_slips >= 10):
        raise ValueError(f"num_slips must be an integer >= 10, got {num_slips!r}")
    t0 = time.perf_counter()
    cases = []
    for source in sources:
        tir, path = _open_tir(source)
        label = _label(path)
        mf = MagicFormula52.from_tir(tir)
        kpumin, kpumax = tir.number("KPUMIN"), tir.number("KPUMAX")
        if not kpumin < 0:
            raise ValueError(f"{path}: KPUMIN = {kpumin:g}: the file has no braking slip range")
        s_max = min(-kpumin, 1.0) if slip_max is None else float(slip_max)
        if not (0 < s_max <= -kpumin):
            raise ValueError(f"slip_max must be in (0, -KPUMIN = {-kpumin:g}], got {s_max:g}")
        if kpumax > 0:  # the reference peak on the braking side only, as the data
            mf = eqx.tree_at(lambda m: m.KPUMAX, mf, np.asarray(0.0))
        slip = np.linspace(0.0, s_max, num_slips)
        fnom, fzmin, fzmax = (tir.number(k) for k in ("FNOMIN", "FZMIN", "FZMAX"))
        match = _PSI_RE.search(label)
        for lf in load_factors:
            if progress is not None:
                progress(f"{label} at {lf:g} FNOMIN")
            fz_req = lf * fnom
            fz = float(np.clip(fz_req, fzmin, fzmax))
            mu = -np.asarray(mf.fx0(-slip, fz)) / fz  # mirrored braking data
            k_pk, m_pk = (float(x) for x in mf.longitudinal_peak(fz))
            s_pk, mu_pk = -k_pk, -m_pk
            fits = {c: _fit_one(c, slip, mu, mu_pk, s_pk) for c in curves}
            cases.append(
                TirLoadCase(
                    source=path,
                    label=label,
                    pressure_psi=float(match.group(1)) if match else None,
                    inflation_pressure=_number_or_none(tir, "INFLATION_PRESSURE"),
                    load_factor=lf,
                    load_requested_N=fz_req,
                    load_N=fz,
                    FNOMIN=fnom,
                    FZMIN=fzmin,
                    FZMAX=fzmax,
                    mf_peak_slip=s_pk,
                    mf_peak_mu=mu_pk,
                    slip=slip,
                    mu=mu,
                    fits=fits,
                )
            )
    return TirFitResult(tuple(cases), curves, load_factors, time.perf_counter() - t0)
