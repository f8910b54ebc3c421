"""Which physical effect is the model missing? Screening candidate effects against a run.

:func:`screen_effects` is the first step of the discrepancy workflow: it fits the baseline
model, then each candidate effect of :mod:`jaxslip.effects` added to it (baseline
parameters refitted together with the effect's own), all by :func:`jaxslip.fit_dynamics`
through the ODE, and ranks the candidates by the Bayesian information criterion of the
normalised residuals::

    chi2 = sum_i ((h_i - d_i) / sigma_i)^2,     BIC = chi2 + k ln(n)

(``k`` fitted parameters, ``n`` residuals; with known noise ``sigma`` the log-likelihood is
``-chi2 / 2`` up to a constant). A candidate *explains* the discrepancy when it lowers the
BIC by more than ``10`` against the baseline (strong evidence) and its residuals are at the
noise floor: ``chi2`` within ``3 sqrt(2 dof)`` of ``dof`` (the chi-square test's normal
approximation).

Not yet here (see the issue): several runs with held-out validation, greedy addition of a
second effect, the residual-window analysis, the sparse-regression fallback, and vmapping
the candidate fits (each candidate is now its own compiled fit).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from . import effects as fx
from .identify import fit_dynamics
from .models.augmented import AugmentedOmniRobot, AugmentedWheel
from .models.omni_robot import OmniRobot
from .models.single_wheel import SingleWheel
from .simulation import SolverConfig

__all__ = ["CandidateFit", "Screening", "screen_effects", "candidate_effects"]

BIC_EVIDENCE = 10.0
"""BIC drop that counts as strong evidence for a candidate (Kass & Raftery)."""


@dataclasses.dataclass(frozen=True)
class CandidateFit:
    """One fitted model of a screening.

    Attributes:
        effect: the effect's id (``"baseline"`` for the model without one), with the sensor
            channel for sensor effects (``"sensor_bias:v"``).
        values, standard_errors: fitted parameters by dotted path.
        chi2, dof, n, k: chi-square of the normalised residuals, degrees of freedom,
            residuals, fitted parameters.
        bic: ``chi2 + k ln(n)``; ``delta_bic`` against the baseline.
        noise_floor_z: ``(chi2 - dof) / sqrt(2 dof)`` (about N(0, 1) at the noise floor).
        success, status: of the fit (a fit that used all its steps is still ranked, by
            the best point it reached, and says so in ``status``).
        usable: the fit produced a solution (its start solved).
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

    @property
    def at_noise_floor(self) -> bool:
        return self.noise_floor_z < 3.0


@dataclasses.dataclass(frozen=True)
class Screening:
    """The result of :func:`screen_effects`: the baseline and the candidates, best first."""

    baseline: CandidateFit
    candidates: list[CandidateFit]

    @property
    def best(self) -> CandidateFit | None:
        """The best candidate if it explains the discrepancy (see the module docstring)."""
        ok = [c for c in self.candidates if c.usable]
        if not ok:
            return None
        c = ok[0]
        return c if c.delta_bic < -BIC_EVIDENCE else None

    @property
    def verdict(self) -> str:
        b = self.best
        if self.baseline.at_noise_floor and b is None:
            return "the baseline is at the noise floor: no missing effect found"
        if b is None:
            return "the baseline misfits, and no single candidate explains it"
        floor = "at" if b.at_noise_floor else "not yet at"
        return (
            f"missing effect: {b.effect} (delta BIC {b.delta_bic:.1f}; residuals {floor} the "
            "noise floor)"
        )

    def table(self) -> str:
        rows = [self.baseline, *self.candidates]
        lines = [
            "| model | chi2/dof | delta BIC | noise-floor z | fitted |",
            "|---|---|---|---|---|",
        ]
        for c in rows:
            fitted = ", ".join(
                f"{p.split('.')[-1]}={_fmt(v)}" for p, v in c.values.items() if "effects" in p
            )
            lines.append(
                f"| {c.effect} | {c.chi2 / max(c.dof, 1):.3f} | {c.delta_bic:.1f} | "
                f"{c.noise_floor_z:.1f} | {fitted} |"
            )
        return "\n".join(lines)


def _fmt(v):
    a = np.asarray(v)
    return f"{float(a):.4g}" if a.ndim == 0 else str(np.round(a, 4).tolist())


