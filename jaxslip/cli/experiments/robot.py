"""Experiment kind ``robot``: Balakrishna & Ghosal's three-omni-wheel robot in closed loop.

The plant is ``jaxslip.OmniRobot`` (with slip, eq. (5)-(11)) or ``jaxslip.IdealOmniRobot``
(rolling without slip, eq. (13)), under the Cartesian PID law (eq. (14)-(15)) or the
model-based law (eq. (16)), tracking a reference path; all three in one
``jaxslip.ClosedLoop``. Config (besides the common ``name``, ``time``, ``solver``,
``sweep``, ``output``)::

    model:
      plant: slip            # slip (OmniRobot) | ideal (IdealOmniRobot)
      L: 0.5                 # m, wheel distance from the centre
      radius: 0.1            # m
      mass: 50.0             # kg
      inertia: 5.0           # kg m^2, body about the vertical
      wheel_inertia: 2.0     # kg m^2, per wheel
      wheel_loads: null      # N, [N1, N2, N3]; null -> M g / 3 each (not in the paper)
      slip_eps: 0.01         # rad/s
      gravity: 9.80665       # m/s^2 (only for the default wheel_loads)
      traction: {model: piecewise_linear, mu_peak: 0.8}     # any jaxslip.TRACTION_CURVES
    controller:
      law: model_based       # pid | model_based
      kp: 2.0                # scalar or per-axis [x, y, psi]
      kv: null               # null -> 2 sqrt(kp) (per member, also when kp is swept)
      ki: null               # pid only; null -> 0
      frame: body            # body | paper (see jaxslip.control.laws)
    reference: {path: circle, radius: 2.0, period: 20.0}    # any jaxslip.REFERENCES
    initial_state:
      start: rest            # rest | on_reference
      offset: [0.0, 0.0, 0.0]  # m, m, rad
      speed_fraction: null   # if set: start rolling at this fraction of the reference speed
    compare:                 # optional: figures from a paper, one per member
      table: table1
      source: Balakrishna & Ghosal (1995), Table I
      paper: {max_radial_error_m: [0.15, 0.58, 1.71]}
    sweep: {grid: {...}, zip: {...}, chunk_size: 64}
    executor: {kind: in_process}   # optional: in_process | processes | dask (see ExecutorConfig)
    output: {plots: [...], dpi: 150, keep_trajectories: null}

**How members are solved.** Every run, swept or not, goes through ``jaxslip.sweep``: the
members are solved ``sweep.chunk_size`` at a time in one compiled, vmapped solve, into the
resumable store ``DIR/sweep.zarr`` (a chunk's data is on disk before its done flag, so a
killed run resumes where it stopped; a different config there is refused). The builder
:class:`RobotBuilder` turns the swept scalars into a ``ClosedLoop`` inside the trace: it
holds the config's numbers as arrays and calls the library constructors, so derived
values follow the swept ones (``kv = 2 sqrt(kp)``, the default wheel loads from the mass).
Only numeric scalar keys of ``model``, ``controller`` and ``reference`` (and
``initial_state.speed_fraction``) can be swept.

Each member is reduced to ``jaxslip.control.metrics.tracking_metrics`` inside its chunk;
trajectories are kept (in the store, and named in ``trajectories.zarr``) when there are
at most 64 members or ``output.keep_trajectories: true``. With trajectories and the
model-based law on the slipping robot, the error dynamics of eq. (17)-(22) are evaluated
(``jaxslip.control.analysis.error_dynamics``) and summarised per member.

Plots: ``xy_time`` (x(t), y(t) and the tracking error beside the reference, like Fig. 5 and
6 of the paper), ``paths``, ``error_dynamics`` (the Lyapunov bound ``||A^-1 D||`` against
``||Y||``, and the traction margin, over time) and, for a two-axis grid sweep,
``heatmap`` (max radial error over the grid, log colour scale, failed members marked).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import equinox as eqx
import numpy as np
from pydantic import Field, PlainValidator, field_validator

import jaxslip
from jaxslip.cli.config import (
    SPEC_BASES,
    Allowed,
    ExecutorConfig,
    ExperimentConfig,
    Finite,
    Flag,
    Integer,
    KindSolverSection,
    ModuleSpec,
    OutputConfig,
    Plan,
    StrictModel,
    SweepConfig,
    Text,
    _bounds_text,
    _fail,
    _fail_at,
    _finite_number,
    _got,
    registry_field,
)
from jaxslip.cli.errors import Problem, UsageError
from jaxslip.cli.experiments.base import EXPERIMENTS, Experiment, MemberStatus, RunResult

__all__ = [
    "METRIC_DEFINITIONS",
    "ERROR_DYNAMICS_DEFINITIONS",
    "ClosedLoopConfig",
    "RobotBuilder",
    "RobotConfig",
    "RobotExperiment",
    "SWEEP_STORE",
    "KEEP_TRAJECTORIES_UP_TO",
]

SWEEP_STORE = "sweep.zarr"
"""The resumable store of ``jaxslip.sweep`` in the output folder."""

KEEP_TRAJECTORIES_UP_TO = 64
"""With ``output.keep_trajectories: null``, trajectories are kept up to this many members."""

_SINGLE = "member_index"
"""Parameter name of the one-member "sweep" of a config without a sweep section."""

METRIC_DEFINITIONS = {
    "max_radial_error_m": (
        "max over the save grid of |R_d - |(x, y) - c|| (Table I; circle references only, "
        "else null), m"
    ),
    "rms_tracking_error_m": "RMS over the save grid of |(x, y) - (x_d, y_d)|, m",
    "peak_abs_slip": "largest |lambda_i| over wheels and save times (slip plant only)",
    "peak_abs_torque_Nm": "largest |tau_i| over wheels and save times, N m",
    "time_beyond_peak_s": (
        "time with any wheel's |lambda| above the traction curve's peak slip, s (trapezoidal "
        "rule on the save grid, so resolved to about one save interval; slip plant only)"
    ),
}
"""Key figures per member (``jaxslip.control.metrics.tracking_metrics``), as in ``summary.json``."""

ERROR_DYNAMICS_DEFINITIONS = {
    "max_lyapunov_bound": (
        "max over time of ||[A]^-1 D|| = ||K_p^-1 f_d|| (eq. (21)); ||Y|| decreases while "
        "it is above this bound (mixed units of (E, Edot), as in the paper)"
    ),
    "max_error_norm": "max over time of ||Y|| = ||(E, Edot)|| (eq. (19))",
    "min_traction_margin": (
        "min over wheels and time of 1 - |F_req| / (mu_peak N_i), F_req the traction for zero "
        "disturbance (eq. (22)); negative: the ground cannot give it"
    ),
    "fraction_negative_margin": (
        "fraction of [t0, t1] during which some wheel's traction margin is negative "
        "(trapezoidal rule on the save grid)"
    ),
}
"""Error-dynamics figures per member (model-based law on the slipping robot)."""

_OUTPUT_UNITS = {
    **{f"slip{i}": "1" for i in (1, 2, 3)},
    **{f"traction{i}": "N" for i in (1, 2, 3)},
    "kinetic_energy": "J",
    **{f"tau{i}": "N m" for i in (1, 2, 3)},
    "x_ref": "m",
    "y_ref": "m",
    "psi_ref": "rad",
    "ex": "m",
    "ey": "m",
    "epsi": "rad",
    "tracking_error": "m",
    "radial_error": "m",
}
_ED_UNITS = {
    "lyapunov_bound": "mixed: (m, m, rad, m/s, m/s, rad/s)",
    "error_norm": "mixed: (m, m, rad, m/s, m/s, rad/s)",
    **{f"traction_margin{i}": "1" for i in (1, 2, 3)},
    **{f"required_traction{i}": "N" for i in (1, 2, 3)},
    "f_d_x": "m/s^2",
    "f_d_y": "m/s^2",
    "f_d_psi": "rad/s^2",
}
_STATE_NAMES = (
    "X", "Y", "psi", "V1", "V2", "psidot", "theta1", "theta2", "theta3",
    "thetadot1", "thetadot2", "thetadot3", "int_ex", "int_ey", "int_epsi",
)  # fmt: skip
# Keys of summary.json written by the runner, which a comparison table must not replace.
_SUMMARY_KEYS = (
    "name", "description", "experiment", "status", "n_members", "n_failed", "config_file",
    "out_dir", "started", "finished", "versions", "platform", "time", "solver", "sweep",
    "members", "failures", "metric_definitions", "files", "plots_requested", "plots_error",
    "wall_time_s", "member_extra", "sweep_run", "compare", "error_dynamics_definitions",
)  # fmt: skip


# --------------------------------------------------------------------------------------
# Field types


def Gain(*, gt: float | None = None, ge: float | None = None, optional: bool = False) -> Any:
    """A controller gain: a finite number, or a list of 3 (per axis ``x, y, psi``)."""
    bounds = _bounds_text(gt, ge, None, None, "")
    one = "a finite number" + (f" {bounds}" if bounds else "")
    desc = f"{one}, or a list of 3 such numbers (x, y, psi)"
    if optional:
        desc = f"null or {desc}"

    def check(v: Any) -> float | list[float] | None:
        if v is None and optional:
            return None
        if isinstance(v, list):
            if len(v) != 3:
                raise _fail(f"must be {desc}, got a list of {len(v)}")
            bad = [
                ((i,), f"must be {one}, got {_got(x)}", x)
                for i, x in enumerate(v)
                if _finite_number(x, gt=gt, ge=ge) is None
            ]
            if bad:
                raise _fail_at("gain", bad)
            return [float(x) for x in v]
        x = _finite_number(v, gt=gt, ge=ge)
        if x is None:
            raise _fail(f"must be {desc}, got {_got(v)}")
        return x

    return Annotated[float | list[float] | None, PlainValidator(check), Allowed(desc)]


def Triple(*, ge: float | None = None, unit: str = "", optional: bool = False) -> Any:
    """A list of exactly 3 finite numbers (optionally ``null``)."""
    bounds = _bounds_text(None, ge, None, None, unit)
    one = "a finite number" + (f" {bounds}" if bounds else "")
    desc = "a list of 3 finite numbers" + (f" ({bounds})" if bounds else "")
    if optional:
        desc = f"null or {desc}"

    def check(v: Any) -> list[float] | None:
        if v is None and optional:
            return None
        if not isinstance(v, list) or len(v) != 3:
            got = f"a list of {len(v)}" if isinstance(v, list) else _got(v)
            raise _fail(f"must be {desc}, got {got}")
        bad = [
            ((i,), f"must be {one}, got {_got(x)}", x)
            for i, x in enumerate(v)
            if _finite_number(x, ge=ge) is None
        ]
        if bad:
            raise _fail_at("triple", bad)
        return [float(x) for x in v]

    return Annotated[list[float] | None, PlainValidator(check), Allowed(desc)]


def OptionalFlag() -> Any:
    """``true``, ``false`` or ``null``."""

    def check(v: Any) -> bool | None:
        if v is not None and not isinstance(v, bool):
            raise _fail(f"must be true, false or null, got {_got(v)}")
        return v

    return Annotated[bool | None, PlainValidator(check), Allowed("true, false or null")]


# --------------------------------------------------------------------------------------
# Library objects from the sections


def _make_plant(
    plant, L, radius, mass, inertia, wheel_inertia, wheel_loads, slip_eps, gravity, traction,
    wheel_angles=True,
):  # fmt: skip
    """The plant of ``model``: ``OmniRobot`` (slip) or ``IdealOmniRobot`` (ideal)."""
    if plant == "ideal":
        return jaxslip.IdealOmniRobot(
            L=L, radius=radius, mass=mass, inertia=inertia, wheel_inertia=wheel_inertia
        )
    return jaxslip.OmniRobot(
        curve=traction,
        L=L,
        radius=radius,
        mass=mass,
        inertia=inertia,
        wheel_inertia=wheel_inertia,
        wheel_loads=wheel_loads,
        slip_eps=slip_eps,
        gravity=gravity,
        wheel_angles=wheel_angles,
    )


def _make_controller(law, kp, kv, ki, frame):
    """The control law of ``controller``; ``kv = null`` means ``2 sqrt(kp)`` (per axis).

    Works on NumPy values (validation) and on JAX tracers (inside a sweep), so a swept
    ``kp`` carries its ``kv`` along.
    """
    if kv is None:
        kv = 2.0 * kp**0.5  # critical damping of eq. (17), the paper's choice
    if law == "pid":
        return jaxslip.CartesianPID(kp=kp, kv=kv, ki=0.0 if ki is None else ki, frame=frame)
    if ki is not None:
        raise ValueError(
            "ki must be null for law model_based (only the pid law has an integral gain)"
        )
    return jaxslip.ModelBased(kp=kp, kv=kv, frame=frame)


class RobotModelConfig(ModuleSpec):
    """The robot (Balakrishna & Ghosal Sec. VI): builds ``OmniRobot`` or ``IdealOmniRobot``.

    Attributes:
        plant: ``slip`` (``OmniRobot``, eq. (5)-(11)) or ``ideal`` (``IdealOmniRobot``,
            eq. (13); ``traction``, ``wheel_loads``, ``slip_eps`` are then unused).
        L: wheel distance from the centre, m (paper: 0.5).
        radius: wheel radius, m (paper: 0.1).
        mass: ``M_p``, kg (paper: 50).
        inertia: ``I_p``, kg m^2 (paper: 5).
        wheel_inertia: ``I_i`` per wheel, kg m^2 (paper: 2).
        wheel_loads: normal loads ``[N_1, N_2, N_3]``, N; null -> ``M_p g / 3`` each (the
            paper does not give the split).
        slip_eps: slip regularisation, rad/s.
        gravity: ``g``, m/s^2, for the default ``wheel_loads``.
        traction: the traction curve, ``{model: NAME, ...}`` from ``jaxslip.TRACTION_CURVES``.
        wheel_angles: keep the wheel angles in the state (``false`` drops them, which
            feed back into nothing: cheaper implicit steps for large sweeps).
    """

    target: ClassVar = staticmethod(_make_plant)

    plant: Text(choices=("slip", "ideal")) = Field(
        "slip", description="slip (OmniRobot) or ideal (IdealOmniRobot)"
    )
    L: Finite(gt=0, unit="m") = Field(0.5, description="wheel distance from the centre, m")
    radius: Finite(gt=0, unit="m") = Field(0.1, description="wheel radius r, m")
    mass: Finite(gt=0, unit="kg") = Field(50.0, description="M_p, kg")
    inertia: Finite(gt=0, unit="kg m^2") = Field(5.0, description="I_p, kg m^2")
    wheel_inertia: Finite(gt=0, unit="kg m^2") = Field(2.0, description="I_i per wheel, kg m^2")
    wheel_loads: Triple(ge=0, unit="N", optional=True) = Field(
        None, description="[N_1, N_2, N_3], N; null -> M_p g / 3 each"
    )
    slip_eps: Finite(gt=0, unit="rad/s") = Field(
        jaxslip.tires.slip.DEFAULT_SLIP_EPS, description="slip regularisation, rad/s"
    )
    gravity: Finite(gt=0, unit="m/s^2") = Field(
        jaxslip.vehicles.STANDARD_GRAVITY, description="g, m/s^2 (for the default wheel_loads)"
    )
    traction: registry_field(jaxslip.TRACTION_CURVES, "model") = Field(
        description="traction curve: {model: NAME, PARAM: VALUE, ...} (unused by plant: ideal)"
    )
    wheel_angles: Flag() = Field(
        True, description="keep theta_1..3 in the state (false: 9 states, cheaper steps)"
    )


class ControllerConfig(ModuleSpec):
    """The control law: builds ``jaxslip.CartesianPID`` or ``jaxslip.ModelBased``.

    Attributes:
        law: ``pid`` (eq. (14)-(15)) or ``model_based`` (eq. (16)).
        kp: proportional gain, scalar or per axis ``[x, y, psi]`` (> 0).
        kv: derivative gain (> 0); null -> ``2 sqrt(kp)``, also per member of a sweep.
        ki: integral gain (>= 0), ``pid`` only; null -> 0.
        frame: ``body`` (exact at any heading) or ``paper`` (eq. (15)-(16) literally).
    """

    target: ClassVar = staticmethod(_make_controller)

    law: Text(choices=("pid", "model_based")) = Field(description="pid or model_based")
    kp: Gain(gt=0) = Field(description="K_p, scalar or [x, y, psi]")
    kv: Gain(gt=0, optional=True) = Field(None, description="K_v; null -> 2 sqrt(K_p)")
    ki: Gain(ge=0, optional=True) = Field(None, description="K_i (pid only); null -> 0")
    frame: Text(choices=("body", "paper")) = Field("body", description="body or paper")


class SplineSpec(ModuleSpec):
    """Base of the ``spline`` reference's spec: checks ``points`` (rows of 2 or 3 numbers)."""

    @field_validator("points", mode="before", check_fields=False)
    @classmethod
    def _rows(cls, v: Any) -> Any:
        desc = "a list of rows [x, y] or [x, y, psi] of finite numbers (m, m, rad)"
        if not isinstance(v, list) or not v:
            raise _fail(f"must be {desc}, got {_got(v)}")
        bad = []
        for i, row in enumerate(v):
            if not isinstance(row, list) or len(row) not in (2, 3):
                bad.append(((i,), f"must be a row [x, y] or [x, y, psi], got {_got(row)}", row))
                continue
            for j, x in enumerate(row):
                if _finite_number(x) is None:
                    bad.append(((i, j), f"must be a finite number, got {_got(x)}", x))
        if bad:
            raise _fail_at("points", bad)
        return [[float(x) for x in row] for row in v]


