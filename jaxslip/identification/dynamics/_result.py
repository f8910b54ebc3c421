"""The result of a dynamics fit, :class:`DynamicsFit`."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
import optimistix as optx

from jaxslip._fields import json_ready as _plain
from jaxslip.identification import _least_squares as _lsq
from jaxslip.identification.dynamics._paths import _get, _parts
from jaxslip.vehicles.base import AbstractVehicleModel

_RESULT_NAMES = {int(item._value): name for name, item in optx.RESULTS._name_to_item.items()}

METRICS = {
    "cost": "0.5 * sum of squared normalised (+ continuity) residuals at the optimum",
    "initial_cost": "the same at the start values",
    "condition_number": "condition number of the magnitude-scaled Fisher information",
    "num_steps": "Levenberg-Marquardt steps",
    "continuity_defect": "max scaled continuity defect at segment joints (0: single shooting)",
    "sigma2": "noise variance of unit weight (1 when every channel's sigma is given)",
}
"""The key figures of :meth:`DynamicsFit.metrics` besides the per-channel and
per-parameter ones, by name: how each is computed."""


@dataclasses.dataclass(frozen=True, eq=False)
class DynamicsFit:
    """The result of :func:`fit_dynamics`.

    Attributes:
        model: the fitted model (start model with the fitted parameters replaced).
        param_names: the fitted paths; ``values`` / ``standard_errors`` by path (float for a
            scalar parameter, an array for an array parameter).
        element_names: one name per fitted scalar (``"plant.wheel_loads[1]"``), the order of
            :attr:`covariance`.
        result: optimistix result; see :attr:`success`, :attr:`status`.
        num_steps: Levenberg-Marquardt steps.
        method: ``"single"`` or ``"multiple"``; ``n_segments`` used.
        rmse: per channel, the unnormalised RMS of ``model - data``.
        cost, initial_cost: ``0.5 * sum(r**2)`` of all (normalised + continuity) residuals.
        continuity_defect: max over segment joints and states of ``|y_end - s_next| / scale``
            (0 for single shooting).
        segment_states: the fitted segment initial states, shape ``(S, num_states)``.
        num_samples, dof, sigma2: data residuals ``n``, ``n - p``, and the noise variance of
            unit weight.
        covariance, standard_errors, correlation, condition_number: Gauss-Newton (of the
            parameters, segment states marginalised).
        jacobian: d(normalised data residuals)/d(parameter elements) at the optimum
            (single shooting: total derivative through the solve).
        y0: the initial state used (``(R, num_states)`` for ``R`` runs).
        models: the fitted model of each run (``model`` is run 0's).
        residuals: normalised ``(model - data) / sigma``, shape ``(R, n_max, C)`` (NaN
            past a shorter run's end), channels in the order of :attr:`channels`.
    """

    model: AbstractVehicleModel
    param_names: tuple[str, ...]
    element_names: tuple[str, ...]
    values: dict[str, Any]
    result: optx.RESULTS
    num_steps: int
    method: str
    n_segments: int
    rmse: dict[str, float]
    cost: float
    initial_cost: float
    continuity_defect: float
    segment_states: np.ndarray
    num_samples: int
    dof: int
    sigma2: float
    jacobian: np.ndarray
    covariance: np.ndarray
    standard_errors: dict[str, Any]
    correlation: np.ndarray
    condition_number: float
    y0: np.ndarray
    models: tuple = ()
    residuals: np.ndarray | None = None
    channels: tuple[str, ...] = ()

    @property
    def result_code(self) -> int:
        return int(np.asarray(self.result._value))

    @property
    def success(self) -> bool:
        return self.result_code == 0

    @property
    def status(self) -> str:
        return _RESULT_NAMES[self.result_code]

    def summary(self) -> str:
        lines = [
            f"{type(self.model).__name__} {self.method}-shooting fit: {self.status} in "
            f"{self.num_steps} steps, cost {self.cost:.6g} (start {self.initial_cost:.6g}), "
            f"n={self.num_samples}, dof={self.dof}"
        ]
        for n in self.param_names:
            lines.append(f"  {n} = {self.values[n]} +- {self.standard_errors[n]}")
        for c, v in self.rmse.items():
            lines.append(f"  rmse[{c}] = {v:.4g}")
        if self.method == "multiple":
            lines.append(f"  max continuity defect {self.continuity_defect:.3g}")
        return "\n".join(lines)

    def to_dict(self, start: AbstractVehicleModel | None = None) -> dict[str, Any]:
        """The fit as plain JSON-ready values (floats, lists, ``None`` for NaN or inf):
        status, method, values, standard errors, relative standard errors, the
        correlation table of the fitted elements, the residual statistics and costs; with
        ``start``, its values of the fitted parameters."""
        out = {
            "status": self.status,
            "method": self.method,
            "n_segments": self.n_segments,
            "values": {p: _plain(v) for p, v in self.values.items()},
            "standard_errors": {p: _plain(v) for p, v in self.standard_errors.items()},
            "relative_standard_errors": {
                p: _lsq._relative(self.standard_errors[p], self.values[p])
                for p in self.param_names
                if np.ndim(self.values[p]) == 0
            },
        }
        if start is not None:
            out["start"] = {p: _plain(np.asarray(_get(start, _parts(p)))) for p in self.param_names}
        return out | {
            "correlation": _lsq._correlation_table(self.element_names, self.correlation),
            "condition_number": _plain(self.condition_number),
            "rmse": {c: _plain(v) for c, v in self.rmse.items()},
            "num_samples": self.num_samples,
            "dof": self.dof,
            "sigma2": _plain(self.sigma2),
            "cost": _plain(self.cost),
            "initial_cost": _plain(self.initial_cost),
            "continuity_defect": _plain(self.continuity_defect),
        }

    def metrics(self, channels: Sequence[str] | None = None) -> dict[str, float]:
        """The fit's key figures as plain floats: those of :data:`METRICS`, then per data
        channel ``rmse_CHANNEL`` (:attr:`rmse`, in the channel's unit) and per fitted
        scalar parameter ``PATH`` (its value) and ``PATH_se`` (its standard error), in the
        parameter's unit.

        Arguments:
            channels: the order of the ``rmse_CHANNEL`` figures (default: :attr:`rmse`'s,
                the channels sorted by name).
        """
        out = {
            "cost": self.cost,
            "initial_cost": self.initial_cost,
            "condition_number": self.condition_number,
            "num_steps": float(self.num_steps),
            "continuity_defect": self.continuity_defect,
            "sigma2": self.sigma2,
            **{f"rmse_{c}": float(self.rmse[c]) for c in (channels or self.rmse)},
        }
        for p in self.param_names:
            v, s = self.values[p], self.standard_errors[p]
            if np.ndim(v) == 0:  # an array parameter has no scalar figure
                out[p], out[f"{p}_se"] = float(v), float(s)
        return out