def candidate_effects(model, channels: Sequence[str]) -> list[fx.AbstractEffect]:
    """Every library effect applicable to ``model``, at its neutral values where it has them
    (else its defaults: torque saturation, actuator lag): sensor effects once per measured
    channel; masses set to the model's."""
    robot = isinstance(model, OmniRobot)
    out = []
    for name in fx.EFFECTS.names():
        cls = fx.EFFECTS[name]
        if robot and cls is fx.LoadTransfer:
            continue  # not modelled for the robot
        kw = {"mass": model.mass} if "mass" in cls.parameters else {}
        kw.update(cls.neutral)  # start where the effect is absent, where it can be
        if cls.kind == "sensor":
            out += [cls(channel=c, **cls.neutral) for c in channels]
        else:
            out.append(cls(**kw))
    return out


def _label(e: fx.AbstractEffect) -> str:
    eid = fx.effect_id(e)
    return f"{eid}:{e.channel}" if e.kind == "sensor" else eid


def screen_effects(
    model: SingleWheel | OmniRobot,
    ts: Any,
    data: Mapping[str, Any],
    *,
    sigma: Mapping[str, Any] | float,
    params: Sequence[str],
    candidates: Sequence[fx.AbstractEffect] | None = None,
    y0: Any = None,
    config: SolverConfig | None = None,
    max_steps: int = 200,
) -> Screening:
    """Fit the baseline and each candidate effect added to it; rank by BIC.

    Arguments:
        model: the baseline vehicle (a :class:`SingleWheel` or an open-loop
            :class:`OmniRobot`), its parameters the start of every fit.
        ts, data, sigma: the run (as for :func:`jaxslip.fit_dynamics`); ``sigma`` must be
            given (the criteria need the noise level).
        params: the baseline's free parameters (paths into ``model``: ``curve.mu_peak``).
        candidates: effects at their start values (default :func:`candidate_effects`).
        y0: the baseline's initial state (the effects' own states are appended).
        config: the solve (default forward mode, Rodas4 at rtol 1e-8).
        max_steps: Levenberg-Marquardt steps per fit.
    """
    if isinstance(model, SingleWheel):
        wrap = AugmentedWheel
    elif isinstance(model, OmniRobot):
        wrap = AugmentedOmniRobot
    else:
        raise TypeError(f"model must be a SingleWheel or an OmniRobot, got {type(model).__name__}")
    if sigma is None:
        raise ValueError("sigma: screening needs the noise level of every channel")
    candidates = (
        list(candidate_effects(model, list(data))) if candidates is None else list(candidates)
    )
    config = config or SolverConfig(solver="Rodas4", rtol=1e-8, atol=1e-10, adjoint="forward")
    base_params = [f"base.{p}" for p in params]
    # Fit what the sensors report (the augmented models' `<channel>_measured` outputs), so
    # that sensor effects act on the comparison and dynamics effects on the motion.
    data = {f"{c}_measured": v for c, v in data.items()}
    if isinstance(sigma, Mapping):
        sigma = {f"{c}_measured": v for c, v in sigma.items()}
    y0_base = np.asarray(model.default_initial_state() if y0 is None else y0)

    def fit(effects, start=model):
        m = wrap(start, tuple(effects))
        extra = [f"effects.0.{p}" for e in effects for p in type(e).fitted_parameters()]
        y0_all = np.concatenate([y0_base, np.asarray(m.default_initial_state())[len(y0_base) :]])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # identifiability warnings are in the result
            try:
                f = fit_dynamics(m, ts, data, params=base_params + extra, sigma=sigma, y0=y0_all,
                                 config=config, max_steps=max_steps)  # fmt: skip
            except ValueError as e:  # a start whose solve fails
                return None, str(e)
        return f, ""

    def record(label, f, msg, k_base=None):
        if f is None:
            nan = float("nan")
            return CandidateFit(
                label, {}, {}, nan, 0, 0, 0, math.inf, math.inf, nan, False, msg, usable=False
            )
        chi2 = 2.0 * f.cost
        n, k = f.num_samples, len(f.element_names)
        dof = max(n - k, 1)
        return CandidateFit(
            effect=label,
            values=dict(f.values),
            standard_errors=dict(f.standard_errors),
            chi2=chi2,
            dof=dof,
            n=n,
            k=k,
            bic=chi2 + k * math.log(n),
            delta_bic=0.0 if k_base is None else chi2 + k * math.log(n) - k_base,
            noise_floor_z=(chi2 - dof) / math.sqrt(2 * dof),
            success=bool(f.success),
            status=f.status,
        )

    f0, msg0 = fit(())
    baseline = record("baseline", f0, msg0)
    if not baseline.usable:
        raise ValueError(f"the baseline fit failed: {msg0}")
    rows = []
    for e in candidates:
        # Warm start from the baseline's optimum: a nested model can then only do better.
        f, msg = fit((e,), f0.model.base)
        rows.append(record(_label(e), f, msg, baseline.bic))
    rows.sort(key=lambda c: (not c.usable, c.bic))
    return Screening(baseline=baseline, candidates=rows)