SPEC_BASES[jaxslip.SplinePath] = SplineSpec


class InitialStateConfig(StrictModel):
    """Where the robot starts (``ClosedLoop.initial_state``).

    Attributes:
        start: ``rest`` (at the reference pose at t0, not moving) or ``on_reference``
            (moving with the reference, wheels rolling without slip).
        offset: ``[dx, dy, dpsi]`` added to the start pose, m, m, rad.
        speed_fraction: if not null, overrides ``start``: the robot starts rolling at this
            fraction of the reference velocity (0: ``rest``, 1: ``on_reference``);
            dimensionless, sweepable.
    """

    start: Text(choices=("rest", "on_reference")) = "rest"
    offset: Triple() = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    speed_fraction: Finite(ge=0, optional=True) = None


_SOLVER_DEFAULTS = {"name": "Rodas5", "linear_solver": "inverse", "rtol": 1e-6, "atol": 1e-8}


class RobotSolverSection(KindSolverSection):
    """The solver, defaulting for this kind to jaxslip's Rodas5 (Rosenbrock) with
    ``linear_solver: inverse``, ``rtol 1e-6``, ``atol 1e-8``; any key may be overridden."""

    defaults: ClassVar[dict[str, Any]] = _SOLVER_DEFAULTS


class RobotSweepConfig(SweepConfig):
    """Members (see :class:`~jaxslip.cli.config.SweepConfig`), solved ``chunk_size`` at a time.

    Attributes:
        chunk_size: members per compiled, vmapped solve (the last chunk is padded); the
            run uses ``min(chunk_size, members)``.
    """

    chunk_size: Integer(ge=1, le=1_000_000) = 64


