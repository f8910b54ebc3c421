"""The result of a traction-curve fit, :class:`CurveFit`, and the warnings it issues."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import optimistix as optx

from jaxslip._fields import json_ready as _plain
from jaxslip._precision import float64_mode
from jaxslip.identification._least_squares import _correlation_table, _relative
from jaxslip.tires.traction import TRACTION_CURVES, AbstractTractionCurve


class IdentifiabilityWarning(UserWarning):
    """A fitted parameter is not identifiable from the data (ill-conditioned Fisher
    information, large relative standard error, or near-perfect correlation)."""


class ParameterAtBoundWarning(UserWarning):
    """A fitted parameter ended at one of its bounds: its standard error is not meaningful."""


_RESULT_NAMES = {int(item._value): name for name, item in optx.RESULTS._name_to_item.items()}

METRICS = {
    "rmse": "root mean square of curve(slip) - mu over the samples (dimensionless)",
    "max_abs_error": "max |curve(slip) - mu| over the samples (dimensionless)",
    "cost": "0.5 * sum(w r^2) at the optimum",
    "initial_cost": "0.5 * sum(w r^2) at the start values",
    "condition_number": "condition number of the magnitude-scaled Fisher information",
    "num_steps": "optimiser steps (summed over the re-solves after pinning at bounds)",
    "peak_slip": "slip at the fitted curve's peak, curve.peak()[0] (dimensionless)",
    "peak_mu": "mu at the fitted curve's peak (dimensionless)",
}
"""The key figures of :meth:`CurveFit.metrics`, by name: how each is computed, with units."""


@dataclasses.dataclass(frozen=True, eq=False)
class CurveFit:
    """The result of :func:`fit_curve`.

    Attributes:
        curve: the fitted curve module (start curve with the fitted fields replaced).
        param_names: the fitted fields, in the order of the matrices below.
        values: fitted value per parameter.
        result: the optimistix result (``optx.RESULTS``); see :attr:`success`, :attr:`status`
            and :attr:`message`.
        num_steps: solver steps taken (summed over the re-solves after pinning at bounds).
        residuals: ``curve(slip) - mu`` at the optimum (unweighted), flattened.
        rmse: root mean square of :attr:`residuals` (unweighted).
        cost: ``0.5 * sum(w r**2)`` at the optimum; ``initial_cost`` at the start.
        num_samples: samples with a positive weight, ``n``; ``dof = n - p``.
        sigma2: the noise variance of unit weight: ``sigma**2`` if ``sigma`` was given (1 for a
            per-sample ``sigma``), else ``sum(w r**2) / dof`` (NaN if ``dof == 0``).
        jacobian: ``d (sqrt(w) r) / d theta`` at the optimum, shape ``(n_samples, p)``.
        fisher_information: ``J^T W J``, shape ``(p, p)``, in the parameters' own units.
        covariance: ``sigma2 (J^T W J)^-1``, shape ``(p, p)``; rows and columns of parameters in
            an exact null direction are ``inf`` (diagonal) / NaN.
        standard_errors: ``sqrt(diag(covariance))`` per parameter.
        correlation: correlation matrix, shape ``(p, p)``.
        condition_number: of the magnitude-scaled Fisher information ``D F D``.
        identifiable: per parameter, whether it passed the identifiability checks.
        identifiability_issues: one line per problem found (also issued as an
            :class:`IdentifiabilityWarning`).
        at_bound: per parameter, ``"lower"``, ``"upper"`` or ``None``.
        notes: other remarks (parameters at bounds, fitted values outside the curve's own
            validity checks, undetermined ``sigma2``).
        bounds: the bounds used, per parameter, ``(lo, hi)`` with ``None`` for no bound.
    """

    curve: AbstractTractionCurve
    param_names: tuple[str, ...]
    values: dict[str, float]
    result: optx.RESULTS
    num_steps: int
    residuals: np.ndarray
    rmse: float
    cost: float
    initial_cost: float
    num_samples: int
    dof: int
    sigma2: float
    jacobian: np.ndarray
    fisher_information: np.ndarray
    covariance: np.ndarray
    standard_errors: dict[str, float]
    correlation: np.ndarray
    condition_number: float
    identifiable: dict[str, bool]
    identifiability_issues: tuple[str, ...]
    at_bound: dict[str, str | None]
    notes: tuple[str, ...]
    bounds: dict[str, tuple[float | None, float | None]]

    @property
    def success(self) -> bool:
        """Whether the solver reported success."""
        return self.result_code == 0

    @property
    def result_code(self) -> int:
        return int(np.asarray(self.result._value))

    @property
    def status(self) -> str:
        """optimistix result name: ``"successful"``, ``"nonlinear_max_steps_reached"``, ..."""
        return _RESULT_NAMES[self.result_code]

    @property
    def message(self) -> str:
        """optimistix's message for the result (empty on success)."""
        return optx.RESULTS._index_to_message[self.result_code]

    @property
    def all_identifiable(self) -> bool:
        return all(self.identifiable.values())

    def correlation_of(self, a: str, b: str) -> float:
        """Correlation between two fitted parameters, by name."""
        i, j = self.param_names.index(a), self.param_names.index(b)
        return float(self.correlation[i, j])

    def summary(self) -> str:
        """A human-readable table of the fit."""
        lines = [
            f"{type(self.curve).__name__} fit: {self.status} in {self.num_steps} steps, "
            f"rmse {self.rmse:.4g}, n={self.num_samples}, dof={self.dof}, "
            f"cond(scaled Fisher)={self.condition_number:.3g}"
        ]
        width = max(len(n) for n in self.param_names)
        for n in self.param_names:
            flag = "" if self.identifiable[n] else "  NOT IDENTIFIABLE"
            if self.at_bound[n]:
                flag += f"  at {self.at_bound[n]} bound"
            lines.append(
                f"  {n:<{width}} = {self.values[n]: .6g} +- {self.standard_errors[n]:.3g}{flag}"
            )
        lines += [f"  issue: {s}" for s in self.identifiability_issues]
        lines += [f"  note: {s}" for s in self.notes]
        return "\n".join(lines)

    def to_dict(self, start: AbstractTractionCurve | None = None) -> dict[str, Any]:
        """The fit as plain JSON-ready values (floats, lists, ``None`` for NaN or inf):
        status, values, standard errors, relative standard errors, the correlation table,
        identifiability, bounds and the residual statistics; with ``start``, its values
        of the fitted parameters."""
        out = {
            "status": self.status,
            "message": self.message,
            "values": {p: _plain(v) for p, v in self.values.items()},
            "standard_errors": {p: _plain(v) for p, v in self.standard_errors.items()},
            "relative_standard_errors": {
                p: _relative(self.standard_errors[p], self.values[p]) for p in self.param_names
            },
            "correlation": _correlation_table(self.param_names, self.correlation),
            "condition_number": _plain(self.condition_number),
            "identifiable": dict(self.identifiable),
            "identifiability_warnings": list(self.identifiability_issues),
            "at_bound": dict(self.at_bound),
            "notes": list(self.notes),
        }
        if start is not None:
            out["start"] = {p: _plain(getattr(start, p)) for p in self.param_names}
        out |= {
            "bounds": {p: list(b) for p, b in self.bounds.items()},
            "num_samples": self.num_samples,
            "dof": self.dof,
            "sigma2": _plain(self.sigma2),
            "rmse": _plain(self.rmse),
        }
        return out

    def metrics(self) -> dict[str, float]:
        """The fit's key figures as plain floats: those of :data:`METRICS` (the fitted
        curve's peak among them), then per fitted parameter ``NAME`` (its value) and
        ``NAME_se`` (its standard error)."""
        with float64_mode():  # the peak's search is as exact as the fit
            peak_s, peak_m = (float(x) for x in self.curve.peak())
        out = {
            "rmse": self.rmse,
            "max_abs_error": float(np.max(np.abs(self.residuals))),
            "cost": self.cost,
            "initial_cost": self.initial_cost,
            "condition_number": self.condition_number,
            "num_steps": float(self.num_steps),
            "peak_slip": peak_s,
            "peak_mu": peak_m,
        }
        for p in self.param_names:
            out[p] = self.values[p]
            out[f"{p}_se"] = self.standard_errors[p]
        return out

    def curve_spec(self) -> dict[str, Any]:
        """The fitted curve as a registry mapping, ``{"model": NAME, FIELD: VALUE, ...}``
        (JSON-ready; the form of a config's ``curve`` section, so a fit can start another
        config)."""
        fields = dataclasses.fields(self.curve)
        return {
            "model": TRACTION_CURVES.name_of(self.curve),
            **{
                f.name: _plain(getattr(self.curve, f.name))
                for f in fields
                if f.init and not f.name.startswith("_")
            },
        }