class RobotOutputConfig(OutputConfig):
    """Output options (see :class:`~jaxslip.cli.config.OutputConfig`).

    Attributes:
        keep_trajectories: store every member's trajectory; null -> only with at most
            64 members. The plots other than ``heatmap`` need them.
    """

    keep_trajectories: OptionalFlag() = None


def _paper_values(v: Any) -> dict[str, list[float | None]]:
    names = ", ".join(METRIC_DEFINITIONS)
    if not isinstance(v, Mapping) or not v:
        raise _fail(f"must be a mapping from metric names ({names}) to lists, got {_got(v)}")
    bad, out = [], {}
    for k, vals in v.items():
        if k not in METRIC_DEFINITIONS:
            bad.append(((str(k),), f"unknown metric {k!r}; allowed: {names}", k))
        elif not isinstance(vals, list) or not vals:
            bad.append(
                ((k,), f"must be a list of numbers (one per member), got {_got(vals)}", vals)
            )
        else:
            for i, x in enumerate(vals):
                if x is not None and _finite_number(x) is None:
                    bad.append(((k, i), f"must be a finite number or null, got {_got(x)}", x))
            out[k] = [None if x is None else float(x) for x in vals]
    if bad:
        raise _fail_at("paper", bad)
    return out


class CompareConfig(StrictModel):
    """Published figures to set beside this run's, one per member (in member order).

    Attributes:
        table: key of the comparison list in ``summary.json`` (e.g. ``table1``).
        source: where the figures come from.
        paper: metric name -> one value per member (null where the paper has none).
    """

    table: Text() = "comparison"
    source: Text() = ""
    paper: Annotated[
        dict[str, list[float | None]],
        PlainValidator(_paper_values),
        Allowed("a mapping from metric names to one value per member"),
    ]

    @field_validator("table", mode="after")
    @classmethod
    def _table_name(cls, v: str) -> str:
        if not v.isidentifier():
            raise _fail(f"must be an identifier such as table1, got {v!r}")
        if v in _SUMMARY_KEYS:
            raise _fail(f"{v!r} is a key summary.json already has; choose another name")
        return v


class ClosedLoopConfig(ExperimentConfig):
    """The sections that build a :class:`jaxslip.ClosedLoop` and its start state (shared by
    the kinds that run the robot in closed loop: ``robot``, ``tune_gains``)."""

    model: RobotModelConfig
    controller: ControllerConfig
    reference: registry_field(jaxslip.REFERENCES, "path") = Field(
        description="reference trajectory: {path: NAME, PARAM: VALUE, ...}"
    )
    initial_state: InitialStateConfig = Field(default_factory=InitialStateConfig)


class RobotConfig(ClosedLoopConfig):
    """Config of the ``robot`` experiment kind."""

    plot_names: ClassVar[tuple[str, ...]] = ("xy_time", "paths", "error_dynamics", "heatmap")
    default_plots: ClassVar[tuple[str, ...]] = ("xy_time", "paths", "error_dynamics", "heatmap")

    experiment: Literal["robot"]
    compare: CompareConfig | None = None
    solver: RobotSolverSection = Field(
        default_factory=lambda: RobotSolverSection.model_validate({})
    )
    sweep: RobotSweepConfig | None = None
    executor: ExecutorConfig | None = None
    output: RobotOutputConfig = Field(default_factory=RobotOutputConfig, validate_default=True)


# --------------------------------------------------------------------------------------
# The builder: swept scalars -> ClosedLoop, inside the trace


def _is_number_tree(v: Any) -> bool:
    if isinstance(v, float):
        return True
    if isinstance(v, list | tuple) and v:
        return all(_is_number_tree(x) for x in v)
    return False


class _Recipe(eqx.Module):
    """How to construct one library object: ``target(**kwargs)``; numbers are arrays."""

    target: Callable[..., Any] = eqx.field(static=True)
    rename: tuple[tuple[str, str], ...] = eqx.field(static=True)
    kwargs: dict[str, Any]

    @classmethod
    def of(cls, spec: ModuleSpec) -> _Recipe:
        kwargs: dict[str, Any] = {}
        for key in spec.library_fields():
            v = getattr(spec, key)
            if isinstance(v, ModuleSpec):
                kwargs[key] = cls.of(v)
            elif _is_number_tree(v):
                kwargs[key] = np.asarray(v, dtype=np.float64)
            else:
                kwargs[key] = v  # strings, flags, integers, None: static
        to_lib = tuple((v, k) for k, v in type(spec).rename.items())
        return cls(type(spec).target, to_lib, kwargs)

    def construct(self, prefix: tuple[str, ...], values: Mapping[tuple[str, ...], Any]) -> Any:
        to_lib = dict(self.rename)
        kwargs = {}
        for key, v in self.kwargs.items():
            path = (*prefix, key)
            if isinstance(v, _Recipe):
                v = v.construct(path, values)
            elif path in values:
                v = values[path]
            kwargs[to_lib.get(key, key)] = v
        return self.target(**kwargs)


class RobotBuilder(eqx.Module):
    """``params -> (ClosedLoop, y0)`` for :func:`jaxslip.sweep`: a pure JAX function.

    It holds the base config's numbers as arrays (so the compiled chunk solve takes them
    as inputs and is shared by every config of the same structure) and, on each call,
    constructs the plant, controller and reference with the swept values in place, through
    the same constructors that validated the config.

    Fields:
        sections: a :class:`_Recipe` per section (``model``, ``controller``, ``reference``).
        params: ``(parameter name, config path)`` of each swept value.
        start: ``initial_state.start``.
        offset: ``initial_state.offset``, m, m, rad.
        speed_fraction: ``initial_state.speed_fraction`` (``None``: ``start`` decides).
        t0: start time, s.
    """

    sections: dict[str, _Recipe]
    params: tuple[tuple[str, tuple[str, ...]], ...] = eqx.field(static=True)
    start: str = eqx.field(static=True)
    offset: np.ndarray
    speed_fraction: np.ndarray | None
    t0: np.ndarray

    @classmethod
    def from_config(cls, config: ClosedLoopConfig, params: Mapping[str, str]) -> RobotBuilder:
        """From a validated config; ``params`` maps parameter names to dotted config paths."""
        return cls(
            sections={
                k: _Recipe.of(getattr(config, k)) for k in ("model", "controller", "reference")
            },
            params=tuple((name, tuple(path.split("."))) for name, path in params.items()),
            start=config.initial_state.start,
            offset=np.asarray(config.initial_state.offset, dtype=np.float64),
            speed_fraction=(
                None if (sf := config.initial_state.speed_fraction) is None else np.asarray(sf)
            ),
            t0=np.asarray(config.time.t0, dtype=np.float64),
        )

    def model(self, params: Mapping[str, Any]) -> jaxslip.ClosedLoop:
        values = {path: params[name] for name, path in self.params if name in params}
        parts = {k: r.construct((k,), values) for k, r in self.sections.items()}
        return jaxslip.ClosedLoop(parts["model"], parts["controller"], parts["reference"])

    def __call__(self, params: Mapping[str, Any]):
        model = self.model(params)
        speed = self.speed_fraction
        for name, path in self.params:
            if path == ("initial_state", "speed_fraction"):
                speed = params[name]
        kwargs = {} if speed is None else {"speed_fraction": speed}
        return model, model.initial_state(self.start, offset=self.offset, t0=self.t0, **kwargs)


@eqx.filter_jit
def _outputs_batch(builder: RobotBuilder, params, ts, ys):
    import jax

    return jax.vmap(lambda p, y: builder.model(p).evaluate_outputs(ts, y))(params, ys)


@eqx.filter_jit
def _error_dynamics_batch(builder: RobotBuilder, params, ts, ys):
    import jax

    return jax.vmap(lambda p, y: jaxslip.control.analysis.error_dynamics(builder.model(p), ts, y))(
        params, ys
    )


# --------------------------------------------------------------------------------------
# The experiment


@dataclasses.dataclass
class _Prepared:
    builder: RobotBuilder
    grid: jaxslip.Grid | jaxslip.MemberList
    params: dict[str, str]  # parameter name -> config path
    keep: bool
    chunk_size: int
    state_names: tuple[str, ...]
    error_dynamics: bool
    fingerprint: dict[str, Any]
    out_dir: Path | None = None
    done_before: int = 0


def _identity(resolved: Mapping[str, Any]) -> dict[str, Any]:
    """The parts of a resolved config that decide the numbers (for resuming a store):
    all but ``name``, ``description``, ``compare``, ``executor`` and the plot options."""
    import yaml

    from jaxslip.cli.output import dump_yaml

    skip = ("name", "description", "compare", "executor")
    data = {k: v for k, v in resolved.items() if k not in skip}
    out = data.get("output")
    keep = out.get("keep_trajectories") if isinstance(out, Mapping) else None
    data["output"] = {"keep_trajectories": keep}
    return yaml.safe_load(dump_yaml(data))  # plain YAML data, as read back from a file


def _coord_values(values: list[Any]) -> np.ndarray:
    return np.asarray(values, dtype=np.float64)


def _scalar_or_list(a: Any) -> float | list[float]:
    a = np.asarray(a, dtype=np.float64)
    return float(a) if a.ndim == 0 else a.tolist()


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(float(v))


@EXPERIMENTS.register("robot")
class RobotExperiment(Experiment):
    """Three-omni-wheel robot with slip in closed loop (Balakrishna & Ghosal Sec. V-VI)."""

    output_files: ClassVar[tuple[str, ...]] = (SWEEP_STORE,)

    name: ClassVar[str] = "robot"
    Config: ClassVar = RobotConfig
    sweepable: ClassVar[tuple[str, ...]] = ("model", "controller", "reference", "initial_state")
    plots: ClassVar[dict[str, str]] = {
        "xy_time": "x(t), y(t) and the tracking error beside the reference (Fig. 5 / 6)",
        "paths": "the paths in the plane beside the reference path",
        "error_dynamics": "per member: the Lyapunov bound ||A^-1 D|| against ||Y||, and the "
        "traction margin over time (eq. (17)-(22); model-based law, slip plant)",
        "heatmap": "max radial error over a two-axis grid sweep (log colour scale; failed "
        "members marked)",
    }

    def reserved_names(self, config: ExperimentConfig) -> set[str]:
        return {
            *super().reserved_names(config),
            *_STATE_NAMES,
            *_OUTPUT_UNITS,
            *_ED_UNITS,
            *METRIC_DEFINITIONS,
            "num_steps",
            "done",
            "ys",
            "state",
            "chunk",
            _SINGLE,
        }

    # ---------------------------------------------------------------- prepare

    def prepare(self, plan: Plan) -> _Prepared:
        cfg: RobotConfig = plan.config  # type: ignore[assignment]
        n = len(plan.members)
        problems: list[Problem] = []

        # Only numbers can be swept: the members share one compiled solve.
        sweep = cfg.sweep
        modes = {p: m for m, p in sweep.axes()} if sweep is not None else {}
        values_of = {**sweep.grid, **sweep.zip} if sweep is not None else {}
        for path in plan.sweep_paths:
            for i, v in enumerate(values_of[path]):
                if not _is_number(v):
                    problems.append(
                        Problem(
                            ("sweep", modes[path], path, i),
                            f"must be a number, got {_got(v)}: the robot experiment sweeps "
                            "numeric parameters only (the members share one compiled solve)",
                        )
                    )
        if not problems and plan.members:
            member = plan.members[0].config
            for path in plan.sweep_paths:
                node: Any = member
                for part in path.split("."):
                    node = getattr(node, part, None)
                if not isinstance(node, float):
                    problems.append(
                        Problem(
                            ("sweep", modes[path], path),
                            f"{path} is not a numeric scalar parameter (got {_got(node)}); "
                            "only numbers such as model.traction.mu_peak, controller.kp or "
                            "reference.period can be swept",
                        )
                    )

        # Trajectories, plots.
        keep = cfg.output.keep_trajectories
        keep = n <= KEEP_TRAJECTORIES_UP_TO if keep is None else keep
        ed = keep and cfg.controller.law == "model_based" and cfg.model.plant == "slip"
        grid2d = sweep is not None and len(sweep.grid) == 2 and not sweep.zip
        why = {
            "xy_time": None if keep else "needs trajectories",
            "paths": None if keep else "needs trajectories",
            "error_dynamics": (
                None
                if ed
                else "needs controller.law: model_based, model.plant: slip and trajectories"
            ),
            "heatmap": None if grid2d else "needs a sweep with exactly two grid axes and no zip",
        }
        raw_out = plan.raw.get("output")
        given = isinstance(raw_out, Mapping) and raw_out.get("plots") is not None
        if given:
            for i, p in enumerate(cfg.output.plots or []):
                if why.get(p):
                    hint = (
                        f" ({n} members: set output.keep_trajectories: true)"
                        if why[p] == "needs trajectories"
                        else ""
                    )
                    problems.append(Problem(("output", "plots", i), f"{p} {why[p]}{hint}"))
        else:
            plots = [p for p in cfg.output.plots or [] if not why.get(p)]
            output = cfg.output.model_copy(update={"plots": plots})
            plan.config = cfg = cfg.model_copy(update={"output": output})

        # Comparison with a paper: one value per member.
        if cfg.compare is not None:
            for k, vals in cfg.compare.paper.items():
                if len(vals) != n:
                    problems.append(
                        Problem(
                            ("compare", "paper", k),
                            f"has {len(vals)} values but the run has {n} member"
                            f"{'s' * (n != 1)}; give one per member, in member order",
                        )
                    )
        if problems:
            raise plan.error(problems)

        # The members: a product grid where possible (so the store reshapes onto it).
        params = {plan.coord_names[p]: p for p in plan.sweep_paths}
        if not params:
            grid: Any = jaxslip.MemberList.from_dict({_SINGLE: [0.0]})
        elif sweep is not None and not sweep.zip:
            grid = jaxslip.Grid.from_dict(
                {plan.coord_names[p]: _coord_values(v) for p, v in sweep.grid.items()}
            )
        else:
            grid = jaxslip.MemberList.from_dict(
                {
                    plan.coord_names[p]: _coord_values([m.values[p] for m in plan.members])
                    for p in plan.sweep_paths
                }
            )
        builder = RobotBuilder.from_config(cfg, params)

        # Probe the closed loop abstractly (shapes only): catches what the sections'
        # own checks cannot see, such as a reference of the wrong dimension.
        first = {k: np.asarray(v[0]) for k, v in grid.members().items()}

        def probe(b, p):
            model, y0 = b(p)
            t = b.t0
            return model.reference(t), model.vector_field(t, y0, None), model.outputs(t, y0)

        try:
            with jaxslip.float64_mode():
                (xd, vd, ad), dy, _ = eqx.filter_eval_shape(probe, builder, first)
        except Exception as e:  # noqa: BLE001 - any failure here is the config's
            raise plan.error(
                [Problem(("reference",), f"the closed loop cannot be evaluated: {e}")]
            ) from None
        bad = [a.shape for a in (xd, vd, ad) if a.shape != (3,)]
        if bad:
            raise plan.error(
                [Problem(("reference",), f"must give a pose (x, y, psi), got shape {bad[0]}")]
            )
        chunk = min(sweep.chunk_size if sweep is not None else 64, n)
        model0 = builder.model(first)
        return _Prepared(
            builder=builder,
            grid=grid,
            params=params,
            keep=bool(keep),
            chunk_size=chunk,
            state_names=tuple(model0.state_names),
            error_dynamics=bool(ed),
            fingerprint={"experiment": self.name, "config": _identity(plan.resolved())},
        )

    stored_per_save: ClassVar[int] = 32

    def identity(self, resolved: Mapping[str, Any]) -> dict[str, Any]:
        return _identity(resolved)

    def stored_values_per_save(self, config: Any, n_members: int) -> int:
        # Without trajectories only the per-member metrics are kept.
        keep = config.output.keep_trajectories
        keep = n_members <= KEEP_TRAJECTORIES_UP_TO if keep is None else keep
        return self.stored_per_save if keep else 0

    # ---------------------------------------------------------------- resume

    def open_out_dir(self, plan: Plan, prepared: _Prepared, out: Path) -> None:
        """Count what an earlier run's sweep store in ``out`` has done: a store made by the
        same config is resumed. (One made by a different config never gets here: the
        runner's ``check_out_dir`` compares this kind's :meth:`identity` of the two
        configs first and refuses it, exit status 2.)
        """
        import xarray as xr

        prepared.out_dir = out
        store = out / SWEEP_STORE
        if not (store / "zarr.json").exists():
            return
        try:
            done = xr.open_zarr(store, consolidated=False)["done"].values
            prepared.done_before = int(np.count_nonzero(done))
        except Exception:  # noqa: BLE001 - an unreadable store is reported by the sweep
            prepared.done_before = 0

    # ---------------------------------------------------------------- run

    def run(self, plan: Plan, prepared: _Prepared, reporter: Any) -> RunResult:
        cfg: RobotConfig = plan.config  # type: ignore[assignment]
        n = len(plan.members)
        chunk = prepared.chunk_size
        n_chunks = -(-n // chunk)
        store = prepared.out_dir / SWEEP_STORE if prepared.out_dir is not None else None
        solver = cfg.solver
        computed = [0]
        bar = None
        if reporter.interactive and n_chunks - prepared.done_before > 0:
            from tqdm import tqdm

            bar = tqdm(
                total=n_chunks,
                initial=prepared.done_before,
                desc="jaxslip: sweep chunks",
                unit="chunk",
                file=reporter.stream or sys.stderr,
                leave=False,
            )
        step = max(1, n_chunks // 10)

        def progress(done: int, total: int) -> None:
            computed[0] += 1
            if bar is not None:
                bar.update(1)
            elif done == total or done % step == 0:
                reporter.info(f"  chunk {done}/{total} done")

        resume = (
            f"; resuming {store}: {prepared.done_before} of {n_chunks} chunks already done"
            if prepared.done_before
            else ""
        )
        message = (
            f"solving {n} member{'s' * (n != 1)} in {n_chunks} chunk{'s' * (n_chunks != 1)} "
            f"of {chunk} ({solver.name}, rtol {solver.rtol:g}, atol {solver.atol:g}; the "
            f"first chunk compiles){resume}"
        )
        try:
            with reporter.stage("solve", message), warnings.catch_warnings():
                # zarr notes that fixed-width strings (the state names) are not in the
                # zarr v3 spec yet; they read back fine with xarray.
                warnings.filterwarnings("ignore", message=".*Zarr V3 specification.*")
                res = jaxslip.sweep(
                    prepared.builder,
                    prepared.grid,
                    metrics=jaxslip.control.metrics.tracking_metrics,
                    t0=cfg.time.t0,
                    t1=cfg.time.t1,
                    n_save=cfg.time.n_save,
                    config=solver.config,
                    chunk_size=chunk,
                    store=store,
                    executor=cfg.executor.make() if cfg.executor is not None else None,
                    keep_trajectories=prepared.keep,
                    state_names=prepared.state_names,
                    fingerprint=prepared.fingerprint,
                    progress=progress,
                )
        except ValueError as e:
            if "holds a different sweep" in str(e):
                raise UsageError(f"--out {prepared.out_dir}: {e}") from None
            raise
        finally:
            if bar is not None:
                bar.close()

        sds = res.dataset
        codes = np.asarray(sds["status"].values, dtype=np.int64)
        failures = {f["member"]: f for f in res.failures()}
        ts = np.asarray(sds["time"].values) if prepared.keep else None
        statuses: list[MemberStatus] = []
        metrics: list[dict[str, float | None]] = []
        for k in range(n):
            ok = bool(codes[k] == 0)
            f = failures.get(k)
            result = "successful" if ok else (f["result"] if f else "not_run")
            statuses.append(
                MemberStatus(
                    ok=ok,
                    result=result,
                    message="" if ok else (f["message"] if f else "chunk not run"),
                    stats={"num_steps": int(sds["num_steps"].values[k])},
                )
            )
            row = {}
            for name in METRIC_DEFINITIONS:
                v = float(sds[name].values[k]) if name in sds else float("nan")
                row[name] = v if ok and math.isfinite(v) else None
            metrics.append(row)

        params = {k: np.asarray(v) for k, v in prepared.grid.members().items()}
        ok_mask = codes == 0
        ed_figures: list[dict[str, float | None]] | None = None
        with reporter.stage("outputs", "evaluating derived outputs"):
            ds, ed_figures = self._dataset(plan, prepared, sds, params, ok_mask, ts)

        member_extra = []
        for k, member in enumerate(plan.members):
            ctrl = member.config.controller.module
            plant = member.config.model.module
            eff: dict[str, Any] = {"kp": _scalar_or_list(ctrl.kp), "kv": _scalar_or_list(ctrl.kv)}
            if isinstance(ctrl, jaxslip.CartesianPID):
                eff["ki"] = _scalar_or_list(ctrl.ki)
            if isinstance(plant, jaxslip.OmniRobot):
                eff["wheel_loads_N"] = _scalar_or_list(plant.wheel_loads)
            extra = {"effective_parameters": eff}
            if ed_figures is not None:
                extra["error_dynamics"] = ed_figures[k]
            member_extra.append(extra)

        extra: dict[str, Any] = {
            "member_extra": member_extra,
            "sweep_run": {
                "store": SWEEP_STORE if store is not None else None,
                "chunk_size": chunk,
                "n_chunks": n_chunks,
                "chunks_computed": computed[0],
                "chunks_resumed": n_chunks - computed[0],
                "keep_trajectories": prepared.keep,
                "members_as": type(prepared.grid).__name__,
                "parameters": dict(prepared.params),  # store coordinate -> config path
                "store_parameters": list(prepared.grid.names),  # member_index: no sweep
                "first_chunk_s": round(res.timings.get("first_chunk_s", 0.0), 4),
                "other_chunks_s": round(res.timings.get("other_chunks_s", 0.0), 4),
            },
        }
        if ed_figures is not None:
            extra["error_dynamics_definitions"] = dict(ERROR_DYNAMICS_DEFINITIONS)
        if cfg.compare is not None:
            extra["compare"] = {
                "table": cfg.compare.table,
                "source": cfg.compare.source,
                "metrics": list(cfg.compare.paper),
            }
            extra[cfg.compare.table] = self._comparison(plan, cfg.compare, metrics, member_extra)
        return RunResult(
            dataset=ds,
            members=statuses,
            metrics=metrics,
            metric_definitions=dict(METRIC_DEFINITIONS),
            extra=extra,
            context={"sweep": res, "prepared": prepared, "ok": ok_mask},
        )

    def _comparison(self, plan, compare, metrics, member_extra) -> list[dict[str, Any]]:
        rows = []
        for k, member in enumerate(plan.members):
            row: dict[str, Any] = {"member": k, "label": plan.label(member)}
            row.update({plan.coord_names[p]: v for p, v in member.values.items()})
            curve = member.config.model.module
            curve = getattr(curve, "curve", None)
            if "mu_peak" not in row and curve is not None and hasattr(curve, "mu_peak"):
                row["mu_peak"] = _scalar_or_list(curve.mu_peak)
            eff = member_extra[k]["effective_parameters"]
            row.setdefault("kp", eff["kp"])
            row.setdefault("kv", eff["kv"])
            for name, vals in compare.paper.items():
                row[name] = metrics[k][name]
                row[f"paper_{name}"] = vals[k]
            rows.append(row)
        return rows

    def _dataset(self, plan, prepared: _Prepared, sds, params, ok_mask, ts):
        """The named dataset of ``trajectories.zarr`` (and the error-dynamics figures)."""
        import jax.numpy as jnp
        import xarray as xr

        cfg = plan.config
        n = len(plan.members)
        coords: dict[str, Any] = {"member": ("member", np.arange(n))}
        for path in plan.sweep_paths:
            coords[plan.coord_names[path]] = (
                "member",
                _coord_values([m.values[path] for m in plan.members]),
                {"config_path": path},
            )
        data_vars: dict[str, Any] = {}
        for name, definition in METRIC_DEFINITIONS.items():
            v = np.asarray(sds[name].values, dtype=np.float64)
            data_vars[name] = (
                ("member",),
                np.where(ok_mask, v, np.nan),
                {"description": definition},
            )
        codes = np.asarray(sds["status"].values)
        present = sorted({int(c) for c in codes})
        names = {0: "successful"}
        names.update(
            {int(k): v for k, v in json.loads(sds["status"].attrs.get("codes", "{}")).items()}
        )
        data_vars["status"] = (
            ("member",),
            codes.astype(np.int16),
            {
                "long_name": "diffrax result code of the member's solve (0 = successful)",
                "flag_values": present,
                "flag_meanings": " ".join(names.get(c, "not_run") for c in present),
            },
        )
        data_vars["num_steps"] = (("member",), np.asarray(sds["num_steps"].values, np.int64), {})
        ed_figures = None
        if prepared.keep:
            ys = np.asarray(sds["ys"].values)
            coords["time"] = ("time", ts, {"units": "s"})
            model0 = prepared.builder.model({k: v[0] for k, v in params.items()})
            units = dict(zip(model0.state_names, model0.state_units, strict=True))
            for i, name in enumerate(model0.state_names):
                data_vars[name] = (("member", "time"), ys[..., i], {"units": units[name]})
            with jaxslip.float64_mode():
                jp = {k: jnp.asarray(v) for k, v in params.items()}
                jts, jys = jnp.asarray(ts), jnp.asarray(ys)
                outs = _outputs_batch(prepared.builder, jp, jts, jys)
                outs = {k: np.asarray(v) for k, v in outs.items()}
                for name, v in outs.items():
                    data_vars[name] = (
                        ("member", "time"),
                        v,
                        {"units": _OUTPUT_UNITS.get(name, "")},
                    )
                if prepared.error_dynamics:
                    ed = _error_dynamics_batch(prepared.builder, jp, jts, jys)
                    ed = {k: np.asarray(v) for k, v in ed.items()}
                    ed_figures = self._ed_figures(ed, ts, ok_mask, cfg)
                    data_vars["lyapunov_bound"] = (
                        ("member", "time"),
                        ed["lyapunov_bound"],
                        {"units": _ED_UNITS["lyapunov_bound"], "equation": "(21)"},
                    )
                    data_vars["error_norm"] = (
                        ("member", "time"),
                        ed["error_norm"],
                        {"units": _ED_UNITS["error_norm"], "equation": "(19)"},
                    )
                    for i in range(3):
                        data_vars[f"traction_margin{i + 1}"] = (
                            ("member", "time"),
                            ed["traction_margin"][..., i],
                            {"units": "1", "equation": "(22)"},
                        )
                        data_vars[f"required_traction{i + 1}"] = (
                            ("member", "time"),
                            ed["required_traction"][..., i],
                            {"units": "N", "equation": "(22)"},
                        )
                    for i, axis in enumerate(("x", "y", "psi")):
                        data_vars[f"f_d_{axis}"] = (
                            ("member", "time"),
                            ed["f_d"][..., i],
                            {"units": _ED_UNITS[f"f_d_{axis}"], "equation": "(17)"},
                        )
        ds = xr.Dataset(data_vars, coords=coords)
        ds.attrs.update(
            name=cfg.name,
            experiment=self.name,
            vehicle_model="closed_loop",
            plant=cfg.model.plant,
            controller=cfg.controller.law,
            reference=type(cfg.reference.module).__name__,
            sweep_store=SWEEP_STORE,
        )
        return ds, ed_figures

    @staticmethod
    def _ed_figures(ed, ts, ok_mask, cfg) -> list[dict[str, float | None]]:
        span = float(cfg.time.t1 - cfg.time.t0)
        out = []
        for k in range(ed["lyapunov_bound"].shape[0]):
            if not ok_mask[k]:
                out.append(dict.fromkeys(ERROR_DYNAMICS_DEFINITIONS))
                continue
            margin = ed["traction_margin"][k]
            neg = np.any(margin < 0, axis=-1).astype(np.float64)
            frac = float(np.sum(0.5 * (neg[1:] + neg[:-1]) * np.diff(ts))) / span
            figs = {
                "max_lyapunov_bound": float(np.max(ed["lyapunov_bound"][k])),
                "max_error_norm": float(np.max(ed["error_norm"][k])),
                "min_traction_margin": float(np.min(margin)),
                "fraction_negative_margin": frac,
            }
            out.append({k2: (v if math.isfinite(v) else None) for k2, v in figs.items()})
        return out

    # ---------------------------------------------------------------- plots

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        fn = {
            "xy_time": plot_xy_time,
            "paths": plot_paths,
            "error_dynamics": plot_error_dynamics,
            "heatmap": plot_heatmap,
        }.get(name)
        if fn is None:  # pragma: no cover - names are validated in the config
            raise ValueError(f"unknown plot {name!r}")
        fn(plan, result, path, dpi)


# --------------------------------------------------------------------------------------
# Plots


def _figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _colors(n: int) -> list[Any]:
    if n <= 10:
        return [f"C{k}" for k in range(n)]
    import matplotlib

    cmap = matplotlib.colormaps["viridis"]
    return [cmap(k / max(n - 1, 1)) for k in range(n)]


def _labels(plan: Plan, result: RunResult) -> list[str]:
    out = []
    for k, member in enumerate(plan.members):
        label = plan.label(member)
        if not result.members[k].ok:
            label += f" (failed: {result.members[k].result})"
        out.append(label)
    return out


def _title(plan: Plan, what: str) -> str:
    title = f"{plan.config.name}: {what}"
    desc = plan.config.description.strip().splitlines()
    if desc and len(desc[0]) <= 90:
        title += f"\n{desc[0]}"
    return title


def _same_rows(a: np.ndarray) -> bool:
    return bool(np.allclose(a, a[:1], equal_nan=True))


def _min_span(ax, values: np.ndarray, span: float) -> None:
    """Widen the y limits to at least ``span`` (round-off must not fill the axes)."""
    v = values[np.isfinite(values)]
    if v.size and v.max() - v.min() < span:
        mid = 0.5 * (v.max() + v.min())
        ax.set_ylim(mid - span / 2, mid + span / 2)


def plot_xy_time(plan: Plan, result: RunResult, path: Path, dpi: int = 150) -> None:
    """x(t), y(t) beside the reference (dashed), and the tracking error, per member."""
    ds = result.dataset
    t = ds["time"].values
    n = len(plan.members)
    colors, labels = _colors(n), _labels(plan, result)
    fig = _figure((9.0, 8.5))
    axes = fig.subplots(3, 1, sharex=True)
    for ax, var, ref, ylabel in (
        (axes[0], "X", "x_ref", "x [m]"),
        (axes[1], "Y", "y_ref", "y [m]"),
    ):
        refs = ds[ref].values
        shared = _same_rows(refs)
        for k in range(n):
            ax.plot(
                t, ds[var].values[k], color=colors[k], lw=1.6, label=labels[k] if n <= 12 else None
            )
            if not shared:
                ax.plot(t, refs[k], color=colors[k], lw=1.0, ls="--")
        if shared:
            ax.plot(t, refs[0], color="k", lw=1.2, ls="--", label="reference", zorder=3)
        _min_span(ax, np.concatenate([ds[var].values.ravel(), refs.ravel()]), 1e-3)
        ax.set(ylabel=ylabel)
        ax.grid(alpha=0.3)
    axes[0].set_title(r"(a) $x(t)$: robot (solid), reference (dashed)")
    axes[1].set_title(r"(b) $y(t)$: robot (solid), reference (dashed)")
    err = ds["radial_error"].values if "radial_error" in ds else ds["tracking_error"].values
    what = "radial error |R_d - |(x, y) - c||" if "radial_error" in ds else "tracking error"
    for k in range(n):
        axes[2].plot(t, err[k], color=colors[k], lw=1.4)
    axes[2].set(xlabel="time t [s]", ylabel=f"{what} [m]", title=f"(c) {what}")
    axes[2].grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    fig.suptitle(_title(plan, "position against time"))
    fig.savefig(path, format="png", dpi=dpi)


def plot_paths(plan: Plan, result: RunResult, path: Path, dpi: int = 150) -> None:
    """The paths ``(x, y)`` of the members beside the reference path (dashed)."""
    ds = result.dataset
    n = len(plan.members)
    colors, labels = _colors(n), _labels(plan, result)
    fig = _figure((8.0, 7.5))
    ax = fig.subplots()
    xr_, yr_ = ds["x_ref"].values, ds["y_ref"].values
    shared = _same_rows(xr_) and _same_rows(yr_)
    if shared:
        ax.plot(xr_[0], yr_[0], color="k", ls="--", lw=1.2, label="reference", zorder=3)
    for k in range(n):
        x, y = ds["X"].values[k], ds["Y"].values[k]
        ax.plot(x, y, color=colors[k], lw=1.6, label=labels[k] if n <= 12 else None)
        if not shared:
            ax.plot(xr_[k], yr_[k], color=colors[k], ls="--", lw=0.9)
        fin = np.isfinite(x) & np.isfinite(y)
        if fin.any():
            i0, i1 = np.argmax(fin), len(fin) - 1 - np.argmax(fin[::-1])
            ax.plot([x[i0]], [y[i0]], "o", color=colors[k], ms=5)
            ax.plot([x[i1]], [y[i1]], "s", color=colors[k], ms=5)
    ax.set(xlabel="x [m]", ylabel="y [m]", title="paths: start (dot), end (square)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.suptitle(_title(plan, "paths"))
    fig.savefig(path, format="png", dpi=dpi)


_ED_ROWS = 8


def plot_error_dynamics(plan: Plan, result: RunResult, path: Path, dpi: int = 150) -> None:
    """Per member: ``||[A]^-1 D||`` against ``||Y||`` over time (eq. (21)), and the
    traction margin ``1 - |F_req| / (mu_peak N_i)`` of each wheel (eq. (22))."""
    ds = result.dataset
    t = ds["time"].values
    n = len(plan.members)
    rows = min(n, _ED_ROWS)
    labels = _labels(plan, result)
    fig = _figure((12.0, 2.6 * rows + 1.0))
    axes = np.atleast_2d(fig.subplots(rows, 2, sharex=True, squeeze=False))
    for k in range(rows):
        ax_a, ax_b = axes[k]
        if not result.members[k].ok:
            for ax in (ax_a, ax_b):
                ax.text(0.5, 0.5, f"solve failed ({result.members[k].result}): no trajectory",
                        ha="center", va="center", transform=ax.transAxes, color="C3")  # fmt: skip
                ax.set_yticks([])
            ax_a.set_title(f"{labels[k]}: Lyapunov bound (eq. (21))")
            continue
        bound = ds["lyapunov_bound"].values[k]
        ynorm = ds["error_norm"].values[k]
        ax_a.semilogy(t, np.maximum(ynorm, 1e-12), color="C0", lw=1.6, label=r"$\|Y\|$")
        ax_a.semilogy(
            t, np.maximum(bound, 1e-12), color="C3", lw=1.3, ls="--", label=r"$\|A^{-1}D\|$"
        )
        ax_a.fill_between(
            t, 1e-12, np.maximum(ynorm, 1e-12), where=ynorm > bound, color="C0", alpha=0.12,
            label=r"$\|Y\| > \|A^{-1}D\|$: $V$ decreasing",
        )  # fmt: skip
        fin = np.concatenate([ynorm[np.isfinite(ynorm)], bound[np.isfinite(bound)]])
        fin = fin[fin > 0]
        if fin.size:
            ax_a.set_ylim(max(fin.min() * 0.5, fin.max() * 1e-6), fin.max() * 2.0)
        ax_a.set(ylabel="norm [mixed]", title=f"{labels[k]}: Lyapunov bound (eq. (21))")
        ax_a.grid(alpha=0.3, which="both")
        for i in range(3):
            ax_b.plot(t, ds[f"traction_margin{i + 1}"].values[k], lw=1.3, label=f"wheel {i + 1}")
        ax_b.axhline(0.0, color="k", lw=0.8)
        m = np.stack([ds[f"traction_margin{i + 1}"].values[k] for i in range(3)])
        lo = np.nanmin(m, axis=0) if np.isfinite(m).any() else np.zeros_like(t)
        ax_b.fill_between(t, lo, 0.0, where=lo < 0, color="C3", alpha=0.2, label="margin < 0")
        ax_b.set(
            ylabel=r"$1 - |F_{req}| / \mu_{peak} N$",
            title="traction margin for zero disturbance (eq. (22))",
        )
        ax_b.grid(alpha=0.3)
        if k == 0:
            ax_a.legend(fontsize=7, loc="best")
            ax_b.legend(fontsize=7, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("time t [s]")
    more = f" (first {rows} of {n} members)" if n > rows else ""
    fig.suptitle(_title(plan, f"error dynamics, eq. (17)-(22){more}"))
    fig.savefig(path, format="png", dpi=dpi)


def _outline():
    from matplotlib import patheffects

    return [patheffects.withStroke(linewidth=1.5, foreground="k")]


def plot_heatmap(plan: Plan, result: RunResult, path: Path, dpi: int = 150) -> None:
    """Max radial error (or RMS tracking error without a circle) over a two-axis grid."""
    from matplotlib.colors import LogNorm

    res = result.context["sweep"]
    metric = "max_radial_error_m"
    values = np.asarray(res.dataset[metric].values, dtype=np.float64)
    ok = np.asarray(result.context["ok"])
    if not np.isfinite(values[ok]).any():
        metric = "rms_tracking_error_m"
    da = res.to_grid(metric)
    status = res.to_grid("status").values
    dims = list(da.dims)
    z = np.where(status == 0, da.values, np.nan)
    a, b = (np.asarray(da[d].values) for d in dims)  # first grid axis along x
    fig = _figure((8.5, 6.8))
    ax = fig.subplots()
    pos = z[np.isfinite(z) & (z > 0)]
    norm = LogNorm(vmin=pos.min(), vmax=max(pos.max(), pos.min() * 1.0001)) if pos.size else None
    zz = np.where(np.isfinite(z) & (z > 0), z, np.nan)
    mesh = ax.pcolormesh(a, b, zz.T, shading="nearest", norm=norm, cmap="viridis")
    label = "max radial error [m]" if metric == "max_radial_error_m" else "RMS tracking error [m]"
    fig.colorbar(mesh, ax=ax, label=f"{label} (log scale)")
    if z.size <= 64:  # small grids: the values in the cells
        for i, j in np.ndindex(z.shape):
            if np.isfinite(z[i, j]):
                ax.text(a[i], b[j], f"{z[i, j]:.3g}", ha="center", va="center", fontsize=7,
                        color="w", path_effects=_outline())  # fmt: skip
    ia, ib = np.nonzero(status != 0)
    if ia.size:
        ax.plot(a[ia], b[ib], "x", color="red", ms=7, mew=1.8, label=f"failed ({ia.size})")
        ax.legend(loc="upper right", fontsize=8)
    coord_paths = {plan.coord_names[p]: p for p in plan.sweep_paths}
    ax.set(
        xlabel=f"{dims[0]} ({coord_paths.get(dims[0], dims[0])})",
        ylabel=f"{dims[1]} ({coord_paths.get(dims[1], dims[1])})",
        title=f"{label} over the grid ({z.size} members)",
    )
    fig.suptitle(_title(plan, "sweep"))
    fig.savefig(path, format="png", dpi=dpi)
